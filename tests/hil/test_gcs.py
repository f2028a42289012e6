"""Ground stations and pilots: heartbeats, the GCS face, MANUAL_CONTROL, the joystick mapping.

The end-to-end tests fly over real sockets: a pymavlink ground station of our own
for MANUAL_CONTROL, and MAVSDK (the real ground-station library) in test_mavsdk.py.
"""
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.hil import codec
from xquad_hil.kk2.node import Kk2Node, make_board
from xquad_hil.pilot import JoystickPilot, parse_axes, sticks_from_axes
from xquad_hil.sim.frames import quat_from_euler


# -- heartbeats -------------------------------------------------------------------------
def _sensor(t_us, gz=-9.80665):
    return mavlink.MAVLink_hil_sensor_message(t_us, 0.0, 0.0, gz, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4,
                                              1013.0, 0.0, 0.0, 20.0, codec.SENSOR_FIELDS, 0)


def _heartbeat_times(traffic, wall_s=6.0, dt_s=0.01):
    """Drive a KK-2 node for wall_s of (fake) wall time; traffic(k, now) -> messages for it.
    Returns [(wall time, heartbeat)] of every heartbeat it sent, from handle or timer."""
    node = Kk2Node(make_board())
    out = []
    for k in range(int(wall_s / dt_s)):
        now = k * dt_s
        for m in traffic(k, now):
            out += [(now, r) for r in node.handle(m) if r.get_type() == "HEARTBEAT"]
        out += [(now, r) for r in node.tick(now) if r.get_type() == "HEARTBEAT"]
    return node, out


@pytest.mark.parametrize("case", ["silence", "parameter traffic", "sensors frozen in time",
                                  "sensors at 0.3x", "sensors at 10x"])
def test_kk2_heartbeat_at_least_every_wall_second_whatever_arrives(case):
    traffic = {
        "silence": lambda k, now: [],
        "parameter traffic": lambda k, now: [mavlink.MAVLink_param_request_list_message(1, 1),
                                             mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)],
        "sensors frozen in time": lambda k, now: [_sensor(10_000_000)],
        "sensors at 0.3x": lambda k, now: [_sensor(int(now * 0.3e6))],
        "sensors at 10x": lambda k, now: [_sensor(int(now * 1e7) + i * 2500) for i in range(40)],
    }[case]
    node, hbs = _heartbeat_times(traffic)
    times = [t for t, _ in hbs]
    assert times and times[0] <= 1.0 + 1e-9, times[:3]
    gaps = np.diff([0.0] + times + [6.0 - 0.01])
    assert gaps.max() <= 1.0 + 0.01 + 1e-9, (case, gaps.max())
    hb = hbs[-1][1]
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY


def test_kk2_heartbeat_says_armed_after_the_rudder_gesture():
    node = Kk2Node(make_board())
    states = []
    for k in range(800):                       # 2 s at 400 Hz: rudder right, throttle idle
        t_us = k * 2500
        if k % 8 == 0:
            node.handle(mavlink.MAVLink_hil_rc_inputs_raw_message(t_us, 1500, 1500, 1000, 2000, 0,
                                                                  *[0] * 7, 255))
        states += [(k * 2.5e-3, r) for r in node.handle(_sensor(t_us)) if r.get_type() == "HEARTBEAT"]
    for k in range(800, 1600):                 # then the receiver goes quiet for 2 s
        states += [(k * 2.5e-3, r) for r in node.handle(_sensor(k * 2500)) if r.get_type() == "HEARTBEAT"]
    armed = [(t, bool(h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), h.system_status) for t, h in states]
    assert armed[0] == (0.0, False, mavlink.MAV_STATE_STANDBY)
    assert armed[1] == (1.0, True, mavlink.MAV_STATE_ACTIVE)          # armed at 0.64 s
    assert armed[2:] == [(2.0, True, mavlink.MAV_STATE_ACTIVE), (3.0, True, mavlink.MAV_STATE_CRITICAL)]


# -- wire units and signs of what a ground station sees -----------------------------------
def test_manual_control_round_trip_and_signs():
    m = codec.manual_control(1, roll=0.25, pitch=-0.5, throttle=0.75, yaw=-1.0)
    assert (m.x, m.y, m.z, m.r) == (500, 250, 750, -1000)     # x: stick forward = nose down
    assert codec.sticks_from_manual_control(m) == (0.25, -0.5, 0.75, -1.0)
    fwd = mavlink.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0)
    assert codec.sticks_from_manual_control(fwd)[1] == -1.0   # forward stick: pitch nose down
    wild = mavlink.MAVLink_manual_control_message(1, -2000, 1500, -100, 3000, 0)
    assert codec.sticks_from_manual_control(wild) == (1.0, 1.0, 0.0, 1.0)


class _Truth:
    t_s = 2.0
    pos_ned_m = (3.0, -4.0, -2.5)
    vel_ned_m_s = (1.0, 0.0, -0.5)
    wind_ned_m_s = (0.0, 0.0, 0.0)
    omega_frd_rad_s = (0.1, -0.2, 0.3)
    q_ned_frd = quat_from_euler(math.radians(10), math.radians(-5), math.radians(270))
    lat_deg, lon_deg, alt_m = 47.4, 8.5, 490.0


def test_telemetry_messages_frames_and_units():
    tr = _Truth()
    a = codec.attitude(2000, tr)
    assert (math.degrees(a.roll), math.degrees(a.pitch)) == pytest.approx((10.0, -5.0))
    assert math.degrees(a.yaw) == pytest.approx(-90.0)
    assert (a.rollspeed, a.pitchspeed, a.yawspeed) == pytest.approx((0.1, -0.2, 0.3))
    g = codec.global_position_int(2000, tr)
    assert (g.lat, g.lon, g.alt, g.relative_alt) == (474000000, 85000000, 490000, 2500)   # up +
    assert (g.vx, g.vy, g.vz, g.hdg) == (100, 0, -50, 27000)
    loc = codec.local_position_ned(2000, tr)
    assert (loc.x, loc.y, loc.z, loc.vz) == pytest.approx((3.0, -4.0, -2.5, -0.5))
    h = codec.vfr_hud(tr, 0.42)
    assert (h.groundspeed, h.heading, h.throttle, h.climb) == (pytest.approx(1.0), 270, 42, pytest.approx(0.5))
    assert h.airspeed == pytest.approx(math.sqrt(1.25))
    r = codec.gps_raw_int(2_000_000, tr)
    assert (r.fix_type, r.lat, r.lon, r.alt, r.vel, r.cog) == (3, 474000000, 85000000, 490000, 100, 0)


# -- the joystick, on a stand-in device ----------------------------------------------------
class FakeDevice:
    """What pygame.joystick.Joystick offers that the pilot uses."""

    def __init__(self, values):
        self.values = list(values)
        self.unplugged = False

    def get_name(self):
        return "stand-in"

    def get_numaxes(self):
        return len(self.values)

    def get_axis(self, i):
        if self.unplugged:
            raise RuntimeError("Joystick not initialized")
        return self.values[i]


def test_joystick_axes_map_onto_the_kk2_receiver_channels():
    dev = FakeDevice([0.5, 1.0, -1.0, -0.2, 0.0])       # roll right, stick forward, throttle low, yaw left
    pilot = JoystickPilot(device=dev)
    s = pilot.sticks(0.0, None)
    assert (s.roll, s.pitch, s.throttle, s.yaw) == (0.5, -1.0, 0.0, -0.2)
    assert pilot.pulses(s) == [1750, 1000, 1000, 1400, 0]   # aileron, elevator, throttle, rudder, aux
    dev.values = [0.0, 0.0, 1.0, 1.0, 0.0]              # throttle low... and the arming gesture
    assert pilot.pulses(pilot.sticks(0.0, None)) == [1500, 1500, 2000, 2000, 0]
    axes, rev = parse_axes("3,2r,1,0")
    assert axes == (3, 2, 1, 0) and rev == (False, True, False, False)
    s = JoystickPilot(axes, rev, device=FakeDevice([0.1, 0.6, -0.4, 0.3])).sticks(0.0, None)
    assert (s.roll, s.pitch, s.throttle, s.yaw) == pytest.approx((0.3, -0.4, 0.8, 0.1))
    assert sticks_from_axes([1.7, -3.0, 2.0, 0.0]).pitch == 1.0          # clamped
    dev.unplugged = True
    assert pilot.sticks(0.0, None) is None              # no receiver frames: the KK-2 sees signal loss


def test_joystick_configuration_errors_are_one_line():
    from xquad_hil.config import ConfigError
    for spec, text in (("a,b", "expected axis numbers"), ("0,1,2", "need 4 axis numbers")):
        with pytest.raises(ConfigError, match=text):
            parse_axes(spec)
    with pytest.raises(ConfigError, match=r"has 3 axes \(0..2\); --joystick asked for axis 3"):
        JoystickPilot(device=FakeDevice([0, 0, 0]))


def test_joystick_without_pygame_gives_the_install_command_from_a_checkout(logdir, capsys, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "pygame", None)          # as if pygame were not installed
    from xquad_hil.cli import main
    assert main(["fly", "--joystick", "--log-dir", str(logdir)]) == 2
    err = capsys.readouterr().err
    assert "pip install '.[joystick]'" in err and err.count("\n") == 1
    assert main(["hil", "--profile", "kk2", "--joystick", "--log-dir", str(logdir)]) == 2
    assert "pip install '.[joystick]'" in capsys.readouterr().err
    assert not list(logdir.iterdir())


# -- a flight flown through MANUAL_CONTROL alone ------------------------------------------
class PymavlinkGcs:
    """A minimal ground station on a real UDP socket (udpin): reads everything, sends sticks."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.peer = None
        self.msgs: list = []

    def read(self) -> list:
        new = []
        while True:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except (socket.timeout, BlockingIOError):
                break
            for m in self.mav.parse_buffer(data) or []:
                new.append(m)
        self.msgs += new
        return new

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def close(self):
        self.sock.close()


def test_manual_control_alone_arms_and_flies_a_roll_step_over_the_gcs_link(logdir, tmp_path):
    """The scenario only idles; the arming gesture, an altitude-holding throttle and a
    10 deg roll step all come from this test's MANUAL_CONTROL over the GCS link of a
    `fly` run; then MANUAL_CONTROL stops, and the KK-2 must treat that as receiver loss."""
    from xquad_hil.flightspec import FlightSpec
    from xquad_hil.fly import fly
    from xquad_hil.record.recording import read_series
    from xquad_hil.sim.airframe import load_airframe
    sc = tmp_path / "idle.toml"
    sc.write_text('name = "idle"\nduration_s = 10.0\ncontroller = "kk2"\nself_level = true\n'
                  '[[step]]\nt_s = 0.0\nthrottle = 0.0\n')
    af = load_airframe("paper-x")
    hover = af.speed_to_throttle(af.hover_speed_rad_s())
    gcs = PymavlinkGcs()
    res = {}
    th = threading.Thread(target=lambda: res.update(s=fly(FlightSpec.of(
        sc, link="mem", log_dir=logdir, speed=2.0, gcs=f"udpout://127.0.0.1:{gcs.port}"))))
    t_wall0 = time.monotonic()
    th.start()
    t_sim, alt_m, climb_m_s, integ, asked = 0.0, 0.0, 0.0, 0.0, False
    last_t = 0.0
    try:
        while th.is_alive():
            for m in gcs.read():
                if m.get_type() == "GLOBAL_POSITION_INT":
                    t_sim, alt_m, climb_m_s = m.time_boot_ms * 1e-3, m.relative_alt * 1e-3, -m.vz * 0.01
            if gcs.peer is not None and not asked:
                gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"ROLL_P", -1))
                asked = True
            if t_sim >= 7.0:
                continue                          # hands off the link: receiver loss from here
            if t_sim < 1.0:                       # arm: throttle idle, rudder right
                roll, thr, yaw = 0.0, 0.0, 1.0
            else:                                 # hold 2 m, roll 10 deg from t = 4 s
                err = max(-1.0, min(1.0, 2.0 - alt_m)) - climb_m_s
                integ = max(-2.0, min(2.0, integ + err * (t_sim - last_t)))
                roll, thr, yaw = (0.2222 if t_sim >= 4.0 else 0.0), hover + 0.15 * err + 0.05 * integ, 0.0
            last_t = t_sim
            gcs.send(codec.manual_control(1, roll, 0.0, max(0.0, min(1.0, thr)), yaw))
            time.sleep(0.005)
    finally:
        th.join()
        wall_s = time.monotonic() - t_wall0
        gcs.read()
        gcs.close()
    s = res["s"]
    types = {}
    for m in gcs.msgs:
        types.setdefault(m.get_type(), []).append(m)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in gcs.msgs} == {(1, 1)}   # one vehicle
    assert [m.param_value for m in types["PARAM_VALUE"] if m.param_id == "ROLL_P"] == [50.0]
    assert any(m.text == "armed" for m in types["STATUSTEXT"])
    assert any(h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for h in types["HEARTBEAT"])
    assert wall_s - 1.5 < len(types["HEARTBEAT"]) < wall_s + 1.5          # 1 Hz of wall time
    assert s["gcs"]["manual_control"] > 50, s["gcs"]
    t, att = read_series(s["rrd"], "plots/attitude_deg")
    settled = att[(t >= 5.5) & (t <= 7.0), 0]
    assert np.all(np.abs(settled - 10.0) < 1.0), (settled.min(), settled.max())
    assert np.all(np.abs(att[(t >= 2.0) & (t < 4.0), 0]) < 1.0)
    _, pos = read_series(s["rrd"], "plots/pos_ned_m")
    assert -pos[:, 2].max() < 2.6 and -pos[:, 2].min() > 1.5      # it flew at about 2 m
    assert any("receiver signal lost" in e for e in s["events"])
    tc, cmd = read_series(s["rrd"], "plots/rotor_cmd_rad_s")
    lost = min(float(e.split()[0]) for e in s["events"] if "receiver signal lost" in e)
    assert 7.0 < lost < 9.0 and np.all(cmd[tc > lost + 0.01] == 0)


def test_hil_kk2_profile_takes_a_scenario_and_arms(logdir, tmp_path, capsys):
    import subprocess
    import sys
    from pymavlink import mavutil
    from xquad_hil.cli import main
    sc = tmp_path / "up.toml"
    sc.write_text('name = "up"\nduration_s = 4.0\ncontroller = "kk2"\nself_level = true\n'
                  '[altitude_hold]\nkp_1_s = 1.0\nmax_rate_m_s = 1.0\nkv = 0.15\nki = 0.05\n'
                  '[[step]]\nt_s = 0.0\ngesture = "arm"\n'
                  '[[step]]\nt_s = 1.5\nthrottle = "hold"\ntarget_down_m = -1.0\n')
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    kk = subprocess.Popen([sys.executable, "-m", "xquad_hil", "kk2", "--link", f"udpout://127.0.0.1:{port}"],
                          stdin=subprocess.DEVNULL)
    try:
        rc = main(["hil", "--profile", "kk2", "--link", f"udpin://127.0.0.1:{port}", "--scenario", str(sc),
                   "--speed", "max", "--no-rerun", "--log-dir", str(logdir), "--connect-timeout", "20"])
    finally:
        kk.terminate()
        kk.wait(5)
    assert rc == 0
    mlog = mavutil.mavlink_connection(str(next(logdir.glob("*.tlog"))))
    texts, alt_m = [], []
    while (m := mlog.recv_match()) is not None:
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "HIL_STATE_QUATERNION":
            alt_m.append(m.alt * 1e-3)
    assert "armed" in texts
    assert 0.7 < max(alt_m) - alt_m[0] < 1.3            # took off towards 1 m
    assert len(alt_m) == pytest.approx(4.0 * 50, abs=2)  # stopped at the scenario's end
    capsys.readouterr()
    assert main(["hil", "--profile", "px4", "--scenario", "hover", "--log-dir", str(logdir)]) == 2
    err = capsys.readouterr().err
    assert "px4 profile takes no sticks" in err and err.count("\n") == 1


def test_gcs_face_routes_answers_and_times_out_sticks():
    """The face as a router node, fed by hand: what goes where, and when."""
    from xquad_hil.hil.gcs import MANUAL_CONTROL_TIMEOUT_S, GcsFace, ManualControlPilot

    fc, gcs = object(), object()
    face = GcsFace()
    face.connect(fc, gcs)
    hb = face.tick(0.0)
    assert [(d is gcs, m.get_type()) for d, m in hb] == [(True, "HEARTBEAT")]
    assert hb[0][1].system_status == mavlink.MAV_STATE_BOOT and face.tick(0.99) == []
    assert [m.get_type() for _, m in face.tick(1.0)] == ["HEARTBEAT"]
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def from_gcs(m):
        m.pack(mav)                            # gives it a frame and the ground station's ids
        return face.handle(m, gcs)
    assert from_gcs(mavlink.MAVLink_param_request_list_message(1, 1)) == []     # held: no controller yet
    kk_hb = Kk2Node(make_board()).heartbeat()
    kk_hb.base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    released = face.handle(kk_hb, fc)
    assert len(released) == 1 and released[0][0] is fc and isinstance(released[0][1], bytes)
    assert face.heartbeat().base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert [d for d, _ in from_gcs(mavlink.MAVLink_param_set_message(1, 1, b"ROLL_P", 40.0, 9))] == [fc]
    pv = mavlink.MAVLink_param_value_message(b"ROLL_P", 40.0, 9, 49, 0)
    assert face.handle(pv, fc) == [(gcs, pv)]
    assert face.handle(mavlink.MAVLink_debug_float_array_message(0, b"KK2", 0, [0.0] * 58), fc) == []
    arm = from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                        1, 0, 0, 0, 0, 0, 0))
    assert arm[0].result == mavlink.MAV_RESULT_DENIED and arm[0].target_system == 255
    assert "rudder" in arm[1].text
    ver = from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    assert ver[0].result == mavlink.MAV_RESULT_ACCEPTED and ver[1].get_type() == "AUTOPILOT_VERSION"
    assert from_gcs(mavlink.MAVLink_mission_request_list_message(1, 1))[0].count == 0
    # sticks: the fallback until the first MANUAL_CONTROL, then MANUAL_CONTROL until it goes quiet

    class Fallback:
        def sticks(self, t, truth):
            return "scenario"

        def messages(self, t):
            return []
    pilot = ManualControlPilot(face, Fallback())
    assert pilot.sticks(0.0, None) == "scenario"
    face.tick(2.0)
    from_gcs(codec.manual_control(1, 0.5, 0.0, 0.3, 0.0))
    from_gcs(codec.manual_control(7, 0.0, 0.0, 1.0, 0.0))        # for another vehicle: ignored
    st = pilot.sticks(0.1, None)
    assert (st.roll, st.pitch, st.throttle, st.yaw) == (0.5, 0.0, 0.3, 0.0)
    face.tick(2.0 + MANUAL_CONTROL_TIMEOUT_S)
    assert pilot.sticks(0.2, None) is not None
    face.tick(2.0 + MANUAL_CONTROL_TIMEOUT_S + 0.01)
    assert pilot.sticks(0.3, None) is None                       # receiver silent: signal loss
