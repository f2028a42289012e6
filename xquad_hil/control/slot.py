"""The slot a controller sits in, whatever its placement (direct or behind a link):
each answer checked (rotor count, finite numbers), a raise turned into a
`ControllerFault` that names the user's file and line and keeps the user's
traceback, loop time against the loop period counted, parameters served by name.
"""
from __future__ import annotations

import inspect
import math
import os
import traceback
from time import perf_counter

from ..errors import UserError
from . import params as P
from .api import Command, OBSERVES

PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class ControllerError(UserError):
    """A controller that cannot be used (import failure, a bad class): one line, and the
    user's traceback in `detail` (printed below it)."""

    def __init__(self, line: str, detail: str = ""):
        super().__init__(line)
        self.detail = detail


class ControllerFault(ControllerError):
    """A controller failed in flight (raised, or answered NaN, infinity or the wrong number
    of rotors): the flight ends in a failsafe."""


def user_frames(tb):
    """The traceback from its first frame outside this package (the user's code on),
    or the whole of it when every frame is ours (a shipped controller's bug)."""
    t = tb
    while t is not None and os.path.abspath(t.tb_frame.f_code.co_filename).startswith(PACKAGE_DIR):
        t = t.tb_next
    return t or tb


def where(tb) -> str:
    """file:line of the deepest frame of a traceback."""
    while tb.tb_next is not None:
        tb = tb.tb_next
    return f"{tb.tb_frame.f_code.co_filename}:{tb.tb_lineno}"


def describe(e: BaseException, tb) -> tuple[str, str]:
    """(file:line: what, the traceback text) of an exception raised in user code."""
    if isinstance(e, SyntaxError) and e.filename:
        return f"{e.filename}:{e.lineno}: SyntaxError: {e.msg}", "".join(traceback.format_exception_only(e))
    return f"{where(tb)}: {type(e).__name__}: {e}", "".join(traceback.format_exception(type(e), e, tb))


def source_of(obj) -> str:
    """file:line where a class or function is defined."""
    try:
        return f"{inspect.getsourcefile(obj)}:{inspect.getsourcelines(obj)[1]}"
    except (OSError, TypeError):
        return getattr(obj, "__qualname__", repr(obj))


class Slot:
    """One controller in its slot. `call(inputs)` -> a checked Command (rotors a list of
    floats in [0, 1], airframe order) or ControllerFault."""

    def __init__(self, controller, n_rotors: int, rate_hz: float):
        self.c = controller
        self.n = n_rotors
        self.period_s = 1.0 / rate_hz
        self.observes = getattr(controller, "observes", "sensors")
        if self.observes not in OBSERVES:
            raise ControllerError(f"{source_of(type(controller))}: {type(controller).__qualname__}.observes "
                                  f"= {self.observes!r}: must be one of {', '.join(OBSERVES)}")
        self.truth_fed = self.observes == "truth"
        self.late = 0                  # loops that took longer than the loop period (wall time)
        self.clamped = 0               # rotor values outside [0, 1], clamped
        self.loops = 0
        self.busy_s = 0.0
        self.last_s = 0.0              # wall time of the last loop

    def call(self, inp) -> Command:
        t0 = perf_counter()
        try:
            cmd = self.c.update(inp)
        except Exception as e:         # the user's bug: their frames, under one line
            line, detail = describe(e, user_frames(e.__traceback__))
            raise ControllerFault(f"controller {line}", detail) from None
        dt = self.last_s = perf_counter() - t0
        self.busy_s += dt
        self.loops += 1
        if dt > self.period_s:
            self.late += 1
        return self.check(cmd)

    def check(self, cmd) -> Command:
        if type(cmd) is not Command and not isinstance(cmd, Command):
            raise self._bad(f"returned {type(cmd).__name__}, not a Command")
        r = cmd.rotors
        if len(r) != self.n:
            raise self._bad(f"returned {len(r)} rotor commands, the airframe has {self.n} rotors")
        try:
            for v in r:
                if not 0.0 <= v <= 1.0:    # False for NaN: the rare case, checked one by one
                    break
            else:
                return cmd
        except TypeError:              # not a number: said below
            pass
        out = []
        for k, v in enumerate(r):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self._bad(f"returned {v!r} for rotor {k + 1} (airframe order)")
            if not 0.0 <= v <= 1.0:
                self.clamped += 1
                v = 0.0 if v < 0.0 else 1.0
            out.append(float(v))
        return cmd._replace(rotors=out)

    def _bad(self, what: str) -> ControllerFault:
        return ControllerFault(f"controller {source_of(type(self.c).update)}: "
                               f"{type(self.c).__qualname__}.update {what}")

    # -- parameters, by name (MAVLink's PARAM protocol, --param, sweep axes) -------------
    def param_list(self) -> list[tuple[str, float]]:
        own = getattr(self.c, "param_list", None)
        return own() if own is not None else P.as_mavlink(self.c.params)

    def set_param(self, name: str, value: float) -> bool:
        own = getattr(self.c, "set_param", None)
        if own is not None:
            return own(name, value)
        new = P.set_mavlink(self.c.params, name, value)
        if new is None:
            return False
        self.c.tune(new)
        return True
