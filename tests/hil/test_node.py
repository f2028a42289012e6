"""The HIL bridge against a PX4-like controller over real TCP, UDP and pty links."""
import math
import os
import socket
import tty

import pytest
from pymavlink import mavutil

from fake_px4 import fly, free_port
from xquad_hil import load_airframe
from xquad_hil.hil.codec import ACCEL, BARO, GYRO, MAG
from xquad_hil.hil.profiles import LayoutMismatch, load_profile, map_outputs


def check_sensor_stream(fc, rate_hz):
    s = fc.sensors
    assert len(s) > 100
    t = [m.time_usec for m in s]
    assert all(b > a for a, b in zip(t, t[1:]))                         # strictly increasing
    assert all(b - a == round(1e6 / rate_hz) for a, b in zip(t, t[1:]))
    for m in s:
        assert m.fields_updated & ACCEL == ACCEL and m.fields_updated & GYRO == GYRO
        assert m.fields_updated & MAG == MAG and m.fields_updated & BARO == BARO
        assert m.id == 0
    rest = s[:10]                                                        # on the ground
    assert all(abs(m.zacc + 9.81) < 0.5 and abs(m.xacc) < 0.5 for m in rest)
    assert all(abs(m.xgyro) < 0.1 for m in rest)
    assert all(900 < m.abs_pressure < 1000 for m in rest)              # hPa at 488 m: ~955
    assert all(0.1 < math.hypot(m.xmag, m.ymag) < 0.4 and 0.2 < m.zmag < 0.6 for m in rest)  # gauss
    assert all(0 < m.temperature < 20 for m in rest)


def test_tcp_px4_sitl_flow(logdir):
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir)
    check_sensor_stream(fc, 250)
    # GPS 10 Hz in sim time, units: degE7, mm, cm/s
    g = fc.gps
    # 3 s of simulated time counted from PX4's first answer (its boot steps come first);
    # first fix at 1 s, released the profile's GPS delay later (10 ms), then 10 Hz
    t_end = (fc.sensors[-1].time_usec - fc.sensors[0].time_usec) * 1e-6
    assert t_end == pytest.approx(3.0 + 12 * 0.004, abs=0.0041)
    first = 1.0 + load_profile("px4-sitl").gps_delay_s
    assert len(g) == int((t_end - first) / 0.1 + 1e-6) + 1
    assert all(abs(m.lat - 473977420) < 100 and abs(m.lon - 85455940) < 100 for m in g[:3])
    assert all(abs(m.alt - 488000) < 2000 and m.fix_type == 3 and m.satellites_visible >= 6 for m in g)
    assert all(m.eph <= 300 and m.epv <= 500 for m in g)
    # ground truth on SITL, at the interval PX4 asked for (5000 us = 200 Hz); ack sent
    assert len(fc.states) == pytest.approx(t_end * 200, abs=3)
    assert fc.acks and fc.acks[0].command == 511 and fc.acks[0].result == 0
    q = fc.states[-1].attitude_quaternion
    assert abs(sum(v * v for v in q) - 1) < 1e-6
    # one heartbeat at start at least (wall clock)
    assert len(fc.heartbeats) >= 1
    # PX4 output 0 (front-right) at 0.6: the airframe's front-right rotor (paper M4) spins
    w = sess.sim.state.rotor_speed_rad_s
    af = load_airframe()
    fr = next(k for k, r in enumerate(af.rotors) if r.position_frd_m[0] > 0 and r.position_frd_m[1] > 0)
    assert af.rotors[fr].index == 4
    assert w[fr] == pytest.approx(0.6 * 760, rel=1e-3)
    assert all(v == 0 for k, v in enumerate(w) if k != fr)
    # the node saw the boot silence then one reply per sensor step
    assert sess.node.c.actuator_msgs == len(fc.sensors) - 12 - (1 if len(fc.sensors) > sess.node.k else 0) \
        or abs(sess.node.c.actuator_msgs - (len(fc.sensors) - 12)) <= 1
    assert sess.node.armed


def test_udp_and_pty_links(logdir):
    port = free_port(socket.SOCK_DGRAM)
    _, fc = fly(f"udpout://127.0.0.1:{port}", f"udpin://127.0.0.1:{port}", logdir, duration=1.5)
    check_sensor_stream(fc, 250)
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    try:
        sess, fc = fly(f"fd://{master}", f"serial://{name}:921600", logdir, profile="px4",
                       duration=1.5, lockstep=True)
    finally:
        os.close(slave)
    check_sensor_stream(fc, 250)
    assert not fc.states                  # sensor-level HITL: never ground truth


def test_realtime_mode_rates(logdir):
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir,
                   profile="px4", duration=2.0, lockstep=False, speed=1.0)
    wall = fc.recv_wall
    rate = (len(wall) - 1) / (wall[-1] - wall[0])
    assert rate == pytest.approx(250, rel=0.05)
    errs = sess.scheduler.timing.period_err_s
    assert len(errs) == sess.node.c.sensor_msgs and len(fc.sensors) >= sess.node.c.sensor_msgs - 2


def _trajectory(logdir, seed):
    port = free_port()
    sess, _ = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir,
                  duration=2.0, seed=seed, fc_kw={"controls": (0.62, 0.6, 0.6, 0.61)})
    return sess.sim.state


def test_lockstep_is_deterministic(logdir):
    a, b, c = _trajectory(logdir, 3), _trajectory(logdir, 3), _trajectory(logdir, 4)
    assert a == b
    assert max(map(abs, a.pos_ned_m)) > 0.1       # it flew (and tumbled: open loop)
    assert a.t_s == c.t_s


def test_tlog_reads_back_with_both_directions(logdir):
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir, duration=1.0)
    mlog = mavutil.mavlink_connection(str(sess.tlog_path))
    types = {}
    while (m := mlog.recv_match()) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types["HIL_SENSOR"] == len(fc.sensors)
    assert types["HIL_ACTUATOR_CONTROLS"] == sess.node.c.actuator_msgs
    assert types["HEARTBEAT"] >= 2 and types["COMMAND_LONG"] == 1


def test_lockstep_timeout_message(logdir):
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir,
                   duration=0.3, fc_kw={"max_sensors": 30})
    assert sess.node.c.lockstep_timeouts >= 1
    msg = [t for _, k, t in sess.node.events if k == "lockstep"][0]
    assert "no HIL_ACTUATOR_CONTROLS" in msg
    assert any(k == "failsafe" for _, k, _ in sess.node.events)


def test_layout_mismatch_refused_with_actionable_message(tmp_path):
    from xquad_hil.config import data_path
    text = data_path("airframes", "paper-x").read_text().replace('spin = "ccw"', 'spin = "tmp"') \
        .replace('spin = "cw"', 'spin = "ccw"').replace('spin = "tmp"', 'spin = "cw"')
    p = tmp_path / "mirrored.toml"
    p.write_text(text)
    af = load_airframe(p)
    with pytest.raises(LayoutMismatch, match=r"rotor 4 \(front-right\) spins clockwise, the px4 "
                       r"profile expects counter-clockwise.*yaw would be inverted"):
        map_outputs(load_profile("px4"), af)
    assert len(map_outputs(load_profile("px4"), af, force=True)) == 4
    pairs = dict(map_outputs(load_profile("px4"), load_airframe()))
    assert pairs == {0: 3, 1: 1, 2: 2, 3: 0}      # PX4 outputs -> paper M4, M2, M3, M1
    assert dict(map_outputs(load_profile("paper"), load_airframe())) == {0: 0, 1: 1, 2: 2, 3: 3}


def test_bad_profile_names_file_and_key(tmp_path):
    from xquad_hil.config import ConfigError, data_path
    text = data_path("firmware_profiles", "px4").read_text()
    for old, new, key in (("sensor_hz = 250", "sensor_hz = -5", "rates.sensor_hz"),
                          ('sticks = "none"', 'sticks = "joy"', "sticks"),
                          ("lockstep = false", "lockstep = 1", "lockstep"),
                          ("lockstep = false\n", "", "lockstep"),
                          ('position = "rear-left"', 'position = "rear-right"', "")):
        p = tmp_path / "p.toml"
        p.write_text(text.replace(old, new, 1))
        if key:
            with pytest.raises(ConfigError, match=rf"p.toml: {key}: "):
                load_profile(p)
        else:
            with pytest.raises(LayoutMismatch):
                map_outputs(load_profile(p), load_airframe())


def test_paper_profile_arms_on_nonzero_controls(logdir):
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir, profile="paper",
                   duration=0.5, lockstep=True, fc_kw={"mode": 1, "controls": (0.0, 0.0, 0.0, 0.5)})
    # paper outputs 0..3 = M1..M4: output 3 is the front-right rotor, slot 3
    assert sess.node.armed and sess.sim.state.rotor_speed_rad_s[3] > 300     # mode 1, yet armed
    assert sess.sim.state.rotor_speed_rad_s[:3] == (0.0, 0.0, 0.0)


def test_spin_margin_is_the_wakeups_99th_percentile_less_the_budget_within_its_bounds():
    from xquad_hil.hil.scheduler import SpinMargin
    m = SpinMargin(20e-6, 200e-6)
    assert m.margin_s == 200e-6                      # conservative until measured
    for k in range(512):                             # 0..204.4 us late: p99 = 505 x 0.4 = 202 us
        m.late(k * 0.4e-6)
    assert abs(m.margin_s - (202e-6 - 50e-6)) < 1e-9     # one step in 100 over the 50 us budget
    for _ in range(512):
        m.late(1e-3)                                 # a VM that wakes 1 ms late: capped
    assert m.margin_s == 200e-6
    for _ in range(512):
        m.late(30e-6)                                # wake-ups within the budget: no spin to speak of
    assert m.margin_s == 20e-6


def test_repeated_outputs_give_the_commands_a_recomputation_would():
    """A controller idle on the ground sends the same outputs every step: the node reuses its
    checked controls, yet arming by heartbeat, failsafe and clamping act as on new ones."""
    from pymavlink.dialects.v20 import common as mavlink

    from xquad_hil.hil.node import HilNode
    from xquad_hil.hil.outputs import rotor_commands
    from xquad_hil.session import output_map
    from xquad_hil.sim.simulator import Simulator
    af, prof = load_airframe(), load_profile("px4-sitl")
    omap = output_map(prof, af)
    node = HilNode(Simulator(af, seed=0), prof, omap)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    hb.pack(mavlink.MAVLink(None, 1, 1))                       # gives it a source: system 1
    node.handle(hb)

    def answer(controls, mode=129):
        m = mavlink.MAVLink_hil_actuator_controls_message(
            node.time_usec, list(controls) + [0.0] * (16 - len(controls)), mode, 0)
        m.pack(mavlink.MAVLink(None, 1, 1))
        node.handle(m)
        node.step()
        return node.sample(0.0, 0, 0.0).rotor_cmd_rad_s

    hover = (0.6, 0.6, 0.6, 1.5)                               # the last one clamped to 1.0
    want = tuple(rotor_commands({0: 0.6, 1: 0.6, 2: 0.6, 3: 1.0}, omap, af.throttle_to_speed))
    assert answer(hover) == answer(hover) == want and node.c.clamped_controls == 2
    node.handle(hb)                                             # a heartbeat without the armed flag
    assert not node.armed
    assert answer(hover, mode=0) == (0.0,) * 4                  # the same outputs, disarmed
    assert answer(hover) == want                                # armed again
    node.enter_failsafe("test")
    assert node.sample(0.0, 0, 0.0).rotor_cmd_rad_s == (0.0,) * 4
    assert answer(hover) == want and not node.failsafe          # the same outputs clear it
    assert node.c.clamped_controls == 5
