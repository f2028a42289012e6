"""The one wall clock. Created once per process and injected into the scheduler;
nothing else reads the time of day or the monotonic clock."""
from __future__ import annotations

import sys
import time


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
