"""Sensor statistics, determinism, environment conversions."""
import math

import numpy as np
import pytest

from xquad_hil import Simulator, load_airframe
from xquad_hil.sim.environment import G0_M_S2, GeoFrame, Home, WindConfig, isa_altitude_m, isa_pressure_pa
from xquad_hil.sim.frames import quat_from_euler
from xquad_hil.sim.sensors import Noise, SensorConfig, Sensors

AF = load_airframe()


def _rest_samples(cfg, n=20000, seed=5, q=(1, 0, 0, 0)):
    sim = Simulator(AF, seed=seed, sensors=cfg)
    sim.reset(q_ned_frd=q)
    acc, gyr, mag, alt = [], [], [], []
    for _ in range(n):
        sim.step(0.004, [0, 0, 0, 0])
        acc.append(sim.imu.accel_frd_m_s2)
        gyr.append(sim.imu.gyro_frd_rad_s)
        mag.append(sim.imu.mag_frd_ga)
        alt.append(sim.imu.pressure_alt_m)
    return sim, np.array(acc), np.array(gyr), np.array(mag), np.array(alt)


def test_white_noise_mean_and_sigma_within_confidence_bounds():
    cfg = SensorConfig(accel_bias_walk_m_s2_sqrt_s=0.0, gyro_bias_walk_rad_s_sqrt_s=0.0)
    n = 20000
    sim, acc, gyr, mag, alt = _rest_samples(cfg, n)
    home = sim.geo.home
    for data, truth, sigma in ((acc, (0, 0, -G0_M_S2), cfg.accel_noise_m_s2),
                               (gyr, (0, 0, 0), cfg.gyro_noise_rad_s),
                               (mag, home.mag_ned_ga, cfg.mag_noise_ga),
                               (alt[:, None], (home.alt_m,), cfg.baro_noise_m)):
        mean, std = data.mean(axis=0), data.std(axis=0, ddof=1)
        # 4.5-sigma bounds: mean error sigma/sqrt(n); std error sigma/sqrt(2n)
        assert np.all(np.abs(mean - truth) < 4.5 * sigma / math.sqrt(n))
        assert np.all(np.abs(std - sigma) < 4.5 * sigma / math.sqrt(2 * n))
    # independent axes: tiny cross-correlation
    assert abs(np.corrcoef(acc[:, 0], acc[:, 1])[0, 1]) < 4.5 / math.sqrt(n)


def test_same_seed_same_numbers_other_seed_other_numbers():
    a = _rest_samples(SensorConfig(), 500, seed=11)[1]
    b = _rest_samples(SensorConfig(), 500, seed=11)[1]
    c = _rest_samples(SensorConfig(), 500, seed=12)[1]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_bias_random_walk_grows_as_sqrt_t():
    walk = 0.01
    cfg = SensorConfig(accel_bias_walk_m_s2_sqrt_s=walk)
    seeds, steps, dt = 300, 1000, 0.004
    b1, b2 = [], []
    truth = Simulator(AF).truth                       # the sensors alone, on a vehicle at rest
    for s in range(seeds):
        sens = Sensors(cfg, GeoFrame(Home()), Noise(s))
        for k in range(steps):
            sens.imu(truth, dt)
            if k == steps // 4 - 1:
                b1.append(sens.ba[0])
        b2.append(sens.ba[0])
    v1, v2 = np.var(b1), np.var(b2)
    t1, t2 = steps // 4 * dt, steps * dt
    # var = walk^2 t; sample variance of 300 normals has relative sigma sqrt(2/300) = 8 %
    assert v2 == pytest.approx(walk ** 2 * t2, rel=0.35)
    assert v1 == pytest.approx(walk ** 2 * t1, rel=0.35)
    assert math.sqrt(v2 / v1) == pytest.approx(2.0, rel=0.25)   # std ~ sqrt(t): x2 for 4x time


def test_tilted_accel_and_mag_rotate_into_body():
    q = quat_from_euler(0.0, 0.0, math.pi / 2)      # nose east
    sim = Simulator(AF, noise=False)
    sim.reset(q_ned_frd=q)
    sim.step(0.004, [0, 0, 0, 0])
    bn, be, bd = sim.geo.home.mag_ned_ga
    assert np.allclose(sim.imu.mag_frd_ga, (be, -bn, bd), atol=1e-12)
    sim = Simulator(AF, noise=False, drag=False)
    sim.reset(pos_ned_m=(0, 0, -100), q_ned_frd=quat_from_euler(0.4, 0, 0), rotor_speed_rad_s=[400] * 4)
    sim.step(0.004, [400] * 4)
    ax, ay, az = sim.imu.accel_frd_m_s2       # thrust only: along -z body
    assert abs(ax) < 1e-6 and abs(ay) < 1e-6
    assert az == pytest.approx(-4 * AF.rotors[0].k_thrust * 400 ** 2 / AF.mass_kg, rel=1e-9)


def test_gps_rate_delay_and_units():
    cfg = SensorConfig(gps_rate_hz=10, gps_delay_s=0.2)
    sim = Simulator(AF, noise=False, sensors=cfg)
    sim.reset(pos_ned_m=(0, 0, -50), vel_ned_m_s=(3, 0, 0))
    got = []
    for _ in range(1000):
        sim.step(0.004, [0, 0, 0, 0])
        if sim.gps is not None:
            got.append((sim.state.t_s, sim.gps))
    first_t = got[0][0]
    assert first_t == pytest.approx(cfg.gps_start_s + 0.2, abs=0.005)
    rates = np.diff([t for t, _ in got])
    assert np.allclose(rates, 0.1, atol=0.005)
    t, g = got[-1]
    assert t - g.t_s == pytest.approx(0.2, abs=0.005)
    assert g.fix_type == 3 and g.satellites >= 6
    assert g.alt_m > 488.0     # above home while flying


def test_geodetic_round_trip_and_distances():
    geo = GeoFrame(Home())
    rng = np.random.default_rng(0)
    for _ in range(50):
        ned = rng.uniform(-10000, 10000, 3) * (1, 1, 0.05)
        lla = geo.ned_to_geodetic(*ned)
        assert np.allclose(geo.geodetic_to_ned(*lla), ned, atol=1e-4)
        assert geo.altitude_m(*ned) == pytest.approx(lla[2], abs=0.02)
    # 100 m north at the home latitude: meridian radius of curvature
    a, e2 = 6378137.0, 0.00669437999014
    lat = math.radians(Home().lat_deg)
    m_radius = a * (1 - e2) / (1 - e2 * math.sin(lat) ** 2) ** 1.5 + Home().alt_m
    lat1 = geo.ned_to_geodetic(100, 0, 0)[0]
    assert math.radians(lat1 - Home().lat_deg) * m_radius == pytest.approx(100.0, abs=1e-3)
    assert geo.ned_to_geodetic(0, 0, 0) == pytest.approx((Home().lat_deg, Home().lon_deg, 488.0), abs=1e-9)


def _geodetic_iterated(x, y, z, iterations=8):
    """Reference: fixed-point iteration on latitude (converges to round-off)."""
    a, e2 = 6378137.0, 0.00669437999014
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - e2))
    for _ in range(iterations):
        n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
        lat = math.atan2(z, p * (1 - e2 * n / (n + p / math.cos(lat) - n)))
    n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    return math.degrees(lat), math.degrees(math.atan2(y, x)), p / math.cos(lat) - n


def test_geodetic_closed_form_matches_iteration():
    """Bowring's closed form (in ned_to_geodetic) against the iteration, over the globe."""
    from xquad_hil.sim.environment import geodetic_to_ecef
    geo = GeoFrame(Home())
    rng = np.random.default_rng(1)
    worst_deg = worst_m = 0.0
    for lat, lon, alt in zip(rng.uniform(-85, 85, 2000), rng.uniform(-180, 180, 2000),
                             rng.uniform(-1000, 20000, 2000)):
        xyz = geodetic_to_ecef(lat, lon, alt)
        got, ref = geo.ned_to_geodetic(*geo.geodetic_to_ned(lat, lon, alt)), _geodetic_iterated(*xyz)
        worst_deg = max(worst_deg, abs(got[0] - ref[0]), abs(got[1] - ref[1]))
        worst_m = max(worst_m, abs(got[2] - ref[2]))
    assert worst_deg < 1e-9 and worst_m < 1e-4


def test_isa():
    assert isa_pressure_pa(0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000) == pytest.approx(89874.6, rel=1e-4)   # ISA table
    assert isa_altitude_m(isa_pressure_pa(488.0)) == pytest.approx(488.0, abs=1e-6)


def test_wind_is_seeded_and_pushes_the_vehicle():
    wind = WindConfig(mean_ned_m_s=(0, 3, 0), gust_sigma_m_s=1.0, gust_tau_s=1.0)
    def run(seed):
        sim = Simulator(AF, seed=seed, wind=wind, noise=False)
        sim.reset(pos_ned_m=(0, 0, -100))
        out = []
        for _ in range(500):
            sim.step(0.004, [0, 0, 0, 0])
            out.append(sim.truth.wind_ned_m_s)
        return sim, np.array(out)
    s1, w1 = run(1)
    _, w2 = run(1)
    assert np.array_equal(w1, w2)
    assert s1.state.vel_ned_m_s[1] > 0.1        # drag carried it east
    assert np.std(w1[:, 0]) > 0.05              # gusts present


def test_gps_position_error_is_gauss_markov_with_its_sigma_and_tau():
    """Stationary sd per axis and lag-one correlation exp(-T/tau), zero mean."""
    from xquad_hil.sim.sensors import Noise, Sensors
    cfg = SensorConfig(gps_pos_sigma_h_m=0.5, gps_pos_sigma_v_m=0.2, gps_pos_tau_s=2.0,
                       gps_rate_hz=10.0, gps_delay_s=0.0, gps_start_s=0.0)
    geo = GeoFrame(Home())
    s = Sensors(cfg, geo, Noise(11))
    from xquad_hil.sim.simulator import Truth
    h = Home()
    err = []
    for k in range(60000):                         # one call per 10 Hz fix
        tr = Truth(k * 0.1 + 1e-4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                   (0.0, 0.0, -9.80665), h.lat_deg, h.lon_deg, h.alt_m, (0.0,) * 4, (0.0, 0.0, 0.0), True, False)
        g = s.gps(tr)
        if g is not None:
            err.append(geo.geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m))
    assert len(err) == pytest.approx(60000, abs=2)
    e = np.array(err)
    a = math.exp(-0.1 / 2.0)
    n_eff = len(e) * (1 - a) / (1 + a)            # about 1500 independent samples
    for axis, sigma in ((0, 0.5), (1, 0.5), (2, 0.2)):
        v = e[:, axis]
        assert abs(v.mean()) < 4 * sigma / math.sqrt(n_eff)
        assert v.std() == pytest.approx(sigma, rel=4 / math.sqrt(2 * n_eff))
        assert np.corrcoef(v[:-1], v[1:])[0, 1] == pytest.approx(a, abs=0.005)
    assert SensorConfig().gps_pos_sigma_v_m <= 0.02     # jMAVSim's level by default (issue 16)
