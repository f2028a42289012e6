"""The HITL harness's serial cable (tests/pty_wire.py): two ptys joined, paced at the baud
rate, counting bytes, damaging them on request; and the bridge's link counting what it
damaged. No PX4 needed."""
import os
import random
import select
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from pty_wire import BITS_PER_BYTE, Direction, Wire, damage
from xquad_hil.link.link import Link


@pytest.fixture
def wire(request):
    w = Wire(*request.param)
    th = threading.Thread(target=w.run, daemon=True)
    th.start()
    a, b = os.open(w.a_path, os.O_RDWR | os.O_NOCTTY), os.open(w.b_path, os.O_RDWR | os.O_NOCTTY)
    yield w, a, b
    w.stop()
    th.join(2)
    os.close(a)
    os.close(b)
    w.close()


def _read(fd: int, n: int, timeout_s: float = 3.0) -> bytes:
    out, end = b"", time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        if select.select([fd], [], [], 0.05)[0]:
            out += os.read(fd, 65536)
    return out


@pytest.mark.parametrize("wire", [(921600,)], indirect=True)
def test_bytes_cross_both_ways_at_the_baud_rate(wire):
    w, a, b = wire
    data = bytes(range(256)) * 18                      # 4608 B: 50 ms at 921,600 baud
    t0 = time.monotonic()
    os.write(a, data)
    got = _read(b, len(data))
    took = time.monotonic() - t0
    assert got == data
    assert took >= 0.9 * len(data) * BITS_PER_BYTE / 921600          # paced, not a pipe's speed
    os.write(b, b"back")
    assert _read(a, 4) == b"back"                        # no echo of what A sent
    assert (w.ab.bytes_in, w.ab.bytes_out, w.ba.bytes_in) == (len(data), len(data), 4)


def test_damage_rate_and_kinds():
    d, rng = Direction(), random.Random(1)
    data = bytes(100_000)
    out = damage(data, 0.01, rng, d)
    # binomial: 1000 expected, sd 31; about half dropped, half changed
    assert 880 <= d.dropped + d.changed <= 1120
    assert 400 <= d.dropped <= 600
    assert len(out) == len(data) - d.dropped
    assert sum(1 for x in out if x) == d.changed                    # every change is a change
    assert damage(data, 0.0, rng, Direction()) == data


def test_the_bridge_link_counts_what_the_fault_breaks():
    """HIL_ACTUATOR_CONTROLS (93 bytes framed) through 1 % damaged bytes: 0.99^93 = 39 %
    arrive whole; the link decodes those and counts the rest as bad, never raising."""
    mav = mavlink.MAVLink(None, 1, 1)
    frames = b"".join(mavlink.MAVLink_hil_actuator_controls_message(i, [0.5] * 16, 129, 0).pack(mav)
                      for i in range(2000))

    class Bytes:
        rx_bytes = tx_bytes = tx_dropped = 0

        def __init__(self, data):
            self.data = data

        def read(self):
            d, self.data = self.data[:4096], self.data[4096:]
            return d

    link = Link(Bytes(damage(frames, 0.01, random.Random(0), Direction())))
    good = []
    while m := link.poll():
        good += m
    assert 0.34 * 2000 <= len(good) <= 0.44 * 2000
    assert all(m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.controls[0] == 0.5 for m in good)
    assert link.bad_frames >= 2000 - len(good)


def test_damage_per_write_hits_one_byte_of_that_share_of_writes():
    from pty_wire import damage_one
    d, rng = Direction(), random.Random(2)
    writes = [bytes(range(1, 78))] * 20000               # HIL_SENSOR-sized writes
    out = [damage_one(w, 0.01, rng, d) for w in writes]
    hit = sum(o != w for o, w in zip(out, writes))
    assert hit == d.dropped + d.changed and 140 <= hit <= 260           # 200 expected, sd 14
    assert all(len(w) - len(o) in (0, 1) for o, w in zip(out, writes))
