"""Environment: gravity, ISA atmosphere, magnetic field, wind, NED <-> geodetic (WGS-84).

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


@dataclass(frozen=True)
class WindConfig:
    """Constant wind plus first-order Gauss-Markov gusts (per NED axis). Off by default."""
    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 2.0

    @property
    def enabled(self) -> bool:
        return self.gust_sigma_m_s > 0.0 or any(self.mean_ned_m_s)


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
    """Seeded wind: constant mean plus a first-order Gauss-Markov gust per NED axis."""

    def __init__(self, cfg: WindConfig, normal):
        self.cfg = cfg
        self.normal = normal          # callable returning a standard normal float
        self.gust = [0.0, 0.0, 0.0]
        self.dt = None

    def step(self, dt: float) -> tuple[float, float, float]:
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
        return (m[0] + self.gust[0], m[1] + self.gust[1], m[2] + self.gust[2])
