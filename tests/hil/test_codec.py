"""Golden bytes: the codec's messages against frames built by hand with pymavlink."""
import math

from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.hil import codec
from xquad_hil.sim.sensors import GpsSample, ImuSample
from xquad_hil.sim.simulator import Truth

G = 9.80665


def frame(msg) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=51)))


def test_hil_sensor_bytes():
    imu = ImuSample(1.0, (0.1, -0.2, -9.8), (0.01, 0.02, -0.03), (0.21, 0.02, 0.43), 955.25, 12.5, 488.1)
    got = frame(codec.hil_sensor(1_700_000_000_123_456, imu))
    want = frame(mavlink.MAVLink_hil_sensor_message(1_700_000_000_123_456, 0.1, -0.2, -9.8, 0.01, 0.02, -0.03,
                                                    0.21, 0.02, 0.43, 955.25, 0.0, 488.1, 12.5, 0x1BFF, 0))
    assert got == want


def _gps(vn, ve):
    return GpsSample(1.0, 47.3977420, 8.5455940, 488.25, (vn, ve, -0.5), 0.3, 0.5, 3, 10)


def test_hil_gps_bytes_units_and_course():
    got = frame(codec.hil_gps(5_000_000, _gps(3.0, 4.0)))
    cog = int(round(math.degrees(math.atan2(4.0, 3.0)) * 100))
    want = frame(mavlink.MAVLink_hil_gps_message(5_000_000, 3, 473977420, 85455940, 488250, 30, 50, 500,
                                                 300, 400, -50, cog, 10, 0, 0))
    assert got == want


def test_hil_gps_course_wraps_at_360_and_is_unknown_when_still():
    just_west_of_north = codec.hil_gps(1, _gps(5.0, -1e-7))          # -1e-6 deg: rounds to 36000
    assert just_west_of_north.cog == 0
    assert codec.hil_gps(1, _gps(0.0, -5.0)).cog == 27000
    assert codec.hil_gps(1, _gps(0.05, 0.05)).cog == 65535            # < 0.1 m/s: unknown


def _truth(vel, f):
    return Truth(2.0, (1.0, 2.0, -3.0), vel, (0.5, 0.5, -0.5, 0.5), (0.1, -0.2, 0.3), f,
                 47.3977420, 8.5455940, 491.0, (400.0,) * 4, (0.0, 0.0, 0.0), False, False)


def test_hil_state_quaternion_bytes():
    got = frame(codec.hil_state_quaternion(7, _truth((1.0, -2.0, 0.5), (0.0, 0.0, -G))))
    speed = int(math.sqrt(1 + 4 + 0.25) * 100)
    want = frame(mavlink.MAVLink_hil_state_quaternion_message(
        7, [0.5, 0.5, -0.5, 0.5], 0.1, -0.2, 0.3, 473977420, 85455940, 491000, 100, -200, 50,
        speed, speed, 0, 0, -1000))
    assert got == want


def test_hil_state_quaternion_saturates_int16():
    m = codec.hil_state_quaternion(7, _truth((400.0, -400.0, 0.0), (40 * G, -40 * G, 0.0)))
    assert (m.vx, m.vy) == (32767, -32768) and (m.xacc, m.yacc) == (32767, -32768)
    assert m.true_airspeed == int(400 * math.sqrt(2) * 100)


def test_manual_control_axis_order():
    # MAVLink: x = pitch stick (forward = nose down), y = roll (right), z = throttle, r = yaw
    got = frame(codec.manual_control(1, roll=0.25, pitch=-0.5, throttle=0.75, yaw=1.0))
    assert got == frame(mavlink.MAVLink_manual_control_message(1, 500, 250, 750, 1000, 0))
    m = mavlink.MAVLink(None).decode(bytearray(got))
    assert codec.sticks_from_manual_control(m) == (0.25, -0.5, 0.75, 1.0)


def test_decode_helpers_are_the_inverse_of_the_wire_units():
    m = codec.hil_state_quaternion(7, _truth((1.0, -2.0, 0.5), (0.0, 0.0, -G)))
    lat, lon, alt = codec.geodetic(m)
    assert (round(lat, 7), round(lon, 7), alt) == (47.397742, 8.545594, 491.0)
    assert codec.velocity_ned_m_s(m) == (1.0, -2.0, 0.5)
    assert abs(codec.specific_force_frd_m_s2(m)[2] + G) < 1e-12
