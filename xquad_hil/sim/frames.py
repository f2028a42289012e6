"""Attitude conversions. Quaternions [w, x, y, z] rotate FRD body vectors into NED.

Euler angles are ZYX (yaw psi, pitch theta, roll phi), radians. The DCM
returned by `dcm_ned_to_frd` is the paper's eq (1) with its two typos fixed
(docs/model.md): R11 = c(theta) c(psi), R32 = c(phi) s(theta) s(psi) - s(phi) c(psi).
"""
from __future__ import annotations

import math


def quat_from_euler(roll: float, pitch: float, yaw: float, trig=math) -> tuple[float, float, float, float]:
    """[w, x, y, z] of ZYX Euler angles (rad); floats, or arrays with trig=numpy."""
    cr, sr = trig.cos(roll / 2), trig.sin(roll / 2)
    cp, sp = trig.cos(pitch / 2), trig.sin(pitch / 2)
    cy, sy = trig.cos(yaw / 2), trig.sin(yaw / 2)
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
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = dcm_frd_to_ned_rows(*q)
    return [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]


def dcm_frd_to_ned_rows(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """dcm_frd_to_ned's nine elements, row by row, as one flat tuple (the hot loop's form)."""
    xx, yy, zz = x * x, y * y, z * z
    xy, wz, xz, wy, yz, wx = x * y, w * z, x * z, w * y, y * z, w * x
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),      # float literals: the
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),      # interpreter's fast
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))      # path, the same bits


def dcm_ned_to_frd(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    """Paper eq (1), corrected: v_frd = R v_ned."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return [[ct * cp, ct * sp, -st],
            [sf * st * cp - cf * sp, sf * st * sp + cf * cp, ct * sf],
            [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]]
