"""The targets (issues 7, 11 and 12) and their verdicts: met or missed, by how much,
beside this machine's floor for the figure where there is one."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    key: str
    what: str
    path: tuple               # where the figure sits in the results
    op: str                   # "<=" or ">="
    limit: float
    unit: str
    issue: int
    floor: tuple | None = None  # where this machine's floor for the figure sits: the same work


TARGETS = (
    Target("sim_step", "dynamics + sensors per step", ("sim", "dyn_plus_sensors_us"), "<=", 30.0, "us", 7),
    Target("udp_loop", "UDP loop 400 Hz (median of runs)",
           ("closed_loop", "udp_400hz", "exchanges_per_s"), ">=", 6000.0, "/s", 12),
    Target("udp_vs_floor", "UDP loop / bare ping-pong floor",
           ("closed_loop", "udp_400hz", "ratio_to_floor"), ">=", 0.6, "", 12),
    Target("mem_loop", "mem loop 400 Hz (median)",
           ("closed_loop", "mem_400hz", "exchanges_per_s"), ">=", 12000.0, "/s", 11,
           ("closed_loop", "mem_400hz", "floor_exchanges_per_s")),
    Target("paced_cpu_lockstep", "paced lockstep 250 Hz, CPU/step",
           ("paced", "lockstep_250hz", "cpu_us_per_step"), "<=", 140.0, "us", 12,
           ("paced", "floor_250hz", "cpu_us_per_step")),
    Target("paced_cpu_realtime", "paced real time 250 Hz, CPU/step",
           ("paced", "realtime_250hz", "cpu_us_per_step"), "<=", 140.0, "us", 12,
           ("paced", "floor_250hz", "cpu_us_per_step")),
    Target("rt_250_p99", "250 Hz p99 |period error|", ("realtime", "250hz", "period_err_p99_us"),
           "<=", 200.0, "us", 7, ("realtime", "floor_250hz", "period_err_p99_us")),
    Target("rt_1k_p99", "1 kHz p99 |period error|", ("realtime", "1000hz", "period_err_p99_us"),
           "<=", 200.0, "us", 7, ("realtime", "floor_1000hz", "period_err_p99_us")),
    Target("rt_250_stall", "250 Hz longest stall, recorder on", ("realtime", "250hz", "longest_stall_ms"),
           "<=", 15.0, "ms", 27, ("realtime", "floor_250hz", "longest_stall_ms")),
    Target("rt_250_stall_norec", "250 Hz longest stall, recorder off",
           ("realtime", "250hz_no_recorder", "longest_stall_ms"), "<=", 15.0, "ms", 27,
           ("realtime", "floor_250hz", "longest_stall_ms")),
    Target("rt_1k_overruns", "1 kHz steps late > 1 period",
           ("realtime", "1000hz", "overruns"), "<=", 0.0, "", 12, ("realtime", "floor_1000hz", "overruns")),
    Target("lockstep_own", "lockstep max: own work per step",
           ("lockstep", "own_work_us_per_step"), "<=", 45.0, "us", 12,
           ("lockstep", "floor", "own_work_us_per_step")),
    Target("log_cost", "recorder cost per step", ("logging", "us_per_step"), "<=", 10.0, "us", 7),
    Target("log_size", "recording per flight-minute", ("logging", "mb_per_flight_minute"),
           "<=", 5.0, "MB", 7),
    Target("help", "xquad-hil --help", ("startup", "help_s"), "<=", 0.2, "s", 7),
    Target("hil_start", "hil start to link answering", ("startup", "hil_answering_s"),
           "<=", 0.5, "s", 12),
    Target("idle_hil", "idle: hil waiting for controller", ("idle", "hil_cpu_pct"), "<", 1.0, "% core", 12),
    Target("idle_kk2", "idle: kk2 waiting for a bridge", ("idle", "kk2_cpu_pct"), "<", 1.0, "% core", 12),
    Target("memory", "peak memory, long flight", ("memory", "peak_rss_mb"), "<=", 300.0, "MB", 7),
    Target("direct_rtf", "direct flight KK-2 400 Hz, one core", ("direct", "real_time_factor"), ">=", 80.0,
           "x", 22, ("direct", "floor_real_time_factor")),
    Target("direct_own", "direct slot's own work per step", ("direct", "overhead_us_per_step"), "<=", 5.0,
           "us", 22),
    Target("gym_vector", "gym vector env N=4096, obs+rewards+resets", ("gym", "vector_4096_vehicle_steps_per_s"),
           ">=", 1_000_000.0, "/s", 36),
    Target("gym_env", "gym env.step / the direct slot's step", ("gym", "env_vs_direct"), "<=", 1.2, "x", 36),
    Target("gym_memory", "gym vector env N=4096 memory", ("gym", "memory_4096_mb"), "<=", 200.0, "MB", 36),
    Target("px4_cpu", "CPU/step beside PX4 SITL / jMAVSim's", ("px4", "ratio_to_jmavsim"), "<=", 1.25, "x", 24),
)


def _get(r: dict, path: tuple):
    for k in path:
        if not isinstance(r, dict) or k not in r:
            return None
        r = r[k]
    return r


def _meets(t: Target, figure: float) -> tuple[float, bool]:
    margin = t.limit - figure if t.op in ("<=", "<") else figure - t.limit
    return margin, (margin > 0 if t.op in ("<", ">") else margin >= 0)


def verdict(t: Target, figure, floor=None) -> dict:
    """{key, what, figure, op, target, unit, met, margin}; margin > 0 is headroom,
    < 0 is by how much it missed (in the figure's unit); met None when not measured.
    With a floor: `floor` and `floor_met` (False: not even the floor meets the target
    on this machine, so no implementation of the figure could)."""
    v = {"key": t.key, "what": t.what, "figure": figure, "op": t.op, "target": t.limit, "unit": t.unit,
         "issue": t.issue, "met": None, "margin": None}
    if floor is not None:
        v["floor"] = floor
        v["floor_met"] = _meets(t, floor)[1]
    if figure is None:
        return v
    margin, v["met"] = _meets(t, figure)
    v["margin"] = round(margin, 3)
    return v


def verdicts(r: dict) -> list[dict]:
    out = [verdict(t, _get(r, t.path), _get(r, t.floor) if t.floor else None) for t in TARGETS]
    by = {v["key"]: v for v in out}
    udp, ratio = by["udp_loop"], by["udp_vs_floor"]
    if udp["met"] is False and ratio["met"]:
        # issue 12: a loop held back by a floor it cannot pass is judged by its ratio to it
        udp["met"] = True
        udp["note"] = (f"below {udp['target']:.0f}/s, but {ratio['figure']:.2f} of the bare "
                       f"ping-pong floor on this machine")
    return out


def missed(r: dict) -> list[dict]:
    return [v for v in r.get("verdicts", verdicts(r)) if v["met"] is False]
