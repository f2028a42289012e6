"""ArduPilot's JSON wire: the codec's bytes, and the face in lockstep over a real UDP socket
against a stand-in that sends servo packets as ArduCopter SITL does (issue 23)."""
import struct

import pytest

from fake_ardupilot import HOVER_PWM, FakeArduPilot, ardupilot_parse, fly, pwm16, session
from xquad_hil.cli import main
from xquad_hil.config import data_path
from xquad_hil.hil import json_codec as jc
from xquad_hil.hil.profiles import LayoutMismatch, load_profile, map_outputs
from xquad_hil.sim.airframe import load_airframe


# -- the codec ------------------------------------------------------------------------------
def test_servo_packet_16_golden_bytes():
    raw = bytes.fromhex("1a48" "b004" "07000000" "4c04" "b004" "1405" "7805") + bytes.fromhex("e803") * 12
    assert len(raw) == 40
    pkt = jc.parse_servo(raw)
    assert pkt == jc.ServoPacket(1200, 7, (1100, 1200, 1300, 1400) + (1000,) * 12)
    assert jc.servo_packet(1200, 7, pkt.pwm_us) == raw


def test_servo_packet_32_golden_bytes():
    raw = bytes.fromhex("8173" "9001" "ffffffff") + bytes.fromhex("dc05") * 4 + bytes.fromhex("0000") * 28
    assert len(raw) == 72
    pkt = jc.parse_servo(raw)
    assert pkt.frame_rate_hz == 400 and pkt.frame_count == 2 ** 32 - 1
    assert pkt.pwm_us == (1500,) * 4 + (0,) * 28
    assert jc.servo_packet(400, 2 ** 32 - 1, pkt.pwm_us) == raw


@pytest.mark.parametrize("raw, why", [
    (b"\x1a", "1 bytes, shorter than a servo packet header"),
    (struct.pack("<HHI16H", 1234, 1200, 1, *[1000] * 16), "magic 1234, expected 18458 (16 channels) or 29569 (32)"),
    (jc.servo_packet(1200, 1, [1000] * 16)[:30], "30 bytes with magic 18458, expected 40"),
    (jc.servo_packet(1200, 1, [1000] * 16) + b"\0\0", "42 bytes with magic 18458, expected 40"),
    (jc.servo_packet(1200, 1, [1000] * 32)[:40], "40 bytes with magic 29569, expected 72"),
])
def test_bad_servo_packets_say_why(raw, why):
    with pytest.raises(jc.BadPacket) as e:
        jc.parse_servo(raw)
    assert str(e.value) == why


def test_state_line_golden_and_read_as_ardupilot_reads_it():
    line = jc.state_line(1.25, (0.01, -0.02, 0.03), (0.1, -0.2, -9.80665), (1.5, -2.25, -3.0),
                         (0.5, 0.0, -0.25), (0.9, 0.1, -0.2, 0.3), 3.0)
    assert line == (b'\n{"timestamp":1.250000,"imu":{"gyro":[0.01,-0.02,0.03],"accel_body":[0.1,-0.2,-9.80665]},'
                    b'"position":[1.5,-2.25,-3],"velocity":[0.5,0,-0.25],"quaternion":[0.9,0.1,-0.2,0.3],'
                    b'"rng_1":3.0000}\n')
    got = ardupilot_parse(line)
    assert got == {"timestamp": 1.25, "gyro": (0.01, -0.02, 0.03), "accel_body": (0.1, -0.2, -9.80665),
                   "position": (1.5, -2.25, -3.0), "velocity": (0.5, 0.0, -0.25),
                   "quaternion": (0.9, 0.1, -0.2, 0.3), "rng_1": 3.0}
    with pytest.raises(AssertionError, match="position"):     # the quirk the line avoids
        ardupilot_parse(line.replace(b'"position":[', b'"position": ['))


def test_rangefinder_reads_along_the_body_axis():
    assert jc.rangefinder_m((0, 0, -2.0), (1, 0, 0, 0)) == pytest.approx(2.0)
    c, s = 0.9659258, 0.2588190                     # 30 deg roll: the beam is 2 / cos 30 long
    assert jc.rangefinder_m((0, 0, -2.0), (c, s, 0, 0)) == pytest.approx(2.0 / 0.8660254, rel=1e-6)
    assert jc.rangefinder_m((0, 0, -2.0), (0.7071068, 0.7071068, 0, 0)) == float("inf")   # 90 deg
    assert jc.rangefinder_m((0, 0, -50.0), (1, 0, 0, 0)) == float("inf")


# -- the motor order ----------------------------------------------------------------------------
def test_ardupilot_quad_x_on_the_papers_numbering():
    af = load_airframe("paper-x")
    pairs = map_outputs(load_profile("ardupilot-sitl"), af)
    # output 0 front-right -> M4, 1 rear-left -> M2, 2 front-left -> M3, 3 rear-right -> M1
    assert [(o, af.rotors[slot].index) for o, slot in pairs] == [(0, 4), (1, 2), (2, 3), (3, 1)]


def test_reversed_spins_are_refused(tmp_path):
    text = data_path("airframes", "paper-x").read_text().replace('spin = "cw"', 'spin = "X"') \
        .replace('spin = "ccw"', 'spin = "cw"').replace('spin = "X"', 'spin = "ccw"')
    p = tmp_path / "rev.toml"
    p.write_text(text)
    with pytest.raises(LayoutMismatch, match="propellers reversed"):
        map_outputs(load_profile("ardupilot-sitl"), load_airframe(p))


# -- the face, in lockstep over UDP ------------------------------------------------------------
def frames(start, n, rate=1200, pwm=None):
    return [("frame", k, rate, pwm or pwm16()) for k in range(start, start + n)]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One flight: ground, one motor alone, hover, a repeated frame, bad datagrams, a second
    sender, a new frame rate, and a restart of the frame count."""
    sess = session(tmp_path_factory.mktemp("logs"))
    port = sess.link.port.local_port
    script = (frames(0, 50) + frames(50, 30, pwm=pwm16(1500))              # output 0 alone
              + frames(80, 600, pwm=pwm16(*[HOVER_PWM + 200] * 4))          # climb
              + [("frame", 679, 1200, pwm16(*[HOVER_PWM + 200] * 4))]       # 679 sent again
              + [("raw", b"junk"), ("raw", struct.pack("<HHI16H", 7, 1200, 680, *[1000] * 16)),
                 ("raw", jc.servo_packet(1200, 680, pwm16())[:20])]
              + frames(680, 300, rate=400, pwm=pwm16(*[HOVER_PWM] * 4))
              + frames(0, 20, pwm=pwm16(*[HOVER_PWM] * 4)))                 # frame count restarts
    ap = FakeArduPilot(port, script)
    other = FakeArduPilot(port, [("when", lambda: len(ap.answers) > 100, 0.0)]
                          + [("raw", jc.servo_packet(1200, 5, pwm16(2000, 2000, 2000, 2000)))] * 3)
    spin = {}

    class Watch:                                     # which rotors spin while output 0 alone is up
        def step(self, s):
            if 60 <= sess.node.frame < 80:
                spin["rotors"] = s.truth.rotor_speed_rad_s
    sess.scheduler.observers.append(Watch())
    fly(sess, ap, other)
    return sess, ap, other, script, spin


def test_every_frame_is_answered_in_lockstep(flight):
    sess, ap, _, script, _ = flight
    for item, ans in zip(script, ap.answers):
        assert (ans is None) == (item[0] == "raw"), item
    c = sess.node.c
    new_frames = sum(1 for i in script if i[0] == "frame") - 1          # one was a resend
    assert c.actuator_msgs == new_frames and c.sensor_msgs == new_frames
    assert sess.node.frame == 19 and sess.node.peer == ap.addr


def test_a_repeated_frame_gets_the_same_answer_without_a_step(flight):
    _, ap, _, script, _ = flight
    i = next(k for k, it in enumerate(script) if it[0] == "frame" and it[1] == 679)
    assert ap.answers[i + 1] == ap.answers[i]          # byte for byte: the step was not taken again
    t = [ardupilot_parse(a)["timestamp"] for a in ap.answers[i:i + 2] + [ap.answers[i + 5]]]
    assert t[0] == t[1] and t[2] - t[1] == pytest.approx(0.0025, abs=1.5e-6)
    assert flight[0].node.c.repeated_frames == 1


def test_the_step_follows_the_frame_rate_and_time_keeps_going(flight):
    _, ap, _, script, _ = flight
    stamps = [(it[1], it[2], ardupilot_parse(a)["timestamp"]) for it, a in zip(script, ap.answers) if a]
    steps = [(r, t1 - t0) for (f0, _, t0), (f1, r, t1) in zip(stamps, stamps[1:]) if f1 > f0]
    assert all(0 < dt < jc.MAX_STEP_S for _, dt in steps)             # ArduPilot's clock accepts each
    assert {round(dt * 1e6) for r, dt in steps if r == 1200} == {833}
    assert {round(dt * 1e6) for r, dt in steps if r == 400} == {2500}


def test_bad_datagrams_and_a_second_sender_are_counted_and_dropped(flight):
    sess, _, other, _, _ = flight
    c, ev = sess.node.c, sess.node.events
    assert c.bad_packets == 3 and c.foreign_msgs == 3
    assert other.answers == [None] * 3
    bad = [t for _, k, t in ev if k == "json" and "no servo packet" in t]
    assert len(bad) == 3 and all("\n" not in t for t in bad)
    assert any("magic 7, expected 18458" in t for t in bad)
    assert sum("second sender" in t for _, _, t in ev) == 1              # one line, not one a packet


def test_a_restart_is_reported_and_the_simulation_goes_on(flight):
    sess, ap, _, script, _ = flight
    assert sess.node.c.restarts == 1
    assert [t for _, k, t in sess.node.events if k == "restart"] == [
        next(t for _, k, t in sess.node.events if k == "restart")]
    assert "frame count went back from 979 to 0" in next(t for _, k, t in sess.node.events if k == "restart")
    # the restarted ArduPilot's clock starts from one step, as the first one's did; ours goes on
    stamps = [ardupilot_parse(a)["timestamp"] for a in ap.answers[-20:]]
    assert stamps == pytest.approx([0.000833 * k for k in range(1, 21)], abs=1.5e-6)
    assert sess.node.t_s > 700 * 0.000833 + 300 * 0.0025


def test_the_first_answer_is_one_step_whatever_the_wait_before(flight):
    # ArduPilot takes 1 / (first timestamp) as its frame rate when it is below 0.1 s: our boot
    # steps before its first packet must not show in it
    sess, ap, *_ = flight
    assert ardupilot_parse(ap.answers[0])["timestamp"] == pytest.approx(0.000833, abs=1e-7)
    assert sess.node.c.exchanges > sess.node.c.actuator_msgs        # there were boot steps


def test_the_imu_is_the_truth_for_ardupilots_own_sensor_model(flight):
    # at rest on the ground, motors off: exactly -g, no rate (ArduPilot adds its SIM_* noise)
    got = ardupilot_parse(flight[1].answers[0])
    assert got["accel_body"] == pytest.approx((0.0, 0.0, -9.80665), abs=1e-9)
    assert got["gyro"] == (0.0, 0.0, 0.0) and got["rng_1"] == 0.0


def test_output_0_alone_spins_the_papers_m4(flight):
    rotors = flight[4]["rotors"]                   # airframe order M1..M4
    assert rotors[3] > 100 and rotors[0] == rotors[1] == rotors[2] == 0.0


def test_the_vehicle_climbs_on_ardupilots_outputs(flight):
    sess = flight[0]
    assert sess.node.armed and any(k == "liftoff" for _, k, _ in sess.node.events)
    assert -sess.sim.truth.pos_ned_m[2] > 0.5


def test_a_new_sender_after_silence_takes_over(tmp_path, logdir):
    text = data_path("firmware_profiles", "ardupilot-sitl").read_text()
    prof = tmp_path / "fast-timeout.toml"
    prof.write_text(text.replace("lockstep_timeout_s = 1.5", "lockstep_timeout_s = 0.2"))
    sess = session(logdir, profile=str(prof))
    port = sess.link.port.local_port
    first = FakeArduPilot(port, frames(0, 100))
    second = FakeArduPilot(port, [("when", lambda: not first.is_alive(), 0.5)]    # silent 0.5 s > 0.2 s
                           + frames(0, 50))
    fly(sess, first, second)
    c = sess.node.c
    assert c.restarts == 1 and c.foreign_msgs == 0
    kinds = [k for _, k, _ in sess.node.events if k in ("lockstep", "restart")]
    assert kinds[:2] == ["lockstep", "restart"]        # (a last timeout may follow the stop)
    assert sum(a is not None for a in second.answers) == 50
    assert ardupilot_parse(second.answers[0])["timestamp"] == pytest.approx(0.000833, abs=1e-7)
    assert any("after 127.0.0.1" in t and "went silent" in t for _, _, t in sess.node.events)


@pytest.mark.parametrize("args, why", [
    (["--link", "tcpin://127.0.0.1:9002"], "needs a udpin:// link"),
    (["--no-lockstep"], "lockstep only"),
    (["--gcs", "udpout://127.0.0.1:14550"], "connects to ArduPilot itself"),
])
def test_bad_options_are_one_line(capsys, logdir, args, why):
    rc = main(["hil", "--profile", "ardupilot-sitl", "--no-rerun", "--quiet", "--log-dir", str(logdir), *args])
    err = capsys.readouterr().err
    assert rc == 2 and why in err and err.count("\n") == 1


# -- handshake diagnosis ------------------------------------------------------------------------
def test_no_servo_packets_is_one_line_naming_what_to_start(capsys, logdir):
    rc = main(["hil", "--profile", "ardupilot-sitl", "--link", "udpin://127.0.0.1:0", "--connect-timeout",
               "0.3", "--no-rerun", "--quiet", "--log-dir", str(logdir),
               "--ardupilot-mavlink", "tcpout://127.0.0.1:9"])       # port 0 names no instance
    err = capsys.readouterr().err
    assert rc == 3 and err.count("\n") == 1
    assert "waiting for servo packets -- no servo packets: start arducopter --model JSON:127.0.0.1" in err
    assert "tcp 5760 + 10 N" in err


def _from_ardupilot(msg):
    from pymavlink.dialects.v20 import common as mavlink
    buf = msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    return mavlink.MAVLink(None).decode(bytearray(buf))


def test_disarmed_stage_says_what_ardupilot_waits_for(logdir):
    from pymavlink.dialects.v20 import common as mavlink
    from xquad_hil.hil.ardupilot_link import ArduPilotWatch, mavlink_url
    sess = session(logdir)
    fly(sess, FakeArduPilot(sess.link.port.local_port, frames(0, 20)))
    face = sess.node
    assert face.stage == "actuators, disarmed" and "arm from the ground station" in face.diagnosis()
    watch = ArduPilotWatch(face)
    asks = watch.handle(_from_ardupilot(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)))
    assert [(a.command, a.param1) for a in asks] == [(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, m) for m in
                                                      (30.0, 33.0, 1.0)]
    watch.handle(_from_ardupilot(mavlink.MAVLink_statustext_message(4, b"PreArm: EKF attitude is bad")))
    assert face.diagnosis() == "ArduPilot is not ready to arm: PreArm: EKF attitude is bad"
    watch.handle(_from_ardupilot(mavlink.MAVLink_sys_status_message(0, 0, mavlink.MAV_SYS_STATUS_PREARM_CHECK,
                                                                    0, 0, 0, 0, 0, 0, 0, 0, 0, 0)))
    assert "arm from the ground station" in face.diagnosis()
    assert ("controller", "ArduPilot: ready to arm") in [(k, t) for _, k, t in face.events]
    assert mavlink_url("udpin://127.0.0.1:9032") == "tcpout://127.0.0.1:5792"      # -I 3: SERIAL1
