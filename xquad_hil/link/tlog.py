"""The tlog writer: a tap on a link that stores every frame, both directions.

Standard tlog: 8-byte big-endian Unix time (us) + the raw frame, as pymavlink's
`mavlink_connection` and MAVExplorer read it. Time stamps follow the simulated
clock (run start + simulated time, from `clock_us`), so a 22 s flight spans 22 s
whatever the speed. The file is created exclusively, flushed every 0.25 s of wall
time by the scheduler (a killed process loses at most that much) and closed on exit.
The loop only gathers bytes: a thread of its own writes them, so a write that waits
on the disk (a filesystem journal commit can take tens of ms) never stalls a step.
A failed write (disk full) is a one-line UserError naming the file, raised in the
loop at its next flush; what was written before stays readable.
"""
from __future__ import annotations

import queue
import struct
import threading
from pathlib import Path
from typing import Callable

from ..errors import UserError

_BE64 = struct.Struct(">Q").pack


class TlogWriter:
    """Append-only tlog; `frame(buf)` stamps it with `clock_us()`."""

    def __init__(self, path: Path, clock_us: Callable[[], int], *, exclusive: bool = True):
        self.path = Path(path)
        try:
            self.f = open(self.path, "xb" if exclusive else "wb", buffering=0)
        except OSError as e:
            raise UserError(f"{self.path}: cannot create the tlog: {e.strerror}") from None
        self.clock_us = clock_us
        self.buf = bytearray()
        self.closed = False
        self._error: OSError | None = None
        self._todo: queue.SimpleQueue = queue.SimpleQueue()
        self._writer = threading.Thread(target=self._write, name=f"tlog {self.path.name}", daemon=True)
        self._writer.start()

    def _failed(self, e: OSError) -> UserError:
        return UserError(f"{self.path}: cannot write the tlog: {e.strerror or e}; the log up to here is kept")

    def _write(self) -> None:
        """The writer thread: each block in turn, until None; the first error stops it."""
        while (block := self._todo.get()) is not None:
            if self._error is None:
                try:
                    self.f.write(block)
                except OSError as e:
                    self._error = e

    def frame(self, buf: bytes) -> None:
        self.buf += _BE64(self.clock_us()) + buf

    def frames(self, bufs) -> None:
        """Several frames of one moment (a step's messages), one stamp."""
        t = _BE64(self.clock_us())
        self.buf += b"".join([t + b for b in bufs])

    def flush(self) -> None:
        """Hand what was gathered to the writer; raise a write error it met."""
        if self._error is not None:
            raise self._failed(self._error) from None
        if self.buf and not self.closed:
            self._todo.put(bytes(self.buf))
            self.buf.clear()

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self.closed = True
            self._todo.put(None)
            self._writer.join()
            try:
                self.f.close()
            except OSError as e:
                self._error = self._error or e
        if self._error is not None:
            raise self._failed(self._error) from None
