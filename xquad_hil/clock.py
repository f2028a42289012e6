"""The one wall clock. Created once per process and injected into the scheduler;
nothing else reads the time of day or the monotonic clock."""
from __future__ import annotations

import os
import sys
import time

RT_NICE = -10           # a real-time loop's niceness, where the OS grants it
RT_FIFO = 10            # or its SCHED_FIFO priority (1-99; PX4's own threads run near 99)


class Clock:
    """Wall time: `monotonic()` (s, for pacing), `unix_s()` (s since 1970, for stamps)."""

    monotonic = staticmethod(time.monotonic)
    unix_s = staticmethod(time.time)
    sleep = staticmethod(time.sleep)

    @staticmethod
    def precise_wakeups() -> bool:
        """Ask the OS to wake timed waits on time (Linux timer slack 50 us -> 1 us).

        A paced loop blocks in select() until just before each deadline; the default
        slack would add up to 50 us to every wake-up. True if the setting took."""
        if not sys.platform.startswith("linux"):
            return False
        try:
            import ctypes
            return ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0) == 0  # PR_SET_TIMERSLACK
        except (OSError, AttributeError):
            return False

    @staticmethod
    def priority() -> int | None:
        """This process's niceness (None where the OS has none)."""
        try:
            return os.getpriority(os.PRIO_PROCESS, 0)
        except (AttributeError, OSError):
            return None

    @classmethod
    def raise_priority(cls, target: int = RT_NICE, fifo: int = RT_FIFO) -> str:
        """Run before ordinary processes (a real-time loop): SCHED_FIFO `fifo` (1-99; 0: not
        asked) where the OS grants it (it sleeps between steps, so it cannot hold a core), else
        the niceness closest to `target`. Never fails; returns what it got, as one phrase."""
        rec = "; the recorder runs at nice 10 above its start"
        try:
            if fifo:
                os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(fifo))
                return f"scheduling priority: SCHED_FIFO {fifo} (real time, children not){rec}"
        except (AttributeError, OSError):
            pass
        cur = cls.priority()
        if cur is None:
            return "scheduling priority: unchanged (no nice levels on this OS)"
        for n in range(target, cur):
            try:
                os.setpriority(os.PRIO_PROCESS, 0, n)
                return f"scheduling priority: nice {n} (was {cur}){rec}"
            except PermissionError:
                continue                       # RLIMIT_NICE may grant less than asked
            except OSError:
                break
        return (f"scheduling priority: nice {cur}, unchanged (raising it needs CAP_SYS_NICE or "
                f"`ulimit -e`/`ulimit -r`){rec}")

    @staticmethod
    def restore_priority(nice: int) -> None:
        """Back to the ordinary scheduler at `nice` after a real-time loop (lowering priority
        is always allowed)."""
        try:
            if os.sched_getscheduler(0) != os.SCHED_OTHER:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except (AttributeError, OSError):
            pass
