"""The bridge itself against a PX4-like peer in another process: paced at 1x (CPU per
step, timing), real time, lockstep as fast as it goes; and `fly`'s closed loop."""
from __future__ import annotations

import statistics
import subprocess
import time
from pathlib import Path

from .floors import mem_floor, pingpong_floor
from .meters import WARM_S, cpu_s, period_stats, process_cpu_s
from .peers import child, free_tcp_port


class _CpuMeter:
    """An observer: CPU of this process and of `pids` (the recorder's process), wall time
    and the scheduler's wait for answers (`timing`), from the first step after the warm-up
    to the last. CPU is read at those two points only (`finish` after the run), so
    measuring costs the loop nothing per step."""

    def __init__(self, warmup_steps: int = 0):
        self.steps = 0
        self.warmup = warmup_steps           # not counted: start-up (the recorder's Rerun import)
        self.pids: list[int] = []
        self.timing = None                   # the scheduler's Timing: wait for answers (lockstep)
        self.cpu0 = self.cpu1 = self.wall0 = self.wall1 = self.wait0 = self.wait1 = 0.0
        self.own0 = self.own1 = 0.0
        self._cpu_steps = 0

    def _read(self) -> tuple[float, float]:
        own = process_cpu_s()
        return own, own + sum(cpu_s(p) for p in self.pids)

    def step(self, sample) -> None:
        if self.warmup:
            self.warmup -= 1
            return
        wait = self.timing.wait_s if self.timing is not None else 0.0
        if not self.steps:
            (self.own0, self.cpu0), self.wall0, self.wait0 = self._read(), time.perf_counter(), wait
        self.steps += 1
        self.wall1, self.wait1 = time.perf_counter(), wait

    def finish(self) -> None:
        """The CPU read at the end of the run (the steps up to the last one seen)."""
        if self.steps:
            (self.own1, self.cpu1), self._cpu_steps = self._read(), self.steps

    def _per_step(self, c0: float, c1: float) -> float | None:
        n = self._cpu_steps - 1
        return round((c1 - c0) / n * 1e6, 1) if n > 0 else None

    @property
    def cpu_us_per_step(self) -> float | None:
        """The bridge's CPU per step: its process and its recorder's."""
        return self._per_step(self.cpu0, self.cpu1)

    @property
    def loop_cpu_us_per_step(self) -> float | None:
        """The loop's process alone."""
        return self._per_step(self.own0, self.own1)

    @property
    def own_work_us_per_step(self) -> float | None:
        """Wall time per step outside the wait for the controller's answer (us)."""
        n = self.steps - 1
        return round(((self.wall1 - self.wall0) - (self.wait1 - self.wait0)) / n * 1e6, 1) if n > 0 else None


def bridge_vs_peer(rate_hz: float, seconds: float, *, lockstep: bool, speed, log_dir: Path | None,
                   logging: bool = True, recorder: bool = True) -> tuple:
    """A px4-sitl bridge in this process against `peer` in another, over TCP. Runs for
    `seconds` of simulated time plus WARM_S of start-up that the CPU and timing figures
    leave out (the recorder's process importing Rerun); returns (session, cpu meter).
    recorder=False: the tlog only, as `hil --no-rerun`."""
    from ..session import SessionConfig, build_session
    port = free_tcp_port()
    rec = None
    if logging and recorder and log_dir is not None:   # the recorder as `hil` runs it: its own process
        from ..record.process import process_factory
        rec = process_factory(scenario="perf")
    meter = _CpuMeter(warmup_steps=int(WARM_S * rate_hz))
    cfg = SessionConfig("px4-sitl", link_url=f"tcpin://127.0.0.1:{port}", rate_hz=rate_hz, lockstep=lockstep,
                        speed=speed, log_dir=log_dir if logging else None, tag="perf",
                        connect_timeout_s=20.0)
    sess = build_session(cfg, recorder_factory=rec, observers=[meter])
    meter.timing = sess.scheduler.timing
    pid = getattr(sess.recorder, "pid", None)      # paced: the recorder's own process
    if pid is not None:
        meter.pids.append(pid)
    p = child("peer", f"tcpout://127.0.0.1:{port}")
    try:
        sess.scheduler.run(duration_s=seconds + WARM_S)
        meter.finish()
    finally:
        sess.close()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return sess, meter


def _timing(sess, rate_hz: float, seconds: float) -> dict:
    """Period errors of the steps after the start-up the CPU meter also leaves out; the
    sensor steps the scheduler skipped, as the node counted them (the whole run)."""
    tm = sess.scheduler.timing
    warm = int(WARM_S * rate_hz)
    out = period_stats(tm.period_err_s[warm:], rate_hz, seconds, tm.spin_margin_s)
    out["skipped_steps"] = sess.node.c.skipped_steps
    out["longest_stall_ms"] = round(max(tm.period_err_s[warm:], default=0.0) * 1e3, 2)
    out["closest_sends_ms"] = round(tm.closest_sends_s * 1e3, 3)
    probe = sess.scheduler.probe
    out["worst_stall"] = probe.worst[1] if probe is not None else ""
    return out


def paced(rate_hz: float, seconds: float, lockstep: bool, log_dir: Path) -> dict:
    """Paced at 1x against the peer, full logging (tlog + recording): CPU per step and timing."""
    sess, meter = bridge_vs_peer(rate_hz, seconds, lockstep=lockstep, speed=1.0, log_dir=log_dir)
    out = {"cpu_us_per_step": meter.cpu_us_per_step, "loop_cpu_us_per_step": meter.loop_cpu_us_per_step,
           "steps": meter.steps,
           "cpu_pct_core": round(meter.cpu_us_per_step * rate_hz / 1e4, 2) if meter.steps > 1 else None}
    if not lockstep:
        out.update(_timing(sess, rate_hz, seconds))
    return out


def realtime(rate_hz: float, seconds: float, log_dir: Path, recorder: bool = True) -> dict:
    """Real-time pacing quality against the peer in another process, logging on (the
    recorder off: the tlog only)."""
    sess, meter = bridge_vs_peer(rate_hz, seconds, lockstep=False, speed=1.0, log_dir=log_dir, recorder=recorder)
    return {**_timing(sess, rate_hz, seconds), "cpu_us_per_step": meter.cpu_us_per_step}


def lockstep_max(seconds: float, log_dir: Path, runs: int = 3) -> dict:
    """Lockstep as fast as it goes against the peer: the bridge's own work per step (wall
    time outside the wait for the answer, after the warm-up), median of `runs`."""
    own, cpu, rate = [], [], []
    for _ in range(runs):
        sess, meter = bridge_vs_peer(250.0, max(seconds, 0.5), lockstep=True, speed=None, log_dir=log_dir)
        own.append(meter.own_work_us_per_step)
        cpu.append(meter.cpu_us_per_step)
        rate.append((meter.steps - 1) / (meter.wall1 - meter.wall0))
    return {"own_work_us_per_step": round(statistics.median(own), 1),
            "own_work_min_us": round(min(own), 1),
            "cpu_us_per_step": round(statistics.median(cpu), 1),
            "exchanges_per_s": round(statistics.median(rate), 1), "runs": runs, "logging": True}


def closed_loop(rate_hz: float, seconds: float, log_dir: Path, runs: int = 3, progress=None) -> dict:
    """`fly` in lockstep: UDP (KK-2 in its own process) with a bare ping-pong floor beside
    each run, and mem (one process) with its bare-work floor beside, `runs` of each, medians."""
    from ..flightspec import FlightSpec
    from ..fly import fly
    hover = FlightSpec.of("hover", log_dir=log_dir, recorder=False, rate_hz=rate_hz, duration_s=seconds)
    udp, floor, mem, mem_fl = [], [], [], []
    for k in range(runs):
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: ping-pong floor")
        floor.append(pingpong_floor()["exchanges_per_s"])
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: UDP")
        udp.append(fly(hover.with_keys({"link.kind": "udp"}))["exchanges_per_s"])
        if progress:
            progress(f"closed loop {int(rate_hz)} Hz, run {k + 1}/{runs}: mem")
        mem.append(fly(hover.with_keys({"link.kind": "mem"}))["exchanges_per_s"])
        mem_fl.append(mem_floor(rate_hz, seconds)["exchanges_per_s"])
    u, f = statistics.median(udp), statistics.median(floor)
    m, mf = statistics.median(mem), statistics.median(mem_fl)
    return {f"udp_{int(rate_hz)}hz": {"exchanges_per_s": u, "runs": udp, "floor_exchanges_per_s": f,
                                      "floor_runs": floor, "ratio_to_floor": round(u / f, 3) if f else None},
            f"mem_{int(rate_hz)}hz": {"exchanges_per_s": m, "runs": mem, "floor_exchanges_per_s": mf,
                                      "floor_runs": mem_fl, "ratio_to_floor": round(m / mf, 3) if mf else None}}
