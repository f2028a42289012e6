"""Environment: gravity, ISA atmosphere, magnetic field, wind, NED <-> geodetic (WGS-84).

Wind: a mean, first-order Gauss-Markov gusts and Dryden turbulence (MIL-F-8785C,
low altitude), each optional, summed (docs/model.md, "Wind and turbulence").

Home defaults are PX4's usual SITL home (Zurich). The magnetic field default
is the WMM-2025 value there, rounded: 0.48 G total, inclination 63.3 deg,
declination 2.9 deg east.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from math import atan2, cos, hypot, sin, sqrt

G0_M_S2 = 9.80665
# WGS-84
A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
B_M = A_M * (1.0 - F)
# ISA troposphere
P0_PA, T0_K, LAPSE_K_M, R_AIR, M_AIR = 101325.0, 288.15, 0.0065, 8.31446, 0.0289644
ISA_EXP = G0_M_S2 * M_AIR / (R_AIR * LAPSE_K_M)


@dataclass(frozen=True)
class Home:
    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0           # above mean sea level (geoid ~ ellipsoid here)
    mag_ned_ga: tuple[float, float, float] = (
        0.48 * math.cos(math.radians(63.3)) * math.cos(math.radians(2.9)),
        0.48 * math.cos(math.radians(63.3)) * math.sin(math.radians(2.9)),
        0.48 * math.sin(math.radians(63.3)))


TURBULENCE = ("none", "dryden")
FT_M = 0.3048
DRYDEN_H_MIN_M, DRYDEN_H_MAX_M = 10.0 * FT_M, 1000.0 * FT_M   # the low-altitude model's range
DRYDEN_V_MIN_M_S = 1.0       # the frozen field moves past the vehicle at least this fast
DRYDEN_REFRESH = 0.01        # the filters follow height and speed in steps of 1 % (a 1 % shift of the spectrum)


@dataclass(frozen=True)
class WindConfig:
    """Constant wind plus first-order Gauss-Markov gusts (per NED axis) plus Dryden
    turbulence. Off by default.

    turbulence_sigma_m_s: the Dryden vertical intensity sigma_w (m/s); None: 0.1 W20, W20
    the horizontal mean wind taken as the wind at 6 m (20 ft). The horizontal intensities
    follow from it by the standard's ratio.
    """
    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 2.0
    turbulence: str = "none"
    turbulence_sigma_m_s: float | None = None

    def __post_init__(self):
        if self.turbulence not in TURBULENCE:
            raise ValueError(f"wind turbulence must be one of {', '.join(TURBULENCE)}, got {self.turbulence!r}")
        if self.turbulence_sigma_m_s is not None and not self.turbulence_sigma_m_s >= 0.0:
            raise ValueError(f"wind turbulence_sigma_m_s must be >= 0, got {self.turbulence_sigma_m_s!r}")

    @property
    def enabled(self) -> bool:
        return self.gust_sigma_m_s > 0.0 or any(self.mean_ned_m_s) or self.turbulence != "none"


def wind_from_table(t) -> WindConfig:
    """A scenario's [wind] table (config.Table; every key optional) as a WindConfig."""
    d = WindConfig()
    turb = t.str("turbulence", d.turbulence, choices=TURBULENCE)
    sigma = t.num("turbulence_sigma_m_s", None, min=0.0) if t.has("turbulence_sigma_m_s") else None
    if sigma is not None and turb == "none":
        raise t.fail("turbulence_sigma_m_s", 'needs turbulence = "dryden"')
    cfg = WindConfig(mean_ned_m_s=t.vec("mean_ned_m_s", 3, d.mean_ned_m_s),
                     gust_sigma_m_s=t.num("gust_sigma_m_s", d.gust_sigma_m_s, min=0.0),
                     gust_tau_s=t.num("gust_tau_s", d.gust_tau_s, positive=True),
                     turbulence=turb, turbulence_sigma_m_s=sigma)
    if turb == "dryden" and sigma is None and not math.hypot(*cfg.mean_ned_m_s[:2]) > 0.0:
        raise t.fail("turbulence", "its intensity is 0.1 x the wind at 6 m: give a horizontal mean_ned_m_s "
                     "or turbulence_sigma_m_s")
    t.done()
    return cfg


def dryden_lengths_m(h_m: float) -> tuple[float, float]:
    """MIL-F-8785C low altitude scale lengths (L_u = L_v, L_w) in m at height h_m above
    ground, h held to 10..1000 ft: L_w = h, L_u = h / (0.177 + 0.000823 h)^1.2 (h in ft)."""
    h_ft = min(max(h_m, DRYDEN_H_MIN_M), DRYDEN_H_MAX_M) / FT_M
    return h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * FT_M, h_ft * FT_M


def dryden_sigmas_m_s(h_m: float, sigma_w_m_s: float) -> tuple[float, float]:
    """(sigma_u = sigma_v, sigma_w) in m/s: sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4."""
    h_ft = min(max(h_m, DRYDEN_H_MIN_M), DRYDEN_H_MAX_M) / FT_M
    return sigma_w_m_s / (0.177 + 0.000823 * h_ft) ** 0.4, sigma_w_m_s


def dryden_psd(omega_rad_s, length_m: float, sigma_m_s: float, v_m_s: float, axis: str):
    """The Dryden spectrum, one-sided in omega (rad/s): (m/s)^2 per rad/s, its integral over
    0..inf is sigma^2. axis "u" (longitudinal) or "v"/"w" (transverse)."""
    a = length_m * omega_rad_s / v_m_s
    if axis == "u":
        return sigma_m_s ** 2 * 2.0 * length_m / (math.pi * v_m_s) / (1.0 + a * a)
    return sigma_m_s ** 2 * length_m / (math.pi * v_m_s) * (1.0 + 3.0 * a * a) / (1.0 + a * a) ** 2


SQRT3 = math.sqrt(3.0)


class Dryden:
    """Dryden turbulence, u along the horizontal mean wind (north without one), v to its right,
    w down; returned in NED. Each component's shaping filter, H_u = 1 / (1 + T s) and
    H_v = H_w = (1 + sqrt(3) T s) / (1 + T s)^2 with T = L / V, is stepped by its exact
    discrete form (any dt), its states kept at unit variance so a change of height or speed
    changes the spectrum from then on, not the variance; the filters are refreshed when the
    height or speed has moved 1 % since they were made. Draws 5 normals a step from `normal`.
    """

    def __init__(self, cfg: WindConfig, normal):
        self.normal = normal
        m = cfg.mean_ned_m_s
        w20 = math.hypot(m[0], m[1])
        self.sigma_w = 0.1 * w20 if cfg.turbulence_sigma_m_s is None else cfg.turbulence_sigma_m_s
        self.cu, self.su = (m[0] / w20, m[1] / w20) if w20 > 0.0 else (1.0, 0.0)
        self.mean = m
        self.x = [0.0] * 5          # u; v1, v2; w1, w2 (unit variance)
        self._key = None

    @staticmethod
    def _second_order(k: float) -> tuple[float, float, float, float, float]:
        """(e, e k, l11, l21, l22) for x' = Phi x + L n over k = dt / T: Phi = e [[1, 0], [k, 1]],
        L the Cholesky factor of P - Phi P Phi^T, P = [[1/2, 1/4], [1/4, 1/4]] the stationary
        covariance (unit output variance for y = sqrt(3) x1 + (1 - sqrt(3)) x2)."""
        e = math.exp(-k)
        one_e2 = -math.expm1(-2.0 * k)     # 1 - e^2
        q11 = 0.5 * one_e2
        q12 = 0.25 * one_e2 - e * e * 0.5 * k
        q22 = 0.25 * one_e2 - e * e * (0.5 * k * k + 0.5 * k)
        l11 = math.sqrt(q11)
        l21 = q12 / l11
        return e, e * k, l11, l21, math.sqrt(max(q22 - l21 * l21, 0.0))

    def step(self, dt: float, height_m: float, vel_ned_m_s) -> tuple[float, float, float]:
        """The turbulence (NED, m/s) after dt (s) at height_m above ground, the vehicle moving at
        vel_ned_m_s (its speed through the air's frozen field sets T = L / V)."""
        m0, m1, m2 = self.mean
        u0, u1, u2 = vel_ned_m_s[0] - m0, vel_ned_m_s[1] - m1, vel_ned_m_s[2] - m2
        v = max(math.sqrt(u0 * u0 + u1 * u1 + u2 * u2), DRYDEN_V_MIN_M_S)
        h = min(max(height_m, DRYDEN_H_MIN_M), DRYDEN_H_MAX_M)
        k = self._key                 # (dt, h, V) of the filters; refreshed past a 1 % change
        if k is None or dt != k[0] or abs(h - k[1]) > DRYDEN_REFRESH * k[1] or abs(v - k[2]) > DRYDEN_REFRESH * k[2]:
            lu, lw = dryden_lengths_m(h)
            self.sig = dryden_sigmas_m_s(h, self.sigma_w)
            a = math.exp(-dt * v / lu)
            self.fu = (a, math.sqrt(-math.expm1(-2.0 * dt * v / lu)))
            self.fv = self._second_order(dt * v / lu)
            self.fw = self._second_order(dt * v / lw)
            self._key = (dt, h, v)
        x, n = self.x, self.normal
        a, b = self.fu
        u = a * x[0] + b * n()
        e, ek, l11, l21, l22 = self.fv
        n1, n2 = n(), n()
        v1, v2 = e * x[1] + l11 * n1, ek * x[1] + e * x[2] + l21 * n1 + l22 * n2
        e, ek, l11, l21, l22 = self.fw
        n1, n2 = n(), n()
        w1, w2 = e * x[3] + l11 * n1, ek * x[3] + e * x[4] + l21 * n1 + l22 * n2
        self.x = [u, v1, v2, w1, w2]
        su, sw = self.sig
        tu = su * u
        tv = su * (SQRT3 * v1 + (1.0 - SQRT3) * v2)
        tw = sw * (SQRT3 * w1 + (1.0 - SQRT3) * w2)
        return self.cu * tu - self.su * tv, self.su * tu + self.cu * tv, tw


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure (Pa) at geopotential altitude alt_m (troposphere)."""
    return P0_PA * (1.0 - LAPSE_K_M * alt_m / T0_K) ** ISA_EXP


def isa_temperature_c(alt_m: float) -> float:
    return T0_K - LAPSE_K_M * alt_m - 273.15


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of isa_pressure_pa."""
    return T0_K / LAPSE_K_M * (1.0 - (pressure_pa / P0_PA) ** (1.0 / ISA_EXP))


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    n = A_M / math.sqrt(1.0 - E2 * sl * sl)
    return ((n + alt_m) * cl * math.cos(lon), (n + alt_m) * cl * math.sin(lon),
            (n * (1.0 - E2) + alt_m) * sl)


EP2 = E2 / (1.0 - E2)         # second eccentricity squared
EP2_B_M, E2_A_M = EP2 * B_M, E2 * A_M                 # Bowring's products, as it multiplies them first
DEG_PER_RAD = 180.0 / math.pi  # math.degrees' own factor: x * it is math.degrees(x), bit for bit


class GeoFrame:
    """Local NED tangent frame at a home point; exact (ECEF-based) conversions."""

    def __init__(self, home: Home):
        self.home = home
        lat, lon = math.radians(home.lat_deg), math.radians(home.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # rows: N, E, D unit vectors in ECEF
        self.r = ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))
        self.o = geodetic_to_ecef(home.lat_deg, home.lon_deg, home.alt_m)
        self._to_ecef = (*self.o, *(self.r[i][j] for j in range(3) for i in range(3)))   # o, then R^T row-major
        w = math.sqrt(1.0 - E2 * sl * sl)
        self.r_east_m = A_M / w + home.alt_m                     # prime vertical
        self.r_north_m = A_M * (1.0 - E2) / w ** 3 + home.alt_m  # meridian

    def ned_to_geodetic(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """NED (m) from home -> (lat deg, lon deg, ellipsoidal alt m), through ECEF and
        Bowring's closed form: within 3.5e-11 deg (latitude) and 5 um (altitude) of the
        iterated solution from -20 km to +100 m and 50 km around home (the barometer reads
        alt each step; tests/sim/test_sensors.py checks 1e-9 deg over the globe)."""
        ox, oy, oz, nx, ex, dx, ny, ey, dy, nz, ez, dz = self._to_ecef
        x, y, z = ox + nx * n + ex * e + dx * d, oy + ny * n + ey * e + dy * d, oz + nz * n + ez * e + dz * d
        p = hypot(x, y)
        th = atan2(z * A_M, p * B_M)
        st, ct = sin(th), cos(th)
        lat = atan2(z + EP2_B_M * st * st * st, p - E2_A_M * ct * ct * ct)
        sl, cl = sin(lat), cos(lat)
        alt = p * cl + z * sl - A_M * sqrt(1.0 - E2 * sl * sl)
        return lat * DEG_PER_RAD, atan2(y, x) * DEG_PER_RAD, alt

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float):
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        dx, dy, dz = x - self.o[0], y - self.o[1], z - self.o[2]
        return tuple(row[0] * dx + row[1] * dy + row[2] * dz for row in self.r)

    def altitude_m(self, n: float, e: float, d: float) -> float:
        """Altitude above the ellipsoid, cheap form (to ~1 mm within 10 km): curvature drop."""
        return self.home.alt_m - d + 0.5 * (n * n / self.r_north_m + e * e / self.r_east_m)


class Wind:
    """Seeded wind: constant mean plus a first-order Gauss-Markov gust per NED axis, plus Dryden
    turbulence drawn from its own stream (`turbulence_normal`), so turning it on changes no
    other number."""

    def __init__(self, cfg: WindConfig, normal, turbulence_normal=None):
        self.cfg = cfg
        self.normal = normal          # callable returning a standard normal float
        self.gust = [0.0, 0.0, 0.0]
        self.dt = None
        self.dryden = Dryden(cfg, turbulence_normal) if cfg.turbulence == "dryden" else None

    def step(self, dt: float, height_m: float = 0.0,
             vel_ned_m_s=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """The wind (NED, m/s) for the next dt (s); the vehicle's height above ground (m) and
        velocity (NED, m/s) are read by the turbulence only."""
        c = self.cfg
        if c.gust_sigma_m_s > 0.0:
            if dt != self.dt:
                self.a = math.exp(-dt / c.gust_tau_s)
                self.b = c.gust_sigma_m_s * math.sqrt(1.0 - self.a * self.a)
                self.dt = dt
            g = self.gust
            for k in range(3):
                g[k] = self.a * g[k] + self.b * self.normal()
        m = c.mean_ned_m_s
        if self.dryden is None:
            return (m[0] + self.gust[0], m[1] + self.gust[1], m[2] + self.gust[2])
        tn, te, td = self.dryden.step(dt, height_m, vel_ned_m_s)
        return (m[0] + self.gust[0] + tn, m[1] + self.gust[1] + te, m[2] + self.gust[2] + td)
