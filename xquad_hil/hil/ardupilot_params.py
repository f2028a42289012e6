"""ArduCopter parameters that fit an airframe, as a .parm file (MAVProxy / Mission Planner,
and arducopter's own `--defaults`), each with the reason it has its value.

ArduPilot's motor model (AP_Motors, Thrust_Linearization): a motor's thrust, as a fraction of
its thrust at MOT_SPIN_MAX, is T(u) = (1 - e) u + e u^2 with e = MOT_THST_EXPO and
u = (a - MOT_SPIN_MIN) / (MOT_SPIN_MAX - MOT_SPIN_MIN), a = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX
- MOT_PWM_MIN) the output. Our rotors: a is the airframe's throttle, speed w(a) from its
throttle curve, thrust K_T w^2. So:

- MOT_PWM_MIN/MAX: the profile's output range (the face maps it to throttle 0..1).
- MOT_SPIN_ARM: the throttle where the curve reaches min_speed_rad_s (any non-zero command
  spins a rotor at least that fast); MOT_SPIN_MIN 0.03 above it (ArduPilot's own advice).
  A curve that stays at speed 0 up to a throttle (a dead band, and min_speed_rad_s 0: ArduPilot's
  built-in model, spin_min 0.15) starts its thrust there, which is what MOT_SPIN_MIN means
  (where ArduPilot's T(u) is 0); MOT_SPIN_ARM is then 0.03 below it.
  MOT_SPIN_MAX the throttle where the curve reaches max_speed_rad_s (thrust stops rising).
- MOT_THST_EXPO: least-squares e of T(u) against our thrust, u in [0, 1].
- MOT_THST_HOVER: T at the throttle whose speed carries the weight (ArduPilot's hover
  throttle is in those thrust units); it still learns it in flight (MOT_HOVER_LEARN).
- MOT_BAT_VOLT_MAX/MIN 0: the JSON wire carries no battery voltage, so no compensation.
- FRAME_CLASS 1 (quad) / FRAME_TYPE 1 (X): the layout the profile's motor order checks.
- ATC_RAT_*: ArduPilot's rate loops output a torque as a thrust fraction; the angular
  acceleration one unit gives is sum_i 0.5 (|arm_i| / max |arm|) T_i arm_i / I (roll, pitch)
  and sum_i 0.5 T_i (K_D / K_T) / I_zz (yaw), T_i a rotor's thrust at MOT_SPIN_MAX. The gains
  ArduPilot's SITL flies its built-in quad with (Tools/autotest copter.parm), in the X layout
  our profile flies (`--model x`, FRAME_TYPE 1), are scaled by that model's figure over ours,
  so each loop has the same gain here (and ArduPilot's own vehicle, `ardupilot-quad`, gets
  ArduPilot's own gains). The built-in's motors follow their command at once (SIM_Motor
  slews the whole range in 7 ms); ours lag it by the time constant tau. Roll and pitch D get
  P x tau more (D/P grows by tau): the derivative's zero then sits on the motor's pole, and
  the loop below the D filter is the built-in's (docs/ardupilot.md).
- PSC_ACCZ_P/I: the vertical acceleration loop outputs thrust; scaled by the built-in model's
  full thrust per mass over ours, for the same reason.
- INS_GYR_CAL 1: ArduPilot's JSON backend turns its boot-time gyro calibration off (an outside
  physics program may not hold the vehicle still); ours rests on its ground contact while
  ArduPilot boots, so it calibrates at boot as a real copter and the built-in model do.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import UserError
from ..sim.airframe import Airframe
from ..sim.environment import G0_M_S2
from .px4_params import Param

REAL32 = 9            # MAV_PARAM_TYPE_REAL32: ArduPilot takes every value as a float
SPIN_MIN_ABOVE_ARM = 0.03


@dataclass(frozen=True)
class BuiltinQuad:
    """ArduPilot's built-in SITL quad (libraries/SITL/SIM_Frame: its default model) in its X
    layout (`--model x`, quad_x_motors), and the gains copter.parm and the firmware give it."""
    mass_kg: float = 3.0
    diagonal_m: float = 0.35
    hover_thrust: float = 0.39               # hoverThrOut: hover thrust, fraction of full
    expo: float = 0.65                       # propExpo
    gains: tuple = (("ATC_RAT_RLL_P", 0.135), ("ATC_RAT_RLL_I", 0.135), ("ATC_RAT_RLL_D", 0.0036),
                    ("ATC_RAT_PIT_P", 0.135), ("ATC_RAT_PIT_I", 0.135), ("ATC_RAT_PIT_D", 0.0036),
                    ("ATC_RAT_YAW_P", 0.3), ("ATC_RAT_YAW_I", 0.02))      # yaw: copter.parm's
    accz: tuple = (("PSC_ACCZ_P", 0.5), ("PSC_ACCZ_I", 1.0))

    def per_unit_rad_s2(self) -> tuple[float, float, float]:
        """Angular acceleration of one unit of roll, pitch, yaw output (rad/s^2). Inertia as
        SIM_Frame estimates it, half the mass on a ring of half the diagonal (SIM_Frame.cpp:603-608);
        each motor a whole diagonal from the centre (SIM_Motor.cpp:185-191), at 45 deg in X, so
        all four act on roll and pitch with factor 0.5 and arm D / sqrt(2); yaw torque
        0.05 D c T(c) per motor (SIM_Motor.cpp:71-72), linearised at hover."""
        r = 0.5 * self.diagonal_m
        ixx, izz = self.mass_kg * 0.25 * r * r, self.mass_kg * 0.5 * r * r
        t_full = self.mass_kg * G0_M_S2 / (4 * self.hover_thrust)
        rp = 4 * 0.5 * t_full * self.diagonal_m / math.sqrt(2) / ixx
        e = self.expo
        c = (-(1 - e) + math.sqrt((1 - e) ** 2 + 4 * e * self.hover_thrust)) / (2 * e)   # T(c) = hover
        slope = (1 - e) + 2 * e * c                                                   # dT/dc
        dtorque_dc = 0.05 * self.diagonal_m * t_full * (self.hover_thrust + c * slope)
        yaw = 4 * (0.5 / slope) * dtorque_dc / izz
        return rp, rp, yaw

    def full_thrust_per_kg(self) -> float:
        return G0_M_S2 / self.hover_thrust


def _rotor_full_thrust(af: Airframe, spin_max: float) -> list[float]:
    w = af.throttle_to_speed(spin_max)
    return [r.k_thrust * min(w, r.max_speed_rad_s) ** 2 for r in af.rotors]


def thrust_expo(af: Airframe, spin_min: float, spin_max: float, n: int = 101) -> float:
    """Least-squares e of (1-e) u + e u^2 to our thrust over its value at spin_max."""
    full = sum(_rotor_full_thrust(af, spin_max))
    num = den = 0.0
    for k in range(n):
        u = k / (n - 1)
        t = sum(_rotor_full_thrust(af, spin_min + (spin_max - spin_min) * u)) / full
        b = u * u - u                     # t - u = e (u^2 - u)
        num += b * (t - u)
        den += b * b
    return min(1.0, max(-1.0, num / den))


def per_unit_rad_s2(af: Airframe, t_full: list[float]) -> tuple[float, float, float]:
    """Our angular acceleration of one unit of roll, pitch, yaw output (rad/s^2), with
    ArduPilot's factors (largest 0.5) and each rotor's thrust at MOT_SPIN_MAX."""
    i = af.inertia_kg_m2
    xs = [abs(r.position_frd_m[0]) for r in af.rotors]
    ys = [abs(r.position_frd_m[1]) for r in af.rotors]
    roll = sum(0.5 * y / max(ys) * t * y for y, t in zip(ys, t_full)) / i[0][0]
    pitch = sum(0.5 * x / max(xs) * t * x for x, t in zip(xs, t_full)) / i[1][1]
    yaw = sum(0.5 * t * r.k_torque / r.k_thrust for r, t in zip(af.rotors, t_full)) / i[2][2]
    return roll, pitch, yaw


def _ceil_cent(u: float) -> float:
    """u rounded up to 0.01 (a float a hair above a whole cent, 0.9500000001, stays 0.95)."""
    return math.ceil(round(100 * u, 6)) / 100


def spin_arm_min(af: Airframe, min_w: float) -> tuple[float, float, str, str]:
    """MOT_SPIN_ARM and MOT_SPIN_MIN (throttle 0..1) with their reasons. Rotors held at
    min_w > 0 for any command spin from the throttle reaching it; a curve at speed 0 up to a
    throttle (min_w 0) makes its first thrust there, ArduPilot's MOT_SPIN_MIN."""
    dead = max((u for u, w in af.throttle_curve if w <= 0.0), default=0.0)
    if min_w <= 0.0 and dead > 0.0:
        spin_min = _ceil_cent(dead)
        return (round(spin_min - SPIN_MIN_ABOVE_ARM, 2), spin_min,
                f"MOT_SPIN_MIN - {SPIN_MIN_ABOVE_ARM}: below it no rotor turns",
                f"the curve's speed is 0 up to throttle {dead:g}: thrust starts there")
    arm = _ceil_cent(af.speed_to_throttle(min_w))
    return (arm, round(arm + SPIN_MIN_ABOVE_ARM, 2), f"throttle reaching min_speed_rad_s {min_w:g}",
            f"MOT_SPIN_ARM + {SPIN_MIN_ABOVE_ARM}")


def derive(af: Airframe, pwm_min: float = 1000, pwm_max: float = 2000, g_m_s2: float = G0_M_S2,
           ref: BuiltinQuad = BuiltinQuad()) -> list[Param]:
    if len(af.rotors) != 4:
        raise UserError(f"airframe {af.name}: ardupilot-params knows the quad X only "
                        f"({len(af.rotors)} rotors)")
    min_w = max(r.min_speed_rad_s for r in af.rotors)
    max_w = min(r.max_speed_rad_s for r in af.rotors)
    arm, spin_min, why_arm, why_min = spin_arm_min(af, min_w)
    spin_max = min(1.0, _ceil_cent(af.speed_to_throttle(max_w)))
    t_full = _rotor_full_thrust(af, spin_max)
    weight = af.mass_kg * g_m_s2
    if weight >= sum(t_full):
        raise UserError(f"airframe {af.name}: {sum(t_full):.2f} N of full thrust cannot lift "
                        f"{weight:.2f} N of weight")
    e = thrust_expo(af, spin_min, spin_max)
    a_hover = af.speed_to_throttle(af.hover_speed_rad_s(g_m_s2))
    u = (a_hover - spin_min) / (spin_max - spin_min)
    hover = (1 - e) * u + e * u * u
    out = [Param("FRAME_CLASS", 1, REAL32, "quad"),
           Param("FRAME_TYPE", 1, REAL32, "X: output 1 front-right, 2 rear-left, 3 front-left, 4 rear-right"),
           Param("MOT_PWM_MIN", pwm_min, REAL32, "the profile's output range"),
           Param("MOT_PWM_MAX", pwm_max, REAL32, ""),
           Param("MOT_SPIN_ARM", arm, REAL32, why_arm),
           Param("MOT_SPIN_MIN", spin_min, REAL32, why_min),
           Param("MOT_SPIN_MAX", spin_max, REAL32, f"throttle reaching max_speed_rad_s {max_w:g}"),
           Param("MOT_THST_EXPO", round(e, 3), REAL32, "fit of (1-e) u + e u^2 to K_T w(u)^2"),
           Param("MOT_THST_HOVER", round(hover, 4), REAL32,
                 f"T at hover throttle {a_hover:.3f} (m g {weight:.3f} N, full {sum(t_full):.3f} N)"),
           Param("MOT_BAT_VOLT_MAX", 0, REAL32, "no battery voltage on the JSON wire: no compensation"),
           Param("MOT_BAT_VOLT_MIN", 0, REAL32, ""),
           Param("INS_GYR_CAL", 1, REAL32, "calibrate the gyros at boot: the vehicle rests on the ground "
                 "(SIM_JSON turns it off)")]
    ours = per_unit_rad_s2(af, t_full)
    theirs = ref.per_unit_rad_s2()
    axis = {"RLL": 0, "PIT": 1, "YAW": 2}
    gains = dict(ref.gains)
    tau = max(r.time_constant_s for r in af.rotors)
    for name, v in ref.gains:
        k = axis[name.split("_")[2]]
        s = theirs[k] / ours[k]
        why = f"{v:g} x {theirs[k]:.1f} / {ours[k]:.1f} rad/s^2 per unit" if name.endswith("_P") else ""
        if name.endswith("_D"):              # lead for the motor's lag: D/P longer by tau
            v += gains[name[:-1] + "P"] * tau
            why = f"(D + P x motor lag {tau:g} s) x the same ratio"
        out.append(Param(name, float(f"{v * s:.4g}"), REAL32, why))
    s = ref.full_thrust_per_kg() / (sum(t_full) / af.mass_kg)
    for name, v in ref.accz:
        out.append(Param(name, round(v * s, 4), REAL32,
                         f"{v:g} x {ref.full_thrust_per_kg():.1f} / {sum(t_full) / af.mass_kg:.1f} m/s^2 "
                         "full thrust per mass" if name.endswith("_P") else ""))
    return out


def for_airframe(airframe: str | Airframe, profile: str = "ardupilot-sitl") -> list[Param]:
    from ..sim.airframe import load_airframe
    from .profiles import load_profile, map_outputs
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    prof = load_profile(profile)
    map_outputs(prof, af)                    # the quad X the profile's motor order needs
    return derive(af, prof.output_min, prof.output_max)


def format_parm(params: list[Param], airframe_name: str) -> str:
    """`NAME VALUE` lines, reasons as comments above them (arducopter --defaults reads it)."""
    lines = [f"# ArduCopter parameters for xquad-hil airframe {airframe_name}",
             "# derived by `xquad-hil ardupilot-params` (see docs/ardupilot.md)"]
    for p in params:
        if p.why:
            lines.append(f"# {p.name}: {p.why}")
        lines.append(f"{p.name} {p.value:.6g}")
    return "\n".join(lines) + "\n"


def read_parm(path) -> list[Param]:
    """A .parm file: `NAME VALUE` or `NAME,VALUE` lines, # comments."""
    from pathlib import Path
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise UserError(f"{path}: {e.strerror}") from None
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        f = line.replace(",", " ").split()
        try:
            name, value = f[0], float(f[1])
        except (IndexError, ValueError):
            raise UserError(f"{path}:{n}: expected 'NAME VALUE'") from None
        if len(name) > 16 or not math.isfinite(value):
            raise UserError(f"{path}:{n}: {name}: name longer than 16 or value not finite")
        out.append(Param(name, value, REAL32))
    return out


__all__ = ["derive", "for_airframe", "format_parm", "read_parm", "BuiltinQuad"]
