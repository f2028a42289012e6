"""Rerun recordings read back; replay of a tlog; durability on SIGTERM."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rerun.chunk import RrdReader

from fake_px4 import wait_for_flight
from xquad_hil import Simulator, load_airframe
from xquad_hil.hil.node import StepSample
from xquad_hil.hil.health import Counters
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.sim.frames import euler_from_quat
from xquad_hil.record.recording import QUANTUM, Recorder, read_events, read_series
from xquad_hil.record.schema import SCHEMA, schema_row, schema_slices
from xquad_hil.record.replay import replay


def _sample(sim, cmd, events, wall_s=0.0):
    return StepSample(sim.truth, sim.imu, tuple(cmd), None, None, Counters(), 0.0, 0, wall_s, events)


@pytest.mark.parametrize("quantize", [False, True])
def test_recording_matches_simulated_states(tmp_path, quantize):
    af = load_airframe()
    sim = Simulator(af, seed=1)
    rec = Recorder(tmp_path / "r.rrd", af, meta={"test": 1}, quantize=quantize)
    events = []
    truth = []
    for k in range(1001):                      # 4 s, not a multiple of the block
        u = 0.62 + 0.02 * np.sin(k / 50)
        cmd = [af.throttle_to_speed(v) for v in (u, u + 0.01, u, u - 0.01)]
        sim.step(0.004, cmd)
        if k == 1000:
            events.append((sim.t, "arm", "test event"))
        rec.step(_sample(sim, cmd, events))
        truth.append(sim.truth)
    rec.close()
    t, pos = read_series(tmp_path / "r.rrd", "plots/pos_ned_m")
    _, att = read_series(tmp_path / "r.rrd", "plots/attitude_deg")
    _, w = read_series(tmp_path / "r.rrd", "plots/rotor_speed_rad_s")
    assert len(t) == len(truth) == 1001
    assert np.allclose(t, [tr.t_s for tr in truth], atol=1e-9)        # ns timeline resolution
    # stored exactly, or rounded to the documented plot resolution (half a quantum at most)
    qp, qa, qw = (QUANTUM[k] / 2 if quantize else 0.0 for k in
                  ("plots/pos_ned_m", "plots/attitude_deg", "plots/rotor_speed_rad_s"))
    assert np.abs(pos - [tr.pos_ned_m for tr in truth]).max() <= qp
    att_true = np.degrees([euler_from_quat(tr.q_ned_frd) for tr in truth])
    assert np.abs(att - att_true).max() <= qa + 1e-12
    assert np.abs(w - [tr.rotor_speed_rad_s for tr in truth][::4]).max() <= qw      # every 4th step
    assert len(w) == 251
    assert any("test event" in e for e in read_events(tmp_path / "r.rrd"))
    reader = RrdReader(str(tmp_path / "r.rrd"))
    assert reader.blueprints()                                       # the layout is in the file


def test_schema_offsets_are_derived():
    sl = schema_slices(4)
    widths = {c.name: (4 if c.width < 0 else c.width) for c in SCHEMA}
    assert [sl[c.name].stop - sl[c.name].start for c in SCHEMA] == [widths[c.name] for c in SCHEMA]
    assert all(a.stop == b.start for a, b in zip(list(sl.values()), list(sl.values())[1:]))
    af = load_airframe()
    sim = Simulator(af)
    row = schema_row(_sample(sim, [0.0] * 4, []))
    assert len(row) == list(sl.values())[-1].stop
    assert row[sl["pos_ned_m"]] == sim.truth.pos_ned_m and row[sl["q_ned_frd"]] == sim.truth.q_ned_frd


def test_replay_of_fly_tlog_gives_same_attitude(logdir, capsys):
    s = fly(FlightSpec.of("roll-step", log_dir=logdir, link="mem"))
    out = replay(s["tlog"], logdir / "replay.rrd")
    t0, a0 = read_series(s["rrd"], "plots/attitude_deg")
    t1, a1 = read_series(out, "plots/attitude_deg")
    assert len(t1) == pytest.approx(9.0 * 50, abs=2)       # HIL_STATE_QUATERNION at 50 Hz
    idx = np.searchsorted(t0, t1 - 1e-7)
    ok = (idx < len(t0)) & (t1 >= t0[0] - 1e-9)      # the live recording starts after step 1
    assert np.all(np.abs(t0[idx[ok]] - t1[ok]) < 1e-6)
    # float32 quaternion on the wire: a few 1e-5 deg
    assert np.abs(a0[idx[ok]] - a1[ok]).max() < 1e-3
    assert np.abs(a1[:, 0]).max() > 9                    # the roll step is there
    assert RrdReader(str(out)).blueprints()
    _, acc = read_series(out, "plots/accel_frd_m_s2")
    assert len(acc) == 3600


def test_sigterm_leaves_logs_readable(tmp_path):
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--realtime", "--log-dir", str(tmp_path)],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    wait_for_flight(tmp_path, min_bytes=100_000)     # about 2.5 s in the tlog, however loaded the machine
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 143, err                  # SIGTERM: 128 + 15, after closing the logs
    rrd = list(tmp_path.glob("*.rrd"))
    tlog = list(tmp_path.glob("*.tlog"))
    assert len(rrd) == 1 and len(tlog) == 1
    t, _ = read_series(rrd[0], "plots/pos_ned_m")
    assert t[-1] > 1.0                                  # several seconds were flown and kept
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(tlog[0]))
    n = 0
    while m.recv_match(type="HIL_SENSOR") is not None:
        n += 1
    assert n >= len(t)
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_flightgear_native_fdm_packets_decode(logdir):
    import math
    import socket as so
    from pymavlink.fgFDM import fgFDM
    rx = so.socket(so.AF_INET, so.SOCK_DGRAM)
    rx.setsockopt(so.SOL_SOCKET, so.SO_RCVBUF, 1 << 21)     # the flight runs ~15x real time
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.0)
    port = rx.getsockname()[1]
    s = fly(FlightSpec.of("hover", log_dir=logdir, recorder=False, flightgear=f"udpout://127.0.0.1:{port}", duration_s=6.0, link="mem"))
    pkts = []
    while True:
        try:
            pkts.append(rx.recv(4096))
        except BlockingIOError:
            break
    rx.close()
    assert len(pkts) == pytest.approx(6.0 * 60, abs=2)
    f = fgFDM()
    f.parse(pkts[-1])
    assert f.get("version") == 24
    assert math.degrees(f.get("latitude")) == pytest.approx(47.397742, abs=1e-4)
    assert math.degrees(f.get("longitude")) == pytest.approx(8.545594, abs=1e-4)
    alt = f.get("altitude", units="meters")
    assert alt == pytest.approx(488.0 + s["max_altitude_m"], abs=0.3)    # hovering at ~2 m at 6 s


def test_view_web_serves_on_localhost(logdir):
    import socket as so
    import urllib.request
    s = fly(FlightSpec.of("hover", log_dir=logdir, duration_s=1.0, link="mem"))
    probe = so.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "view", "--web", "--port", str(port), s["rrd"]],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert f"http://127.0.0.1:{port}" in p.stdout.readline()
        code = None
        for _ in range(100):
            try:
                code = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1).status
                break
            except OSError:
                time.sleep(0.1)
        assert code == 200
    finally:
        p.terminate()
        p.wait(10)


def test_spawn_without_display_records_to_file(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    af = load_airframe()
    sim = Simulator(af)
    rec = Recorder(tmp_path / "s.rrd", af, meta={}, spawn=True)
    for _ in range(300):
        sim.step(0.004, [0.0] * 4)
        rec.step(_sample(sim, [0.0] * 4, []))
    rec.close()
    assert "no display for the Rerun viewer" in capsys.readouterr().err
    t, _ = read_series(tmp_path / "s.rrd", "plots/pos_ned_m")
    assert len(t) == 300
