"""`xquad-hil perf`: every measurement in turn (progress on a terminal), the verdicts,
then the table or `--json`."""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from .bridge import closed_loop, lockstep_max, paced, realtime
from .commands import help_time, hil_startup, kk2_idle, memory
from .costs import codec_costs, round_trips, serial_capacity, sim_costs
from .direct import direct_flight
from .floors import lockstep_floor, paced_floor, wakeup_floor
from .px4 import beside_px4, px4_paths
from .recorder import logging_cost
from .report import gym_table, table
from .targets import missed, verdicts


class Progress:
    """One self-overwriting line on stderr (<= 79 columns); silent unless stderr is a terminal."""

    def __init__(self, enabled: bool | None = None, stream=None):
        self.stream = stream or sys.stderr
        self.on = self.stream.isatty() if enabled is None else enabled
        self.n, self.total = 0, 0

    def __call__(self, text: str) -> None:
        if self.on:
            line = f"perf [{self.n}/{self.total}] {text}"[:79]
            self.stream.write("\r" + line.ljust(79))
            self.stream.flush()

    def step(self, text: str) -> None:
        self.n += 1
        self(text)

    def done(self) -> None:
        if self.on:
            self.stream.write("\r" + " " * 79 + "\r")
            self.stream.flush()


def machine() -> dict:
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"cpus": os.cpu_count(), "load_avg_1_5_15": load, "python": sys.version.split()[0]}


def _gym(args, progress: Progress) -> dict | None:
    """The gym envs' figures (perf/gym.py), or None without Gymnasium (the [gym] extra)."""
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        return None
    from .gym import gym_figures
    progress.step("gym: vector env N=4096, env.step against the direct slot, memory")
    return gym_figures(args.loop_runs)


def run(args, progress: Progress | None = None) -> dict:
    progress = progress or Progress(False)
    if getattr(args, "only", None) == "gym":
        progress.total = 1
        res = {"machine_before": machine(), "gym": _gym(args, progress), "machine_after": machine()}
        res["verdicts"] = [v for v in verdicts(res) if v["key"].startswith("gym")]
        progress.done()
        return res
    progress.total = 15
    tmp = Path(tempfile.mkdtemp(prefix="xquad-perf-"))
    res = {"machine_before": machine()}
    progress.step("dynamics, sensors and codec costs")
    res["sim"], res["codec"] = sim_costs(), codec_costs()
    progress.step("loopback round trips (udp, tcp, pty)")
    res["round_trip"] = round_trips(args.round_trips)     # forks: before any thread starts
    progress.step("closed loop 400 Hz: floor, UDP, mem")
    res["closed_loop"] = closed_loop(400.0, args.loop_seconds, tmp, args.loop_runs, progress)
    progress.step("lockstep as fast as it goes, against a PX4-like peer, and its floor")
    res["lockstep"] = lockstep_max(args.loop_seconds / 2, tmp, args.loop_runs)
    res["lockstep"]["floor"] = lockstep_floor(args.loop_seconds / 2)
    progress.step(f"paced 1x, 250 Hz, logging on: lockstep ({args.rt_seconds:g} s)")
    res["paced"] = {"lockstep_250hz": paced(250.0, args.rt_seconds, True, tmp)}
    progress.step(f"paced 1x, 250 Hz, logging on: real time ({args.rt_seconds:g} s)")
    res["paced"]["realtime_250hz"] = rt250 = paced(250.0, args.rt_seconds, False, tmp)
    res["paced"]["floor_250hz"] = paced_floor(250.0, min(args.rt_seconds, 10.0))
    res["realtime"] = {"250hz": {k: v for k, v in rt250.items() if k not in ("cpu_pct_core",)}}
    progress.step(f"real time 250 Hz, recorder off ({args.rt_seconds:g} s)")
    res["realtime"]["250hz_no_recorder"] = realtime(250.0, args.rt_seconds, tmp, recorder=False)
    progress.step(f"real time 1 kHz ({args.rt_long_seconds:g} s)")
    res["realtime"]["1000hz"] = realtime(1000.0, args.rt_long_seconds, tmp)
    progress.step("real-time floors: a loop that only keeps deadlines (250 Hz, 1 kHz)")
    res["realtime"]["floor_250hz"] = wakeup_floor(250.0, args.rt_seconds)
    res["realtime"]["floor_1000hz"] = wakeup_floor(1000.0, args.rt_long_seconds)
    progress.step("recorder cost and size")
    res["logging"] = logging_cost(args.log_steps, tmp)
    progress.step("start-up and idle CPU (hil, kk2)")
    res["startup"], hil_idle = hil_startup(tmp, idle_s=args.idle_seconds)
    res["startup"]["help_s"] = help_time()
    res["idle"] = {"hil_cpu_pct": hil_idle, "kk2_cpu_pct": kk2_idle(args.idle_seconds),
                   "seconds": args.idle_seconds}
    progress.step("direct flight (fly --link direct, KK-2, 400 Hz) and its floor")
    res["direct"] = direct_flight(args.loop_runs)
    res["gym"] = _gym(args, progress)
    progress.step(f"memory of a {args.memory_minutes:g}-minute flight")
    res["memory"] = memory(args.memory_minutes, tmp)
    if px4_paths() is not None:
        progress.total += 1
        progress.step("CPU beside a real PX4 SITL: xquad-hil, then jMAVSim (PX4_ROOT)")
        res["px4"] = beside_px4()
    progress.step("done")
    res["serial"] = serial_capacity(args.baud, res["codec"])
    res["machine_after"] = machine()
    res["verdicts"] = verdicts(res)
    progress.done()
    return res


def main(args) -> int:
    """`xquad-hil perf` (the CLI's subcommand body): exit 1 with --strict when a target is missed."""
    r = run(args, Progress(False if args.json else None))
    gym_only = getattr(args, "only", None) == "gym"
    print(json.dumps(r) if args.json else gym_table(r) if gym_only else table(r))
    return 1 if args.strict and missed(r) else 0
