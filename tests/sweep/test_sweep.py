"""`xquad-hil sweep`: SPEC, metrics, a flight equal to `fly`'s, and a real Dask cluster
(a `dask scheduler` and two `dask worker` processes on localhost, one killed mid-sweep)."""
import csv
import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from xquad_hil.cli import main
from xquad_hil.config import ConfigError
from xquad_hil.flightspec import FlightSpec, airframe_of, to_toml
from xquad_hil.flightspec import load_spec as load_flight
from xquad_hil.fly import fly, rounded
from xquad_hil.pilot import load_scenario
from xquad_hil.record.metrics import TRACKING, FlightMetrics, first_step, set_point
from xquad_hil.sweep.run import Progress
from xquad_hil.sweep.spec import load_spec, plan
from xquad_hil.record.metrics import stick_scaling
from xquad_hil.sweep.worker import flight_spec, fly_one, task

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent

# A roll step in 2 s: arm at 0, hold 1 m from 0.7 s, roll 10 deg at 1.2 s.
SHORT_ROLL = """name = "short-roll"
duration_s = 2.0
controller = "kk2"
self_level = true
[altitude_hold]
kp_1_s = 1.0
max_rate_m_s = 1.0
kv = 0.15
ki = 0.05
[[step]]
t_s = 0.0
gesture = "arm"
[[step]]
t_s = 0.7
throttle = "hold"
target_down_m = -1.0
[[step]]
t_s = 1.2
roll = 0.2222
"""

SPEC8 = """scenario = "short-roll.toml"
airframe = "paper-x"
seeds = [0, 1]
duration_s = 2.0
[grid]
ROLL_P = [40, 80]
"wind.gust_sigma_m_s" = [0.0, 2.0]
"""


def _write_spec(d: Path, text: str = SPEC8, name: str = "spec.toml") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "short-roll.toml").write_text(SHORT_ROLL)
    p = d / name
    p.write_text(text)
    return p


def _rows(path: Path, drop=("wall_s",)) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def _sweep(capsys, *argv) -> dict:
    assert main(["sweep", *map(str, argv), "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


# -- SPEC ------------------------------------------------------------------------

ISSUE_SPEC = """scenario = "roll-step"
airframe = "paper-x"
seeds = [0, 1, 2]
duration_s = 6.0
[grid]
ROLL_P = [40, 60, 80, 100]
"airframe.mass_kg" = [1.0, 1.1, 1.2]
"wind.gust_sigma_m_s" = [0.0, 2.0]
"""


def test_the_issues_spec_form_gives_the_cartesian_product_times_seeds(tmp_path):
    spec = load_spec(_write_spec(tmp_path, ISSUE_SPEC))
    fl = plan(spec)
    assert len(fl) == 4 * 3 * 2 * 3
    assert spec.axes == ["ROLL_P", "airframe.mass_kg", "wind.gust_sigma_m_s"]
    assert [f.index for f in fl] == list(range(72))
    assert dict(fl[0].values) == {"ROLL_P": 40, "airframe.mass_kg": 1.0, "wind.gust_sigma_m_s": 0.0}
    assert [f.seed for f in fl[:4]] == [0, 1, 2, 0]             # seeds inner, last axis next
    assert dict(fl[3].values)["wind.gust_sigma_m_s"] == 2.0
    assert dict(fl[-1].values) == {"ROLL_P": 100, "airframe.mass_kg": 1.2, "wind.gust_sigma_m_s": 2.0}
    assert len({f.id for f in fl}) == 72
    assert "name = \"roll-step\"" in spec.scenario_text          # contents, not a path
    assert plan(load_spec(_write_spec(tmp_path, ISSUE_SPEC))) == fl


def test_random_sampling_and_limits(tmp_path):
    text = SPEC8 + '[random]\ncount = 5\nseed = 3\n[random.uniform]\n"airframe.mass_kg" = [1.0, 1.3]\n' \
        "[limits]\nwall_s = 30.0\n"
    spec = load_spec(_write_spec(tmp_path, text))
    fl = plan(spec)
    assert len(fl) == 10 and spec.wall_s == 30.0
    assert spec.axes == ["ROLL_P", "wind.gust_sigma_m_s", "airframe.mass_kg"]
    masses = [dict(f.values)["airframe.mass_kg"] for f in fl[::2]]
    assert all(1.0 <= m <= 1.3 for m in masses) and len(set(masses)) == 5
    assert all(dict(f.values)["ROLL_P"] in (40, 80) for f in fl)
    assert plan(load_spec(tmp_path / "spec.toml")) == fl        # same draws every time


@pytest.mark.parametrize("text, key", [
    ("colour = 1\n" + SPEC8, "colour"),
    (SPEC8.replace("ROLL_P", "ROLL_Q"), "grid.ROLL_Q"),
    (SPEC8 + '"airframe.wingspan_m" = [1.0]\n', "grid.airframe.wingspan_m"),
    (SPEC8 + '"gps.rate_hz" = [1.0]\n', "grid.gps.rate_hz"),
    (SPEC8 + 'YAW_P = []\n', "grid.YAW_P"),
    (SPEC8 + 'YAW_P = ["a"]\n', "grid.YAW_P"),
    (SPEC8.replace("seeds = [0, 1]", "seeds = [0, 0]"), "seeds"),
    (SPEC8.replace("duration_s = 2.0", "duration_s = -2.0"), "duration_s"),
    (SPEC8.replace('"short-roll.toml"', '"no-such.toml"'), "scenario"),
    (SPEC8.replace('"paper-x"', '"paper-y"'), "airframe"),
    (SPEC8 + "[limits]\nwall = 3\n", "limits.wall"),
    (SPEC8 + '"sensors.gps_satellites" = [7.5]\n', "grid.sensors.gps_satellites"),
    (SPEC8 + '"ctrl.kp_pos" = [1.0]\n', "grid.ctrl.kp_pos"),                 # not a KK-2 parameter
    (SPEC8.replace("[grid]", 'controller = ["pid", "pid"]\n[grid]'), "controller"),
    (SPEC8.replace("[grid]", 'controller = "nope.py:X"\n[grid]'), "controller"),
    (SPEC8.replace("[grid]", 'link = "udp"\n[grid]'), "link"),
])
def test_bad_spec_is_one_line_naming_file_and_key_and_exit_2(tmp_path, capsys, text, key):
    p = _write_spec(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}: {key}:"), msg
    assert main(["sweep", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and key in err
    assert not (tmp_path / "out").exists()


def test_bad_scenario_file_is_named_before_any_worker(tmp_path):
    p = _write_spec(tmp_path)
    (tmp_path / "short-roll.toml").write_text(SHORT_ROLL.replace("self_level = true", "self_level = 3"))
    with pytest.raises(ConfigError, match=r"spec.toml: scenario short-roll: self_level: expected true"):
        load_spec(p)


# -- metrics ---------------------------------------------------------------------

def test_step_detection_and_set_points():
    sc = load_scenario("roll-step")
    assert first_step(sc) == ("roll", 5.0, 0.0, 0.2222, 8.0)
    assert first_step(load_scenario("hover")) is None
    stk = {"roll": 30.0, "pitch": 30.0, "yaw": 50.0}
    assert set_point("roll", 0.2222, True, stk) == (pytest.approx(0.222 * 45.0), "angle")
    assert set_point("yaw", 0.2, True, stk) == (pytest.approx(50.0), "rate")      # 0.2 of 250 deg/s
    assert set_point("pitch", 1.0, False, {**stk, "pitch": 15.0}) == (pytest.approx(75.0), "rate")


class _EachStep:
    """An observer of one StepSample after another (it has no step_block), for `inner`."""

    def __init__(self, inner):
        self.inner = inner

    def step(self, s):
        self.inner.step(s)


def test_direct_figures_from_blocks_are_those_step_by_step():
    """A direct flight hands the summary's observers its steps 256 at a time: the same figures,
    bit for bit, as the same observers fed each step's sample on the same flight."""
    from xquad_hil.control.tracking import Tracking
    from xquad_hil.pilot import ScenarioPilot
    from xquad_hil.sim.airframe import load_airframe
    sc, af = load_scenario("roll-step"), load_airframe("paper-x")
    m = FlightMetrics(sc, af, stick_scaling({}))
    tr = Tracking(ScenarioPilot(sc, 0.5).reference, sc.reference, af)      # summing its own energy
    s = fly(FlightSpec.of("roll-step", link="direct", log_dir=None, duration_s=7.1), observers=[_EachStep(m), _EachStep(tr)])
    each, track = m.result(), tr.result()
    assert s["exchanges"] % 256 and each["settling_s"] > 0 and track["rms_pos_err_m"] > 0   # a partial block; both
    assert {k: s[k] for k in each} == rounded(each)                      # figures defined, to their precision
    assert {col: s[col] for col in TRACKING} == rounded({col: None if math.isnan(track[k]) else track[k]
                                                          for col, k in TRACKING.items()})  # None: JSON's empty
    assert track["energy_j"] == each["energy_j"]


def test_full_roll_step_metrics_are_those_of_a_settling_step():
    sc = load_scenario("roll-step")
    from xquad_hil.sim.airframe import load_airframe
    af = load_airframe("paper-x")
    m = FlightMetrics(sc, af, stick_scaling({}))
    s = fly(FlightSpec.of("roll-step", link="mem", log_dir=None, recorder=False), observers=[m])
    r = m.result()
    assert r["crashed"] == 0 and r["max_tilt_deg"] == pytest.approx(s["max_tilt_deg"], abs=0.005)
    assert 0.0 < r["settling_s"] < 3.0 and 0.0 <= r["overshoot_pct"] < 30.0
    assert 0.0 < r["rms_att_err_deg"] < 5.0 and 0.0 < r["rms_alt_err_m"] < 2.0
    # shaft energy: roughly 4 rotors at hover for the airborne time
    w = af.hover_speed_rad_s()
    hover_w = 4 * af.rotors[0].k_torque * w ** 3
    assert 0.5 * hover_w * 7.0 < r["energy_j"] < 1.5 * hover_w * 9.0


# -- a sweep flight is a `fly` flight --------------------------------------------

def test_a_sweep_flight_is_the_same_flight_as_fly(tmp_path):
    text = SPEC8.replace("[grid]", "[grid]\n\"airframe.mass_kg\" = [1.15]\n\"airframe.rotors.k_thrust\" = "
                         "[1.3e-5]\n\"sensors.gyro_noise_rad_s\" = [0.02]\nSTK_ROLL = [40]")
    spec = load_spec(_write_spec(tmp_path, text))
    f = plan(spec)[3]                 # ROLL_P 40, gusts 2 m/s, seed 1
    row = fly_one(task(spec, f))
    assert row["status"] == "ok", row["error"]

    import dataclasses
    from xquad_hil.sim.airframe import load_airframe
    from xquad_hil.sim.environment import WindConfig
    from xquad_hil.sim.sensors import SensorConfig
    af = load_airframe("paper-x")
    af = dataclasses.replace(af, mass_kg=1.15,
                             rotors=tuple(dataclasses.replace(r, k_thrust=1.3e-5) for r in af.rotors))
    sc = tmp_path / "short-roll.toml"
    m = FlightMetrics(load_scenario(sc), af, {"roll": 40.0, "pitch": 30.0, "yaw": 50.0})
    s = fly(FlightSpec.of(str(sc), link="mem", airframe=af, seed=1, log_dir=None, recorder=False, duration_s=2.0,
                          kk2_params={"ROLL_P": 40, "STK_ROLL": 40}, wind=WindConfig(gust_sigma_m_s=2.0),
                          sensors=SensorConfig(gyro_noise_rad_s=0.02)), observers=[m])
    ref = m.result()
    assert {k: row[k] for k in ref} == rounded(ref)    # exactly, every metric (to its precision)
    assert row["max_tilt_deg"] == s["max_tilt_deg"] and row["crashed"] == s["crashed"]
    assert ref["settling_s"] == ref["settling_s"]       # the step happened and settled (not NaN)
    # and the flight the worker built is this one: the sweep's spec with the row's grid values
    w = flight_spec(task(spec, f))
    af2 = airframe_of(w.airframe)
    assert af2 == dataclasses.replace(af, source=af2.source) and w.wind == WindConfig(gust_sigma_m_s=2.0)
    assert dict(w.controller.params) == {"ROLL_P": 40, "STK_ROLL": 40} and w.seed == 1
    assert w.sensors == SensorConfig(gyro_noise_rad_s=0.02)
    assert dict(w.airframe.override) == {"mass_kg": 1.15, "rotors.k_thrust": 1.3e-5}
    assert load_flight(_saved(tmp_path, w)) == w         # a sweep row is a spec fly --spec flies


def _saved(d, spec):
    p = d / "row.toml"
    p.write_text(to_toml(spec))
    return p


def test_a_flight_that_raises_or_runs_too_long_is_a_failed_row(tmp_path):
    spec = load_spec(_write_spec(tmp_path, SPEC8 + '"airframe.mass_kg" = [-1.0]\n'))
    row = fly_one(task(spec, plan(spec)[0]))
    assert row["status"] == "failed" and row["error"] == "ValueError: math domain error"
    assert "max_tilt_deg" not in row and row["wall_s"] > 0
    spec = load_spec(_write_spec(tmp_path, SPEC8 + "[limits]\nwall_s = 0.02\n"))
    row = fly_one(task(spec, plan(spec)[0]))
    assert row["status"] == "timeout" and row["error"].startswith("timed out: wall limit 0.02 s")
    assert row["wall_s"] < 1.0


def test_progress_line():
    out = io.StringIO()
    t = iter([0.0, 2.0, 2.1, 4.0])
    p = Progress(8, stream=out, clock=lambda: next(t))
    p(2)
    p(3)                                  # within 0.25 s of the last: not drawn
    p(8, final=True)
    assert out.getvalue() == ("\r[sweep] 2/8 flights, 1.00 flights/s, ETA 6 s   "
                              "\r[sweep] 8/8 flights, 2.00 flights/s, ETA 0 s   \n")


# -- a real cluster ------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    def __init__(self, tmp: Path):
        self.env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp))   # worker temp files here
        self.tmp = tmp
        self.addr = f"tcp://127.0.0.1:{_free_port()}"
        self.procs = [self._start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                                   self.addr.rsplit(":", 1)[1], "--no-dashboard"], "scheduler")]
        self.workers = [self.start_worker(i) for i in range(2)]
        with distributed.Client(self.addr, timeout=20) as c:
            c.wait_for_workers(2, timeout=30)

    def _start(self, cmd, name):
        log = open(self.tmp / f"{name}.log", "wb")
        p = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True, cwd=self.tmp)
        log.close()
        return p

    def start_worker(self, i):
        p = self._start([str(BIN / "dask"), "worker", self.addr, "--host", "127.0.0.1", "--nworkers", "1",
                         "--nthreads", "1", "--no-dashboard", "--name", f"w{i}"], f"worker{i}")
        self.procs.append(p)
        return p

    def kill(self, p):
        os.killpg(p.pid, signal.SIGKILL)       # the nanny and its worker process at once
        p.wait(10)

    def close(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


# Tests that share the module's cluster run on one pytest-xdist worker (one cluster, not one each).
ON_THE_CLUSTER = pytest.mark.xdist_group("dask-cluster")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dask"))
    yield c
    c.close()


@pytest.fixture(scope="module")
def killed_run(cluster, tmp_path_factory):
    """8 flights on the two-worker cluster through --scheduler; one worker killed mid-sweep."""
    d = tmp_path_factory.mktemp("external")
    spec = _write_spec(d)
    out = d / "out"
    res, killed = {}, {}

    def watch():
        with distributed.Client(cluster.addr, timeout=20) as c:
            victim = next(a for a, w in c.scheduler_info()["workers"].items() if w["name"] == "w0")
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end:
                proc = c.processing()
                if proc.get(victim):           # it has a flight: kill it now
                    killed["tasks"] = list(proc[victim])
                    cluster.kill(cluster.workers[0])
                    return
                time.sleep(0.005)

    th = threading.Thread(target=watch)
    th.start()
    buf = io.StringIO()
    import contextlib
    with contextlib.redirect_stdout(buf):
        res["rc"] = main(["sweep", str(spec), "--scheduler", cluster.addr, "--out", str(out), "--json"])
    th.join()
    cluster.workers[0] = cluster.start_worker(2)        # back to two for the tests after
    return out, res["rc"], json.loads(buf.getvalue().strip().splitlines()[-1]), killed


@ON_THE_CLUSTER
def test_external_cluster_survives_a_killed_worker(killed_run):
    out, rc, summary, killed = killed_run
    assert rc == 0 and killed.get("tasks"), "no worker was killed while it held a flight"
    rows = _rows(out / "results.csv", drop=())
    assert [r["flight"] for r in rows] == [str(i) for i in range(8)]
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows), rows
    assert summary["count"] == 8 and summary["failures"] == 0 and summary["flown"] == 8
    assert summary["best"]["rms_att_err_deg"] <= summary["worst"]["rms_att_err_deg"]
    assert (out / "sweep.rrd").stat().st_size > 0 and json.loads((out / "summary.json").read_text()) == summary


@ON_THE_CLUSTER
def test_local_default_cluster_gives_identical_results(killed_run, tmp_path, capsys):
    spec = _write_spec(tmp_path)
    s = _sweep(capsys, spec, "--out", tmp_path / "out")
    assert s["workers"] == (os.cpu_count() or 1) and s["failures"] == 0
    assert capsys.readouterr().err == ""                   # quiet when not on a terminal
    assert _rows(tmp_path / "out" / "results.csv") == _rows(killed_run[0] / "results.csv")
    head = (tmp_path / "out" / "results.csv").read_text().splitlines()[0]
    assert head == ("flight,id,ROLL_P,wind.gust_sigma_m_s,seed,status,crashed,max_tilt_deg,rms_att_err_deg,"
                    "rms_alt_err_m,settling_s,overshoot_pct,energy_j,rms_pos_err_m,max_pos_err_m,"
                    "pos_settling_s,pos_overshoot_pct,max_altitude_m,landed,verdict,missed,wall_s,error")


@ON_THE_CLUSTER
def test_resume_skips_done_rows(cluster, killed_run, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    spec = _write_spec(tmp_path)
    full = (killed_run[0] / "results.csv").read_text().splitlines(keepends=True)
    for name in ("sweep.json",):
        (out / name).write_text((killed_run[0] / name).read_text())
    (out / "results.csv").write_text("".join(full[:1] + full[1:4] + full[7:]))   # flights 3-5 missing
    s = _sweep(capsys, spec, "--scheduler", cluster.addr, "--out", out)
    assert (s["flown"], s["resumed"], s["count"]) == (3, 5, 8)
    assert _rows(out / "results.csv") == _rows(killed_run[0] / "results.csv")
    before = (out / "results.csv").read_text()
    s = _sweep(capsys, spec, "--scheduler", cluster.addr, "--out", out)
    assert (s["flown"], s["resumed"]) == (0, 8) and (out / "results.csv").read_text() == before
    # another SPEC into the same folder is refused, in one line
    other = _write_spec(tmp_path, SPEC8.replace("[0, 1]", "[0, 2]"), "other.toml")
    assert main(["sweep", str(other), "--scheduler", cluster.addr, "--out", str(out)]) == 2
    assert "holds the results of another SPEC" in capsys.readouterr().err


@ON_THE_CLUSTER
def test_record_writes_one_rrd_per_flight_and_the_sweep_rrd_plots_each_axis(cluster, tmp_path, capsys):
    from rerun.chunk import RrdReader
    from xquad_hil.record.recording import read_series
    text = SPEC8.replace("seeds = [0, 1]", "seeds = [0]").replace("[0.0, 2.0]", "[0.0]") + \
        '"airframe.mass_kg" = [-1.0, 1.1]\n'
    s = _sweep(capsys, _write_spec(tmp_path, text), "--scheduler", cluster.addr, "--out", tmp_path / "o",
               "--record", "--rank", "energy_j")
    rows = _rows(tmp_path / "o" / "results.csv")
    assert [r["status"] for r in rows] == ["failed", "ok", "failed", "ok"] and s["failures"] == 2
    assert rows[0]["error"] == "ValueError: math domain error" and rows[0]["max_tilt_deg"] == ""
    assert s["rank"] == "energy_j" and s["best"]["flight"] in (1, 3)
    rrds = sorted((tmp_path / "o" / "flights").glob("*.rrd"))
    assert [p.name[:5] for p in rrds] == ["00001", "00003"]
    t, pos = read_series(rrds[0], "plots/pos_ned_m")
    assert len(t) > 700                                 # a 2 s flight at 400 Hz, every step
    timelines = {}
    for ch in RrdReader(str(tmp_path / "o" / "sweep.rrd")).store().stream():
        if ch.entity_path == "/sweep/energy_j":
            rb = ch.to_record_batch()
            if "Scalars:scalars" in rb.schema.names:
                timelines = {n: rb.column(n).to_pylist() for n in rb.schema.names}
    assert timelines["flight"] == [1, 3]
    assert [v.total_seconds() if hasattr(v, "total_seconds") else v * 1e-9
            for v in timelines["airframe.mass_kg"]] == pytest.approx([1.1, 1.1])
    assert "ROLL_P" in timelines and "seed" in timelines


def test_local_cluster_flies_a_lost_flight_once_more_on_another_worker(tmp_path):
    """allowed-failures 0 on the local cluster: the scheduler gives the task up at the first
    death (KilledWorker) and the sweep's own handling resubmits it once."""
    from xquad_hil.sweep.cluster import local_cluster
    from xquad_hil.sweep.run import run_sweep
    spec = load_spec(_write_spec(tmp_path))
    cl = local_cluster(2)
    killed = {}
    try:
        with distributed.Client(cl) as c:
            pids = c.run(os.getpid)
            victim = sorted(pids)[0]

            def watch():
                t_end = time.monotonic() + 30
                while time.monotonic() < t_end:
                    if c.processing().get(victim):
                        killed["tasks"] = c.processing()[victim]
                        os.kill(pids[victim], signal.SIGKILL)
                        return
                    time.sleep(0.005)
            th = threading.Thread(target=watch)
            th.start()
            s = run_sweep(spec, tmp_path / "out", client=c)
            th.join()
    finally:
        cl.close()
    assert killed.get("tasks") and s["retried"] >= 1 and s["failures"] == 0 and s["count"] == 8
    assert all(r["status"] == "ok" for r in _rows(tmp_path / "out" / "results.csv"))


def test_the_documented_spec_is_a_valid_spec(tmp_path):
    text = (ROOT / "docs" / "sweep.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    spec = load_spec(_write_spec(tmp_path, block))
    assert len(plan(spec)) == 20 * 3 and spec.wall_s == 60.0
    assert spec.axes == ["ROLL_P", "airframe.mass_kg", "wind.gust_sigma_m_s", "wind.turbulence_sigma_m_s", "ROLL_I"]


def test_a_sweep_over_controllers_and_their_parameters(cluster, tmp_path, capsys):
    """controller = [...] is an axis, ctrl.NAME a parameter of each; flights run direct."""
    text = ('scenario = "step"\ncontroller = ["pid", "lqr"]\nduration_s = 8.0\n'
            '[grid]\n"ctrl.q_pos" = [1.0]\n')
    assert main(["sweep", str(_write_spec(tmp_path, text, "bad.toml")), "--out", str(tmp_path / "x")]) == 2
    assert "controller pid has no parameter 'q_pos'" in capsys.readouterr().err
    text = 'scenario = "step"\ncontroller = ["pid", "se3"]\nduration_s = 8.0\n'
    s = _sweep(capsys, _write_spec(tmp_path, text), "--scheduler", cluster.addr, "--out", tmp_path / "o",
               "--rank", "pos_settling_s")
    rows = _rows(tmp_path / "o" / "results.csv")
    assert [r["controller"] for r in rows] == ["pid", "se3"] and s["failures"] == 0
    for r in rows:                                 # each its own flight: the step flown and settled
        assert float(r["pos_settling_s"]) < 3.0 and float(r["max_pos_err_m"]) >= 1.0
    assert rows[0]["pos_settling_s"] != rows[1]["pos_settling_s"]
    spec = _write_spec(tmp_path, 'scenario = "step"\ncontroller = "pid"\nduration_s = 8.0\n'
                       '[grid]\n"ctrl.kp_pos" = [0.4, 0.8]\n', "gains.toml")
    # the step scenario expects settling within 3 s: the slower gain misses it (exit 1)
    assert main(["sweep", str(spec), "--scheduler", cluster.addr, "--out", str(tmp_path / "g")]) == 1
    capsys.readouterr()
    rows = _rows(tmp_path / "g" / "results.csv")
    assert [(r["verdict"], r["missed"]) for r in rows] == [("fail", "pos_settling_s"), ("pass", "")]
    direct = fly(FlightSpec.of("step", "pid", link="direct", log_dir=None, duration_s=8.0, params={"kp_pos": 0.4}))
    assert float(rows[0]["rms_pos_err_m"]) == pytest.approx(direct["tracking"]["rms_pos_err_m"], abs=1e-4)
    assert rows[0]["rms_pos_err_m"] != rows[1]["rms_pos_err_m"]


def test_expect_judges_every_flight_counts_per_grid_point_and_rejudges_on_resume(cluster, tmp_path, capsys):
    """A 3 kg vehicle barely leaves the ground in 2 s: it misses max_altitude_m > 0.3, the 1.1 kg
    one meets it, on every seed. A rerun with other expectations flies nothing and judges again."""
    text = SPEC8.replace("[0.0, 2.0]", "[0.0]").replace("ROLL_P = [40, 80]", '"airframe.mass_kg" = [1.1, 3.0]')
    spec, out = _write_spec(tmp_path, text), tmp_path / "o"
    argv = ["sweep", str(spec), "--scheduler", cluster.addr, "--out", str(out), "--json"]
    assert main(argv + ["--expect", "max_altitude_m>0.3", "--expect", "crashed=false"]) == 1
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["expectations"] == ["max_altitude_m > 0.3", "crashed = false"]
    assert s["passed"] == 2 and s["points"] == 2 and s["points_passed"] == 1
    rows = _rows(out / "results.csv")
    assert [(r["airframe.mass_kg"], r["verdict"], r["missed"]) for r in rows] == [
        ("1.1", "pass", ""), ("1.1", "pass", ""), ("3.0", "fail", "max_altitude_m"), ("3.0", "fail", "max_altitude_m")]
    assert all(float(r["max_altitude_m"]) > 0.3 for r in rows[:2]) and float(rows[2]["max_altitude_m"]) <= 0.3
    assert _rows(out / "points.csv", drop=("wind.gust_sigma_m_s",)) == [
        {"airframe.mass_kg": "1.1", "flights": "2", "passed": "2"},
        {"airframe.mass_kg": "3.0", "flights": "2", "passed": "0"}]
    assert main(argv + ["--expect", "max_altitude_m>=0"]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["flown"] == 0 and s["passed"] == 4 and s["points_passed"] == 2
    assert main(argv + ["--expect", "max_alt<3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no figure 'max_alt'" in err and "max_altitude_m" in err
