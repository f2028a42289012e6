"""`xquad-hil perf`: the table, the JSON and `--strict` on canned figures (the benchmark
itself is not run here: it takes minutes and its figures depend on the machine)."""
import io
import json

import pytest

from xquad_hil.perf import cli as perf_cli, costs, floors, report, targets
from xquad_hil.cli import main
from xquad_hil.sim.airframe import AERO_KEYS, load_airframe


def canned(**over) -> dict:
    """Results as `perf.cli.run` returns them, every target met."""
    r = {
        "machine_before": {"cpus": 2, "load_avg_1_5_15": [0.5, 0.4, 0.3], "python": "3.11"},
        "machine_after": {"cpus": 2, "load_avg_1_5_15": [0.6, 0.4, 0.3], "python": "3.11"},
        "sim": {"dynamics_us": 10.0, "sensors_us": 2.5, "sim_step_us": 14.0, "dyn_plus_sensors_us": 12.5,
                "step_vs_rk4": 1.4},
        "codec": {"hil_sensor_pack_us": 3.0, "hil_sensor_parse_us": 7.0, "hil_actuator_pack_us": 3.0,
                  "hil_actuator_parse_us": 7.0, "hil_sensor_bytes": 76, "hil_actuator_bytes": 93},
        "round_trip": {k: {"median_us": 60.0, "p99_us": 120.0} for k in ("udp", "tcp", "pty")},
        "closed_loop": {
            "udp_400hz": {"exchanges_per_s": 6500.0, "runs": [6400.0, 6500.0, 6600.0],
                          "floor_exchanges_per_s": 9000.0, "floor_runs": [9000.0] * 3, "ratio_to_floor": 0.722},
            "mem_400hz": {"exchanges_per_s": 12500.0, "runs": [12400.0, 12500.0, 12600.0]}},
        "lockstep": {"own_work_us_per_step": 40.0, "own_work_min_us": 38.0, "cpu_us_per_step": 90.0,
                     "exchanges_per_s": 7000.0, "runs": 3, "logging": True},
        "paced": {"lockstep_250hz": {"cpu_us_per_step": 120.0, "steps": 2500, "cpu_pct_core": 3.0},
                  "realtime_250hz": {"cpu_us_per_step": 130.0, "steps": 2500, "cpu_pct_core": 3.25}},
        "realtime": {k: {"rate_hz": hz, "seconds": 10, "steps": 2500, "period_err_p50_us": 5.0,
                         "period_err_p99_us": 150.0, "period_err_max_us": 900.0, "overruns": 0,
                         "longest_overrun_periods": 0.0, "spin_margin_us": 60.0, "longest_stall_ms": 0.9,
                         "skipped_steps": 0, "closest_sends_ms": 3.9, "worst_stall": ""}
                     for k, hz in (("250hz", 250.0), ("250hz_no_recorder", 250.0), ("1000hz", 1000.0))},
        "logging": {"us_per_step": 8.0, "steps": 24000, "mb_per_flight_minute": 3.0},
        "startup": {"hil_answering_s": 0.3, "hil_runs_s": [0.3] * 3, "help_s": 0.1},
        "idle": {"hil_cpu_pct": 0.4, "kk2_cpu_pct": 0.3, "seconds": 3.0},
        "memory": {"flight_minutes": 10.0, "peak_rss_mb": 150.0, "rss_first_fifth_mb": 140.0,
                   "rss_last_fifth_mb": 145.0},
        "direct": {"scenario": "hover", "rate_hz": 400.0, "steps": 8000, "real_time_factor": 90.0,
                   "runs": [90.0] * 3, "wall_real_time_factor": 85.0, "us_per_step": 27.8,
                   "physics_us_per_step": 18.0, "controller_us_per_step": 5.0, "floor_us_per_step": 23.0,
                   "floor_real_time_factor": 108.7, "overhead_us_per_step": 4.8,
                   "floor_in_turns_us_per_step": 25.0, "own_work_beyond_turns_us_per_step": 2.8},
        "px4": {"seconds": 30.0, "ratio_to_jmavsim": 1.1,
                "xquad": {"us_per_step": 220.0, "cpu_pct_core": 5.5, "px4_cpu_pct_core": 10.0, "seconds": 30.0},
                "jmavsim": {"us_per_step": 200.0, "cpu_pct_core": 5.0, "px4_cpu_pct_core": 10.0, "seconds": 30.0}},
        "serial": costs.serial_capacity(57600, {"hil_sensor_bytes": 76, "hil_actuator_bytes": 93}),
        "gym": {"rate_hz": 100.0, "physics_us_per_step": 13.0, "direct_us_per_step": 20.0, "env_us_per_step": 23.0,
                "env_unwrapped_us_per_step": 22.0, "env_vs_direct": 1.15,
                "direct_policy_us_per_step": 24.0, "env_vs_direct_policy": 0.96, "env_rotors_us_per_step": 21.0,
                "env_rotors_vs_direct": 1.05, "vector_runs": [1_200_000] * 3, "vector_4096_vehicle_steps_per_s": 1_200_000,
                "vector_truth_vehicle_steps_per_s": 1_500_000, "vector_vs_physics": 15.6,
                "vector": {"num_envs": 4096, "steps": 300, "vehicle_steps_per_s": 1_200_000,
                           "us_per_batch_step": 3413.0, "episodes_ended": 900},
                "memory_4096_mb": 20.0},
    }
    for path, v in over.items():
        *head, last = path.split("__")
        d = r
        for k in head:
            d = d[k]
        d[last] = v
    r["verdicts"] = targets.verdicts(r)
    return r


def by_key(r):
    return {v["key"]: v for v in r["verdicts"]}


def test_every_target_has_a_verdict_with_figure_and_target_side_by_side():
    r = canned()
    v = by_key(r)
    assert set(v) == {t.key for t in targets.TARGETS}
    assert all(x["met"] for x in v.values())
    assert v["mem_loop"]["figure"] == 12500.0 and v["mem_loop"]["target"] == 12000.0
    assert v["mem_loop"]["margin"] == pytest.approx(500.0)
    assert v["paced_cpu_lockstep"]["op"] == "<=" and v["paced_cpu_lockstep"]["margin"] == pytest.approx(20.0)
    assert targets.missed(r) == []


def test_misses_say_by_how_much():
    r = canned(paced__lockstep_250hz__cpu_us_per_step=180.0, closed_loop__mem_400hz__exchanges_per_s=9000.0,
               realtime__1000hz__overruns=2)
    v = by_key(r)
    assert v["paced_cpu_lockstep"]["met"] is False and v["paced_cpu_lockstep"]["margin"] == pytest.approx(-40.0)
    assert v["mem_loop"]["met"] is False and v["mem_loop"]["margin"] == pytest.approx(-3000.0)
    assert v["rt_1k_overruns"]["met"] is False
    assert {m["key"] for m in targets.missed(r)} == {"paced_cpu_lockstep", "mem_loop", "rt_1k_overruns"}
    text = report.table(r)
    assert "MISSED by 40 us" in text and "MISSED by 3,000/s" in text
    assert f"targets: {len(targets.TARGETS) - 3} of {len(targets.TARGETS)} met, 3 missed" in text


def test_a_target_below_the_machines_floor_is_missed_and_says_so():
    r = canned(paced__lockstep_250hz__cpu_us_per_step=300.0,
               paced__floor_250hz={"cpu_us_per_step": 160.0, "rate_hz": 250.0, "steps": 1950},
               closed_loop__mem_400hz__exchanges_per_s=13000.0,
               closed_loop__mem_400hz__floor_exchanges_per_s=14000.0,
               closed_loop__mem_400hz__ratio_to_floor=0.929)
    v = by_key(r)
    pc = v["paced_cpu_lockstep"]
    assert pc["met"] is False and pc["floor"] == 160.0 and pc["floor_met"] is False
    assert v["mem_loop"]["met"] is True and v["mem_loop"]["floor_met"] is True
    assert "paced_cpu_lockstep" in {m["key"] for m in targets.missed(r)}        # a floor never passes a miss
    text = report.table(r)
    assert "MISSED; floor 160 too" in text
    assert "floor: bare pymavlink + physics" in text
    r = canned(lockstep__own_work_us_per_step=70.0,
               lockstep__floor={"own_work_us_per_step": 64.0, "exchanges_per_s": 6500.0, "steps": 2500})
    own = by_key(r)["lockstep_own"]
    assert own["met"] is False and own["floor"] == 64.0 and own["floor_met"] is False
    assert "MISSED; floor 64 too" in report.table(r) and "64.0 us/step own work" in report.table(r)
    r = canned(realtime__1000hz__overruns=40,
               realtime__floor_1000hz={"rate_hz": 1000.0, "seconds": 60, "steps": 60000, "period_err_p50_us": 0.0,
                                       "period_err_p99_us": 90.0, "period_err_max_us": 4000.0, "overruns": 25,
                                       "longest_overrun_periods": 4.0, "spin_margin_us": 200.0})
    ov = by_key(r)["rt_1k_overruns"]
    assert ov["met"] is False and ov["floor"] == 25 and ov["floor_met"] is False
    assert by_key(r)["rt_1k_p99"]["floor_met"] is True
    assert "floor 1000hz (a loop that only keeps deadlines): p99 90.0 us, 25 overruns" in report.table(r)
    assert {m["key"] for m in targets.missed(r)} == {"rt_1k_overruns"}         # a miss below a floor stays a miss


def test_udp_loop_below_target_is_judged_by_its_ratio_to_the_floor():
    r = canned(closed_loop__udp_400hz__exchanges_per_s=4000.0, closed_loop__udp_400hz__ratio_to_floor=0.8)
    v = by_key(r)
    assert v["udp_loop"]["met"] is True and "floor" in v["udp_loop"]["note"]
    r = canned(closed_loop__udp_400hz__exchanges_per_s=4000.0, closed_loop__udp_400hz__ratio_to_floor=0.5)
    v = by_key(r)
    assert v["udp_loop"]["met"] is False and v["udp_vs_floor"]["met"] is False


def test_unmeasured_figure_is_neither_met_nor_missed():
    r = canned(idle__kk2_cpu_pct=None)
    assert by_key(r)["idle_kk2"]["met"] is None
    assert targets.missed(r) == []
    assert "not measured" in report.table(r)


def test_table_lines_fit_a_terminal_and_name_every_figure():
    text = report.table(canned())
    assert "whole sim.step                   14.00 us   (1.40x the RK4 step alone)" in text
    assert "0 sensor steps skipped (never sent stale), closest sends 3.9 ms apart" in text
    for word in ("dynamics step", "round trip udp", "closed loop udp_400hz", "closed loop mem_400hz",
                 "bare pymavlink ping-pong", "lockstep max", "paced 1x", "real time 1000hz", "logging",
                 "hil start to answering", "idle CPU", "memory", "serial 57600", "machine",
                 "direct flight (KK-2, 400 Hz)", "the slot's own work"):
        assert word in text
    for r in (canned(), canned(closed_loop__mem_400hz__exchanges_per_s=9000.0)):
        for v in r["verdicts"]:
            assert len(report.verdict_line(v)) <= 79, report.verdict_line(v)


def _cli(monkeypatch, capsys, results, *flags):
    monkeypatch.setattr(perf_cli, "run", lambda args, progress=None: results)
    code = main(["perf", *flags])
    return code, capsys.readouterr().out


def test_json_carries_figures_and_verdicts(monkeypatch, capsys):
    code, out = _cli(monkeypatch, capsys, canned(), "--json")
    assert code == 0
    r = json.loads(out)
    assert r["closed_loop"]["mem_400hz"]["exchanges_per_s"] == 12500.0
    assert {v["key"] for v in r["verdicts"]} == {t.key for t in targets.TARGETS}
    assert all({"figure", "target", "op", "met", "margin"} <= set(v) for v in r["verdicts"])


def test_strict_exit_codes(monkeypatch, capsys):
    assert _cli(monkeypatch, capsys, canned(), "--strict")[0] == 0
    bad = canned(startup__hil_answering_s=0.9)
    assert _cli(monkeypatch, capsys, bad)[0] == 0               # reporting only
    code, out = _cli(monkeypatch, capsys, bad, "--strict")
    assert code == 1 and "MISSED by 0.4 s" in out
    assert _cli(monkeypatch, capsys, bad, "--strict", "--json")[0] == 1


def test_progress_only_on_a_terminal_and_within_79_columns():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    s = Tty()
    p = perf_cli.Progress(stream=s)
    p.total = 3
    p.step("closed loop 400 Hz, run 1/3: ping-pong floor " + "x" * 100)
    lines = [x for x in s.getvalue().split("\r") if x]
    assert lines and all(len(x) <= 79 for x in lines) and "[1/3]" in lines[0]
    p.done()
    quiet = io.StringIO()                  # piped: nothing written
    q = perf_cli.Progress(stream=quiet)
    q.step("anything")
    q.done()
    assert quiet.getvalue() == ""


def test_lockstep_floor_runs_against_the_peer():
    """The bare lockstep exchange for real, briefly: every step answered by the PX4-like
    peer in its own process, its own work a part of each exchange."""
    f = floors.lockstep_floor(seconds=0.4)
    assert f["steps"] == 100
    assert 0.0 < f["own_work_us_per_step"] < 1e6 / f["exchanges_per_s"]


def test_direct_flight_figures_hang_together():
    """The direct figure and its floor from one short run (their values are perf's business)."""
    from xquad_hil.perf.direct import direct_flight
    d = direct_flight(runs=1, scenario="step")
    assert d["steps"] == 4000 and d["rate_hz"] == 400.0
    assert d["floor_us_per_step"] == pytest.approx(d["physics_us_per_step"] + d["controller_us_per_step"], abs=0.02)
    assert d["overhead_us_per_step"] == pytest.approx(d["us_per_step"] - d["floor_us_per_step"], abs=0.02)
    assert d["own_work_beyond_turns_us_per_step"] == pytest.approx(
        d["us_per_step"] - d["floor_in_turns_us_per_step"], abs=0.02)
    assert d["physics_us_per_step"] > 0 and d["controller_us_per_step"] > 0


def test_sim_costs_time_the_step_beside_its_rk4_and_its_aero_step_in_the_same_run():
    c = costs.sim_costs(n=50, rounds=2)
    assert c["dynamics_us"] > 0.0 and c["sim_step_us"] > 0.0          # (their order is perf's business)
    assert c["step_vs_rk4"] == pytest.approx(c["sim_step_us"] / c["dynamics_us"], rel=0.01)
    assert c["aero_vs_plain"] == pytest.approx(c["sim_step_aero_us"] / c["sim_step_us"], rel=0.01)
    # the ratios are printed, not judged
    assert "sim_vs_rk4" not in by_key(canned(sim__step_vs_rk4=9.0))
    r = canned(sim__sim_step_aero_us=20.0, sim__aero_vs_plain=1.43)
    assert "every aero term on" in report.table(r) and "1.43x the plain step" in report.table(r)


def test_the_aero_cost_flies_every_term():
    a = costs.every_aero_term(load_airframe(costs.AERO_AIRFRAME)).aero
    assert a.ground_effect and a.rotor_radius_m > 0
    assert all(getattr(a, k) for k in AERO_KEYS[:4]) and all(a.parasitic_drag_frd_n_s2_m2)
