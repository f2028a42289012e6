"""`mem://`: an in-process pair of byte ports. Frames still go through pymavlink's
packing and parsing on both ends, exactly as over a socket, but no system call is made.
"""
from __future__ import annotations

from collections import deque

from .ports import Port, Url


class MemPort(Port):
    """One end of an in-process pipe; `write` appends to the peer's queue."""

    def __init__(self, name: str):
        super().__init__()
        self.url = Url("mem", host=name)
        self.q: deque[bytes] = deque()
        self.peer: MemPort | None = None

    def fileno(self) -> int:
        return -1                     # nothing to select on: `pending` says if bytes wait

    @property
    def pending(self) -> bool:
        return bool(self.q)

    def read(self) -> bytes:
        q = self.q
        if not q:
            return b""
        if len(q) == 1:
            data = q.popleft()
        else:
            data = b"".join(q)
            q.clear()
        self.rx_bytes += len(data)
        return data

    def write(self, data: bytes) -> None:
        peer = self.peer
        if peer is None:
            self.tx_dropped += 1
            return
        self.tx_bytes += len(data)
        peer.q.append(data if type(data) is bytes else bytes(data))

    def close(self) -> None:
        if self.peer is not None:
            self.peer.peer = None
        self.peer = None


def mem_pair(name: str = "mem") -> tuple[MemPort, MemPort]:
    """Two connected ends: (bridge side, controller side)."""
    a, b = MemPort(f"{name}-a"), MemPort(f"{name}-b")
    a.peer, b.peer = b, a
    return a, b
