"""Sensor models: IMU, magnetometer, barometer, GPS. SI units, FRD body frame.

All randomness comes from one `Noise` source (seeded numpy generator, drawn in
blocks): same seed, same numbers. Defaults are jMAVSim's noise levels
(docs/hil-contract.md): accel 0.05 m/s^2, gyro 0.01 rad/s, mag 0.005 G, baro 0.1 m, GPS velocity exact.
Biases follow random walks: b += sigma_walk * sqrt(dt) * N(0, 1).
Wire units (hPa stays hPa as MAVLink wants; degE7, cm/s, mm) belong to the codec.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .environment import GeoFrame, isa_pressure_pa, isa_temperature_c
from .frames import dcm_frd_to_ned_rows

GPS_EPS_S = 1e-9                # a fix due at t is taken at t - GPS_EPS_S too (step times are sums)


_new = tuple.__new__        # a NamedTuple from its fields without its Python-level __new__ (hot path)


class Noise:
    """Standard normal numbers from one seeded generator, drawn 8192 at a time."""

    def __init__(self, seed: int, block: int = 8192):
        self.rng = np.random.default_rng(seed)
        self.block = block
        self.buf: list[float] = []
        self.i = 0

    def __call__(self) -> float:
        i = self.i
        if i >= len(self.buf):
            self.buf = self.rng.standard_normal(self.block).tolist()
            i = 0
        self.i = i + 1
        return self.buf[i]

    def take(self, k: int) -> list[float]:
        """The next k standard normals as a list (same stream as calling k times)."""
        i, buf = self.i, self.buf
        if i + k <= len(buf):
            self.i = i + k
            return buf[i:i + k]
        return [self() for _ in range(k)]


@dataclass(frozen=True)
class SensorConfig:
    accel_noise_m_s2: float = 0.05
    accel_bias_walk_m_s2_sqrt_s: float = 0.001
    gyro_noise_rad_s: float = 0.01
    gyro_bias_walk_rad_s_sqrt_s: float = 0.0001
    mag_noise_ga: float = 0.005
    baro_noise_m: float = 0.1
    gps_rate_hz: float = 10.0
    gps_delay_s: float = 0.11           # fix age on delivery; sessions take the profile's (PX4 SITL 10 ms)
    gps_start_s: float = 1.0            # first fix 1 s after start (jMAVSim)
    # Gauss-Markov position error. jMAVSim's GPS random walk (SimpleSensors: sigma 10,
    # decay 1/30 per 4 ms step) holds about 1 cm rms with a 0.12 s correlation: PX4
    # SITL is tuned and tested against that. PX4 fuses GPS height by default, so this
    # error *is* its height estimate's wander: 0.15 m here moved it 0.13 m in 10 s on
    # the ground (issue 16). A real receiver's metre-level, minutes-long error is a
    # different experiment: raise sigma and tau for it.
    gps_pos_sigma_h_m: float = 0.01
    gps_pos_sigma_v_m: float = 0.01
    gps_pos_tau_s: float = 5.0
    # GPS velocity exact, as jMAVSim (its default quad passes the true velocity): with 0.05 m/s
    # of white noise on it PX4's position controller chased the noise and its hover tilted
    # 0.6-0.8 deg against jMAVSim's 0.24-0.47 (issue 16). A real receiver: about 0.05-0.1 m/s.
    gps_vel_noise_m_s: float = 0.0
    gps_eph_m: float = 0.3
    gps_epv_m: float = 0.5
    gps_satellites: int = 10


class ImuSample(NamedTuple):
    """One sample of IMU, magnetometer and barometer (true time t_s)."""
    t_s: float
    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]
    mag_frd_ga: tuple[float, float, float]
    abs_pressure_hpa: float
    temperature_c: float
    pressure_alt_m: float


class GpsSample(NamedTuple):
    """One GPS measurement: WGS-84 latitude and longitude, altitude as Truth's (above the
    ellipsoid, about MSL here), velocity NED (m/s)."""
    t_s: float                  # time of the measurement (it is released t_s + delay)
    lat_deg: float
    lon_deg: float
    alt_m: float                # above the ellipsoid (about MSL here), as Truth.alt_m
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


class Sensors:
    """Samples every sensor from the true state. `noise=False` gives exact values."""

    def __init__(self, cfg: SensorConfig, geo: GeoFrame, noise: Noise, enabled: bool = True):
        self.cfg, self.geo, self.noise, self.on = cfg, geo, noise, enabled
        self.ba = (0.0, 0.0, 0.0)     # the biases (FRD): accelerometer m/s^2, gyroscope rad/s
        self.bg = (0.0, 0.0, 0.0)
        self.gps_err = [0.0, 0.0, 0.0]
        self.queue: deque[tuple[float, GpsSample]] = deque()
        self.next_gps_t = cfg.gps_start_s
        self.due_t_s = cfg.gps_start_s  # while t + GPS_EPS_S < this, `gps` has nothing to do
        self._dt = None
        self._mag_ned_ga = geo.home.mag_ned_ga
        self._sigma = (cfg.accel_noise_m_s2, cfg.gyro_noise_rad_s, cfg.mag_noise_ga, cfg.baro_noise_m)

    def imu(self, truth, dt: float) -> ImuSample:
        """IMU + mag + baro from a Truth sample, dt (s) after the previous one."""
        self.draw(dt)
        return self.imu_of(truth.t_s, truth.specific_force_frd_m_s2, truth.omega_frd_rad_s,
                           dcm_frd_to_ned_rows(*truth.q_ned_frd), truth.alt_m)

    def draw(self, dt: float) -> None:
        """A new sample's randomness, dt (s) after the previous one: the biases' random walks
        advance and its noise is taken from the stream, in the stream's order, whether or not
        the sample is ever built (`imu_of` builds it from these)."""
        if self.on:
            if dt != self._dt:
                r = math.sqrt(dt)
                self.wa = self.cfg.accel_bias_walk_m_s2_sqrt_s * r
                self.wg = self.cfg.gyro_bias_walk_rad_s_sqrt_s * r
                self._dt = dt
            self._n = n = self.noise.take(16)
            (a0, a1, a2), (g0, g1, g2), wa, wg = self.ba, self.bg, self.wa, self.wg
            self.ba = (a0 + wa * n[0], a1 + wa * n[1], a2 + wa * n[2])
            self.bg = (g0 + wg * n[3], g1 + wg * n[4], g2 + wg * n[5])

    def imu_of(self, t_s: float, f_frd, w_frd, r_frd_to_ned: tuple[float, ...], alt: float) -> ImuSample:
        """The sample of the last `draw` from the parts of a true state (the simulator's hot
        path): time (s), specific force and body rates (FRD; m/s^2, rad/s), the attitude's
        `dcm_frd_to_ned_rows`, and the altitude (m)."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r_frd_to_ned
        bn, be, bd = self._mag_ned_ga
        # R^T b: the NED field in FRD body axes.
        mx = r00 * bn + r10 * be + r20 * bd
        my = r01 * bn + r11 * be + r21 * bd
        mz = r02 * bn + r12 * be + r22 * bd
        if self.on:
            _, _, _, _, _, _, n6, n7, n8, n9, n10, n11, n12, n13, n14, n15 = self._n
            (a0, a1, a2), (g0, g1, g2) = self.ba, self.bg
            sa, sg, sm, sb = self._sigma
            f0, f1, f2 = f_frd
            w0, w1, w2 = w_frd
            accel = (f0 + a0 + sa * n6, f1 + a1 + sa * n7, f2 + a2 + sa * n8)
            gyro = (w0 + g0 + sg * n9, w1 + g1 + sg * n10, w2 + g2 + sg * n11)
            mag = (mx + sm * n12, my + sm * n13, mz + sm * n14)
            alt_meas = alt + sb * n15
        else:
            accel, gyro, mag, alt_meas = f_frd, w_frd, (mx, my, mz), alt
        return _new(ImuSample, (t_s, accel, gyro, mag, isa_pressure_pa(alt_meas) * 0.01,
                                isa_temperature_c(alt), alt_meas))

    def gps(self, truth) -> GpsSample | None:
        """Take a GPS measurement when due; return the newest one whose delay has passed.
        Before `due_t_s` (with GPS_EPS_S) it returns None: the simulator's step skips the call."""
        c, t = self.cfg, truth.t_s
        if t + GPS_EPS_S >= self.next_gps_t:
            period = 1.0 / c.gps_rate_hz
            self.next_gps_t += period * max(1, math.floor((t - self.next_gps_t) / period) + 1)
            e = self.gps_err
            vn, ve, vd = truth.vel_ned_m_s
            pn, pe, pd = truth.pos_ned_m
            if self.on:
                a = math.exp(-period / c.gps_pos_tau_s)
                b = math.sqrt(1 - a * a)
                n = self.noise
                e[0] = a * e[0] + b * c.gps_pos_sigma_h_m * n()
                e[1] = a * e[1] + b * c.gps_pos_sigma_h_m * n()
                e[2] = a * e[2] + b * c.gps_pos_sigma_v_m * n()
                s = c.gps_vel_noise_m_s
                vn, ve, vd = vn + s * n(), ve + s * n(), vd + s * n()
            lat, lon, alt = self.geo.ned_to_geodetic(pn + e[0], pe + e[1], pd + e[2])
            self.queue.append((t + c.gps_delay_s, _new(GpsSample, (
                t, lat, lon, alt, (vn, ve, vd), c.gps_eph_m, c.gps_epv_m, 3, c.gps_satellites))))
        out = None
        q = self.queue
        while q and q[0][0] <= t + GPS_EPS_S:
            out = q.popleft()[1]
        self.due_t_s = min(self.next_gps_t, q[0][0]) if q else self.next_gps_t
        return out
