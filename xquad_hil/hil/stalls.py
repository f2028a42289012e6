"""Why a real-time tick started late: an account of where the wall time went.

The scheduler marks each real-time step's phases (`StepMarks`, monotonic seconds). When
a tick starts `STALL_S` or more late, `StallProbe.account` says which it was: the step
before ran long (and in which phase), housekeeping ran long, or the bridge slept past
its deadline because it was not running (the OS's run queue, the hypervisor's steal, as
Linux counts them once a second), and how much of it the garbage collector took.
"""
from __future__ import annotations

import gc

STALL_S = 0.010          # a tick this late gets an account (a board's bar is 15 ms)
MAX_ACCOUNTS = 50        # per run: a machine that stalls all the time is said to, not logged to death


class StepMarks:
    """Wall-clock times (s) of one real-time step's phase ends."""
    __slots__ = ("start", "serviced", "woke", "sent", "logged", "stepped", "gc_s")

    def __init__(self) -> None:
        self.start = self.serviced = self.woke = self.sent = self.logged = self.stepped = 0.0
        self.gc_s = 0.0                    # the collector's running total at the wake-up


def _read_first(path: str) -> str:
    try:
        with open(path, "rb") as f:
            return f.readline().decode()
    except OSError:
        return ""


def os_wait_s() -> tuple[float, float]:
    """(this thread's time waiting for a CPU, the machine's stolen time), s since boot;
    0 where Linux's procfs does not say."""
    ss = _read_first("/proc/thread-self/schedstat").split()
    wait = int(ss[1]) * 1e-9 if len(ss) > 1 else 0.0
    cpu = _read_first("/proc/stat").split()
    steal = int(cpu[8]) / 100.0 if len(cpu) > 8 and cpu[0] == "cpu" else 0.0   # USER_HZ ticks
    return wait, steal


class StallProbe:
    """The collector's time (a gc callback while `active`), the OS's counters once a
    second, and a one-line account of each stall."""

    def __init__(self, clock) -> None:
        self.clock = clock
        self.gc_s = 0.0
        self._gc_t0 = 0.0
        self._os = (0.0, 0.0)
        self._os_at = 0.0
        self.accounts: list[str] = []
        self.worst: tuple[float, str] = (0.0, "")

    def _gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = self.clock.monotonic()
        else:
            self.gc_s += self.clock.monotonic() - self._gc_t0

    def __enter__(self) -> "StallProbe":
        gc.callbacks.append(self._gc)
        self.tick(self.clock.monotonic())
        return self

    def __exit__(self, *exc) -> None:
        if self._gc in gc.callbacks:
            gc.callbacks.remove(self._gc)

    def tick(self, now: float) -> None:
        """Once a second: the OS's counters, the baseline of the next account."""
        if now - self._os_at >= 1.0:
            self._os, self._os_at = os_wait_s(), now

    def account(self, late_s: float, prev: StepMarks, this: StepMarks, target_s: float) -> str | None:
        """The account of a tick `late_s` (STALL_S or more) late, None past MAX_ACCOUNTS;
        `prev` the step before, `this` up to its wake-up, `target_s` when the sleep meant to end."""
        ms = 1e3
        wait, steal = os_wait_s()
        w0, s0 = self._os
        gc_s = self.gc_s - prev.gc_s
        slept_late = this.woke - max(target_s, this.serviced)
        text = (f"tick {late_s * ms:.1f} ms late: the step before took {(prev.stepped - prev.woke) * ms:.1f} ms "
                f"(send {(prev.sent - prev.woke) * ms:.1f}, log {(prev.logged - prev.sent) * ms:.1f}, "
                f"physics {(prev.stepped - prev.logged) * ms:.1f}), housekeeping "
                f"{(this.serviced - this.start) * ms:.1f} ms, woke {max(0.0, slept_late) * ms:.1f} ms after "
                f"its deadline; since {this.woke - self._os_at:.1f} s before: {(wait - w0) * ms:.1f} ms "
                f"waiting for a CPU, {(steal - s0) * ms:.0f} ms stolen by the hypervisor; "
                f"garbage collector {gc_s * ms:.1f} ms")
        if late_s > self.worst[0]:
            self.worst = (late_s, text)
        if len(self.accounts) >= MAX_ACCOUNTS:
            return None
        self.accounts.append(text)
        return text
