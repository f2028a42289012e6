"""The one wall clock. Created once per process and injected into the scheduler;
nothing else reads the time of day or the monotonic clock."""
from __future__ import annotations

import time


class Clock:
    """Wall time: `monotonic()` (s, for pacing), `unix_s()` (s since 1970, for stamps)."""

    monotonic = staticmethod(time.monotonic)
    unix_s = staticmethod(time.time)
    sleep = staticmethod(time.sleep)
