"""Rotor aerodynamics ([aero]): each term against its analytic value, its sign, its frame, and
RotorPy's own compute_body_wrench where RotorPy is installed."""
import math
from dataclasses import replace

import numpy as np
import pytest

from xquad_hil.config import ConfigError
from xquad_hil.sim.airframe import Aero, load_airframe
from xquad_hil.sim.dynamics import GROUND_EFFECT_MAX_E, RigidBodyModel, ground_effect_factor, state_vector
from xquad_hil.sim.environment import G0_M_S2
from xquad_hil.sim.frames import dcm_frd_to_ned, quat_from_euler
from xquad_hil.sim.simulator import Simulator

AF = load_airframe("paper-x")
W = AF.hover_speed_rad_s()
KD, KZ, KF, KH, CD = 2.0e-4, 3.0e-4, 2.0e-5, 3.0e-3, (0.005, 0.007, 0.011)


def aero_af(**kw) -> "Airframe":  # noqa: F821
    return replace(AF, aero=Aero(**kw))


def air_wrench(af, pos_d=-100.0, vel=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0),
               w=(W,) * 4, wind=(0.0, 0.0, 0.0), ground=True):
    """The aerodynamic part of the force (N, FRD body) and moment (N m, FRD) from the model's
    derivative with the airframe's [aero] less without it, at the same state: m R^T dv and
    I d(omega) (the rest of each derivative is the same)."""
    out = []
    for a in (af, replace(af, aero=None)):
        m = RigidBodyModel(a, G0_M_S2, drag=True, ground=ground)
        x = state_vector((0.0, 0.0, pos_d), vel, q, omega)
        out.append(np.array(m.deriv(x, m.wrench(list(w), [0.0] * 4), *wind)))
    dv, dw = (out[0] - out[1])[3:6], (out[0] - out[1])[10:13]
    return np.concatenate([np.array(dcm_frd_to_ned(q)).T @ dv * af.mass_kg, np.array(af.inertia_kg_m2) @ dw])


def test_h_force_in_forward_flight_is_minus_kd_w_v_per_rotor():
    f = air_wrench(aero_af(h_force_inplane_n_s2_rad_m=KD), vel=(5.0, 0.0, 0.0))
    assert f[0] == pytest.approx(-4 * KD * W * 5.0, rel=1e-12)
    assert np.allclose(f[1:], 0.0, atol=1e-12)       # symmetric X: no moment, no other force


def test_h_force_axial_balances_a_steady_descent():
    """Rotors below hover speed, k_z only: the vehicle sinks at the speed where thrust plus the
    rotors' axial drag 4 k_z w v carries the weight (no body drag)."""
    w, kz = 0.97 * W, 3.0e-3
    af = aero_af(h_force_axial_n_s2_rad_m=kz)
    v_exact = (AF.mass_kg * G0_M_S2 - 4 * AF.rotors[0].k_thrust * w * w) / (4 * kz * w)
    sim = Simulator(af, drag=False, ground=False, noise=False)
    sim.reset(pos_ned_m=(0.0, 0.0, -100.0), rotor_speed_rad_s=[w] * 4)
    for _ in range(1500):                             # 6 s: 27 time constants m / (4 k_z w)
        sim.step(0.004, [w] * 4)
    assert sim.state.vel_ned_m_s[2] == pytest.approx(v_exact, rel=1e-9)
    assert max(map(abs, sim.state.vel_ned_m_s[:2])) < 1e-12


def test_yaw_rate_gives_each_hub_omega_x_r_and_an_opposing_moment():
    """Spinning about z at r in still air, hub i moves at omega x r_i = r (-y_i, x_i, 0): its
    H-force makes a yaw moment -k_d w r (x_i^2 + y_i^2) against the spin."""
    r = 2.0
    f = air_wrench(aero_af(h_force_inplane_n_s2_rad_m=KD), omega=(0.0, 0.0, r))
    arm2 = sum(ro.position_frd_m[0] ** 2 + ro.position_frd_m[1] ** 2 for ro in AF.rotors)
    assert f[5] == pytest.approx(-KD * W * r * arm2, rel=1e-12)
    assert np.allclose(f[:5], 0.0, atol=1e-12)


def test_roll_rate_gives_axial_hub_speeds_and_damping():
    """Rolling at p, hub i moves along z at p y_i: the axial H-force -k_z w p y_i at y_i damps
    the roll, moment -k_z w p sum y_i^2."""
    p = 1.5
    f = air_wrench(aero_af(h_force_axial_n_s2_rad_m=KZ), omega=(p, 0.0, 0.0))
    assert f[3] == pytest.approx(-KZ * W * p * sum(ro.position_frd_m[1] ** 2 for ro in AF.rotors), rel=1e-12)
    assert f[2] == pytest.approx(0.0, abs=1e-12) and abs(f[4]) < 1e-12


def test_flapping_moment_pitches_the_nose_down_in_forward_flight():
    """RotorPy's -k_flap w (v x e_z) in its z-up body is k_flap w (v_y, -v_x, 0) in FRD: flying
    forward it pitches nose down (negative pitch moment), sideways right it rolls right."""
    fwd = air_wrench(aero_af(flapping_n_m_s2_rad_m=KF), vel=(4.0, 0.0, 0.0))
    assert fwd[4] == pytest.approx(-4 * KF * W * 4.0, rel=1e-12)
    right = air_wrench(aero_af(flapping_n_m_s2_rad_m=KF), vel=(0.0, 3.0, 0.0))
    assert right[3] == pytest.approx(4 * KF * W * 3.0, rel=1e-12)
    assert np.allclose(fwd[:3], 0.0, atol=1e-12)


def test_translational_lift_adds_kh_v_squared_upward():
    f = air_wrench(aero_af(translational_lift_n_s2_m2=KH), vel=(3.0, 4.0, 1.0))
    assert f[2] == pytest.approx(-4 * KH * 25.0, rel=1e-12)      # in-plane speed 5 m/s; up is -z
    assert np.allclose([f[0], f[1]], 0.0, atol=1e-12)


def test_parasitic_drag_is_per_body_axis():
    """Nose east (yaw 90 deg), flying east: body x airspeed, drag c_Dx v^2; flying north: body -y,
    drag c_Dy v^2 (the wind counts as airspeed: still air at v equals wind at -v)."""
    q = quat_from_euler(0.0, 0.0, math.pi / 2)
    af = aero_af(parasitic_drag_frd_n_s2_m2=CD)
    east = air_wrench(af, vel=(0.0, 6.0, 0.0), q=q)
    assert east[0] == pytest.approx(-CD[0] * 36.0, rel=1e-9) and abs(east[1]) < 1e-9
    north = air_wrench(af, vel=(0.0, 0.0, 0.0), q=q, wind=(-6.0, 0.0, 0.0))
    assert north[1] == pytest.approx(CD[1] * 36.0, rel=1e-9) and abs(north[0]) < 1e-9


def test_ground_effect_factor_at_known_heights():
    R = 0.127
    assert ground_effect_factor(R, R) == pytest.approx(16.0 / 15.0, rel=1e-15)    # 1 / (1 - 1/16)
    assert ground_effect_factor(2 * R, R) == pytest.approx(64.0 / 63.0, rel=1e-15)
    # bounded near the ground as gym-pybullet-drones bounds it (at most 19/15), also below it
    for h in (0.5 * R, 0.1 * R, 0.0, -0.05):
        assert ground_effect_factor(h, R) == pytest.approx(1.0 / (1.0 - GROUND_EFFECT_MAX_E), rel=1e-15)
    assert 1.0 / (1.0 - GROUND_EFFECT_MAX_E) == pytest.approx(19.0 / 15.0)


def test_ground_effect_lifts_each_rotor_by_its_own_hub_height():
    R = 0.127
    af = aero_af(rotor_radius_m=R, ground_effect=True)
    T = 4 * AF.rotors[0].k_thrust * W * W
    level = air_wrench(af, pos_d=-R)
    assert level[2] == pytest.approx(-T / 15.0, rel=1e-12)          # every hub R up: 16/15
    assert np.allclose(level[3:], 0.0, atol=1e-12)
    off = air_wrench(af, pos_d=-R, ground=False)                      # no ground, no ground effect
    assert np.allclose(off, 0.0, atol=1e-15)
    # rolled right: the right rotors' hubs are lower and push harder, rolling it back left
    rolled = air_wrench(af, pos_d=-0.25, q=quat_from_euler(0.3, 0.0, 0.0))
    assert rolled[3] < -1e-4
    upside_down = air_wrench(af, pos_d=-0.25, q=quat_from_euler(math.pi, 0.0, 0.0))
    assert np.allclose(upside_down, 0.0, atol=1e-15)                # only upright, as gym's


def test_the_aero_section_is_strict():
    with pytest.raises(ConfigError, match="aero.k_d: unknown key"):
        load_airframe(_toml_with('[aero]\nk_d = 1e-4\n'))
    with pytest.raises(ConfigError, match="ground_effect: needs rotor_radius_m"):
        load_airframe(_toml_with('[aero]\nground_effect = true\n'))
    with pytest.raises(ConfigError, match="h_force_inplane_n_s2_rad_m: must be >= 0"):
        load_airframe(_toml_with('[aero]\nh_force_inplane_n_s2_rad_m = -1.0\n'))
    a = load_airframe(_toml_with('[aero]\nh_force_inplane_n_s2_rad_m = 1e-4\n')).aero
    assert a == Aero(h_force_inplane_n_s2_rad_m=1e-4)
    assert load_airframe("paper-x").aero is None


def _toml_with(extra: str, _n=[0]):
    import tempfile
    from pathlib import Path
    _n[0] += 1
    p = Path(tempfile.mkdtemp()) / f"af{_n[0]}.toml"
    p.write_text(Path(AF.source).read_text() + "\n" + extra)
    return p


def test_paper_x_aero_is_paper_x_with_its_rotor_drag():
    a = load_airframe("paper-x-aero")
    assert replace(a, aero=None, name=AF.name, description=AF.description, source=AF.source) == AF
    assert a.aero.h_force_inplane_n_s2_rad_m > 0 and a.aero.ground_effect


def test_every_term_matches_rotorpy_compute_body_wrench():
    """RotorPy's own wrench (its z-up body: v_flu = C v_frd, C = diag(1, -1, -1)) at a tumbling,
    sliding state with uneven rotor speeds, every term on, no ground effect (RotorPy has none)."""
    rotorpy_mr = pytest.importorskip("rotorpy.vehicles.multirotor")
    from xquad_hil.control.rotorpy import quad_params
    af = aero_af(h_force_inplane_n_s2_rad_m=KD, h_force_axial_n_s2_rad_m=KZ, flapping_n_m_s2_rad_m=KF,
                 translational_lift_n_s2_m2=KH, parasitic_drag_frd_n_s2_m2=CD)
    qp = quad_params(replace(af, aero=None))
    qp.update(k_d=KD, k_z=KZ, k_flap=KF, k_h=KH, c_Dx=CD[0], c_Dy=CD[1], c_Dz=CD[2])
    on = rotorpy_mr.Multirotor(qp, aero=True)
    off = rotorpy_mr.Multirotor(qp, aero=False)
    C = np.diag([1.0, -1.0, -1.0])
    q = quat_from_euler(0.4, -0.3, 1.1)
    vel, omega, wind = (3.0, -2.0, 1.0), (0.7, -1.1, 2.3), (1.0, 0.5, -0.2)
    w = (W * 1.1, W * 0.9, W * 1.05, W * 0.95)
    ours = air_wrench(af, vel=vel, q=q, omega=omega, w=w, wind=wind)
    v_b = np.array(dcm_frd_to_ned(q)).T @ (np.array(vel) - wind)
    args = (C @ omega, np.array(w), C @ v_b)
    f_on, m_on = on.compute_body_wrench(*args)
    f_off, m_off = off.compute_body_wrench(*args)
    theirs = np.concatenate([C @ (f_on - f_off), C @ (m_on - m_off)])
    assert np.allclose(ours, theirs, rtol=1e-9, atol=1e-12), (ours, theirs)
    assert np.linalg.norm(theirs) > 0.1                # every term really acted


def test_the_accelerometer_reads_the_aero_forces():
    """With every term on, near the ground, in wind: the noise-free IMU reads R^T (dv/dt - g),
    dv/dt the model's derivative at the step's end (the specific force repeats d's terms)."""
    af = aero_af(h_force_inplane_n_s2_rad_m=KD, h_force_axial_n_s2_rad_m=KZ, flapping_n_m_s2_rad_m=KF,
                 translational_lift_n_s2_m2=KH, parasitic_drag_frd_n_s2_m2=CD, rotor_radius_m=0.127,
                 ground_effect=True)
    from xquad_hil.sim.environment import WindConfig
    sim = Simulator(af, noise=False, wind=WindConfig(mean_ned_m_s=(4.0, -3.0, 0.5)))
    sim.reset(pos_ned_m=(0.0, 0.0, -0.3), q_ned_frd=quat_from_euler(0.1, -0.05, 0.3),
              omega_frd_rad_s=(0.3, -0.2, 0.4), rotor_speed_rad_s=[W] * 4)
    m, worst, moved = sim.model, 0.0, 0.0
    for k in range(50):
        w_prev = list(sim.truth.rotor_speed_rad_s)
        cmd = [W * (1.0 + 0.05 * math.sin(k + i)) for i in range(4)]
        tr = sim.step(0.004, cmd)
        _, _, (w_end, a_end) = m.rotor_profile(w_prev, m.clamp_command(cmd), 0.004)
        x = state_vector(tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd, tr.omega_frd_rad_s)
        dv = np.array(m.deriv(x, m.wrench(w_end, a_end), *tr.wind_ned_m_s)[3:6])
        plain = np.array(RigidBodyModel(AF, G0_M_S2).deriv(x, m.wrench(w_end, a_end)[:5], *tr.wind_ned_m_s)[3:6])
        expect = np.array(dcm_frd_to_ned(tr.q_ned_frd)).T @ (dv - [0.0, 0.0, G0_M_S2])
        worst = max(worst, float(np.abs(np.array(sim.imu.accel_frd_m_s2) - expect).max()))
        moved = max(moved, float(np.abs(dv - plain).max()))
    assert worst < 1e-12 and moved > 0.1                 # the aero terms were a large part of it
