"""Measuring instruments: CPU time of a process (the scheduler's own count in /proc),
its recorder child, and period-error statistics of a paced loop."""
from __future__ import annotations

import os
import time

WARM_S = 2.0              # start-up left out of paced figures (the first steps: caches, peers settling)


def process_cpu_s() -> float:
    """CPU time of this process, all threads (s). Linux: the scheduler's exact run time
    (/proc/self/task/*/schedstat, ns); the tick-sampled process_time() misjudges a
    loop that wakes on the timer tick. Elsewhere: process_time()."""
    try:
        tot = 0
        for t in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{t}/schedstat") as f:
                tot += int(f.read().split()[0])
        return tot * 1e-9
    except (OSError, ValueError, IndexError):
        return time.process_time()


def cpu_s(pid: int) -> float:
    """CPU time of a process, all threads (s): the scheduler's run time in ns (exact),
    else utime + stime in clock ticks."""
    try:
        tot = 0
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/schedstat") as f:
                tot += int(f.read().split()[0])
        return tot * 1e-9
    except (OSError, ValueError, IndexError):
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    """Direct children of a process (its recorder, its KK-2)."""
    out = []
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def recorder_of(pid: int) -> list[int]:
    """The recorder process among a bridge's children."""
    out = []
    for c in children(pid):
        try:
            with open(f"/proc/{c}/cmdline", "rb") as f:
                if b"xquad_hil.record.process" in f.read():
                    out.append(c)
        except OSError:
            pass
    return out


def period_stats(errs_s: list, rate_hz: float, seconds: float, spin_margin_s: float) -> dict:
    """p50/p99/max |period error|, steps later than a period and the longest (periods)."""
    e = sorted(abs(x) for x in errs_s)
    if not e:
        return {"rate_hz": rate_hz, "seconds": seconds, "steps": 0}
    period = 1.0 / rate_hz
    late = [x for x in e if x > period]
    return {"rate_hz": rate_hz, "seconds": seconds, "steps": len(e),
            "period_err_p50_us": round(e[len(e) // 2] * 1e6, 1),
            "period_err_p99_us": round(e[int(0.99 * (len(e) - 1))] * 1e6, 1),
            "period_err_max_us": round(e[-1] * 1e6, 1), "overruns": len(late),
            "longest_overrun_periods": round(late[-1] / period, 2) if late else 0.0,
            "spin_margin_us": round(spin_margin_s * 1e6, 1)}
