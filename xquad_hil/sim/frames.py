"""Attitude conversions. Quaternions [w, x, y, z] rotate FRD body vectors into NED.

Euler angles are ZYX (yaw psi, pitch theta, roll phi), radians. The DCM
returned by `dcm_ned_to_frd` is the paper's eq (1) with its two typos fixed
(docs/model.md): R11 = c(theta) c(psi), R32 = c(phi) s(theta) s(psi) - s(phi) c(psi).
"""
from __future__ import annotations

import math


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_from_quat(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians; pitch clamped at +-90 deg."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def dcm_frd_to_ned(q) -> list[list[float]]:
    """R such that v_ned = R v_frd."""
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def dcm_ned_to_frd(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    """Paper eq (1), corrected: v_frd = R v_ned."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return [[ct * cp, ct * sp, -st],
            [sf * st * cp - cf * sp, sf * st * sp + cf * cp, ct * sf],
            [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]]
