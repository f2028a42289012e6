"""Helpers for controllers of the slot: control allocation from the airframe's own
geometry (thrust and FRD torques -> rotor speeds -> normalised commands), and the
few rotations a position controller needs. Plain floats; numpy only at start.
"""
from __future__ import annotations

import math

import numpy as np

from ..sim.environment import G0_M_S2

G = G0_M_S2


class Allocation:
    """Rotor commands for a total thrust (N, along -z FRD) and torques (N m, FRD), from each
    rotor's position, spin and coefficients: thrust_i = K_T w_i^2, roll -y_i thrust_i,
    pitch x_i thrust_i, yaw -s_i K_Q w_i^2 (s_i = +1 clockwise from above)."""

    def __init__(self, airframe):
        r = airframe.rotors
        a = np.array([[x.k_thrust for x in r],
                      [-x.position_frd_m[1] * x.k_thrust for x in r],
                      [x.position_frd_m[0] * x.k_thrust for x in r],
                      [-x.spin_dir * x.k_torque for x in r]])
        self.inv = np.linalg.pinv(a).tolist()          # w^2 = inv [T, tx, ty, tz]
        self.wmin = [x.min_speed_rad_s for x in r]
        self.wmax = [x.max_speed_rad_s for x in r]
        self._rows = tuple(zip(self.inv, self.wmin, self.wmax))
        self.to_throttle = airframe.speed_to_throttle
        self.n = len(r)
        self.idle = (0.0,) * self.n                    # every motor stopped
        self.mass_kg = airframe.mass_kg
        self.inertia_diag = [airframe.inertia_kg_m2[i][i] for i in range(3)]   # kg m^2, FRD axes

    def speeds(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        """Rotor speeds (rad/s, airframe order), each within its [min, max]."""
        out = []
        for (a, b, c, d), lo, hi in self._rows:
            w2 = a * thrust_n + b * tx + c * ty + d * tz
            w = math.sqrt(w2) if w2 > 0.0 else 0.0
            out.append(lo if w < lo else hi if w > hi else w)     # min(max(w, lo), hi)
        return out

    def commands(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        """Normalised commands 0..1 (airframe order) through the airframe's throttle curve."""
        return [self.to_throttle(w) for w in self.speeds(thrust_n, tx, ty, tz)]


def dcm(q) -> list[list[float]]:
    """R (FRD -> NED) of a quaternion [w, x, y, z]."""
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def clamp(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v
