"""What recording costs: the loop's share per step, the recorder process's CPU, and the
size of a flight-minute."""
from __future__ import annotations

import time
from pathlib import Path

from .meters import cpu_s


class _Timed:
    """An observer that times another one (and, for a recorder's process, reads its CPU from
    the first step, after its start-up)."""

    def __init__(self, inner):
        self.inner, self.spent_s, self.steps = inner, 0.0, 0
        self.child_cpu0 = None

    def wait_ready(self) -> None:
        self.inner.wait_ready()

    def step(self, sample) -> None:
        if self.child_cpu0 is None:
            self.child_cpu0 = cpu_s(self.inner.pid)
        t0 = time.perf_counter()
        self.inner.step(sample)
        self.spent_s += time.perf_counter() - t0
        self.steps += 1


def logging_cost(steps: int, log_dir: Path) -> dict:
    """On a real closed-loop flight in this process, recording as `hil` does it: what it costs
    the loop per step (each step's row, batches handed to the recorder's process, and the
    close, which waits for the file), the recorder process's CPU per step after its start-up,
    and the size per flight-minute."""
    import resource
    from ..flightspec import FlightSpec
    from ..fly import fly
    from ..record.process import RecorderProcess
    from ..sim.airframe import load_airframe
    path = log_dir / "perf.rrd"
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec = _Timed(RecorderProcess(path, load_airframe(), meta={"perf": True}))
    s = fly(FlightSpec.of("sticks-3d", link="mem", log_dir=None, recorder=False, rate_hz=400.0,
                          duration_s=steps / 400.0), observers=[rec])
    t0 = time.perf_counter()
    rec.inner.close()                     # waits for the recorder's process to finish the file
    spent = rec.spent_s + time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    child_s = ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime - (rec.child_cpu0 or 0.0)
    minutes = s["sim_duration_s"] / 60.0
    n = max(1, rec.steps)
    return {"us_per_step": round(spent / n * 1e6, 2), "steps": rec.steps,
            "loop_only_us_per_step": round(rec.spent_s / n * 1e6, 2),
            "recorder_process_cpu_us_per_step": round(child_s / n * 1e6, 2),
            "mb_per_flight_minute": round(path.stat().st_size / 1e6 / minutes, 2)}
