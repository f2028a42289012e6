"""Flight model against analytic results and an independent integration."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from xquad_hil import Simulator, load_airframe
from xquad_hil.sim.environment import G0_M_S2
from xquad_hil.sim.frames import dcm_frd_to_ned, dcm_ned_to_frd, euler_from_quat, quat_from_euler

AF = load_airframe("paper-x")
W_HOVER = math.sqrt(AF.mass_kg * G0_M_S2 / (4 * AF.rotors[0].k_thrust))


def test_hover_holds_position():
    sim = Simulator(AF, noise=False)
    sim.reset(pos_ned_m=(0, 0, -10), rotor_speed_rad_s=[W_HOVER] * 4)
    assert sim.airframe.hover_speed_rad_s() == pytest.approx(W_HOVER, rel=1e-12)
    for _ in range(2500):
        sim.step(0.004, [W_HOVER] * 4)
    s = sim.state
    assert s.t_s == pytest.approx(10.0)
    assert max(abs(a - b) for a, b in zip(s.pos_ned_m, (0, 0, -10))) < 1e-6
    assert max(map(abs, s.q_ned_frd[1:])) < 1e-9


def test_free_fall_matches_g_t2_over_2():
    sim = Simulator(AF, drag=False, noise=False)
    sim.reset(pos_ned_m=(0, 0, -100))
    for _ in range(1000):
        sim.step(0.004, [0, 0, 0, 0])
    fallen = sim.state.pos_ned_m[2] + 100
    exact = 0.5 * G0_M_S2 * sim.state.t_s ** 2
    assert abs(fallen - exact) / exact < 1e-9
    assert not sim.state.landed


def _momentum_energy(sim):
    s = sim.state
    i = np.array(AF.inertia_kg_m2)
    w = np.array(s.omega_frd_rad_s)
    return np.array(dcm_frd_to_ned(s.q_ned_frd)) @ (i @ w), 0.5 * w @ i @ w


def test_torque_free_tumbling_conserves_momentum_and_energy():
    sim = Simulator(AF, drag=False, ground=False, noise=False)
    sim.reset(pos_ned_m=(0, 0, -1000), omega_frd_rad_s=(0.8, -0.5, 1.2),
              q_ned_frd=quat_from_euler(0.3, -0.2, 1.0))
    l0, e0 = _momentum_energy(sim)
    for _ in range(10000):
        sim.step(0.001, [0, 0, 0, 0])
    l1, e1 = _momentum_energy(sim)
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-9
    assert abs(e1 - e0) / e0 < 1e-9
    # it really tumbled: the body rates changed a lot
    assert np.linalg.norm(np.array(sim.state.omega_frd_rad_s) - (0.8, -0.5, 1.2)) > 0.1


def test_constant_yaw_torque_spins_up_at_tau_over_izz():
    sim = Simulator(AF, drag=False, ground=False, noise=False)
    a, b = 400.0, 420.0          # CW pair (M1, M3) slower, CCW pair (M2, M4) faster
    cmd = [a, b, a, b]
    sim.reset(pos_ned_m=(0, 0, -1000), rotor_speed_rad_s=cmd)
    kd = AF.rotors[0].k_torque
    tau = kd * (-a * a + b * b - a * a + b * b)     # eq (11), sign corrected (docs/model.md)
    for _ in range(1000):
        sim.step(0.004, cmd)
    r = sim.state.omega_frd_rad_s[2]
    assert tau > 0 and r > 0
    assert abs(r - tau / AF.inertia_kg_m2[2][2] * 4.0) / r < 1e-9


def _angular_accel(w):
    sim = Simulator(AF, noise=False)
    return sim.model.deriv([0, 0, -10, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0],
                           sim.model.wrench(w, [0, 0, 0, 0]), 0, 0, 0)[10:13]


def test_moment_signs_follow_paper_equations():
    kt, kd = AF.rotors[0].k_thrust, AF.rotors[0].k_torque
    ly = lx = 0.16
    ixx, iyy, izz = (AF.inertia_kg_m2[k][k] for k in range(3))
    rng = np.random.default_rng(1)
    for _ in range(20):
        w1, w2, w3, w4 = W_HOVER * (1 + 0.1 * rng.standard_normal(4))
        p, q, r = _angular_accel([w1, w2, w3, w4])
        assert p == pytest.approx(kt * ly * (-w1**2 + w2**2 + w3**2 - w4**2) / ixx, rel=1e-12)   # eq 7
        assert q == pytest.approx(kt * lx * (-w1**2 - w2**2 + w3**2 + w4**2) / iyy, rel=1e-12)   # eq 9
        assert r == pytest.approx(kd * (-w1**2 + w2**2 - w3**2 + w4**2) / izz, rel=1e-12)        # eq 11 fixed
    h = W_HOVER
    assert _angular_accel([h, 1.01 * h, 1.01 * h, h])[0] > 0      # 2, 3 stronger: roll right
    assert _angular_accel([h, h, 1.01 * h, 1.01 * h])[1] > 0      # 3, 4 stronger: nose up
    assert _angular_accel([h, 1.01 * h, h, 1.01 * h])[2] > 0      # 2, 4 stronger: nose right


def test_gyroscopic_and_rotor_reaction_torques():
    sim = Simulator(AF, drag=False, noise=False)
    m = sim.model
    x = [0, 0, -10, 0, 0, 0, 1, 0, 0, 0, 0.3, -0.2, 0.0]
    w = [500.0, 300.0, 500.0, 300.0]      # net CW momentum
    d = m.deriv(x, m.wrench(w, [0, 0, 0, 0]), 0, 0, 0)
    jr = AF.rotors[0].inertia_kg_m2
    big_omega = 500 + 500 - 300 - 300
    i = [AF.inertia_kg_m2[k][k] for k in range(3)]
    tx = jr * big_omega * (-x[11]) - x[11] * x[12] * (i[2] - i[1])
    ty = jr * big_omega * x[10] - x[12] * x[10] * (i[0] - i[2])
    assert d[10] == pytest.approx(tx / i[0] + 0.0, rel=1e-12)   # roll: rotors balanced
    assert d[11] == pytest.approx(ty / i[1] + 0.0, rel=1e-12)
    # accelerating a CW rotor yaws the body counter-clockwise (negative)
    d2 = m.deriv([0, 0, -10, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0],
                 m.wrench([0, 0, 0, 0], [1000.0, 0, 0, 0]), 0, 0, 0)
    assert d2[12] == pytest.approx(-jr * 1000.0 / i[2], rel=1e-12)


def _reference_rhs(t, y, u, af, g):
    """Independent numpy implementation, rotor speeds as ODE states."""
    v, q, om, w = y[3:6], y[6:10], y[10:13], y[13:17]
    q = q / np.linalg.norm(q)
    rot = np.array(dcm_frd_to_ned(q))
    inertia = np.array(af.inertia_kg_m2)
    tau_m = np.array([r.time_constant_s for r in af.rotors])
    wd = (u - w) / tau_m
    force_b = np.zeros(3)
    torque = np.zeros(3)
    h = 0.0
    for k, r in enumerate(af.rotors):
        f = np.array([0, 0, -r.k_thrust * w[k] ** 2])
        force_b += f
        torque += np.cross(r.position_frd_m, f)
        torque += np.array([0, 0, -r.spin_dir * (r.k_torque * w[k] ** 2 + r.inertia_kg_m2 * wd[k])])
        h += r.spin_dir * r.inertia_kg_m2 * w[k]
    torque -= np.cross(om, [0, 0, h])
    acc = rot @ force_b / af.mass_kg + [0, 0, g]
    omd = np.linalg.solve(inertia, torque - np.cross(om, inertia @ om))
    qd = 0.5 * np.array([-q[1:] @ om,
                         q[0] * om[0] + q[2] * om[2] - q[3] * om[1],
                         q[0] * om[1] + q[3] * om[0] - q[1] * om[2],
                         q[0] * om[2] + q[1] * om[1] - q[2] * om[0]])
    return np.concatenate([v, acc, qd, omd, wd])


def test_independent_integration_agrees():
    sim = Simulator(AF, drag=False, ground=False, noise=False)
    w0 = [W_HOVER] * 4
    sim.reset(pos_ned_m=(0, 0, -50), rotor_speed_rad_s=w0)
    y = np.array([0, 0, -50, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0] + w0, float)
    rng = np.random.default_rng(42)
    dt, hold = 0.004, 25                    # a new random command every 0.1 s, for 5 s
    for _ in range(50):
        u = W_HOVER * (1 + 0.1 * rng.uniform(-1, 1, 4))
        for _ in range(hold):
            sim.step(dt, list(u))
        y = solve_ivp(_reference_rhs, (0, hold * dt), y, args=(u, AF, G0_M_S2), method="DOP853",
                      rtol=1e-10, atol=1e-12).y[:, -1]
    s = sim.state
    flown = max(np.linalg.norm(y[0:3] - (0, 0, -50)), 1e-3)
    assert np.linalg.norm(np.array(s.pos_ned_m) - y[0:3]) < 1e-6 * flown
    qr = y[6:10] / np.linalg.norm(y[6:10])
    ang = 2 * math.acos(min(1.0, abs(float(np.dot(qr, s.q_ned_frd)))))
    assert ang < 1e-6
    assert np.allclose(s.rotor_speed_rad_s, y[13:17], rtol=1e-8)
    assert max(map(abs, euler_from_quat(s.q_ned_frd))) > 0.01    # it actually moved


def test_euler_dcm_quaternion_round_trips():
    rng = np.random.default_rng(3)
    for _ in range(200):
        e = (rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi))
        q = quat_from_euler(*e)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(euler_from_quat(q), e, atol=1e-9)
        r_paper = np.array(dcm_ned_to_frd(*e))            # corrected eq (1)
        r_q = np.array(dcm_frd_to_ned(q))
        assert np.allclose(r_paper, r_q.T, atol=1e-12)
        assert np.allclose(r_paper @ r_paper.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r_paper) == pytest.approx(1.0, abs=1e-12)
    # nose-up pitch turns the body x axis upward (negative down component)
    assert dcm_frd_to_ned(quat_from_euler(0, 0.3, 0))[2][0] < 0
    # roll right puts the right wing (body +y) down
    assert dcm_frd_to_ned(quat_from_euler(0.3, 0, 0))[2][1] > 0


def test_motor_lag_is_exact():
    sim = Simulator(AF, ground=False, noise=False)
    sim.reset(pos_ned_m=(0, 0, -100))
    tau = AF.rotors[0].time_constant_s
    for k in range(1, 51):
        sim.step(0.004, [600.0] * 4)
        assert sim.state.rotor_speed_rad_s[0] == pytest.approx(600 * (1 - math.exp(-0.004 * k / tau)), rel=1e-12)
    sim.step(0.004, [5000.0, -3.0, float("nan"), 1.0])        # clamped: max, stop, stop, min
    w = sim.state.rotor_speed_rad_s
    assert w[0] < AF.rotors[0].max_speed_rad_s and all(math.isfinite(v) for v in w)


def test_ground_rest_liftoff_landing_crash():
    sim = Simulator(AF)
    for _ in range(15000):                       # 60 s motors off, noise on
        sim.step(0.004, [0, 0, 0, 0])
    assert np.linalg.norm(sim.state.pos_ned_m) < 1e-3 and sim.state.landed
    assert sim.imu.accel_frd_m_s2[2] == pytest.approx(-G0_M_S2, abs=0.3)
    for _ in range(500):                         # just below weight: still resting
        sim.step(0.004, [0.99 * W_HOVER] * 4)
    assert sim.state.pos_ned_m == (0.0, 0.0, 0.0)
    for _ in range(250):
        sim.step(0.004, [1.05 * W_HOVER] * 4)
    assert sim.state.pos_ned_m[2] < -0.1 and not sim.state.landed
    for _ in range(2000):                        # gentle descent then rest
        sim.step(0.004, [0.98 * W_HOVER] * 4)
    assert sim.state.landed and not sim.state.crashed
    assert any(e.kind == "touchdown" for e in sim.events)
    sim.reset(pos_ned_m=(0, 0, -20))
    for _ in range(1000):
        sim.step(0.004, [0, 0, 0, 0])
    assert sim.state.crashed and any(e.kind == "crash" for e in sim.events)


def test_accelerometer_reads_the_integrators_specific_force_with_drag_and_wind():
    """Noise off: accel == R^T (dv/dt - g) with dv/dt from the integrator's own derivative at
    the end of each step (end-of-step rotor speeds and accelerations, the step's wind)."""
    from xquad_hil.sim.dynamics import state_vector
    from xquad_hil.sim.environment import WindConfig
    from xquad_hil.sim.frames import dcm_frd_to_ned
    sim = Simulator(AF, seed=4, drag=True, ground=False, noise=False,
                    wind=WindConfig(mean_ned_m_s=(3.0, -2.0, 0.5), gust_sigma_m_s=1.5))
    sim.reset(pos_ned_m=(0, 0, -30), rotor_speed_rad_s=[W_HOVER] * 4)
    m = sim.model
    rng = np.random.default_rng(8)
    dt, worst, checked = 0.004, 0.0, 0
    for k in range(500):
        w_prev = list(sim.truth.rotor_speed_rad_s)
        cmd = list(W_HOVER * (1 + 0.08 * rng.uniform(-1, 1, 4)))
        tr = sim.step(dt, cmd)
        _, _, (w_end, a_end) = m.rotor_profile(w_prev, m.clamp_command(cmd), dt)
        x = state_vector(tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd, tr.omega_frd_rad_s)
        dv = np.array(m.deriv(x, m.wrench(w_end, a_end), *tr.wind_ned_m_s)[3:6])
        f_ned = dv - np.array([0.0, 0.0, G0_M_S2])
        expect = np.array(dcm_frd_to_ned(tr.q_ned_frd)).T @ f_ned
        worst = max(worst, float(np.abs(np.array(sim.imu.accel_frd_m_s2) - expect).max()))
        checked += 1
    assert checked == 500 and worst < 1e-9
    assert np.linalg.norm(sim.truth.vel_ned_m_s) > 0.5            # the wind and drag did act


def _bits(values) -> list[bytes]:
    """The exact doubles (so -0.0 differs from 0.0, and NaN compares)."""
    import struct
    return [struct.pack("<d", v) for v in values]


def test_the_quads_fast_paths_give_the_general_bits():
    """Four rotors take unrolled paths (the clamp's in-range chain, the RK4's rotor stages):
    they must give what the general loops give, bit for bit, stopped rotors and signed zeros
    included. A fifth command takes the clamp's loop (it is dropped); the stages' end is what
    `rotor_profile` and `wrench` say."""
    from dataclasses import replace
    af0 = replace(AF, rotors=tuple(replace(r, min_speed_rad_s=0.0) for r in AF.rotors))
    rng = np.random.default_rng(5)
    for af in (AF, af0):
        m = Simulator(af).model
        lo, hi = af.rotors[0].min_speed_rad_s, af.rotors[0].max_speed_rad_s
        edge = [0.0, -0.0, float("nan"), 5e-324, lo, hi, hi * 1.5, -3.0, 0.5 * (lo + hi), lo * 0.5]
        for _ in range(200):
            cmd = [float(v) for v in rng.choice(edge, 4)]
            assert _bits(m.clamp_command(cmd)) == _bits(m.clamp_command(cmd + [0.0]))
        x = [0.0, 0.0, -10.0, 0.1, -0.2, 0.3, 0.9, 0.1, -0.2, 0.3, 0.2, -0.1, 0.5]
        stopped = [([0.0] * 4, [0.0] * 4), ([-0.0] * 4, [0.0] * 4), ([0.0, -0.0, 0.0, -0.0], [0.0] * 4)]
        for k in range(200):
            w0 = [float(v) for v in rng.choice([0.0, -0.0, lo, hi, float(rng.uniform(lo, hi))], 4)]
            u = m.clamp_command([float(v) for v in rng.choice([0.0, lo, hi, float(rng.uniform(lo, hi))], 4)])
            if k < len(stopped):
                w0, u = stopped[k]
            _, w_end, wr_end = m.rk4(x, w0, u, 0.004, (0.0, 0.0, 0.0))
            _, _, (w_ref, a_ref) = m.rotor_profile(w0, u, 0.004)
            assert _bits(w_end) == _bits(w_ref) and _bits(wr_end) == _bits(m.wrench(w_ref, a_ref))
