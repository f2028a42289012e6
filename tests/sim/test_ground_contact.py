"""Touch-down through the landing gear: what the accelerometer tells an estimator."""
import math

import pytest

from xquad_hil import Simulator, load_airframe
from xquad_hil.sim.environment import G0_M_S2

AF = load_airframe()
W_HOVER = AF.hover_speed_rad_s()


@pytest.mark.parametrize("v_down", [0.3, 0.7, 1.5])
def test_integrated_accelerometer_sees_the_vehicle_stop(v_down):
    """An estimator integrating (specific force + g) must end at rest when the truth does.

    With the old instant stop the accelerometer read 1 g throughout, so the integral
    kept the full touch-down speed: PX4's height estimate sank below the ground.
    """
    sim = Simulator(AF, noise=False)
    sim.reset(pos_ned_m=(0, 0, -0.05), vel_ned_m_s=(0, 0, v_down), rotor_speed_rad_s=[0.97 * W_HOVER] * 4)
    v_est, peak = v_down, 0.0
    for _ in range(500):                          # 2 s
        sim.step(0.004, [0.97 * W_HOVER] * 4)
        q = sim.state.q_ned_frd
        f = sim.imu.accel_frd_m_s2
        # down component of R f (body -> NED), third row of R
        fd = (2 * (q[1] * q[3] - q[0] * q[2]) * f[0] + 2 * (q[2] * q[3] + q[0] * q[1]) * f[1]
              + (1 - 2 * (q[1] ** 2 + q[2] ** 2)) * f[2])
        v_est += (fd + G0_M_S2) * 0.004
        peak = max(peak, abs(fd + G0_M_S2))
    assert sim.state.landed and not sim.state.crashed
    assert sim.state.pos_ned_m[2] == 0.0 and sim.state.vel_ned_m_s == (0.0, 0.0, 0.0)
    # 1 mm/s: the drag sampled at the end of each step (rectangle rule); the old
    # instant stop left the whole v_down (0.3 to 1.5 m/s) here
    assert abs(v_est) < 1e-3
    assert peak < 16 * G0_M_S2                     # inside PX4's accelerometer range, no clipping
    # critically damped: no bounce above the ground
    assert [e.kind for e in sim.events].count("touchdown") == 1


def test_gear_stops_within_a_tenth_of_a_second_and_holds_the_weight():
    sim = Simulator(AF, noise=False)
    sim.reset(pos_ned_m=(0, 0, -0.001), vel_ned_m_s=(0, 0, 0.7))
    t_landed = None
    deepest = 0.0
    for k in range(250):
        sim.step(0.004, [0, 0, 0, 0])
        deepest = max(deepest, sim.state.pos_ned_m[2])
        if sim.state.landed and t_landed is None:
            t_landed = (k + 1) * 0.004
    assert t_landed is not None and t_landed < 0.2
    # peak compression: v0 / (e omega) plus the static deflection g / omega^2, about 1.3 cm
    assert 0.005 < deepest < 0.02
    assert sim.imu.accel_frd_m_s2[2] == pytest.approx(-G0_M_S2)


def test_crash_still_stops_dead():
    sim = Simulator(AF, noise=False)
    sim.reset(pos_ned_m=(0, 0, -0.01), vel_ned_m_s=(0, 0, 5.0))
    sim.step(0.004, [0, 0, 0, 0])
    assert sim.state.crashed and sim.state.landed and math.isclose(sim.state.pos_ned_m[2], 0.0)


@pytest.mark.parametrize("ends", [True, False])
def test_a_crash_ends_the_flight_unless_asked_to_continue(ends):
    """After the crash, full throttle: the wreck stays down, rotors stopped, the accelerometer
    reads 1 g; with crash_ends_flight=False the same commands lift it off again."""
    sim = Simulator(AF, noise=False, crash_ends_flight=ends)
    sim.reset(pos_ned_m=(0, 0, -0.01), vel_ned_m_s=(0, 0, 5.0))
    sim.step(0.004, [0, 0, 0, 0])
    assert sim.state.crashed and [e.kind for e in sim.events] == ["crash"]
    rest = sim.state.pos_ned_m
    for _ in range(250):                                # 1 s of full throttle
        sim.step(0.004, [AF.rotors[0].max_speed_rad_s] * 4)
    if ends:
        assert sim.state.pos_ned_m == rest and sim.state.vel_ned_m_s == (0.0, 0.0, 0.0)
        assert sim.state.rotor_speed_rad_s == (0.0,) * 4 and sim.state.landed and sim.state.crashed
        assert sim.imu.accel_frd_m_s2 == pytest.approx((0.0, 0.0, -G0_M_S2))
        assert [e.kind for e in sim.events] == ["crash"]
    else:
        assert [e.kind for e in sim.events][:2] == ["crash", "liftoff"] and sim.state.pos_ned_m[2] < -1.0
