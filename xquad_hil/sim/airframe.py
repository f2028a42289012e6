"""Airframes: frozen, validated parameters of one quadrotor, loaded from TOML.

Units are in the key names. Rotor positions are FRD body metres from the
centre of mass; rotor indices are the *airframe's* numbering (for paper-x, the
paper's M1..M4). No controller's output numbering appears here: that lives in
firmware profiles.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..config import MISSING, Table, data_path, load_toml
from .battery import LIPO_CELL_CURVE, BatteryConfig
from .environment import G0_M_S2

SPIN = {"cw": 1, "ccw": -1}


@dataclass(frozen=True)
class Rotor:
    """One motor + propeller.

    spin_dir: +1 when it turns clockwise seen from above (spin vector along +z
    body, down), -1 counter-clockwise. A clockwise rotor pushes the body
    counter-clockwise (negative yaw).
    """
    index: int
    position_frd_m: tuple[float, float, float]
    spin_dir: int
    k_thrust: float          # N / (rad/s)^2
    k_torque: float          # N m / (rad/s)^2
    inertia_kg_m2: float     # rotor + propeller about its spin axis
    time_constant_s: float   # first-order lag of speed to command
    min_speed_rad_s: float   # lowest spinning speed for a non-zero command
    max_speed_rad_s: float

    @property
    def azimuth_deg(self) -> float:
        """Direction of the rotor from the centre, deg clockwise from the nose."""
        return math.degrees(math.atan2(self.position_frd_m[1], self.position_frd_m[0]))


@dataclass(frozen=True)
class Aero:
    """The rotors' and the body's aerodynamics beyond K_T w^2 (RotorPy's terms; docs/model.md).

    FRD body frame, SI. v_i is rotor i's hub airspeed, R^T (v - wind) + omega x r_i, and w_i
    its speed (rad/s). Every term is off at 0 (the default).
    """
    h_force_inplane_n_s2_rad_m: float = 0.0   # k_d: H-force -k_d w_i (v_ix, v_iy) at the hub, N/((rad/s)(m/s))
    h_force_axial_n_s2_rad_m: float = 0.0     # k_z: -k_z w_i v_iz along the rotor's axis, N/((rad/s)(m/s))
    flapping_n_m_s2_rad_m: float = 0.0        # k_flap: moment k_flap w_i (v_iy, -v_ix, 0), N m/((rad/s)(m/s))
    translational_lift_n_s2_m2: float = 0.0   # k_h: thrust k_h (v_ix^2 + v_iy^2) added along -z, N/(m/s)^2
    parasitic_drag_frd_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)   # -|v| c_D v_b per body axis
    rotor_radius_m: float = 0.0               # R of Cheeseman-Bennett's ground effect
    ground_effect: bool = False               # thrust / (1 - (R / 4 h_i)^2), h_i the hub's height


AERO_KEYS = ("h_force_inplane_n_s2_rad_m", "h_force_axial_n_s2_rad_m", "flapping_n_m_s2_rad_m",
             "translational_lift_n_s2_m2", "parasitic_drag_frd_n_s2_m2", "rotor_radius_m", "ground_effect")


@dataclass(frozen=True)
class Airframe:
    name: str
    description: str
    source: str
    mass_kg: float
    inertia_kg_m2: tuple[tuple[float, float, float], ...]   # 3x3, body FRD, about the CoM
    rotors: tuple[Rotor, ...]                               # in the airframe's index order
    drag_n_s2_m2: float        # translational drag: F = -c |v_air| v_air (NED, N)
    rot_drag_n_m_s: float      # rotational drag: tau = -c omega (FRD, N m)
    crash_speed_m_s: float     # touch-down faster than this is a crash
    throttle_curve: tuple[tuple[float, float], ...]         # (throttle 0..1, rad/s)
    battery: BatteryConfig | None = None    # [battery]; None: a constant supply (no sag, no drain)
    aero: Aero | None = None   # [aero]: rotor drag, flapping, lift, parasitic drag, ground effect; None: none

    def throttle_to_speed(self, u: float) -> float:
        """Steady rotor speed (rad/s) for a normalised throttle 0..1 (linear interpolation)."""
        c = self.throttle_curve
        if len(c) == 2:                       # the common linear curve
            (u0, w0), (u1, w1) = c
            return w0 if u <= 0.0 else w1 if u >= 1.0 else w0 + (w1 - w0) * u
        if u <= c[0][0]:
            return c[0][1]
        for (u0, w0), (u1, w1) in zip(c, c[1:]):
            if u <= u1:
                return w0 + (w1 - w0) * (u - u0) / (u1 - u0) if u1 > u0 else w1
        return c[-1][1]

    def speed_to_throttle(self, w: float) -> float:
        """Inverse of throttle_to_speed (the lowest throttle reaching speed w)."""
        c = self.throttle_curve
        if len(c) == 2:                       # the common linear curve: the loop's one segment
            (u0, w0), (u1, w1) = c
            return (u0 + (u1 - u0) * (w - w0) / (w1 - w0) if w1 > w0 else u0) if w <= w1 else 1.0
        for (u0, w0), (u1, w1) in zip(c, c[1:]):
            if w <= w1:
                return u0 + (u1 - u0) * (w - w0) / (w1 - w0) if w1 > w0 else u0
        return 1.0

    def hover_speed_rad_s(self, g: float = G0_M_S2) -> float:
        """sqrt(m g / sum K_T): the speed at which equal rotors carry the weight."""
        return math.sqrt(self.mass_kg * g / sum(r.k_thrust for r in self.rotors))


PROP_KEYS = ("k_thrust_n_s2_rad2", "k_torque_n_m_s2_rad2", "rotor_inertia_kg_m2",
             "time_constant_s", "min_speed_rad_s", "max_speed_rad_s")


def _prop(t: Table, k: str, inherit: dict[str, float] | None) -> float:
    if inherit is not None and not t.has(k):
        return inherit[k]
    lo = 0.0 if k in ("min_speed_rad_s", "rotor_inertia_kg_m2") else None   # 0: none (RotorPy, jMAVSim)
    return t.num(k, min=lo) if lo is not None else t.num(k, positive=True)


def load_airframe(name_or_path: str | os.PathLike = "paper-x") -> Airframe:
    """Load a shipped airframe by name (`paper-x`, `paper-table2`) or a TOML path.

    Raises ConfigError (one line, naming file and key) on any problem.
    """
    path = data_path("airframes", name_or_path)
    t = Table(load_toml(path), path)
    name = t.str("name")
    desc = t.str("description", "")
    mass = t.num("mass_kg", positive=True)
    inertia = _inertia(t)
    drag = t.sub("drag")
    drag_lin = drag.num("translational_n_s2_m2", min=0.0)
    drag_rot = drag.num("rotational_n_m_s", min=0.0)
    drag.done()
    crash = t.num("crash_speed_m_s", positive=True)
    prop_t = t.sub("propulsion")
    prop = {k: _prop(prop_t, k, None) for k in PROP_KEYS}
    curve = _curve(prop_t, "throttle_curve")
    prop_t.done()
    if prop["min_speed_rad_s"] >= prop["max_speed_rad_s"]:
        prop_t.bad("min_speed_rad_s", "must be below max_speed_rad_s")
    rotors = []
    for rt in t.subs("rotor"):
        pos = rt.vec("position_frd_m", 3)
        rp = {k: _prop(rt, k, prop) for k in PROP_KEYS}
        rotors.append(Rotor(
            index=rt.int("index", min=0), position_frd_m=pos,
            spin_dir=SPIN[rt.str("spin", choices=tuple(SPIN))],
            k_thrust=rp["k_thrust_n_s2_rad2"], k_torque=rp["k_torque_n_m_s2_rad2"],
            inertia_kg_m2=rp["rotor_inertia_kg_m2"], time_constant_s=rp["time_constant_s"],
            min_speed_rad_s=rp["min_speed_rad_s"], max_speed_rad_s=rp["max_speed_rad_s"]))
        if math.hypot(pos[0], pos[1]) == 0:
            rt.bad("position_frd_m", "a rotor cannot sit on the z axis")
        rt.done()
    battery = _battery(t.sub("battery")) if t.has("battery") else None
    aero = _aero(t.sub("aero")) if t.has("aero") else None
    if len(rotors) < 3:
        raise t.fail("rotor", f"need at least 3 rotors, got {len(rotors)}")
    idx = [r.index for r in rotors]
    if len(set(idx)) != len(idx):
        raise t.fail("rotor", f"duplicate rotor index in {idx}")
    t.done()
    return Airframe(name=name, description=desc, source=str(path), mass_kg=mass,
                    inertia_kg_m2=inertia, rotors=tuple(sorted(rotors, key=lambda r: r.index)),
                    drag_n_s2_m2=drag_lin, rot_drag_n_m_s=drag_rot, crash_speed_m_s=crash,
                    throttle_curve=curve, battery=battery, aero=aero)


def _battery(t: Table) -> BatteryConfig:
    """The [battery] table: cells, capacity_mah, resistance_ohm, esc_efficiency, motor_efficiency and
    an optional cell_curve of [charge %, rest volts] pairs (ArduPilot's LiPo table by default)."""
    curve = LIPO_CELL_CURVE
    if t.has("cell_curve"):
        v = t.raw("cell_curve")
        ok = isinstance(v, list) and len(v) >= 2 and all(
            isinstance(p, list) and len(p) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)
            for p in v)
        if not ok:
            raise t.fail("cell_curve", "expected a list of at least two [charge_pct, volts] pairs")
        curve = tuple((float(a), float(b)) for a, b in v)
        if curve[0][0] <= 0.0 or curve[-1][0] != 100.0:
            raise t.fail("cell_curve", "charge must run from above 0 to 100 %")
        if any(s1 <= s0 or v1 < v0 for (s0, v0), (s1, v1) in zip(curve, curve[1:])) or curve[0][1] <= 0:
            raise t.fail("cell_curve", "charge must increase and volts (> 0) must not decrease")
    cfg = BatteryConfig(cells=t.int("cells", min=1), capacity_mah=t.num("capacity_mah", positive=True),
                        resistance_ohm=t.num("resistance_ohm", min=0.0),
                        esc_efficiency=t.num("esc_efficiency", positive=True, max=1.0),
                        motor_efficiency=t.num("motor_efficiency", positive=True, max=1.0), cell_curve=curve)
    t.done()
    return cfg


def _aero(t: Table) -> Aero:
    """The [aero] section (every key optional, 0 or false when absent)."""
    a = Aero(**{k: t.num(k, 0.0, min=0.0) for k in AERO_KEYS[:4]},
             parasitic_drag_frd_n_s2_m2=t.vec("parasitic_drag_frd_n_s2_m2", 3, (0.0, 0.0, 0.0)),
             rotor_radius_m=t.num("rotor_radius_m", 0.0, min=0.0), ground_effect=t.bool("ground_effect", False))
    if min(a.parasitic_drag_frd_n_s2_m2) < 0.0:
        raise t.fail("parasitic_drag_frd_n_s2_m2", "must be >= 0")
    if a.ground_effect and not a.rotor_radius_m > 0.0:
        raise t.fail("ground_effect", "needs rotor_radius_m > 0")
    t.done()
    return a


_UNIT_INERTIA = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))   # stands in for a bad one


def _inertia(t: Table) -> tuple[tuple[float, float, float], ...]:
    v = t.raw("inertia_kg_m2")
    if v is MISSING:
        return _UNIT_INERTIA
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(r, list) and len(r) == 3 for r in v)
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for r in v for x in r)):
        return t.bad("inertia_kg_m2", "expected a 3x3 list of numbers", _UNIT_INERTIA)
    a = np.array(v, float)
    if not np.all(np.isfinite(a)):
        return t.bad("inertia_kg_m2", "must be finite", _UNIT_INERTIA)
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-15):
        return t.bad("inertia_kg_m2", "must be symmetric", _UNIT_INERTIA)
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0:
        return t.bad("inertia_kg_m2", f"not positive definite (eigenvalues {eig.round(9).tolist()})",
                     _UNIT_INERTIA)
    e1, e2, e3 = sorted(eig)
    if e1 + e2 < e3 * (1 - 1e-9):
        return t.bad("inertia_kg_m2", f"breaks the triangle inequality: principal moments "
                     f"{e1:.6g} + {e2:.6g} < {e3:.6g}", _UNIT_INERTIA)
    return tuple(tuple(float(x) for x in r) for r in a)


def _curve(t: Table, k: str) -> tuple[tuple[float, float], ...]:
    v = t.raw(k)
    if v is MISSING:
        return ((0.0, 0.0), (1.0, 1.0))
    ok = isinstance(v, list) and len(v) >= 2 and all(
        isinstance(p, list) and len(p) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)
        for p in v)
    if not ok:
        raise t.fail(k, "expected a list of at least two [throttle, speed_rad_s] pairs")
    pts = tuple((float(a), float(b)) for a, b in v)
    if pts[0][0] != 0.0 or pts[-1][0] != 1.0:
        raise t.fail(k, "throttle must run from 0.0 to 1.0")
    for (u0, w0), (u1, w1) in zip(pts, pts[1:]):
        if u1 <= u0 or w1 < w0:
            raise t.fail(k, "throttle must increase and speed must not decrease")
    if pts[0][1] < 0:
        raise t.fail(k, "speeds must be >= 0")
    return pts
