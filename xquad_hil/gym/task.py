"""The environments' keywords, checked once into a frozen Task that both envs (single and
vector) read: airframe, scenario and reference, observation and action, rate, episode,
start, noise, wind, domain randomisation, reward and bounds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..config import ConfigError
from ..control.reference import Piece, Trajectory
from ..sim.airframe import Airframe, load_airframe
from ..sim.environment import WindConfig
from . import spaces as S

try:
    from gymnasium.error import Error as _GymError
except ImportError:                      # pragma: no cover - the [gym] extra is missing
    _GymError = Exception

TASKS = ("hover", "track")
TRACKS = ("circle", "figure8", "waypoints")     # Track-v0's own references, when no scenario is given


def track_pieces(kind: str, p0, radius_m: float, speed_m_s: float) -> tuple:
    """Hold p0 (NED m) for 1 s, then a circle or figure eight of radius_m at speed_m_s through
    it, or the corners of a square of side radius_m in turn (control/reference.py's pieces)."""
    n, e, d = p0
    if kind == "waypoints":
        pts = ((n + radius_m, e, d), (n + radius_m, e + radius_m, d), (n, e + radius_m, d), (n, e, d))
        return (Piece(0.0, "hold", (tuple(p0),)), Piece(1.0, "waypoints", pts, speed_m_s=speed_m_s))
    return (Piece(0.0, "hold", (tuple(p0),)), Piece(1.0, kind, radius_m=radius_m, speed_m_s=speed_m_s))
STARTS = ("air", "ground")
RANDOMIZE = ("mass", "inertia", "k_thrust", "motor_tau", "wind_m_s")


class KeywordError(_GymError, ValueError):
    """A bad keyword value of an xquad-hil env: one line naming the keyword."""


@dataclass(frozen=True)
class Task:
    kind: str                              # hover or track
    airframe: Airframe
    pieces: tuple                          # control.reference.Piece: the reference
    t0_s: float                            # the reference's time at the episode's start
    ref_start_ned_m: tuple                 # where the reference starts (control.reference.Trajectory)
    scenario: object                       # pilot.Scenario (start="ground": its flight, as `fly`) or None
    observes: str = "sensors"
    action: str = "ctbr"
    rate_hz: float = 100.0
    episode_s: float = 5.0
    start: str = "air"
    start_spread_m: float = 0.5            # air start: uniform +- this about the reference (NED, m)
    start_tilt_deg: float = 10.0           # and +- this in roll and pitch
    start_yaw_deg: float = 180.0           # and +- this in heading
    noise: bool = True
    wind: WindConfig = WindConfig()
    randomize: dict = field(default_factory=dict)   # name -> +- fraction (wind_m_s: m/s, horizontal)
    reward: S.RewardWeights = S.RewardWeights()
    bounds: S.Bounds = S.Bounds()
    rate_loop: S.RateLoop = S.RateLoop()

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def steps(self) -> int:
        return int(round(self.episode_s * self.rate_hz))

    def reference(self):
        """t (s, the episode's) -> control.api.Reference or None."""
        at = Trajectory(self.pieces, self.ref_start_ned_m).at
        t0 = self.t0_s
        return at if not t0 else (lambda t: at(t + t0))

    def airframe_for(self, rng: np.random.Generator) -> Airframe:
        """The airframe of an episode: the nominal one, randomised by `randomize`'s ranges."""
        r = self.randomize
        af = self.airframe
        if not any(r.get(k, 0.0) for k in ("mass", "inertia", "k_thrust", "motor_tau")):
            return af
        u = rng.uniform(-1.0, 1.0, 4)
        m = 1.0 + r.get("mass", 0.0) * u[0]
        i = 1.0 + r.get("inertia", 0.0) * u[1]
        rot = tuple(replace(x, k_thrust=x.k_thrust * (1.0 + r.get("k_thrust", 0.0) * u[2]),
                            time_constant_s=x.time_constant_s * (1.0 + r.get("motor_tau", 0.0) * u[3]))
                    for x in af.rotors)
        return replace(af, mass_kg=af.mass_kg * m, rotors=rot,
                       inertia_kg_m2=tuple(tuple(v * i for v in row) for row in af.inertia_kg_m2))

    def wind_for(self, rng: np.random.Generator) -> WindConfig:
        """The wind of an episode: the task's, plus a random horizontal mean up to wind_m_s."""
        s = self.randomize.get("wind_m_s", 0.0)
        if not s:
            return self.wind
        sp, az = s * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        m = self.wind.mean_ned_m_s
        return replace(self.wind, mean_ned_m_s=(m[0] + sp * math.cos(az), m[1] + sp * math.sin(az), m[2]))


def _choice(name: str, v, choices) -> str:
    if v not in choices:
        raise KeywordError(f"{name}={v!r}: must be one of {', '.join(map(repr, choices))}")
    return v


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or not math.isfinite(v):
        raise KeywordError(f"{name}={v!r}: must be a positive number")
    return float(v)


@dataclass(frozen=True)
class Keywords:
    """The envs' keywords as given (docs/gym.md), before `make_task` checks them."""
    airframe: object = "paper-x"
    scenario: str | None = None
    observes: str = "sensors"
    action: str = "ctbr"
    rate_hz: float = 100.0
    episode_s: float | None = None
    start: str = "air"
    target_ned_m: tuple = (0.0, 0.0, -2.0)
    start_spread_m: float = 0.5
    start_tilt_deg: float = 10.0
    start_yaw_deg: float = 180.0
    noise: bool = True
    wind: WindConfig | None = None
    randomize: dict | None = None
    reward: dict | None = None
    bounds_m: float = 3.0
    max_tilt_deg: float = 80.0
    max_rate_rad_s: float = 4.0
    kp_rate_1_s: float = 20.0
    track: str = "circle"
    track_radius_m: float = 2.0
    track_speed_m_s: float = 0.5


def task_from(kind: str, kw: dict) -> Task:
    """The Task of an env's keywords; an unknown one named in one line (not Python's TypeError)."""
    import difflib
    known = [f.name for f in fields(Keywords)]
    for k in kw:
        if k not in known:
            near = difflib.get_close_matches(k, known, 1)
            raise KeywordError(f"unknown keyword {k!r}" + (f" (did you mean {near[0]!r}?)" if near else
                                                            f" (keywords: {', '.join(known)})"))
    return make_task(kind, Keywords(**kw))


def make_task(kind: str, kw: Keywords = Keywords()) -> Task:
    """A Task from an env's keywords, each checked (KeywordError: one line naming it)."""
    kind = _choice("task", kind, TASKS)
    try:
        af = kw.airframe if isinstance(kw.airframe, Airframe) else load_airframe(kw.airframe)
    except ConfigError as e:
        raise KeywordError(f"airframe={kw.airframe!r}: {e}") from None
    sc = _scenario(kw.scenario)
    start = _choice("start", kw.start, STARTS)
    pieces, t0, p0, dur = _reference(kind, kw, sc, start)
    randomize = dict(kw.randomize or {})
    for name, v in randomize.items():
        _choice("randomize key", name, RANDOMIZE)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v or (name != "wind_m_s" and v >= 1):
            raise KeywordError(f"randomize[{name!r}]={v!r}: a +- fraction in [0, 1) (wind_m_s: m/s >= 0)")
    try:
        w = S.weights_from(kw.reward or {})
    except ValueError as e:
        raise KeywordError(str(e)) from None
    wind = kw.wind if kw.wind is not None else getattr(sc, "wind", None)   # else the scenario's own, as `fly`
    return Task(kind, af, tuple(pieces), t0, tuple(p0), sc if start == "ground" else None,
                _choice("observes", kw.observes, S.OBSERVES), _choice("action", kw.action, S.ACTIONS),
                _positive("rate_hz", kw.rate_hz),
                _positive("episode_s", kw.episode_s if kw.episode_s is not None else dur),
                start, float(kw.start_spread_m), float(kw.start_tilt_deg), float(kw.start_yaw_deg), bool(kw.noise),
                wind or WindConfig(), randomize, w,
                S.Bounds(_positive("bounds_m", kw.bounds_m), _positive("max_tilt_deg", kw.max_tilt_deg)),
                S.RateLoop(_positive("max_rate_rad_s", kw.max_rate_rad_s), _positive("kp_rate_1_s", kw.kp_rate_1_s)))


def _scenario(name):
    """The pilot.Scenario named, or None."""
    if name is None:
        return None
    from ..pilot import load_scenario
    try:
        sc = load_scenario(name)
    except ConfigError as e:
        raise KeywordError(f"scenario={name!r}: {e}") from None
    if not sc.reference:
        raise KeywordError(f"scenario={name!r}: gives no reference (no [[reference]] nor altitude hold)")
    return sc


def _reference(kind: str, kw: Keywords, sc, start: str):
    """(pieces, the reference's time at the start, where it starts (NED m), the episode's default length)."""
    if sc is not None:
        pieces = sc.reference
    else:
        if len(kw.target_ned_m) != 3:
            raise KeywordError(f"target_ned_m={kw.target_ned_m!r}: expected [north, east, down] (m)")
        p0 = tuple(float(v) for v in kw.target_ned_m)
        pieces = (Piece(0.0, "hold", (p0,), speed_m_s=1.0),) if kind == "hover" else track_pieces(
            _choice("track", kw.track, TRACKS), p0, _positive("track_radius_m", kw.track_radius_m),
            _positive("track_speed_m_s", kw.track_speed_m_s))
    live = [p for p in pieces if p.kind != "off"]
    if start == "ground":
        return pieces, 0.0, (0.0, 0.0, 0.0), sc.duration_s if sc is not None else 10.0
    t0 = live[0].t_s if live else 0.0          # from the reference's first point, in the air, at once
    p0 = live[0].points[0] if live and live[0].points else (0.0, 0.0, -2.0)
    return pieces, t0, p0, sc.duration_s - t0 if sc is not None else 5.0 if kind == "hover" else 10.0
