"""Controllers written for RotorPy, flown unmodified (`--controller rotorpy:MODULE_OR_FILE:Class`):
RotorPy's course pattern, `__init__(quad_params)` and `update(t, state, flat_output)`
returning a dict with `cmd_motor_speeds` (rad/s). Truth-fed.

Its frames stay here and only here. RotorPy's world is z up and its body z up (FLU);
ours NED and FRD. Both map by C = diag(1, -1, -1), a half turn about x (north stays
north, forward stays forward): v_zup = C v_ned, v_flu = C v_frd, R_zup = C R_ned C, so a
quaternion [w, x, y, z] becomes [w, x, -y, -z], written scalar-last [x, -y, -z, w].
A heading psi (north toward east) is -psi about up. A rotor's spin, +1 clockwise seen
from above, is RotorPy's rotor_directions sign (its yaw moment +k_m w^2 about body up).
"""
from __future__ import annotations

import math

import numpy as np

from ..sim.airframe import Aero
from .api import Command, Controller, Inputs, NoParams


def ned_to_zup(v) -> np.ndarray:
    """A world (NED) or body (FRD) vector in RotorPy's z-up frame (or back: C is its own inverse)."""
    return np.array([v[0], -v[1], -v[2]], dtype=float)


zup_to_ned = ned_to_zup


def quat_to_rotorpy(q_ned_frd) -> np.ndarray:
    """[w, x, y, z] body(FRD)-to-NED -> RotorPy's [x, y, z, w] body(FLU)-to-world(z up)."""
    w, x, y, z = q_ned_frd
    return np.array([x, -y, -z, w], dtype=float)


def quat_from_rotorpy(q_xyzw) -> tuple[float, float, float, float]:
    x, y, z, w = q_xyzw
    return (float(w), float(x), float(-y), float(-z))


def quad_params(airframe) -> dict:
    """RotorPy's quad_params for an airframe: mass, inertia, rotors (in airframe order) in its
    body frame, coefficients, its [aero] terms (RotorPy's own: k_d, k_z, k_h, k_flap, c_D per
    body axis, the isotropic [drag] added to each axis), motor lag, speed limits. RotorPy's
    controller gains (kp_att, ...) are not the airframe's: its controllers use their defaults."""
    inertia = np.array(airframe.inertia_kg_m2)
    C = np.diag([1.0, -1.0, -1.0])
    i = C @ inertia @ C
    r0 = airframe.rotors[0]
    for r in airframe.rotors[1:]:
        if (r.k_thrust, r.k_torque, r.time_constant_s) != (r0.k_thrust, r0.k_torque, r0.time_constant_s):
            raise ValueError(f"{airframe.name}: RotorPy takes one k_eta, k_m and tau_m for every rotor")
    a = airframe.aero or Aero()
    c_d = [airframe.drag_n_s2_m2 + c for c in a.parasitic_drag_frd_n_s2_m2]   # diagonal: the same in FLU
    return {
        "mass": airframe.mass_kg,
        "Ixx": i[0, 0], "Iyy": i[1, 1], "Izz": i[2, 2], "Ixy": i[0, 1], "Ixz": i[0, 2], "Iyz": i[1, 2],
        "num_rotors": len(airframe.rotors),
        "rotor_radius": a.rotor_radius_m,     # RotorPy draws with it (it has no ground effect)
        "rotor_pos": {f"r{k + 1}": ned_to_zup(r.position_frd_m) for k, r in enumerate(airframe.rotors)},
        "rotor_directions": np.array([r.spin_dir for r in airframe.rotors], dtype=float),
        "rI": np.zeros(3),
        "c_Dx": c_d[0], "c_Dy": c_d[1], "c_Dz": c_d[2],
        "k_eta": r0.k_thrust, "k_m": r0.k_torque,
        "k_d": a.h_force_inplane_n_s2_rad_m, "k_z": a.h_force_axial_n_s2_rad_m,
        "k_h": a.translational_lift_n_s2_m2, "k_flap": a.flapping_n_m_s2_rad_m,
        "tau_m": r0.time_constant_s,
        "rotor_speed_min": min(r.min_speed_rad_s for r in airframe.rotors),
        "rotor_speed_max": max(r.max_speed_rad_s for r in airframe.rotors),
        "motor_noise_std": 0.0,
    }


def state(truth, rotor_speeds) -> dict:
    """RotorPy's state dict from a VehicleState (z up, scalar-last, FLU rates)."""
    return {"x": ned_to_zup(truth.pos_ned_m), "v": ned_to_zup(truth.vel_ned_m_s),
            "q": quat_to_rotorpy(truth.q_ned_frd), "w": ned_to_zup(truth.omega_frd_rad_s),
            "wind": np.zeros(3), "rotor_speeds": np.array(rotor_speeds, dtype=float)}


def flat_output(ref) -> dict:
    """RotorPy's flat_output from a Reference (jerk, snap and yaw acceleration zero)."""
    return {"x": ned_to_zup(ref.pos_ned_m), "x_dot": ned_to_zup(ref.vel_ned_m_s),
            "x_ddot": ned_to_zup(ref.acc_ned_m_s2), "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3),
            "yaw": -ref.yaw_rad, "yaw_dot": -ref.yaw_rate_rad_s, "yaw_ddot": 0.0}


def adapter_for(cls, spec: str) -> type:
    """A controller of the slot that runs RotorPy controller class `cls`."""

    class RotorPyController(Controller):
        Params = NoParams
        observes = "truth"
        rotorpy_class = cls

        def __init__(self, airframe, rate_hz, params):
            super().__init__(airframe, rate_hz, params)
            self.inner = cls(quad_params(airframe))
            self.to_throttle = airframe.speed_to_throttle
            self.speeds = [0.0] * len(airframe.rotors)     # what it last commanded (rad/s)
            self.idle = [0.0] * len(airframe.rotors)

        def update(self, inp: Inputs) -> Command:
            if inp.ref is None:
                self.speeds = [0.0] * len(self.speeds)
                return Command(self.idle, armed=False)
            out = self.inner.update(inp.t_s, state(inp.truth, self.speeds), flat_output(inp.ref))
            w = [float(x) for x in np.asarray(out["cmd_motor_speeds"], dtype=float).ravel()]
            self.speeds = w
            # a speed to a throttle; NaN or infinity passes through, for the slot to refuse
            return Command([x if not math.isfinite(x) else self.to_throttle(x) if x > 0.0 else 0.0 for x in w])

    RotorPyController.__name__ = RotorPyController.__qualname__ = f"RotorPy{cls.__name__}"
    RotorPyController.update.__qualname__ = f"{cls.__qualname__}.update"
    return RotorPyController
