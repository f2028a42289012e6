"""The pilot: scenario files (time-stamped sticks, arming gestures, parameter
changes), an optional altitude-holding throttle hand, and joystick input.

Sticks: roll, pitch, yaw in -1..1 (positive = roll right, nose up, nose right),
throttle 0..1. As receiver pulses (KK-2 channel order aileron, elevator,
throttle, rudder, aux): 1500 +- 500 us, throttle 1000..2000 us.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from .config import ConfigError, Table, data_path, load_toml
from .hil.sticks import Sticks, pulses
from .sim.environment import WindConfig, wind_from_table

GESTURE_S = 1.0     # how long a gesture holds the rudder (the board needs 0.64 s)


@dataclass(frozen=True)
class Step:
    t_s: float
    roll: float | None
    pitch: float | None
    yaw: float | None
    throttle: float | str | None    # number, "hold" (altitude hold) or None (keep)
    target_down_m: float | None
    gesture: str | None
    rc_lost: bool | None


@dataclass(frozen=True)
class ParamChange:
    t_s: float
    name: str
    value: float


@dataclass(frozen=True)
class AltitudeHold:
    kp_1_s: float = 1.0            # climb-rate command per metre of error
    max_rate_m_s: float = 1.0
    kv: float = 0.15               # throttle per m/s of climb-rate error
    ki: float = 0.05               # throttle per (m/s * s)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    duration_s: float
    controller: str                 # kk2, none, pid, lqr, se3 or FILE.py:Class (controllers.py)
    self_level: bool
    thrust_mismatch: tuple[float, ...] | None
    hold: AltitudeHold | None
    steps: tuple[Step, ...]
    params: tuple[ParamChange, ...]
    crash_ends_flight: bool         # after_crash = "stay-down" (default) or "continue"
    expect: tuple                   # ci.expect.Expectation: the [expect] table
    reference: tuple = ()           # control.reference.Piece: [[reference]], or from the hold steps
    wind: WindConfig = WindConfig()  # the [wind] table: mean, gusts, Dryden turbulence
    faults: tuple = ()              # sim.faults.Fault: [[faults]] (docs/faults.md)


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    path = data_path("scenarios", name_or_path)
    t = Table(load_toml(path), path)
    name = t.str("name")
    desc = t.str("description", "")
    dur = t.num("duration_s", positive=True)
    ctrl = t.str("controller")
    if ctrl and ":" not in ctrl:
        from .controllers import NAMES
        if ctrl not in NAMES:
            t.bad("controller", f"must be one of {', '.join(NAMES)} or FILE.py:Class, got {ctrl!r}")
    sl = t.bool("self_level")
    dist = t.sub("disturbance", {})
    mism = dist.vec("thrust_mismatch", default=None) if dist.has("thrust_mismatch") else None
    dist.done()
    hold = None
    if t.has("altitude_hold"):
        h = t.sub("altitude_hold")
        hold = AltitudeHold(h.num("kp_1_s", positive=True), h.num("max_rate_m_s", positive=True),
                            h.num("kv", positive=True), h.num("ki", min=0.0))
        h.done()
    steps = []
    for st in t.subs("step"):
        thr = st.raw("throttle", None)
        if thr is not None and thr != "hold":
            thr = st.num("throttle", min=0.0, max=1.0)
        if thr == "hold" and hold is None:
            st.bad("throttle", '"hold" needs an [altitude_hold] table')
        g = st.str("gesture", None, choices=("arm", "disarm")) if st.has("gesture") else None
        steps.append(Step(st.num("t_s", min=0.0),
                          *(st.num(k, min=-1.0, max=1.0) if st.has(k) else None
                            for k in ("roll", "pitch", "yaw")),
                          thr, st.num("target_down_m") if st.has("target_down_m") else None, g,
                          st.bool("rc_lost") if st.has("rc_lost") else None))
        st.done()
    ts = [s.t_s for s in steps]
    if ts != sorted(ts):
        t.bad("step", "steps must be in time order")
    params = []
    if t.has("param"):
        for pt in t.subs("param"):
            params.append(ParamChange(pt.num("t_s", min=0.0), pt.str("name"), pt.num("value")))
            pt.done()
    after = t.str("after_crash", "stay-down", choices=("stay-down", "continue"))
    from .ci.expect import from_table
    from .control.reference import pieces_from_steps, pieces_from_table
    from .record.metrics import FIGURES
    expect = from_table(t.sub("expect", {}), FIGURES)
    ref = pieces_from_table(t) if t.has("reference") else pieces_from_steps(steps)
    wind = wind_from_table(t.sub("wind", {}))
    from .sim.faults import faults_from_table
    faults = faults_from_table(t) if t.has("faults") else ()
    t.done()
    return Scenario(name, desc, str(path), dur, ctrl, sl, mism, hold, tuple(steps), tuple(params),
                    after == "stay-down", expect, ref, wind, faults)


class ScenarioPilot:
    """Plays a scenario: `sticks(t, truth)` at the sticks rate, `messages(t)` for PARAM_SET."""

    def __init__(self, sc: Scenario, hover_throttle: float, target_system: int = 1):
        self.sc = sc
        self.hover = hover_throttle
        self.i = 0
        self.cur = dict(roll=0.0, pitch=0.0, yaw=0.0, throttle=0.0, target=-2.0, gesture=None,
                        gesture_t=0.0, rc_lost=False)
        self.integral = 0.0
        self.last_t = None
        self.pending = list(sc.params)
        self.target_system = target_system
        from .control.reference import Trajectory
        self.reference = Trajectory(sc.reference).at     # t -> control.api.Reference or None

    def _advance(self, t: float) -> None:
        c = self.cur
        steps = self.sc.steps
        while self.i < len(steps) and steps[self.i].t_s <= t + 1e-9:
            s = steps[self.i]
            for k in ("roll", "pitch", "yaw", "throttle"):
                v = getattr(s, k)
                if v is not None:
                    c[k] = v
            if s.target_down_m is not None:
                c["target"] = s.target_down_m
            if s.gesture is not None:
                c["gesture"], c["gesture_t"] = s.gesture, s.t_s
            if s.rc_lost is not None:
                c["rc_lost"] = s.rc_lost
            self.i += 1

    def sticks(self, t: float, truth) -> Sticks | None:
        self._advance(t)
        c = self.cur
        if c["rc_lost"]:
            return None
        dt = 0.0 if self.last_t is None else t - self.last_t
        self.last_t = t
        yaw, thr = c["yaw"], c["throttle"]
        if c["gesture"] is not None and t - c["gesture_t"] < GESTURE_S:
            yaw = 1.0 if c["gesture"] == "arm" else -1.0
            thr = 0.0
        elif thr == "hold":
            thr = self._hold(dt, truth, c["target"])
        return Sticks(c["roll"], c["pitch"], float(thr), yaw)

    def _hold(self, dt: float, truth, target_down_m: float) -> float:
        """A person on the throttle: climb-rate from height error, throttle from rate error."""
        h = self.sc.hold
        down_m, vd_m_s = truth.pos_ned_m[2], truth.vel_ned_m_s[2]
        rate_cmd = max(-h.max_rate_m_s, min(h.max_rate_m_s, h.kp_1_s * (down_m - target_down_m)))
        err = rate_cmd + vd_m_s                        # climb rate wanted - climb rate
        self.integral = max(-2.0, min(2.0, self.integral + err * dt))
        _, qx, qy, _ = truth.q_ned_frd
        tilt_cos = max(0.5, 1 - 2 * (qx * qx + qy * qy))    # add throttle when tilted
        return max(0.0, min(1.0, (self.hover + h.kv * err + h.ki * self.integral) / tilt_cos))

    pulses = staticmethod(pulses)

    def messages(self, t: float) -> list:
        out = []
        while self.pending and self.pending[0].t_s <= t + 1e-9:
            p = self.pending.pop(0)
            out.append(mavlink.MAVLink_param_set_message(self.target_system, 1, p.name.encode(),
                                                         p.value, mavlink.MAV_PARAM_TYPE_REAL32))
        return out


def parse_axes(spec: str) -> tuple[tuple[int, ...], tuple[bool, ...]]:
    """`--joystick` AXES: "roll,pitch,throttle,yaw" axis numbers, each with an optional
    `r` suffix to reverse it ("0,1,2r,3"). Returns (axes, reversed flags)."""
    items = [a.strip() for a in spec.split(",")]
    try:
        axes = tuple(int(a[:-1] if a.endswith("r") else a) for a in items)
    except ValueError:
        raise ConfigError(f"--joystick {spec!r}: expected axis numbers like 0,1,2,3 "
                          f"(an r after a number reverses that axis)") from None
    if len(axes) != 4 or min(axes) < 0:
        raise ConfigError(f"--joystick {spec!r}: need 4 axis numbers >= 0 (roll, pitch, throttle, yaw)")
    return axes, tuple(a.endswith("r") for a in items)


def sticks_from_axes(values, axes=(0, 1, 2, 3), reverse=(False, False, False, False)) -> Sticks:
    """SDL axis values (-1..1; a stick pushed forward or right reads +1 on most
    transmitters in joystick mode, -1 forward on game pads) as sticks:
      roll  = axis[0]          right = roll right
      pitch = -axis[1]         forward = nose down (pitch is positive nose up)
      throttle = (axis[2] + 1) / 2   -1 (low) .. +1 (high) -> 0..1
      yaw   = axis[3]          right = nose right
    each axis negated first when reversed. Values outside -1..1 are clamped."""
    v = []
    for a, rev in zip(axes, reverse):
        x = float(values[a]) * (-1.0 if rev else 1.0)
        v.append(-1.0 if x < -1.0 else 1.0 if x > 1.0 else x)
    return Sticks(roll=v[0], pitch=-v[1], throttle=(v[2] + 1.0) / 2.0, yaw=v[3])


class JoystickPilot:
    """Sticks from a game controller or a transmitter in joystick mode (SDL through
    pygame, the `joystick` extra); mapping in `sticks_from_axes`. A device that
    vanishes stops the receiver frames (the KK-2 then treats it as signal loss)."""

    def __init__(self, axes=(0, 1, 2, 3), reverse=(False, False, False, False), index: int = 0,
                 device=None):
        if len(axes) != 4:
            raise ConfigError(f"joystick axes: need 4 (roll, pitch, throttle, yaw), got {list(axes)}")
        self.axes, self.reverse = tuple(axes), tuple(reverse)
        self.pg = None
        if device is None:
            try:
                os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
                import pygame
            except ImportError:
                raise ConfigError("joystick input needs pygame: pip install '.[joystick]' "
                                  "(from the checkout; pip install pygame works too)") from None
            pygame.init()
            pygame.joystick.init()
            if pygame.joystick.get_count() <= index:
                raise ConfigError(f"no joystick {index} found (SDL sees {pygame.joystick.get_count()})")
            self.pg = pygame
            device = pygame.joystick.Joystick(index)
        n = device.get_numaxes()
        if max(self.axes) >= n:
            raise ConfigError(f"joystick {device.get_name()!r} has {n} axes (0..{n - 1}); "
                              f"--joystick asked for axis {max(self.axes)}")
        self.js = device

    def sticks(self, t: float, truth) -> Sticks | None:
        if self.pg is not None:
            self.pg.event.pump()
        try:
            values = [self.js.get_axis(a) for a in range(self.js.get_numaxes())]
        except Exception:               # unplugged (SDL raises): receiver silent
            return None
        if len(values) <= max(self.axes):
            return None
        return sticks_from_axes(values, self.axes, self.reverse)

    pulses = staticmethod(ScenarioPilot.pulses)

    def messages(self, t: float) -> list:
        return []

    def reference(self, t: float):
        return None


def pilot_from_args(scenario: str | None, joystick: str | None, airframe) -> tuple[object, float | None]:
    """`--scenario` / `--joystick` of `hil` as (pilot or None, the scenario's duration or None)."""
    if scenario is not None and joystick is not None:
        raise ConfigError("--scenario and --joystick: choose one stick source")
    if joystick is not None:
        return JoystickPilot(*parse_axes(joystick)), None
    if scenario is not None:
        sc = load_scenario(scenario)
        return ScenarioPilot(sc, airframe.speed_to_throttle(airframe.hover_speed_rad_s())), sc.duration_s
    return None, None
