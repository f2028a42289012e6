"""The batch physics against the scalar Simulator: the same flights, the same sensor statistics."""
import math
from dataclasses import replace

import numpy as np
import pytest

from xquad_hil import Simulator, load_airframe
from xquad_hil.sim.airframe import Aero
from xquad_hil.control.mixing import Allocation
from xquad_hil.sim.batch import BatchConfig, BatchSimulator
from xquad_hil.sim.environment import G0_M_S2, WindConfig
from xquad_hil.sim.sensors import SensorConfig

PAPER_X, TABLE2, AERO = load_airframe("paper-x"), load_airframe("paper-table2"), load_airframe("paper-x-aero")
# every rotor-aerodynamics term on (RotorPy's coefficients' order of magnitude), ground effect too
FULL_AERO = replace(AERO, name="full-aero", aero=Aero(
    h_force_inplane_n_s2_rad_m=2e-4, h_force_axial_n_s2_rad_m=1e-4, flapping_n_m_s2_rad_m=5e-6,
    translational_lift_n_s2_m2=2e-3, parasitic_drag_frd_n_s2_m2=(0.02, 0.03, 0.05), rotor_radius_m=0.127,
    ground_effect=True))
DT_S = 0.02          # 50 Hz: the 1,024-vehicle flight in about a second


def airframes(n: int, seed: int = 3):
    """n airframes: paper-x, paper-table2, paper-x-aero and one with every aerodynamic term,
    then perturbed copies (mass, inertia with products, K_T, K_D, motor time constant, drag),
    so a batch mixes them."""
    rng = np.random.default_rng(seed)
    out = [PAPER_X, TABLE2, AERO, FULL_AERO][:n]
    while len(out) < n:
        base = out[len(out) % 4]
        s = rng.uniform(0.8, 1.25, 6)
        i = np.array(base.inertia_kg_m2) * s[1]
        if len(out) % 3 == 0:                     # products of inertia: the general branch
            i[0, 1] = i[1, 0] = 0.05 * i[0, 0]
        rot = tuple(replace(r, k_thrust=r.k_thrust * s[2], k_torque=r.k_torque * s[3],
                            time_constant_s=r.time_constant_s * s[4]) for r in base.rotors)
        out.append(replace(base, mass_kg=base.mass_kg * s[0], inertia_kg_m2=tuple(map(tuple, i)),
                           rotors=rot, drag_n_s2_m2=base.drag_n_s2_m2 * s[5]))
    return out


class BatchPd:
    """A cheap truth-fed PD on arrays: up to the reference, hold, descend to the ground."""

    def __init__(self, afs):
        self.inv = np.array([Allocation(a).inv for a in afs])            # (N, n, 4)
        self.m = np.array([a.mass_kg for a in afs])
        self.j = np.array([[a.inertia_kg_m2[k][k] for k in range(3)] for a in afs]).T
        self.wmax = np.array([[r.max_speed_rad_s for r in a.rotors] for a in afs]).T

    def __call__(self, t, x, ref_ned_m):
        p, v, q, w = x[0:3], x[3:6], x[6:10], x[10:13]
        acc = 1.5 * (ref_ned_m - p) - 2.0 * v
        acc[:2] = np.clip(acc[:2], -2, 2)
        thrust = self.m * np.maximum(G0_M_S2 - acc[2], 2.0)
        # small-angle tilt targets; the quaternion's vector part is half the tilt
        roll_sp, pitch_sp = acc[1] / G0_M_S2, -acc[0] / G0_M_S2
        att = np.array((roll_sp - 2 * q[1] * np.sign(q[0]), pitch_sp - 2 * q[2] * np.sign(q[0]),
                        -2 * q[3] * np.sign(q[0])))
        tau = self.j * (40.0 * att - 8.0 * w)
        w2 = np.einsum("nkj,jn->kn", self.inv, np.vstack((thrust, tau)))
        return np.minimum(np.sqrt(np.maximum(w2, 0.0)), self.wmax)


def reference(t):
    """Take off to 1.5 m, move 1 m north-east, and land (touch-down about t = 8 s)."""
    if t < 3.0:
        return np.array((0.0, 0.0, -1.5))
    if t < 6.0:
        return np.array((1.0, 1.0, -1.5))
    return np.array((1.0, 1.0, 2.0))          # below the ground: down until it rests


def fly_batch(afs, wind):
    b = BatchSimulator(afs, config=BatchConfig(noise=False), wind=wind)
    ctrl = BatchPd(afs)
    cmds = []
    for k in range(int(round(10.0 / DT_S))):
        u = ctrl(k * DT_S, b.x, reference(k * DT_S)[:, None])
        cmds.append(u)
        b.step(DT_S, u)
    return b, cmds


def angle_between(q1, q2) -> float:
    """Rotation angle (rad) between two unit quaternions [w, x, y, z]."""
    d = abs(float(np.dot(q1, q2)))
    return 2.0 * math.acos(min(1.0, d)) if d < 1.0 - 1e-15 else \
        2.0 * float(np.linalg.norm(np.array(q1[1:]) * q2[0] - np.array(q2[1:]) * q1[0]))


@pytest.mark.parametrize("n, sample", [(1, [0]), (7, range(7)), (1024, [1, 3, 510, 1023])])
def test_each_vehicle_flies_as_the_scalar_simulator(n, sample):
    afs = airframes(n)
    winds = [WindConfig(mean_ned_m_s=(1.0, -0.5, 0.0)) if k % 4 == 1 else WindConfig() for k in range(n)]
    b, cmds = fly_batch(afs, winds)
    assert b.landed.sum() > 0.9 * n and not b.crashed.any()       # it flew, and landed
    for i in sample:
        sim = Simulator(afs[i], noise=False, wind=winds[i])
        sim.reset()
        top = 0.0
        for u in cmds:
            sim.step(DT_S, u[:, i].tolist())
            top = min(top, sim.state.pos_ned_m[2])
        assert top < -1.3                                        # it took off
        s = sim.state
        assert np.abs(np.array(s.pos_ned_m) - b.x[0:3, i]).max() < 1e-9
        assert angle_between(s.q_ned_frd, b.x[6:10, i]) < 1e-9
        assert np.abs(np.array(s.omega_frd_rad_s) - b.x[10:13, i]).max() < 1e-9
        assert s.landed == b.landed[i] and s.crashed == b.crashed[i]
        assert np.abs(np.array(s.specific_force_frd_m_s2) - b.specific_force_frd_m_s2[:, i]).max() < 1e-9


def test_a_crash_and_a_partial_reset_as_the_scalar_one():
    """A vehicle dropped from 3 m crashes (rotors stopped, it stays down); a reset of some
    vehicles places them and leaves the others' flight as it was."""
    afs = [PAPER_X, TABLE2, PAPER_X]
    b = BatchSimulator(afs, config=BatchConfig(noise=False))
    hover = np.array([[a.hover_speed_rad_s()] * 4 for a in afs]).T
    b.reset(pos_ned_m=np.array([[0, 0, -3.0]] * 3).T, rotor_speed_rad_s=hover)
    sim = Simulator(PAPER_X, noise=False)
    sim.reset(pos_ned_m=(0, 0, -3.0), rotor_speed_rad_s=hover[:, 0])
    for k in range(150):
        u = hover * np.array([0.0, 1.0, 1.0])
        b.step(DT_S, u)
        sim.step(DT_S, u[:, 0].tolist())
        if k == 50:
            b.reset(pos_ned_m=np.array([[0, 0, -1.0]] * 3).T, rotor_speed_rad_s=hover, mask=[False, True, False])
    assert b.crashed[0] and sim.state.crashed and not b.w[:, 0].any()
    assert np.array_equal(b.x[:, 0], [*sim.state.pos_ned_m, *sim.state.vel_ned_m_s, *sim.state.q_ned_frd,
                                      *sim.state.omega_frd_rad_s])
    assert b.t_s[1] == pytest.approx(99 * DT_S) and b.t_s[2] == pytest.approx(150 * DT_S)
    assert b.x[2, 1] < -0.9 and b.x[2, 2] < -2.9                 # hovering, each from its own start


def _rest_stats(n_vehicles, steps, cfg, seed):
    b = BatchSimulator([PAPER_X] * n_vehicles, seed=seed, config=BatchConfig(sensors=cfg))
    acc, gyr, mag, alt = [], [], [], []
    u = np.zeros((4, n_vehicles))
    for _ in range(steps):
        b.step(0.004, u)
        acc.append(b.imu.accel_frd_m_s2)
        gyr.append(b.imu.gyro_frd_rad_s)
        mag.append(b.imu.mag_frd_ga)
        alt.append(b.imu.pressure_alt_m[None])
    return b, [np.array(a) for a in (acc, gyr, mag, alt)]          # (steps, axes, vehicles)


def test_sensor_noise_means_and_sigmas_match_the_scalar_model():
    """White noise at rest: the batch's mean and sd within 4.5 sigma of the scalar model's
    truth and sigma (sd of a mean sigma/sqrt(n); of an sd sigma/sqrt(2n)), and the scalar
    sensors' own sample within the same bounds."""
    cfg = SensorConfig(accel_bias_walk_m_s2_sqrt_s=0.0, gyro_bias_walk_rad_s_sqrt_s=0.0)
    b, (acc, gyr, mag, alt) = _rest_stats(64, 300, cfg, seed=11)
    sim = Simulator(PAPER_X, seed=11, sensors=cfg)
    ref = []
    for _ in range(3000):
        sim.step(0.004, [0, 0, 0, 0])
        ref.append((*sim.imu.accel_frd_m_s2, *sim.imu.gyro_frd_rad_s, *sim.imu.mag_frd_ga, sim.imu.pressure_alt_m))
    ref = np.array(ref)
    home = b.geo.home
    for k, (data, truth, sigma) in enumerate(((acc, (0, 0, -G0_M_S2), cfg.accel_noise_m_s2),
                                              (gyr, (0, 0, 0), cfg.gyro_noise_rad_s),
                                              (mag, home.mag_ned_ga, cfg.mag_noise_ga),
                                              (alt, (home.alt_m,), cfg.baro_noise_m))):
        flat = data.transpose(1, 0, 2).reshape(data.shape[1], -1)
        n = flat.shape[1]
        mean, sd = flat.mean(axis=1), flat.std(axis=1, ddof=1)
        assert np.all(np.abs(mean - truth) < 4.5 * sigma / math.sqrt(n))
        assert np.all(np.abs(sd - sigma) < 4.5 * sigma / math.sqrt(2 * n))
        cols = ref[:, 3 * k:3 * k + len(truth)]
        assert np.all(np.abs(cols.mean(axis=0) - truth) < 4.5 * sigma / math.sqrt(len(ref)))
        assert np.all(np.abs(cols.std(axis=0, ddof=1) - sigma) < 4.5 * sigma / math.sqrt(2 * len(ref)))


def test_bias_walks_and_gps_error_grow_as_the_scalar_model_says():
    """Bias random walks: after T s each bias has sd sigma_walk sqrt(T) (across 2,048
    vehicles, 4.5 sigma of an sd); the GPS error's sd is its configured sigma (Gauss-Markov
    started at 0: sigma sqrt(1 - a^(2k)) after k fixes), and the fixes come every 0.1 s,
    released when the scalar model releases them."""
    cfg = SensorConfig(accel_bias_walk_m_s2_sqrt_s=0.01, gyro_bias_walk_rad_s_sqrt_s=0.002,
                       gps_pos_sigma_h_m=0.5, gps_pos_sigma_v_m=0.8, gps_pos_tau_s=1.0)
    n, dt, steps = 2048, 0.01, 300
    b = BatchSimulator([PAPER_X] * n, seed=4, config=BatchConfig(sensors=cfg))
    fixes = []
    for _ in range(steps):
        b.step(dt, np.zeros((4, n)))
        if b.gps.new.any():
            fixes.append((b.t_s[0], b.gps.t_s[0], b.gps.pos_ned_m.copy()))
    T = steps * dt
    for bias, walk in ((b.ba, cfg.accel_bias_walk_m_s2_sqrt_s), (b.bg, cfg.gyro_bias_walk_rad_s_sqrt_s)):
        sigma = walk * math.sqrt(T)
        assert np.all(np.abs(bias.mean(axis=1)) < 4.5 * sigma / math.sqrt(n))
        assert np.all(np.abs(bias.std(axis=1, ddof=1) - sigma) < 4.5 * sigma / math.sqrt(2 * n))
    sim = Simulator(PAPER_X, seed=4, sensors=cfg)
    scalar = []
    for _ in range(steps):
        sim.step(dt, [0, 0, 0, 0])
        if sim.gps is not None:
            scalar.append((sim.t, sim.gps.t_s))
    assert len(scalar) > 15
    assert np.array([f[:2] for f in fixes]) == pytest.approx(np.array(scalar), abs=1e-12)   # when, and how old
    _, _, pos = fixes[-1]
    k = len(fixes) + 1                       # fixes measured by the last one released
    a = math.exp(-0.1 / cfg.gps_pos_tau_s)
    for axis, sigma in ((0, 0.5), (1, 0.5), (2, 0.8)):
        s = sigma * math.sqrt(1 - a ** (2 * k))
        assert abs(pos[axis].std(ddof=1) - s) < 4.5 * s / math.sqrt(2 * n)


def test_a_vehicle_given_another_airframe_at_a_reset_flies_as_that_airframe():
    """Domain randomisation's path: a new variant (paper-x-aero) assigned to one vehicle at
    its reset; it then flies as a scalar Simulator of that airframe, its neighbour as before."""
    b = BatchSimulator([PAPER_X, PAPER_X], config=BatchConfig(noise=False))
    v = b.model.add_variants([AERO])
    hover = np.full((4, 2), PAPER_X.hover_speed_rad_s())
    b.reset(pos_ned_m=np.array([[0, 0, -2.0]] * 2).T, rotor_speed_rad_s=hover)
    for _ in range(20):
        b.step(DT_S, hover)
    sel = np.array([False, True])
    b.model.assign(sel, v)
    b.reset(pos_ned_m=np.array([[0, 0, -1.0]] * 2).T, vel_ned_m_s=np.array([[2.0, 0, 0]] * 2).T,
            rotor_speed_rad_s=hover, mask=sel)
    sims = [Simulator(PAPER_X, noise=False), Simulator(AERO, noise=False), Simulator(PAPER_X, noise=False)]
    for s in sims[1:]:
        s.reset(pos_ned_m=(0, 0, -1.0), vel_ned_m_s=(2.0, 0, 0), rotor_speed_rad_s=hover[:, 1])
    sims[0].reset(pos_ned_m=(0, 0, -2.0), rotor_speed_rad_s=hover[:, 0])
    for _ in range(20):
        sims[0].step(DT_S, hover[:, 0].tolist())
    for _ in range(100):
        b.step(DT_S, hover)
        for s, i in zip(sims, (0, 1, 1)):
            s.step(DT_S, hover[:, i].tolist())
    for i, s in enumerate(sims[:2]):
        assert np.abs(np.array(s.state.pos_ned_m) - b.x[0:3, i]).max() < 1e-9
    assert sims[2].state.vel_ned_m_s[0] - b.x[3, 1] > 0.1    # the rotor drag slowed it: the variant flew
