"""The tlog writer: a tap on a link that stores every frame, both directions.

Standard tlog: 8-byte big-endian Unix time (us) + the raw frame, as pymavlink's
`mavlink_connection` and MAVExplorer read it. Time stamps follow the simulated
clock (run start + simulated time, from `clock_us`), so a 22 s flight spans 22 s
whatever the speed. The file is created exclusively, flushed every second of
0.25 s of wall time by the scheduler (a killed process loses at most that much) and
closed on exit. A failed write (disk full) is a one-line UserError naming the file;
what was written before stays readable.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable

from ..errors import UserError

_BE64 = struct.Struct(">Q").pack


class TlogWriter:
    """Append-only tlog; `frame(buf)` stamps it with `clock_us()`."""

    def __init__(self, path: Path, clock_us: Callable[[], int], *, exclusive: bool = True):
        self.path = Path(path)
        try:
            self.f = open(self.path, "xb" if exclusive else "wb", buffering=1 << 16)
        except OSError as e:
            raise UserError(f"{self.path}: cannot create the tlog: {e.strerror}") from None
        self.clock_us = clock_us

    def _failed(self, e: OSError) -> UserError:
        return UserError(f"{self.path}: cannot write the tlog: {e.strerror or e}; the log up to here is kept")

    def frame(self, buf: bytes) -> None:
        try:
            self.f.write(_BE64(self.clock_us()) + buf)
        except OSError as e:
            raise self._failed(e) from None

    def frames(self, bufs) -> None:
        """Several frames of one moment (a step's messages), one stamp and one write."""
        t = _BE64(self.clock_us())
        try:
            self.f.write(b"".join([t + b for b in bufs]))
        except OSError as e:
            raise self._failed(e) from None

    def flush(self) -> None:
        if not self.f.closed:
            try:
                self.f.flush()
            except OSError as e:
                raise self._failed(e) from None

    def close(self) -> None:
        if not self.f.closed:
            try:
                self.f.close()                 # flushes; the file is closed even if that fails
            except OSError as e:
                raise self._failed(e) from None
