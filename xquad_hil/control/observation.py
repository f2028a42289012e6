"""The face of a learned controller on the controller slot: the observation layouts (names,
frames and units declared once) built from the slot's Inputs, and the action mappings with
the "ctbr" inner rate loop. The gym envs (xquad_hil/gym/) observe and act through these, and
a trained policy flown in the slot (control/policy.py) does the same, so the two agree.
Functions take plain floats or numpy arrays with one column per vehicle: one formula for both.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.environment import Home
from .mixing import Allocation

OBSERVES = ("sensors", "truth")
ACTIONS = ("rotors", "ctbr")

# (name, width, unit): the board's sensors as the controller slot gives them (control/api.py), FRD body
# and NED Earth. baro_up_m: pressure altitude above home's altitude. The GPS fix is held from one
# fix to the next (10 Hz, 0.11 s old on delivery, the first 1 s after the start); gps_age_s is the
# time since it arrived, capped at GPS_AGE_MAX_S (also before the first fix, when position and velocity are 0).
SENSOR_FIELDS = (("accel_frd_m_s2", 3, "m/s^2"), ("gyro_frd_rad_s", 3, "rad/s"), ("mag_frd_ga", 3, "G"),
                 ("baro_up_m", 1, "m"), ("gps_pos_ned_m", 3, "m"), ("gps_vel_ned_m_s", 3, "m/s"),
                 ("gps_age_s", 1, "s"))
TRUTH_FIELDS = (("pos_ned_m", 3, "m"), ("vel_ned_m_s", 3, "m/s"), ("q_ned_frd", 4, "1"),
                ("omega_frd_rad_s", 3, "rad/s"))
# the reference (control.api.Reference), after either; none given (a scenario's "off"): all zero
REF_FIELDS = (("ref_pos_ned_m", 3, "m"), ("ref_vel_ned_m_s", 3, "m/s"), ("ref_acc_ned_m_s2", 3, "m/s^2"),
              ("ref_yaw_rad", 1, "rad"))
GPS_AGE_MAX_S = 1.0
HOME_ALT_M = Home().alt_m


def layout(observes: str) -> tuple[tuple[str, int, str], ...]:
    return (SENSOR_FIELDS if observes == "sensors" else TRUTH_FIELDS) + REF_FIELDS


def offsets(observes: str) -> dict[str, int]:
    """Field name -> its first index in the observation."""
    out, k = {}, 0
    for name, w, _ in layout(observes):
        out[name] = k
        k += w
    return out


def size(observes: str) -> int:
    return sum(w for _, w, _ in layout(observes))


def describe(observes: str) -> str:
    """The observation's layout, one field a line with its slice and unit (the space's doc)."""
    out, k = [], 0
    for name, w, unit in layout(observes):
        out.append(f"[{k}:{k + w}] {name} ({unit})")
        k += w
    return "; ".join(out)


ZERO_REF = (0.0,) * 10


def ref_values(ref) -> tuple:
    """A control.api.Reference (or None) as the observation's ten reference values."""
    if ref is None:
        return ZERO_REF
    return (*ref.pos_ned_m, *ref.vel_ned_m_s, *ref.acc_ned_m_s2, ref.yaw_rad)


class SensorHold:
    """The "sensors" observation from the slot's Inputs, holding the last GPS fix
    (the single env and the policy in the slot build theirs with this)."""

    def __init__(self):
        self.fix, self.fix_t = None, None

    def observe(self, inp) -> np.ndarray:
        imu, g = inp.imu, inp.gps
        if g is not None:
            self.fix, self.fix_t = g, inp.t_s
        f = self.fix
        if f is None:
            gps = (0.0,) * 6 + (GPS_AGE_MAX_S,)
        else:
            gps = (*f.pos_ned_m, *f.vel_ned_m_s, min(inp.t_s - self.fix_t, GPS_AGE_MAX_S))
        return np.array((*imu.accel_frd_m_s2, *imu.gyro_frd_rad_s, *imu.mag_frd_ga,
                         imu.baro_alt_m - HOME_ALT_M, *gps, *ref_values(inp.ref)), np.float32)


def observe_truth(inp) -> np.ndarray:
    """The "truth" observation from the slot's Inputs (inp.truth: float32 as on the wire)."""
    s = inp.truth
    return np.array((*s.pos_ned_m, *s.vel_ned_m_s, *s.q_ned_frd, *s.omega_frd_rad_s, *ref_values(inp.ref)),
                    np.float32)


class Observer:
    """observe(inputs) -> the observation vector (float32), for `observes`."""

    def __init__(self, observes: str):
        self.observe = SensorHold().observe if observes == "sensors" else observe_truth


# -- actions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RateLoop:
    """The "ctbr" action's inner loop: action [-1, 1]^4 -> collective thrust (N, along -z FRD)
    (a0 + 1) / 2 x the rotors' full thrust, body-rate set-points a[1:4] x max_rate_rad_s
    (roll, pitch, yaw FRD), and torques J kp_rate_1_s (rate_sp - gyro) (N m, J the inertia's
    diagonal), allocated to the rotors by the airframe's geometry (control/mixing.py)."""
    max_rate_rad_s: float = 4.0
    kp_rate_1_s: float = 20.0


def thrust_max_n(airframe) -> float:
    """Every rotor at full speed: sum K_T w_max^2 (N)."""
    return sum(r.k_thrust * r.max_speed_rad_s ** 2 for r in airframe.rotors)


def ctbr_wrench(action, gyro, thrust_max, j, loop: RateLoop):
    """(thrust N, tau_x, tau_y, tau_z N m) of a "ctbr" action; floats or arrays alike.
    action: 4 values (or rows); gyro: 3 (rad/s FRD); j: the inertia's diagonal (kg m^2)."""
    a0, a1, a2, a3 = action[0], action[1], action[2], action[3]
    k, r = loop.kp_rate_1_s, loop.max_rate_rad_s
    return ((a0 + 1.0) * 0.5 * thrust_max, j[0] * k * (a1 * r - gyro[0]), j[1] * k * (a2 * r - gyro[1]),
            j[2] * k * (a3 * r - gyro[2]))


def rotors_from_action(action):
    """The "rotors" action [-1, 1] -> normalised rotor commands 0..1 (airframe order)."""
    return (action + 1.0) * 0.5


class Actuator:
    """An action -> the controller slot's Command rotors (0..1, airframe order): "rotors"
    directly, "ctbr" through the rate loop (spaces.RateLoop) and the airframe's allocation."""

    def __init__(self, airframe, action: str, loop: RateLoop):
        self.mode, self.loop = action, loop
        self.alloc = Allocation(airframe)
        self.thrust_max = thrust_max_n(airframe)
        self.j = self.alloc.inertia_diag

    def rotors(self, a: list[float], gyro_frd_rad_s) -> list[float]:
        """a: the action, each value within [-1, 1] (`clip`)."""
        if self.mode == "rotors":
            return [rotors_from_action(v) for v in a]
        return self.alloc.commands(*ctbr_wrench(a, gyro_frd_rad_s, self.thrust_max, self.j, self.loop))


def clip(action) -> list[float]:
    """An action as floats within [-1, 1]."""
    return [-1.0 if v < -1.0 else 1.0 if v > 1.0 else v for v in np.asarray(action, np.float32).tolist()]
