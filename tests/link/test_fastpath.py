"""The fast framing of the step's messages against pymavlink: the same bytes out (sequence
numbers, zero-cut payloads, signing), the same messages and bad-frame counts in."""
import random

from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.hil import codec
from xquad_hil.link import Link, mem_pair
from xquad_hil.link.fastpath import ActuatorControls
from xquad_hil.link.tlog import TlogWriter

KEY = bytes(range(32))


def _sensor_args(r: random.Random, zero_tail: bool):
    vals = [r.uniform(-50, 50) for _ in range(13)]
    if zero_tail:
        vals[-3:] = [0.0, 0.0, 0.0]               # the payload's tail is zero bytes: cut on the wire
    return (r.randrange(1 << 62), *vals, 0 if zero_tail else 0x1BFF, 0)


def _state_args(r: random.Random):
    return (r.randrange(1 << 62), [r.uniform(-1, 1) for _ in range(4)], r.uniform(-5, 5), r.uniform(-5, 5),
            r.uniform(-5, 5), r.randrange(-900_000_000, 900_000_000), r.randrange(-1_800_000_000, 1_800_000_000),
            r.randrange(-10_000, 5_000_000), *(r.randrange(-32768, 32768) for _ in range(3)),
            r.randrange(65536), r.randrange(65536), *(r.randrange(-32768, 32768) for _ in range(3)))


def _sent(signing: bool, fast: bool, tlog=None) -> list[bytes]:
    """300 steps' frames (sequence numbers wrap), as the link writes them."""
    a, b = mem_pair()
    kw = {"signing_key": KEY, "signing_unix_s": 1.7e9} if signing else {}
    link = Link(a, 1, 51, **kw)
    link.tap = tlog
    r = random.Random(5)
    sensor = codec.HilSensor if fast else mavlink.MAVLink_hil_sensor_message
    state = codec.HilState if fast else mavlink.MAVLink_hil_state_quaternion_message
    for k in range(300):
        msgs = [sensor(*_sensor_args(r, k % 7 == 0))]
        if k % 5:
            msgs.append(state(*_state_args(r)))
        link.send_all(msgs)
    link.send(state(0, [0.0] * 4, *[0] * 14))              # an all-zero payload keeps one byte
    return list(b.q)


def test_packing_is_byte_for_byte_pymavlinks_including_sequence_numbers(tmp_path):
    tlog = TlogWriter(tmp_path / "a.tlog", lambda: 1_700_000_000_000_000)
    fast, ref = _sent(signing=False, fast=True, tlog=tlog), _sent(signing=False, fast=False)
    tlog.close()
    assert len(fast) == 301 and fast == ref
    assert sum(f[1] < 62 for f in fast[:-1]) == 43          # zero tails cut (62: id and 2 bytes of fields)
    assert fast[-1][1] == 1 and fast[0][4] == 0 and fast[-1][4] == (300 + 240) % 256    # seq wraps
    logged, raw = [], (tmp_path / "a.tlog").read_bytes()
    while raw:                                    # the tlog: each frame behind its 8-byte stamp
        n = 8 + 12 + raw[9]
        assert raw[:8] == (1_700_000_000_000_000).to_bytes(8, "big")
        logged.append(raw[8:n])
        raw = raw[n:]
    assert len(logged) == 300 + 240 + 1 and b"".join(logged) == b"".join(fast)


def test_a_signing_link_packs_through_pymavlink():
    assert _sent(signing=True, fast=True) == _sent(signing=True, fast=False)


def test_packed_message_reads_back_with_its_fields():
    m = codec.HilSensor(*_sensor_args(random.Random(1), False))
    back = mavlink.MAVLink(None).decode(bytearray(m.pack(mavlink.MAVLink(None, 1, 51))))
    assert back.get_type() == "HIL_SENSOR" and back.time_usec == m.time_usec and back.fields_updated == 0x1BFF


def _stream(seed: int) -> list[bytes]:
    """Reads as a port delivers them: actuator frames (zero-cut controls too), other
    messages, bad CRCs, cut frames, junk, frames split across reads."""
    r = random.Random(seed)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=7, srcComponent=3)
    pieces = []
    for i in range(400):
        k = r.random()
        ctl = [r.uniform(-1, 1) for _ in range(r.choice((4, 8, 16)))]
        ctl += [0.0] * (16 - len(ctl))
        act = mavlink.MAVLink_hil_actuator_controls_message(i, ctl, r.choice((0, 129)), r.choice((0, 1)))
        if k < 0.6:
            f = bytearray(act.pack(enc if r.random() < 0.9 else other))
        elif k < 0.7:
            f = bytearray(mavlink.MAVLink_heartbeat_message(2, 12, 129, i, 4, 3).pack(enc))
        elif k < 0.8:
            f = bytearray(act.pack(enc))
            f[r.randrange(1, len(f))] ^= 1 << r.randrange(8)        # a bit flip: a bad CRC (or header)
        elif k < 0.9:
            f = bytearray(act.pack(enc))[:r.randrange(1, 40)]        # cut short
        else:
            f = bytearray(r.randbytes(r.randrange(1, 20)))
        enc.seq = (enc.seq + 1) % 256
        pieces.append(bytes(f))
    reads, i = [], 0
    while i < len(pieces):                # mostly whole frames per read, as over TCP in lockstep
        n = r.choice((1, 1, 1, 2, 3))
        d = b"".join(pieces[i:i + n])
        i += n
        if r.random() < 0.15:             # a frame split across two reads
            cut = r.randrange(1, len(d) + 1)
            reads += [d[:cut], d[cut:]]
        else:
            reads.append(d)
    return [d for d in reads if d]


class _Tap:
    def __init__(self):
        self.seen = []

    def frame(self, buf):
        self.seen.append(bytes(buf))


def _received(reads, fast: bool):
    a, b = mem_pair()
    link = Link(b, fast=fast)
    link.tap = _Tap()
    got = []
    for d in reads:
        a.write(d)
        got += link.poll()
    return got, link.stats(), link.tap.seen


def test_parsing_gives_pymavlinks_messages_and_counts_the_same_bad_frames():
    for seed in range(3):
        reads = _stream(seed)
        fast, fast_stats, fast_tap = _received(reads, True)
        ref, ref_stats, ref_tap = _received(reads, False)
        assert fast_stats == ref_stats and ref_stats["bad_frames"] > 20
        assert fast_tap == ref_tap
        assert len(fast) == len(ref) > 200
        assert sum(isinstance(m, ActuatorControls) for m in fast) > 100      # the fast path was taken
        for f, m in zip(fast, ref):
            assert f == m and m == f                       # type, crc, seq, source, every field
            assert f.to_dict() == m.to_dict()
            assert bytes(f.get_msgbuf()) == bytes(m.get_msgbuf())
            assert (f.get_srcSystem(), f.get_srcComponent(), f.get_seq()) == \
                (m.get_srcSystem(), m.get_srcComponent(), m.get_seq())
            assert vars(f.get_header()) == vars(m.get_header())
            assert (f.get_payload(), f.get_crc(), f.get_signed(), f.get_link_id(), f.get_msgId()) == \
                (m.get_payload(), m.get_crc(), m.get_signed(), m.get_link_id(), m.get_msgId())
            if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                assert type(f.controls) is list and f.controls == m.controls
                assert (f.time_usec, f.mode, f.flags) == (m.time_usec, m.mode, m.flags)


def test_a_signing_link_rejects_unsigned_actuator_frames():
    a, b = mem_pair()
    link = Link(b, signing_key=KEY, signing_unix_s=1.7e9)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    a.write(mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 129, 0).pack(enc))
    assert link.poll() == [] and link.bad_signatures == 1
