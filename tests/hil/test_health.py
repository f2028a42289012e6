"""HIL in the field: handshake stages, port discovery, GCS relay, failsafe, reconnects,
fuzzing, signing, SIGTERM. Real sockets and ptys throughout."""
import io
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from fake_px4 import HANDSHAKE_S, FakePx4, fly, free_port, run_until_timeout, wait_for_flight
from xquad_hil.session import SessionConfig, build_session
from xquad_hil.status import HilStatus, Progress
from xquad_hil.link import Link, open_port
from xquad_hil.hil.codec import heartbeat
from xquad_hil.link.discovery import probe
from xquad_hil.link.ports import FdPort, parse_url


def _tcp(logdir, duration, fc_kw, profile="px4-sitl", **kw):
    port = free_port()
    return fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir, profile=profile,
               duration=duration, fc_kw=fc_kw, **kw)


@pytest.mark.parametrize("fc_kw, stage, hint", [
    ({"send_heartbeat": False, "answer": False}, "waiting for heartbeat", "no PX4 yet"),
    ({"answer": False}, "heartbeat, no actuators", "PX4 still booting"),
    ({"armed": False}, "actuators, disarmed", "arm it"),
    ({"controls": (0.0, 0.0, 0.0, 0.0)}, "armed, all motors zero", "output functions unset"),
    ({}, "armed", ""),
])
def test_handshake_stages_reported(logdir, fc_kw, stage, hint):
    port = free_port()
    out = io.StringIO()
    status = HilStatus(Progress(out, enabled=True))
    sess = build_session(SessionConfig("px4-sitl", link_url=f"tcpin://127.0.0.1:{port}", log_dir=logdir,
                                       tag="s", speed=None, connect_timeout_s=1.0), status=status)
    fc = FakePx4(f"tcpout://127.0.0.1:{port}", **fc_kw)
    fc.start()
    try:
        run_until_timeout(sess, 0.5)
        status(sess.node, sess.scheduler, time.monotonic())
    finally:
        fc.stop = True
        fc.join(5)
        sess.close()
    assert sess.node.stage == stage
    live = [seg.splitlines()[0] for seg in out.getvalue().split("\r") if seg.startswith("[")]
    assert f"] {stage}:" in live[-1] and all(len(seg) <= 79 for seg in live)
    assert hint in out.getvalue()


def _answering_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    stop = threading.Event()

    def run():
        link = Link(FdPort(parse_url(f"fd://{master}")), system_id=7, component_id=1)
        while not stop.is_set():
            if link.poll():
                link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                                            mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3))
            time.sleep(0.01)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return master, slave, stop, th


def test_ports_finds_answering_pty_and_not_silent_one():
    master, slave, stop, th = _answering_pty()
    m2, s2 = os.openpty()
    tty.setraw(s2)
    try:
        ans = probe(os.ttyname(slave), 921600, 1.5, heartbeat)
        silent = probe(os.ttyname(s2), 921600, 0.5, heartbeat)
    finally:
        stop.set()
        th.join(2)
        for fd in (master, slave, m2, s2):
            os.close(fd)
    assert "system 7" in ans and "PX4" in ans and "QUADROTOR" in ans
    assert silent == "nothing answers"
    assert "cannot open" in probe("/dev/does-not-exist", 921600, 0.1, heartbeat)


def test_gcs_relay_both_ways_while_sensor_rate_holds(logdir):
    qgc = Link(open_port("udpin://127.0.0.1:0"))
    qport = qgc.port.local_port
    port = free_port()
    sess = build_session(SessionConfig("px4-sitl", link_url=f"tcpin://127.0.0.1:{port}", log_dir=logdir, tag="g", speed=None, gcs_url=f"udpout://127.0.0.1:{qport}", connect_timeout_s=HANDSHAKE_S))
    fc = FakePx4(f"tcpout://127.0.0.1:{port}")
    fc.start()
    got = []
    sent = threading.Event()

    def ground_station():
        t_end = time.monotonic() + 8
        while time.monotonic() < t_end and not fc.stop:
            for m in qgc.poll():
                got.append(m)
                if m.get_type() == "HEARTBEAT" and not sent.is_set():
                    qgc.send(mavlink.MAVLink_param_set_message(1, 1, b"MC_ROLL_P", 6.5,
                                                               mavlink.MAV_PARAM_TYPE_REAL32))
                    sent.set()
            qgc.wait(0.01)
    g = threading.Thread(target=ground_station, daemon=True)
    g.start()
    try:
        run_until_timeout(sess, 2.0)
    finally:
        fc.stop = True
        fc.join(5)
        g.join(5)
        sess.close()
        qgc.close()
    hb = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert hb and hb[0].get_srcSystem() == 1 and hb[0].autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert not any(m.get_type() == "HIL_ACTUATOR_CONTROLS" for m in got)
    ps = [m for m in fc.other if m.get_type() == "PARAM_SET"]
    assert ps and ps[0].param_id == "MC_ROLL_P" and ps[0].param_value == 6.5
    flown = sess.node.t_s - sess.node.health.first_actuator_t
    assert flown == pytest.approx(2.0, abs=1e-6) and sess.node.c.lockstep_timeouts == 0  # every step exchanged


def test_heartbeat_loss_reported_on_hitl_profile(logdir):
    # the px4 (HITL) profile times out after 3 s without heartbeats; the test FC sends one only
    sess, fc = _tcp(logdir, 4.0, {}, profile="px4", lockstep=True)
    assert any("no heartbeat for 3.0 s" in t for _, _, t in sess.node.events)
    sess, fc = _tcp(logdir, 4.0, {})                      # px4-sitl: one heartbeat is normal
    assert not any("no heartbeat" in t for _, _, t in sess.node.events)


def test_failsafe_on_silence_and_recovery(logdir):
    sess, fc = _tcp(logdir, 1.5, {"pause": (100, 110)})
    kinds = [(k, t) for _, k, t in sess.node.events if k in ("failsafe", "lockstep")]
    assert any("motors stopped" in t for k, t in kinds)
    assert any("failsafe cleared" in t for k, t in kinds)
    assert not sess.node.failsafe and sess.node.armed
    assert sess.node.c.failsafes == 1


def test_tcp_peer_reconnect_is_accepted(logdir):
    port = free_port()
    sess = build_session(SessionConfig("px4-sitl", link_url=f"tcpin://127.0.0.1:{port}", log_dir=logdir, tag="r", speed=None, connect_timeout_s=HANDSHAKE_S))
    fc1 = FakePx4(f"tcpout://127.0.0.1:{port}", max_sensors=200)
    fc1.start()
    fc2 = None

    def second():
        nonlocal fc2
        fc1.join(10)
        time.sleep(0.3)
        fc2 = FakePx4(f"tcpout://127.0.0.1:{port}")
        fc2.start()
    th = threading.Thread(target=second, daemon=True)
    th.start()
    try:
        run_until_timeout(sess, 3.0)
    finally:
        th.join(10)
        if fc2 is not None:
            fc2.stop = True
            fc2.join(5)
        sess.close()
    assert sess.link.port.accepts == 2 and sess.link.port.disconnects >= 1
    assert len(fc2.sensors) > 100                               # the restarted PX4 got sensors
    assert any("failsafe cleared" in t for _, _, t in sess.node.events)
    assert sess.node.c.actuator_msgs > 200


def test_serial_device_vanishes_and_comes_back(logdir, tmp_path):
    link_path = tmp_path / "ttyFAKE"

    def new_pty():
        m, s = os.openpty()
        tty.setraw(s)
        tty.setraw(m)
        if link_path.is_symlink():
            link_path.unlink()
        link_path.symlink_to(os.ttyname(s))
        return m, s

    m1, s1 = new_pty()
    os.close(s1)                      # only the bridge holds the slave side
    sess = build_session(SessionConfig("px4", link_url=f"serial://{link_path}:921600", log_dir=logdir, tag="v", speed=1.0, connect_timeout_s=HANDSHAKE_S))
    fc = FakePx4("fd://0", port=FdPort(parse_url(f"fd://{m1}")))
    fc.start()
    fc2_holder = {}

    def replug():
        time.sleep(1.0)
        fc.stop = True
        fc.join(5)                    # closes master 1: the device vanishes
        time.sleep(0.7)
        m2, s2 = new_pty()
        os.close(s2)
        fc2 = FakePx4("fd://0", port=FdPort(parse_url(f"fd://{m2}")))
        fc2_holder["fc"] = fc2
        fc2.start()
    th = threading.Thread(target=replug, daemon=True)
    th.start()
    try:
        run_until_timeout(sess, 3.5)
    finally:
        th.join(10)
        fc2 = fc2_holder.get("fc")
        if fc2 is not None:
            fc2.stop = True
            fc2.join(5)
        sess.close()
    texts = [t for _, k, t in sess.node.events if k == "link"]
    assert any("device lost" in t for t in texts) and any("device back" in t for t in texts)
    flown = sess.node.t_s - sess.node.health.first_actuator_t
    assert flown == pytest.approx(3.5, abs=0.01)                # the simulation kept going
    assert len(fc2.sensors) > 100 and sess.link.port.reopens >= 1
    assert any("failsafe cleared" in t for _, _, t in sess.node.events)


def test_fuzz_bytes_dropped_valid_frames_decoded():
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    rx = Link(open_port(f"serial://{os.ttyname(slave)}:921600"))
    mav = mavlink.MAVLink(None, 3, 1)
    rng = np.random.default_rng(7)
    chunks, n_valid, n_garbage = [], 0, 0
    while n_garbage < 120_000:
        g = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
        if rng.random() < 0.3:                       # a corrupted frame: one byte flipped
            f = bytearray(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mav))
            f[int(rng.integers(1, len(f)))] ^= 0x5A
            g += bytes(f)
        chunks.append(g)
        n_garbage += len(g)
        chunks.append(mavlink.MAVLink_hil_actuator_controls_message(n_valid, [0.5] * 16, 129, 1).pack(mav))
        n_valid += 1
    chunks.append(b"\x00" * 400)                     # flush a trailing false start
    got = []
    done = threading.Event()

    def reader():
        while True:
            msgs = rx.poll()
            got.extend(m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS")
            if done.is_set() and not msgs and rx.port.ser.in_waiting == 0:
                return
            if not msgs:
                rx.wait(0.01)
    th = threading.Thread(target=reader, daemon=True)
    th.start()
    for c in chunks:
        os.write(master, c)
    time.sleep(0.5)
    done.set()
    th.join(30)
    rx.close()
    os.close(master)
    seen = {m.time_usec for m in got}
    assert n_garbage >= 100_000
    assert len(seen) >= 0.99 * n_valid, (len(seen), n_valid)     # valid frames still decoded
    assert rx.bad_frames > 1000                                   # drops counted
    assert all(m.controls[0] == 0.5 for m in got)


def test_nan_controls_are_dropped_whole_and_change_nothing(logdir):
    sess, fc = _tcp(logdir, 1.0, {"controls": (float("nan"), 0.7, 0.7, float("inf")), "max_sensors": 200},
                    connect_s=1.0)
    c = sess.node.c
    assert c.nonfinite_controls >= len(fc.sensors) - 13 > 20 and c.actuator_msgs == 0   # counted, none accepted
    assert sess.sim.state.pos_ned_m == (0.0, 0.0, 0.0) and sess.sim.state.landed


def test_out_of_range_controls_are_clamped(logdir):
    sess, fc = _tcp(logdir, 1.0, {"controls": (0.6, -3.0, 7.0, 0.6)})
    c = sess.node.c
    assert c.clamped_controls > 100 and c.nonfinite_controls == 0
    s = sess.sim.state
    assert all(math.isfinite(v) for v in s.pos_ned_m + s.q_ned_frd + s.rotor_speed_rad_s)
    w = sess.sim.state.rotor_speed_rad_s
    assert max(w) <= 760.0 and min(w) >= 0.0


def test_signing_rejects_unsigned_and_wrong_key_and_foreign_system(logdir):
    key, other = b"k" * 32, b"o" * 32
    rx = Link(open_port("udpin://127.0.0.1:0"), signing_key=key, signing_unix_s=time.time())
    port = rx.port.local_port
    frames = []
    for k in (key, None, other):
        tx = Link(open_port(f"udpout://127.0.0.1:{port}"), system_id=1, signing_key=k, signing_unix_s=time.time())
        frames.append(tx)
    for tx in frames:
        tx.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
    time.sleep(0.2)
    good = []
    for _ in range(10):
        good += rx.poll()
    # udpin locks onto the first peer: later peers are foreign datagrams; test the parser on one peer
    for tx in frames:
        tx.close()
    rx.close()
    assert len(good) == 1 and rx.port.foreign_datagrams == 2
    # one peer sending all three kinds
    rx = Link(open_port("udpin://127.0.0.1:0"), signing_key=key, signing_unix_s=time.time())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in (key, None, other, key):
        mav = mavlink.MAVLink(None, 1, 1)
        if k is not None:
            mav.signing.secret_key, mav.signing.sign_outgoing = k, True
            mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        sock.sendto(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mav),
                    ("127.0.0.1", rx.port.local_port))
    time.sleep(0.2)
    good = []
    for _ in range(10):
        good += rx.poll()
    sock.close()
    rx.close()
    assert len(good) == 2 and rx.bad_signatures == 2
    # a foreign system id on the controller link is ignored and counted
    sess, fc = _tcp(logdir, 1.0, {"foreign_every": 50})
    assert sess.node.c.foreign_msgs >= 4 and sess.node.controller == (1, 1)


def test_sigterm_during_hil_leaves_logs_readable(tmp_path):
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl", "--link",
                          f"tcpin://127.0.0.1:{port}", "--log-dir", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    fc = FakePx4(f"tcpout://127.0.0.1:{port}")
    fc.start()
    wait_for_flight(tmp_path)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=20)
    fc.stop = True
    fc.join(5)
    assert p.returncode == 143, err
    tlog = list(tmp_path.glob("*.tlog"))[0]
    m = mavutil.mavlink_connection(str(tlog))
    n = 0
    while m.recv_match(type="HIL_SENSOR") is not None:
        n += 1
    assert n > 100
    from xquad_hil.record.recording import read_series
    t, _ = read_series(list(tmp_path.glob("*.rrd"))[0], "plots/pos_ned_m")
    assert len(t) > 100


@pytest.mark.parametrize("hostile, counter", [("flood", "surplus_actuators"), ("backwards", "time_backwards")])
def test_hostile_controller_is_counted_and_changes_nothing(logdir, hostile, counter):
    kw = {"controls": (0.62, 0.6, 0.6, 0.61)}
    clean, _ = _tcp(logdir, 1.0, kw, seed=2)
    bad, fc = _tcp(logdir, 1.0, {**kw, "hostile": hostile}, seed=2)
    c = bad.node.c
    answers = len(fc.sensors) - fc.boot_unanswered
    assert getattr(c, counter) >= (9 if hostile == "flood" else 1) * (answers - 2)   # every one counted
    assert c.actuator_msgs == clean.node.c.actuator_msgs
    assert bad.sim.truth == clean.sim.truth                            # the same flight, bit for bit


@pytest.mark.parametrize("args", [
    ["hil", "--profile", "px4-sitl", "--link", "tcpin://127.0.0.1:{port}", "--connect-timeout", "1"],
    ["kk2", "--link", "udpin://127.0.0.1:{port}", "--connect-timeout", "1"]])
def test_connect_timeout_ends_the_wait_with_the_diagnosis_and_exit_3(tmp_path, args):
    port = free_port()
    cmd = [a.format(port=port) for a in args] + (["--log-dir", str(tmp_path)] if args[0] == "hil" else [])
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "xquad_hil", *cmd], capture_output=True, text=True, timeout=30)
    assert p.returncode == 3 and time.monotonic() - t0 < 10 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert f"127.0.0.1:{port}" in lines[0] and "waiting for" in lines[0]     # what it waited for, where
    assert lines[-1].startswith("xquad-hil: error: ") and "Traceback" not in p.stderr
    assert ("no PX4 yet" in lines[-1]) if args[0] == "hil" else ("no bridge" in lines[-1])


def test_kk2_leaves_when_its_bridge_has_gone_silent(tmp_path):
    """`fly` starts its KK-2 with --exit-after-silence: a killed bridge leaves no orphan."""
    port = free_port(socket.SOCK_DGRAM)
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "kk2", "--link", f"udpin://127.0.0.1:{port}",
                          "--exit-after-silence", "0.5", "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        assert p.poll() is None                          # nobody talked yet: it waits
        bridge = Link(open_port(f"udpout://127.0.0.1:{port}"))
        bridge.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        bridge.close()
        assert p.wait(10) == 0 and not p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
