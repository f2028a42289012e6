"""A scenario's position reference for position controllers: NED position, velocity
and acceleration, heading. Pieces start at their `t_s` from where the reference was:

    [[reference]]                      # hold a point (NED, m from the take-off point)
    t_s = 1.5
    kind = "hold"
    pos_ned_m = [0.0, 0.0, -2.0]
    speed_m_s = 1.0                    # optional (default 1): peak speed of the move there
    [[reference]]                      # waypoints in turn, each a minimum-jerk move
    kind = "waypoints"                 # (at rest at each point, peak speed speed_m_s)
    points_ned_m = [[2, 0, -2], [2, 2, -2]]
    [[reference]]                      # a straight leg at constant speed (docs/bench.md,
    kind = "line"                      # the drag legs): from where the reference is to
    to_ned_m = [40.0, 0.0, -5.0]       # to_ned_m, speed eased in and out over ramp_s,
    speed_m_s = 4.0                    # speed_m_s between (ramp_s shortened when the leg is
    ramp_s = 2.0                       # shorter than speed x ramp_s); optional (default 2)
    [[reference]]                      # a circle (or kind = "figure8") started from where
    kind = "circle"                    # the reference is: centre radius_m behind it (-x),
    radius_m = 2.0                     # at speed_m_s, its angular rate eased in over ramp_s
    speed_m_s = 0.5
    ramp_s = 2.0                       # optional (default 2)
    [[reference]]
    kind = "step"                      # jump to pos_ned_m at once (velocity 0)
    [[reference]]
    kind = "off"                       # no reference: position controllers stop the motors
    yaw_deg = 0.0                      # optional on every piece (default 0)

Without [[reference]], a scenario's altitude-hold steps give one: off until the pilot
first holds altitude, then the take-off point at each target height (moves at 1 m/s),
off again when the throttle goes back to a number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .api import Reference

KINDS = ("hold", "waypoints", "line", "circle", "figure8", "step", "off")
ZERO3 = (0.0, 0.0, 0.0)
_new = tuple.__new__       # a Reference without its NamedTuple's Python-level __new__ (each loop)


def min_jerk(p0, p1, t: float, T: float):
    """Rest-to-rest minimum-jerk move p0 -> p1 (NED m) over T s: (pos, vel, acc) at t."""
    if t >= T or T <= 0:
        return tuple(p1), ZERO3, ZERO3
    s = t / T
    f = s ** 3 * (10 - 15 * s + 6 * s * s)
    df = 30 * s * s * (1 - s) ** 2 / T
    ddf = 60 * s * (1 - 3 * s + 2 * s * s) / (T * T)
    a0, a1, a2 = p0
    d0, d1, d2 = p1[0] - a0, p1[1] - a1, p1[2] - a2
    return (a0 + f * d0, a1 + f * d1, a2 + f * d2), (df * d0, df * d1, df * d2), (ddf * d0, ddf * d1, ddf * d2)


def line(p0, p1, t: float, speed: float, ramp_s: float):
    """p0 -> p1 (NED m) at `speed` m/s, the speed eased in and out over ramp_s s with a
    raised cosine (acceleration continuous at the start and the end of each ramp): (pos, vel, acc) at t."""
    d = math.dist(p0, p1)
    T = min(ramp_s, d / speed)                     # a short leg: shorter ramps, the same peak speed
    cruise = d / speed - T                         # each ramp covers speed T / 2
    total = 2 * T + cruise
    if t >= total or d == 0:
        return tuple(p1), ZERO3, ZERO3
    if t < T:
        s = speed * (t / 2 - T / (2 * math.pi) * math.sin(math.pi * t / T))
        ds, dds = speed * (1 - math.cos(math.pi * t / T)) / 2, speed * math.pi / (2 * T) * math.sin(math.pi * t / T)
    elif t < T + cruise:
        s, ds, dds = speed * (t - T / 2), speed, 0.0
    else:
        r = total - t                              # the ramp in, backwards
        s = d - speed * (r / 2 - T / (2 * math.pi) * math.sin(math.pi * r / T))
        ds, dds = speed * (1 - math.cos(math.pi * r / T)) / 2, -speed * math.pi / (2 * T) * math.sin(math.pi * r / T)
    u = [(b - a) / d for a, b in zip(p0, p1)]
    return (tuple(a + s * k for a, k in zip(p0, u)), tuple(ds * k for k in u), tuple(dds * k for k in u))


def line_time(p0, p1, speed: float, ramp_s: float) -> float:
    """Duration of `line` (s)."""
    d = math.dist(p0, p1)
    return d / speed + min(ramp_s, d / speed)


def move_time(p0, p1, speed: float) -> float:
    """Duration of a minimum-jerk move whose peak speed (1.875 x the mean) is `speed`."""
    return 1.875 * math.dist(p0, p1) / speed


@dataclass(frozen=True)
class Piece:
    t_s: float
    kind: str
    points: tuple = ()                  # hold/step: one point; waypoints: several
    speed_m_s: float = 1.0
    radius_m: float = 0.0
    ramp_s: float = 2.0
    yaw_rad: float = 0.0


class Trajectory:
    """`at(t) -> Reference | None` over a scenario's pieces (evaluated in time order)."""

    def __init__(self, pieces: tuple[Piece, ...], start_ned_m=ZERO3):
        self.pieces = pieces
        self._plan = []                 # (piece, where the reference was at its start, moves)
        p = tuple(start_ned_m)
        for i, pc in enumerate(pieces):
            moves, t0, p_start = [], pc.t_s, p
            if pc.kind in ("hold", "waypoints"):
                for q in pc.points:
                    T = move_time(p, q, pc.speed_m_s)
                    moves.append((t0, p, q, T))
                    p, t0 = q, t0 + T
            elif pc.kind == "line":
                q = pc.points[0]
                moves.append((t0, p, q, line_time(p, q, pc.speed_m_s, pc.ramp_s)))
                p = q
            elif pc.kind == "step":
                p = pc.points[0]
            elif pc.kind in ("circle", "figure8") and i + 1 < len(pieces):
                p = self._loop(pc, p_start, pieces[i + 1].t_s - pc.t_s).pos_ned_m
            self._plan.append((pc, p_start, moves))
        self._i, self._t_last, self._last = -1, None, None

    def at(self, t: float) -> Reference | None:
        if t == self._t_last:            # the controller's and the tracking figures' look-up
            return self._last
        ref = self._at(t)
        self._t_last, self._last = t, ref
        return ref

    def _at(self, t: float) -> Reference | None:
        plan, i = self._plan, self._i    # the piece under way at the last look-up (-1: none)
        if self._t_last is not None and t < self._t_last:
            i = -1                       # time went back: from the first piece again
        while i + 1 < len(plan) and plan[i + 1][0].t_s <= t + 1e-9:
            i += 1
        self._i = i
        if i < 0:
            return None
        pc, p_start, moves = plan[i]
        if pc.kind == "off":
            return None
        if pc.kind == "step":
            return Reference(tuple(pc.points[0]), ZERO3, ZERO3, pc.yaw_rad, 0.0)
        if pc.kind in ("circle", "figure8"):
            return self._loop(pc, p_start, t - pc.t_s)
        if pc.kind == "line":
            t0, p0, p1, _ = moves[0]
            p, v, a = line(p0, p1, max(t - t0, 0.0), pc.speed_m_s, pc.ramp_s)
            return _new(Reference, (p, v, a, pc.yaw_rad, 0.0))
        for t0, p0, p1, T in reversed(moves):
            if t >= t0 - 1e-9:
                p, v, a = min_jerk(p0, p1, t - t0, T)
                return _new(Reference, (p, v, a, pc.yaw_rad, 0.0))
        return Reference(tuple(p_start), ZERO3, ZERO3, pc.yaw_rad, 0.0)

    @staticmethod
    def _loop(pc: Piece, p0, tau: float) -> Reference:
        """A circle (or figure eight) through p0, its angle's rate eased in over ramp_s."""
        r, w = pc.radius_m, pc.speed_m_s / pc.radius_m
        T = pc.ramp_s
        if tau < T:
            th = w * (tau / 2 - T / (2 * math.pi) * math.sin(math.pi * tau / T))
            dth = w * (1 - math.cos(math.pi * tau / T)) / 2
            ddth = w * math.pi / (2 * T) * math.sin(math.pi * tau / T)
        else:
            th, dth, ddth = w * (tau - T / 2), w, 0.0
        c, s = math.cos(th), math.sin(th)
        if pc.kind == "circle":            # centre r behind p0 (-x): p0 + r (cos - 1, sin)
            x, y = r * (c - 1), r * s
            dx, dy = -r * s, r * c                      # d/dtheta
            ddx, ddy = -r * c, -r * s
        else:                              # Gerono's lemniscate through p0: (r sin, r sin cos)
            x, y = r * s, r * s * c
            dx, dy = r * c, r * (c * c - s * s)
            ddx, ddy = -r * s, -4 * r * s * c
        pos = (p0[0] + x, p0[1] + y, p0[2])
        vel = (dx * dth, dy * dth, 0.0)
        acc = (ddx * dth * dth + dx * ddth, ddy * dth * dth + dy * ddth, 0.0)
        return Reference(pos, vel, acc, pc.yaw_rad, 0.0)


def pieces_from_table(t) -> tuple[Piece, ...]:
    """[[reference]] tables (config.Table views) -> pieces, strictly."""
    out = []
    for rt in t.subs("reference"):
        kind = rt.str("kind", choices=KINDS)
        ts = rt.num("t_s", min=0.0)
        yaw = math.radians(rt.num("yaw_deg", 0.0))
        kw = {}
        if kind in ("hold", "step"):
            kw["points"] = (rt.vec("pos_ned_m", 3),)
        elif kind == "line":
            kw["points"] = (rt.vec("to_ned_m", 3),)
        elif kind == "waypoints":
            pts = rt.raw("points_ned_m")
            if not isinstance(pts, list) or not pts:
                raise rt.fail("points_ned_m", "expected a non-empty list of [n, e, d] points")
            kw["points"] = tuple(_point(rt, p) for p in pts)
        if kind in ("circle", "figure8"):
            kw["radius_m"] = rt.num("radius_m", positive=True)
        if kind in ("circle", "figure8", "line"):
            kw["ramp_s"] = rt.num("ramp_s", 2.0, positive=True)
        if kind in ("hold", "waypoints"):
            kw["speed_m_s"] = rt.num("speed_m_s", 1.0, positive=True)
        elif kind in ("circle", "figure8", "line"):
            kw["speed_m_s"] = rt.num("speed_m_s", positive=True)
        out.append(Piece(ts, kind, yaw_rad=yaw, **kw))
        rt.done()
    if [p.t_s for p in out] != sorted(p.t_s for p in out):
        raise t.fail("reference", "pieces must be in time order")
    return tuple(out)


def _point(rt, p) -> tuple[float, float, float]:
    if not (isinstance(p, list) and len(p) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)):
        raise rt.fail("points_ned_m", f"expected [n, e, d] points of finite numbers, got {p!r}")
    return tuple(float(x) for x in p)


def pieces_from_steps(steps) -> tuple[Piece, ...]:
    """The reference a scenario's altitude-hold steps imply (see the module docstring)."""
    out, holding, target = [], False, -2.0
    for s in steps:
        if s.target_down_m is not None:
            target = s.target_down_m
        was = holding
        if s.throttle == "hold":
            holding = True
        elif s.throttle is not None:
            holding = False
        if holding and (not was or s.target_down_m is not None):
            out.append(Piece(s.t_s, "hold", ((0.0, 0.0, target),)))
        elif was and not holding:
            out.append(Piece(s.t_s, "off"))
    return tuple(out)
