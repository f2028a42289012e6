"""Two pseudo-terminals joined as one serial cable: a board's USB or UART, for tests.

A pty has one end with a path (/dev/pts/N) and one without, so two programs that both open
a device by path, PX4's `mavlink start -d DEVICE` and `xquad-hil hil --link serial://DEVICE`,
need two ptys and something that copies bytes between their other ends. This is that
something, and the harness's measuring point and fault:

- each direction is paced at the baud rate, 10 bits a byte (a UART's start and stop bits):
  a byte leaves no earlier than the wire could carry it, and a burst waits its turn;
- it counts the bytes each way, and what it did to them;
- `fault` > 0 damages bytes at that rate (seeded): half of them dropped, half changed
  (XOR with a random non-zero byte), in both directions; with `per_write`, that rate is of
  the writes (one frame, or a step's few frames), each hit losing or changing one byte.

Run as a program it prints the two devices on one line (`A B`: A for PX4, B for the bridge),
then copies until SIGTERM, appending its counters once a second to `--stats FILE` as JSON
lines (`t` Unix s, then per direction `ab`/`ba`: bytes in, bytes out, dropped, changed,
overflowed):

    python tests/pty_wire.py --baud 921600 [--fault 0.01 [--per-write]] [--seed 0] [--stats FILE]
        [--rt-priority N]

`--rt-priority N` runs it at SCHED_FIFO N: it stands for the kernel's serial driver, which no
ordinary process on the host delays (without the permission it says so and runs as it is).
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import random
import select
import signal
import sys
import time
import tty
from dataclasses import asdict, dataclass

BITS_PER_BYTE = 10          # 8N1: a start bit, 8 data bits, a stop bit


@dataclass
class Direction:
    """One direction's counters (bytes)."""
    bytes_in: int = 0         # read from the sending end
    bytes_out: int = 0        # written to the receiving end
    dropped: int = 0          # the fault: removed
    changed: int = 0          # the fault: one byte replaced by another
    overflowed: int = 0       # the receiver's buffer was full (nobody reading): lost, as on a UART


def open_pty() -> tuple[int, int, str]:
    """(master fd, slave fd, slave path), the slave raw (no echo, no line discipline) before
    anyone opens it: a fresh pty echoes, and an echo would send PX4 its own bytes back."""
    m, s = os.openpty()
    tty.setraw(s)
    os.set_blocking(m, False)
    return m, s, os.ttyname(s)


def damage(data: bytes, rate: float, rng: random.Random, d: Direction) -> bytes:
    """`data` with each byte, at `rate`, dropped or changed (half each)."""
    if rate <= 0.0:
        return data
    out = bytearray()
    for b in data:
        u = rng.random()
        if u >= rate:
            out.append(b)
        elif u < rate / 2:
            d.dropped += 1
        else:
            out.append(b ^ rng.randrange(1, 256))
            d.changed += 1
    return bytes(out)


def damage_one(data: bytes, rate: float, rng: random.Random, d: Direction) -> bytes:
    """`data` (one write), at `rate`, with one byte of it dropped or changed (half each)."""
    if not data or rng.random() >= rate:
        return data
    i = rng.randrange(len(data))
    if rng.random() < 0.5:
        d.dropped += 1
        return data[:i] + data[i + 1:]
    d.changed += 1
    return data[:i] + bytes((data[i] ^ rng.randrange(1, 256),)) + data[i + 1:]


class Wire:
    """The two ptys and the copying between them (call `run()`; `stop()` from a signal)."""

    def __init__(self, baud: int, fault: float = 0.0, seed: int = 0, per_write: bool = False):
        self.a_m, self.a_s, self.a_path = open_pty()
        self.b_m, self.b_s, self.b_path = open_pty()
        self.byte_s = BITS_PER_BYTE / baud
        self.fault = fault
        self._damage = damage_one if per_write else damage
        self.rng = random.Random(seed)
        self.ab, self.ba = Direction(), Direction()
        self._queue = {self.a_m: collections.deque(), self.b_m: collections.deque()}   # by sender
        self._free_at = {self.a_m: 0.0, self.b_m: 0.0}        # when the wire is next idle
        self.running = True

    def _dest(self, src: int) -> tuple[int, Direction]:
        return (self.b_m, self.ab) if src == self.a_m else (self.a_m, self.ba)

    def _read(self, src: int, now: float) -> None:
        try:
            data = os.read(src, 4096)
        except BlockingIOError:
            return
        except OSError:                          # EIO: no end open (we hold both: not expected)
            time.sleep(0.001)
            return
        _, d = self._dest(src)
        d.bytes_in += len(data)
        data = self._damage(data, self.fault, self.rng, d) if self.fault else data
        if data:
            done = max(now, self._free_at[src]) + len(data) * self.byte_s
            self._free_at[src] = done
            self._queue[src].append((done, data))

    def _deliver(self, now: float) -> float:
        """Write what is due; the time until the next chunk is (inf: nothing waits)."""
        wait = float("inf")
        for src, q in self._queue.items():
            dst, d = self._dest(src)
            while q and q[0][0] <= now:
                _, data = q.popleft()
                try:
                    n = os.write(dst, data)
                except (BlockingIOError, OSError):
                    n = 0
                d.bytes_out += n
                d.overflowed += len(data) - n
            if q:
                wait = min(wait, q[0][0] - now)
        return wait

    def counters(self) -> dict:
        return {"t": time.time(), "ab": asdict(self.ab), "ba": asdict(self.ba)}

    def run(self, stats=None, every_s: float = 1.0) -> None:
        next_stats = time.monotonic()
        while self.running:
            now = time.monotonic()
            wait = self._deliver(now)
            if stats is not None and now >= next_stats:
                stats.write(json.dumps(self.counters()) + "\n")
                stats.flush()
                next_stats = now + every_s
            try:
                ready, _, _ = select.select([self.a_m, self.b_m], [], [],
                                            max(0.0, min(wait, next_stats - now, 0.1)))
            except InterruptedError:
                continue
            now = time.monotonic()
            for fd in ready:
                self._read(fd, now)
        if stats is not None:
            stats.write(json.dumps(self.counters()) + "\n")
            stats.flush()

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        for fd in (self.a_m, self.a_s, self.b_m, self.b_s):
            os.close(fd)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baud", type=int, default=921600)
    ap.add_argument("--fault", type=float, default=0.0, help="rate of damaged bytes, 0..1")
    ap.add_argument("--per-write", action="store_true", help="--fault is a rate of writes, not bytes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stats", help="append the counters here once a second (JSON lines)")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority, 1-99 (0: none)")
    a = ap.parse_args(argv)
    if not 0.0 <= a.fault <= 1.0 or a.baud <= 0:
        print("pty_wire: --fault must be 0..1 and --baud positive", file=sys.stderr)
        return 2
    if a.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except (PermissionError, OSError) as e:
            print(f"pty_wire: no SCHED_FIFO {a.rt_priority} ({e.strerror}): ordinary priority",
                  file=sys.stderr)
    w = Wire(a.baud, a.fault, a.seed, a.per_write)
    signal.signal(signal.SIGTERM, w.stop)
    signal.signal(signal.SIGINT, w.stop)
    print(w.a_path, w.b_path, flush=True)
    stats = open(a.stats, "a") if a.stats else None
    try:
        w.run(stats)
    finally:
        if stats is not None:
            stats.close()
        w.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
