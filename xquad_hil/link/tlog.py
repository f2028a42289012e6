"""The tlog writer: a tap on a link that stores every frame, both directions.

Standard tlog: 8-byte big-endian Unix time (us) + the raw frame, as pymavlink's
`mavlink_connection` and MAVExplorer read it. Time stamps follow the simulated
clock (run start + simulated time, from `clock_us`), so a 22 s flight spans 22 s
whatever the speed. The file is created exclusively, flushed every second of
simulated time and closed on exit.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable

_BE64 = struct.Struct(">Q").pack


class TlogWriter:
    """Append-only tlog; `frame(buf)` stamps it with `clock_us()`."""

    def __init__(self, path: Path, clock_us: Callable[[], int], *, exclusive: bool = True):
        self.path = Path(path)
        self.f = open(self.path, "xb" if exclusive else "wb", buffering=1 << 16)
        self.clock_us = clock_us
        self.last_flush_us = None
        self.records = 0

    def frame(self, buf: bytes) -> None:
        t_us = self.clock_us()
        self.f.write(_BE64(t_us) + buf)
        self.records += 1
        if self.last_flush_us is None:
            self.last_flush_us = t_us
        elif t_us - self.last_flush_us > 500_000 and self.records & 63 == 0:
            self.f.flush()
            self.last_flush_us = t_us

    def flush(self) -> None:
        if not self.f.closed:
            self.f.flush()

    def close(self) -> None:
        if not self.f.closed:
            self.f.flush()
            self.f.close()
