"""Fuzzing: random and corrupted bytes interleaved with valid frames on UDP,
TCP and a pty, through the project's Link into a HIL node; and random
mutations of every kind of input file.

The suite runs a small, seeded sample. XQUAD_FUZZ_BYTES=1000000 runs the
full size (a million bytes per transport) and prints the figures.
"""
import math
import os
import random
import socket
import tty

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.bench.fits import motor_step, thrust_stand
from xquad_hil.bench.inertia import analyse, load_components
from xquad_hil.config import data_path, shipped_names
from xquad_hil.errors import UserError
from xquad_hil.hil.node import HilNode
from xquad_hil.hil.profiles import load_profile
from xquad_hil.session import output_map
from xquad_hil.kk2.node import settings_from_profile
from xquad_hil.link import Link
from xquad_hil.link.tlog import TlogWriter
from xquad_hil.link.ports import FdPort, TcpPort, UdpPort, parse_url
from xquad_hil.pilot import load_scenario
from xquad_hil.record.replay import read_tlog
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.simulator import Simulator

FUZZ_BYTES = int(os.environ.get("XQUAD_FUZZ_BYTES", "40000"))
HOSTILE = (math.nan, math.inf, -math.inf, 1e38, -1e38, 2.0, -1.0)


class Stream:
    """A seeded byte stream: valid frames, each with a unique id, between garbage and
    corrupted (bit-flipped or cut) copies of frames."""

    def __init__(self, seed: int):
        self.rng = random.Random(seed)
        self.enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.valid: set[tuple[str, int]] = set()
        self.corruptions = 0
        self.valid_bytes = self.junk_bytes = 0

    def _frame(self, i: int):
        r = self.rng
        k = r.random()
        if k < 0.5:
            ctl = [r.choice(HOSTILE) if r.random() < 0.05 else r.uniform(-1, 1) for _ in range(16)]
            m = mavlink.MAVLink_hil_actuator_controls_message(i, ctl, r.choice((0, 128)), 0)
            key = ("HIL_ACTUATOR_CONTROLS", i)
        elif k < 0.7:
            m = mavlink.MAVLink_heartbeat_message(2, 0, r.choice((0, 128)), i, 4, 3)
            key = ("HEARTBEAT", i)
        elif k < 0.9:
            m = mavlink.MAVLink_hil_sensor_message(i, *(r.uniform(-50, 50) for _ in range(9)),
                                                   1013.0, 0.0, 10.0, 20.0, 0x1FFF, 0)
            key = ("HIL_SENSOR", i)
        else:
            m = mavlink.MAVLink_statustext_message(6, f"fuzz {i}".encode())
            key = ("STATUSTEXT", i)
        return bytes(m.pack(self.enc)), key

    def _junk(self) -> bytes:
        r = self.rng
        n = r.randint(1, 120)
        b = bytearray(r.getrandbits(8) for _ in range(n))
        for j in range(n):             # plenty of false starts: magic bytes in the noise
            if r.random() < 0.05:
                b[j] = r.choice((0xFD, 0xFE))
        return bytes(b)

    def chunks(self, total: int):
        """Chunks of about 1-4 kB until `total` bytes were produced."""
        r, i, made, buf = self.rng, 0, 0, bytearray()
        while made < total:
            k = r.random()
            if k < 0.55:
                f, key = self._frame(i)
                self.valid.add(key)
                piece = f
                self.valid_bytes += len(f)
            elif k < 0.8:
                piece = self._junk()
                self.junk_bytes += len(piece)
                self.corruptions += 1
            else:
                f, _ = self._frame(i)
                f = bytearray(f)
                if r.random() < 0.5:        # one bit flipped
                    f[r.randrange(len(f))] ^= 1 << r.randrange(8)
                else:                       # cut short
                    f = f[:r.randrange(1, len(f))]
                piece = bytes(f)
                self.junk_bytes += len(piece)
                self.corruptions += 1
            i += 1
            buf += piece
            made += len(piece)
            if len(buf) >= r.randint(1000, 4000) or made >= total:
                yield bytes(buf)
                buf = bytearray()


def _id(m):
    t = m.get_type()
    if t == "HEARTBEAT":
        return t, m.custom_mode
    if t == "STATUSTEXT":
        txt = m.text
        return t, int(txt.split()[1]) if txt.startswith("fuzz ") and txt[5:].isdigit() else -1
    return t, getattr(m, "time_usec", -1)


def _pair(kind):
    """(receiving project port, send(bytes), close)."""
    if kind == "udp":
        rx = UdpPort(parse_url("udpin://127.0.0.1:0"))
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.connect(("127.0.0.1", rx.local_port))
        return rx, tx.send, tx.close
    if kind == "tcp":
        rx = TcpPort(parse_url("tcpin://127.0.0.1:0"))
        tx = socket.create_connection(rx.listener.getsockname())
        return rx, tx.sendall, tx.close
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    rx = FdPort(parse_url(f"fd://{master}"))

    def send(b):
        view = memoryview(b)
        while view:
            n = os.write(slave, view)
            view = view[n:]
    return rx, send, lambda: os.close(slave)


def fuzz(kind: str, total: int, seed: int = 1) -> dict:
    stream = Stream(seed)
    port, send, close = _pair(kind)
    link = Link(port)
    af = load_airframe()
    prof = load_profile("px4")
    node = HilNode(Simulator(af, seed=seed), prof, output_map(prof, af), lockstep=False)
    got: set = set()
    extra = sent = 0
    false_types: list[str] = []
    try:
        for chunk in stream.chunks(total):
            send(chunk)
            sent += len(chunk)
            while port.rx_bytes < sent:        # every byte sent is read before the next chunk
                msgs = link.poll()
                if not msgs:
                    link.wait(0.05)
                for m in msgs:
                    key = _id(m)
                    if key in stream.valid and key not in got:
                        got.add(key)
                    else:
                        extra += 1
                        false_types.append(key[0])
                    node.handle(m)
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                        node.step()
        for m in link.poll():
            got.add(_id(m))
    finally:
        close()
        port.close()
    sim = node.sim
    return {"transport": kind, "bytes": sent, "valid_bytes": stream.valid_bytes, "junk_bytes": stream.junk_bytes,
            "valid_frames": len(stream.valid), "decoded": len(got & stream.valid),
            "decoded_pct": 100.0 * len(got & stream.valid) / len(stream.valid),
            "corruptions": stream.corruptions, "bad_frames_counted": link.bad_frames,
            "false_frames": extra, "false_types": false_types, "rx_bytes": port.rx_bytes, "steps": node.k,
            "nonfinite_controls": node.c.nonfinite_controls, "clamped_controls": node.c.clamped_controls,
            "state_finite": bool(all(np.all(np.isfinite(v)) for v in sim.truth[:-2]))}


@pytest.mark.parametrize("kind", ["udp", "tcp", "pty"])
def test_link_survives_noise_and_decodes_the_valid_frames(kind):
    r = fuzz(kind, FUZZ_BYTES, seed={"udp": 1, "tcp": 2, "pty": 3}[kind])
    if "XQUAD_FUZZ_BYTES" in os.environ:
        print("\nFUZZ", r)
    assert r["rx_bytes"] == r["bytes"] >= FUZZ_BYTES              # nothing lost in transport
    assert r["decoded_pct"] >= 99.0
    # Noise passes MAVLink's CRC-16 now and then (a false start with a known id, 2^-16 each):
    # about 0.2 a megabyte of this stream. More than that would be a parser bug.
    assert r["false_frames"] <= 3 * max(1.0, r["bytes"] / 1e6), r["false_types"]
    assert r["bad_frames_counted"] >= r["corruptions"]            # every corrupt piece was counted
    assert r["nonfinite_controls"] > 0 and r["steps"] > 0         # hostile values reached the node...
    assert r["state_finite"]                                      # ...and the state stayed finite


# -- files ---------------------------------------------------------------------------------------

def _mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.random()
        if not b:
            b += bytes([rng.getrandbits(8)])
        i = rng.randrange(len(b))
        if op < 0.3:
            b[i] = rng.getrandbits(8)
        elif op < 0.45:
            b[i] = rng.choice(b"=[]\"',.-0123456789eE\n#{}\x00\xff")
        elif op < 0.6:
            del b[i:i + rng.randint(1, 40)]
        elif op < 0.75:
            b[i:i] = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 8)))
        elif op < 0.85:
            del b[i:]
        else:                               # repeat a line
            s = b.rfind(b"\n", 0, i) + 1
            e = b.find(b"\n", i)
            e = len(b) if e < 0 else e + 1
            b[e:e] = b[s:e]
    return bytes(b)


def _tlog(path):
    now = [0]
    w = TlogWriter(path, lambda: now[0])
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(60):
        t = now[0] = 1_700_000_000_000_000 + k * 2500
        w.frame(bytes(mavlink.MAVLink_hil_sensor_message(t, *([0.1] * 9), 1013.0, 0.0, 1.0, 20.0, 0x1FFF, 0)
                      .pack(enc)))
        w.frame(bytes(mavlink.MAVLink_hil_actuator_controls_message(t, [0.5] * 16, 128, 0).pack(enc)))
        if k % 10 == 0:
            w.frame(bytes(mavlink.MAVLink_hil_state_quaternion_message(
                t, [1, 0, 0, 0], 0, 0, 0, 473977420, 85455940, 488000, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc)))
    w.close()


def _profile_and_kk2(p):
    prof = load_profile(p)
    settings_from_profile(prof.controller, prof.source)


def _originals(tmp_path):
    """(loader, name, bytes) for every shipped file kind, plus bench CSVs and a tlog."""
    out = []
    for kind, load in (("airframes", load_airframe), ("scenarios", load_scenario)):
        for n in shipped_names(kind):
            out.append((load, n, data_path(kind, n).read_bytes()))
    for n in shipped_names("firmware_profiles"):
        out.append((_profile_and_kk2, n, data_path("firmware_profiles", n).read_bytes()))
    out.append((lambda p: analyse(load_components(p)), "paper-table1",
                data_path("examples", "paper-table1").read_bytes()))
    rows = ["ESC signal (µs),Motor Optical Speed (RPM),Thrust (gf),Torque (N·m)"]
    rows += [f"{1000 + 100 * k},{700 * k},{40.0 * k * k},{0.001 * k * k}" for k in range(1, 11)]
    out.append((thrust_stand, "stand.csv", ("\n".join(rows) + "\n").encode()))
    t = np.arange(0, 0.3, 0.004)
    w = np.where(t < 0.1, 228.0, 532 + (228 - 532) * np.exp(-(t - 0.1) / 0.05))
    out.append((motor_step, "step.csv", ("time_s,throttle,speed_rad_s\n" + "\n".join(
        f"{a:.4f},{0.3 if a < 0.1 else 0.7},{b:.3f}" for a, b in zip(t, w))).encode()))
    _tlog(tmp_path / "orig.tlog")
    out.append((read_tlog, "run.tlog", (tmp_path / "orig.tlog").read_bytes()))
    return out


def test_mutated_input_files_load_or_give_one_line(tmp_path):
    n = int(os.environ.get("XQUAD_FUZZ_FILES", "25"))
    rng = random.Random(7)
    ok = errors = 0
    for load, name, data in _originals(tmp_path):
        load(_write(tmp_path, name, data))                  # the original loads
        for k in range(n):
            p = _write(tmp_path, f"m{k}-{name}", _mutate(data, rng))
            try:
                load(p)
                ok += 1
            except UserError as e:
                msg = str(e)
                assert "\n" not in msg and msg, (name, msg)
                errors += 1
    assert errors > 0 and ok > 0


def _write(d, name, data):
    p = d / (name if "." in name else name + ".toml")
    p.write_bytes(data)
    return p
