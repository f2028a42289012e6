"""`bench drag`: the rotors' linear drag and the body's quadratic drag from steady level legs.

In a steady leg the forces balance. Resolved in the body frame (FRD) with the hub airspeed
v_b = R^T v (still air, the body's rotation negligible), the in-plane part is

    m (R^T (g e_z - a))_xy = k_d W v_bxy + c |v| v_bxy

with W = sum of the rotor speeds (rad/s), k_d the H-force coefficient of each rotor
([aero] h_force_inplane_n_s2_rad_m) and c the quadratic body drag ([drag]
translational_n_s2_m2, which then stands for the parasitic drag too). For a leg along the
nose this is m g tan(tilt) = k_d W v + c v^2 exactly: the H-force lies in the rotor plane,
tilted with the thrust. W comes from the axial balance, the thrust n K_T w^2 (+ the airframe's
translational lift and axial H-force) carrying m (R^T (g e_z - a))_z: thrust known from the
airframe. Projected on the in-plane airspeed's direction and averaged over each leg, the
balance is linear in (k_d, c): least squares over the legs, t-based 95 % intervals; W is
updated from the fit and the fit repeated until it settles (a few rounds).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from ..errors import UserError
from ..sim.airframe import Aero, Airframe
from ..sim.environment import G0_M_S2
from ..sim.frames import dcm_ned_to_frd
from .flightlog import FlightSamples, read_flight

MIN_LEG_S = 3.0          # a steady leg lasts at least this long
MIN_SPEED_M_S = 1.0      # below this the drag is lost in the noise
BLOCK_S = 0.5            # the leg finder's averaging block


@dataclass(frozen=True)
class Leg:
    """One steady level leg: samples [i0, i1) of the flight."""
    i0: int
    i1: int
    t0_s: float
    t1_s: float
    speed_m_s: float          # mean ground speed
    tilt_deg: float           # mean tilt of the body z axis from the vertical


def steady_legs(s: FlightSamples, min_leg_s: float = MIN_LEG_S) -> list[Leg]:
    """Runs of BLOCK_S blocks at a constant velocity (within 0.1 m/s + 3 %), level (|v_d| under
    0.3 m/s + 10 % of the speed), faster than MIN_SPEED_M_S, lasting min_leg_s or more; one block
    trimmed at each end."""
    t, v = s.time_s, s.vel_ned_m_s
    edges = np.searchsorted(t, np.arange(t[0], t[-1] + BLOCK_S, BLOCK_S))
    edges = np.unique(edges[edges < len(t)])
    counts = np.diff(np.append(edges, len(t)))
    vb = np.add.reduceat(v, edges, axis=0) / counts[:, None]
    sp = np.hypot(vb[:, 0], vb[:, 1])
    ok = (sp > MIN_SPEED_M_S) & (np.abs(vb[:, 2]) < 0.3 + 0.1 * sp)
    same = np.r_[False, np.linalg.norm(np.diff(vb, axis=0), axis=1) < 0.1 + 0.03 * sp[1:]]
    legs, k, n_min = [], 0, int(math.ceil(min_leg_s / BLOCK_S)) + 2
    while k < len(edges):
        j = k + 1
        while j < len(edges) and ok[j] and same[j] and ok[k]:
            j += 1
        if ok[k] and j - k >= n_min:
            i0, i1 = int(edges[k + 1]), int(edges[j - 1])          # trimmed
            R33 = np.cos(s.euler_rad[i0:i1, 0]) * np.cos(s.euler_rad[i0:i1, 1])
            legs.append(Leg(i0, i1, float(t[i0]), float(t[i1 - 1]),
                            float(np.mean(np.hypot(v[i0:i1, 0], v[i0:i1, 1]))),
                            float(np.degrees(np.mean(np.arccos(np.clip(R33, -1, 1)))))))
        k = j
    return legs


def _rotor_speed(af: Airframe, f_bz: np.ndarray, v_bz: np.ndarray, vxy: np.ndarray, speed: np.ndarray,
                 c: float) -> np.ndarray:
    """Each rotor's speed w (rad/s, all equal) that carries the axial (body z) balance
    n K_T w^2 + n k_h vxy^2 = m f_bz - n k_z w v_bz - c |v| v_bz (f_b = R^T (g e_z - a), m/s^2)."""
    n = len(af.rotors)
    kt = sum(r.k_thrust for r in af.rotors) / n
    a = af.aero or Aero()
    A = n * kt
    B = n * a.h_force_axial_n_s2_rad_m * v_bz
    C = n * a.translational_lift_n_s2_m2 * vxy * vxy - af.mass_kg * f_bz + c * speed * v_bz
    return (-B + np.sqrt(np.maximum(B * B - 4 * A * C, 0.0))) / (2 * A)


def fit_drag(s: FlightSamples, af: Airframe, path: Path | str = "log", min_leg_s: float = MIN_LEG_S) -> dict:
    """k_d (N/((rad/s)(m/s)), per rotor) and c (N/(m/s)^2) with 95 % intervals from the steady legs."""
    dur = float(s.time_s[-1] - s.time_s[0]) if len(s.time_s) else 0.0
    if len(s.time_s) < 10 or dur < min_leg_s:
        raise UserError(f"{path}: too short: {dur:.1f} s of velocity and attitude, a steady leg needs "
                        f"{min_leg_s:g} s")
    legs = steady_legs(s, min_leg_s)
    if not legs:
        raise UserError(f"{path}: no steady leg: no {min_leg_s:g} s at a constant level speed above "
                        f"{MIN_SPEED_M_S:g} m/s (fly the drag-legs scenario, docs/bench.md)")
    if len(legs) < 3 or max(lg.speed_m_s for lg in legs) < 1.5 * min(lg.speed_m_s for lg in legs):
        raise UserError(f"{path}: {len(legs)} steady leg(s) at " + ", ".join(f"{lg.speed_m_s:.1f}" for lg in legs)
                        + " m/s: need 3 or more, at speeds apart by 1.5x or more, to tell linear from "
                        "quadratic drag")
    Rt = np.array([dcm_ned_to_frd(*e) for e in s.euler_rad])               # (N, 3, 3) NED -> FRD
    acc = np.gradient(s.vel_ned_m_s, s.time_s, axis=0)
    f_ned = np.column_stack([-acc[:, 0], -acc[:, 1], G0_M_S2 - acc[:, 2]])   # g e_z - a, m/s^2
    f_b = np.einsum("nij,nj->ni", Rt, f_ned)
    v_b = np.einsum("nij,nj->ni", Rt, s.vel_ned_m_s)
    vxy = np.hypot(v_b[:, 0], v_b[:, 1])
    speed = np.linalg.norm(s.vel_ned_m_s, axis=1)
    sel = np.concatenate([np.arange(lg.i0, lg.i1) for lg in legs])
    leg_of = np.concatenate([np.full(lg.i1 - lg.i0, k) for k, lg in enumerate(legs)])
    u = v_b[sel, :2] / vxy[sel, None]
    y = af.mass_kg * np.einsum("ni,ni->n", f_b[sel, :2], u)                 # N, along the airspeed
    n_legs, n = len(legs), len(af.rotors)
    mean = lambda a: np.bincount(leg_of, a, n_legs) / np.bincount(leg_of, None, n_legs)
    Y, X2 = mean(y), mean(speed[sel] * vxy[sel])
    c = 0.0
    for _ in range(8):                                # W depends on c through the axial balance
        w = _rotor_speed(af, f_b[sel, 2], v_b[sel, 2], vxy[sel], speed[sel], c)
        X = np.column_stack([mean(n * w * vxy[sel]), X2])
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        if abs(coef[1] - c) <= 1e-12 * max(abs(c), 1e-9):
            break
        c = float(coef[1])
    r = Y - X @ coef
    dof = n_legs - 2
    cov = float(r @ r) / dof * np.linalg.inv(X.T @ X)
    h = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    kd, c, h = float(coef[0]), float(coef[1]), [float(x) for x in h]
    w_h = af.hover_speed_rad_s()
    warnings = []
    if kd < 0 or c < 0:
        warnings.append("a negative coefficient: the legs do not separate the two drags (fly more speeds)")
    return {
        "rotor_drag_n_s2_rad_m": {"value": kd, "ci95": [kd - h[0], kd + h[0]]},
        "body_drag_n_s2_m2": {"value": c, "ci95": [c - h[1], c + h[1]]},
        "linear_drag_at_hover_n_s_m": {"value": n * kd * w_h, "ci95": [n * (kd - h[0]) * w_h, n * (kd + h[0]) * w_h]},
        "hover_speed_rad_s": w_h,
        "legs": [[lg.speed_m_s, lg.tilt_deg, lg.t1_s - lg.t0_s] for lg in legs],
        "legs_columns": ["speed_m_s", "tilt_deg", "duration_s"],
        "residual_rms_n": float(np.sqrt(np.mean(r * r))),
        "source": s.source,
        "notes": ["still air assumed: fly out and back so a steady wind cancels"],
        "warnings": warnings,
    }


def drag_from_log(path: Path, af: Airframe) -> dict:
    """`bench drag LOG`: read any supported log and fit."""
    return fit_drag(read_flight(path), af, path)
