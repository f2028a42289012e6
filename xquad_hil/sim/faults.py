"""Fault specs: what fails, when, and how much (docs/faults.md). A scenario's `[[faults]]`
tables and `--fault "KIND key=value ... at=T"` strings both become `Fault`s here, checked
key by key: a bad one is one line naming it (ConfigError, exit 2), before a flight starts.
Applying them to the simulator is sim/injection.py's.
"""
from __future__ import annotations

import math
import shlex
from dataclasses import dataclass
from typing import Any, Mapping

from ..config import ConfigError, Table

# Value types of a fault's keys.
FLAG, SHARE, NONNEG, POS, ROTOR, VEC3, FACTOR = "flag", "share", "nonneg", "pos", "rotor", "vec3", "factor"

# Per kind: its keys and their types, and the groups of which exactly one key must be given
# (the fault's mode). Units are in the key names; shares run 0..1; factors are >= 1.
SCHEMA: dict[str, tuple[dict[str, str], tuple[str, ...]]] = {
    "motor": ({"rotor": ROTOR, "efficiency": SHARE, "stop": FLAG, "stuck_rad_s": NONNEG},
              ("efficiency", "stop", "stuck_rad_s")),
    "propeller": ({"rotor": ROTOR, "thrust_loss": SHARE, "vibration_m_s2": NONNEG}, ()),
    "battery": ({"cell_failed": FLAG, "capacity_lost": SHARE}, ("cell_failed", "capacity_lost")),
    "gps": ({"loss": FLAG, "glitch_ned_m": VEC3, "jamming": FLAG, "degraded": FACTOR},
            ("loss", "glitch_ned_m", "jamming", "degraded")),
    "imu": ({"accel_bias_m_s2": VEC3, "gyro_bias_rad_s": VEC3, "noise": FACTOR, "accel_clip_m_s2": POS,
             "gyro_clip_rad_s": POS, "vibration_m_s2": NONNEG}, ()),
    "baro": ({"drift_m_s": NONNEG, "freeze": FLAG}, ("drift_m_s", "freeze")),
    "mag": ({"field_frd_ga": VEC3}, ()),
    "link": ({"drop": SHARE, "latency_s": NONNEG}, ()),
}
REQUIRED = {"motor": ("rotor",), "propeller": ("rotor",), "mag": ("field_frd_ga",)}
KINDS = tuple(SCHEMA)


@dataclass(frozen=True)
class Fault:
    """One scheduled fault: its kind, start and end (simulated s; end None: to the flight's end)
    and its values by key (SCHEMA's types: bool, float, int rotor index, 3-tuple)."""
    kind: str
    at_s: float
    end_s: float | None
    values: tuple[tuple[str, Any], ...]

    def get(self, key: str, default: Any = None) -> Any:
        for k, v in self.values:
            if k == key:
                return v
        return default

    @property
    def label(self) -> str:
        """`motor rotor=2 efficiency=0.7`: the fault as --fault writes it, without its times."""
        parts = [self.kind]
        for k, v in self.values:
            parts.append(k if v is True else f"{k}={','.join(f'{x:g}' for x in v)}" if isinstance(v, tuple)
                         else f"{k}={v:g}")
        return " ".join(parts)

    def window(self) -> str:
        return f"at {self.at_s:g} s" + (f" to {self.end_s:g} s" if self.end_s is not None else "")

    def as_dict(self) -> dict:
        """For `fly --json` and sweeps' results."""
        return {"kind": self.kind, "at_s": self.at_s, "end_s": self.end_s,
                **{k: list(v) if isinstance(v, tuple) else v for k, v in self.values}}


def _value(kind: str, key: str, typ: str, v: Any, fail) -> Any:
    """One value checked against its type; fail(key, why) raises."""
    if typ == FLAG:
        if v is not True:
            raise fail(key, f"is a switch: write it alone (or true), got {v!r}")
        return True
    if typ == VEC3:
        if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(_finite(x) for x in v)):
            raise fail(key, f"expected three numbers (x,y,z), got {v!r}")
        return tuple(float(x) for x in v)
    if not _finite(v):
        raise fail(key, f"expected a finite number, got {v!r}")
    x = float(v)
    if typ == ROTOR:
        if x != int(x) or x < 0:
            raise fail(key, f"expected a rotor index, got {v!r}")
        return int(x)
    lo, hi = {SHARE: (0.0, 1.0), NONNEG: (0.0, math.inf), POS: (0.0, math.inf), FACTOR: (1.0, math.inf)}[typ]
    if not lo <= x <= hi or (typ == POS and x == 0.0):
        rng = {SHARE: "0..1", NONNEG: ">= 0", POS: "> 0", FACTOR: ">= 1"}[typ]
        raise fail(key, f"must be {rng}, got {v!r}")
    return x


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def make_fault(kind: Any, values: Mapping[str, Any], fail) -> Fault:
    """A Fault from a kind and its raw values (with at_s and optional end_s); fail(key, why)
    returns the ConfigError that names the key."""
    if kind not in SCHEMA:
        raise fail("kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    keys, modes = SCHEMA[kind]
    if "at_s" not in values:
        raise fail("at_s", "missing key (when the fault starts, s)")
    at = values["at_s"]
    if not _finite(at) or at < 0:
        raise fail("at_s", f"must be a time >= 0 s, got {at!r}")
    end = values.get("end_s")
    if end is not None and (not _finite(end) or end <= at):
        raise fail("end_s", f"must be a time after at_s ({at:g} s), got {end!r}")
    out = []
    for k, v in values.items():
        if k in ("at_s", "end_s"):
            continue
        if k not in keys:
            raise fail(k, f"unknown key for a {kind} fault (keys: {', '.join(keys)})")
        out.append((k, _value(kind, k, keys[k], v, fail)))
    given = [k for k, _ in out]
    for k in REQUIRED.get(kind, ()):
        if k not in given:
            raise fail(k, f"missing key (a {kind} fault needs {', '.join(REQUIRED[kind])})")
    chosen = [k for k in modes if k in given]
    if modes and len(chosen) != 1:
        raise fail(chosen[1] if len(chosen) > 1 else "kind",
                   f"a {kind} fault takes exactly one of {', '.join(modes)}"
                   + (f", got {', '.join(chosen)}" if chosen else ""))
    if not modes and len(given) == len(REQUIRED.get(kind, ())) < len(keys):
        raise fail("kind", f"a {kind} fault needs at least one of "
                   f"{', '.join(k for k in keys if k not in REQUIRED.get(kind, ()))}")
    return Fault(kind, float(at), None if end is None else float(end), tuple(out))


def faults_from_table(t: Table, name: str = "faults") -> tuple[Fault, ...]:
    """A `[[faults]]` array of a scenario, a flight spec or a sweep: each table has kind, at_s,
    optional end_s and its keys."""
    out = []
    for ft in t.subs(name):
        values = {k: ft.raw(k) for k in list(ft.data) if k != "kind"}
        out.append(make_fault(ft.raw("kind", None), values, ft.fail))
    return tuple(out)


def parse_fault(text: str) -> Fault:
    """`--fault "motor rotor=2 efficiency=0.7 at=5 end=9"`: KIND, then key=value words (a bare word
    is a switch; x,y,z a vector; at/end are at_s/end_s)."""
    def fail(k, why):
        return ConfigError(f"--fault {text!r}: {k}: {why}")
    try:
        words = shlex.split(text)
    except ValueError as e:
        raise ConfigError(f"--fault {text!r}: {e}") from None
    if not words:
        raise fail("kind", f"missing (one of {', '.join(KINDS)})")
    values: dict[str, Any] = {}
    for w in words[1:]:
        k, eq, v = w.partition("=")
        k = {"at": "at_s", "end": "end_s"}.get(k, k)
        if not k or (eq and not v):
            raise fail(w, "expected key=value or a switch")
        if k in values:
            raise fail(k, "given twice")
        values[k] = _word(v) if eq else True
    return make_fault(words[0], values, fail)


def _word(v: str) -> Any:
    """A --fault value: a number, x,y,z numbers, true/false, or the word itself."""
    parts = v.split(",")
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        return {"true": True, "false": False}.get(v, v)
    return nums if len(parts) > 1 else nums[0]


def check_faults(faults, airframe, *, lockstep_link: bool = False) -> None:
    """Before a flight: each rotor a fault names must be one of the airframe's, a battery fault
    needs a [battery], and a link's dropped sensor messages need real time or the direct
    placement (a lockstep link waits for each one). One line otherwise."""
    have = [r.index for r in airframe.rotors]
    for f in faults:
        if lockstep_link and f.get("drop"):
            raise ConfigError(f"fault {f.label} {f.window()}: drop: a lockstep link waits for every sensor "
                              "message; fly it with --realtime, or --link direct")
        r = f.get("rotor")
        if r is not None and r not in have:
            raise ConfigError(f"fault {f.label} {f.window()}: rotor: {airframe.name} has no rotor {r} "
                              f"(its rotors: {', '.join(map(str, have))})")
        if f.kind == "battery" and airframe.battery is None:
            raise ConfigError(f"fault {f.label} {f.window()}: kind: {airframe.name} has no [battery] "
                              "(an airframe with one: paper-x-3s)")


def with_value(faults, key: str, value) -> tuple[Fault, ...]:
    """A sweep axis on the flight's faults: `at_s` or `end_s` moves every fault; `KIND.KEY` sets
    KEY on every fault of KIND (`motor.efficiency`). One line naming the axis when no fault has
    that kind, the kind has no such key, or the value is out of its range."""
    def fail(k, why):
        return ConfigError(f"fault.{key}: {k}: {why}")
    kind, _, name = key.rpartition(".")
    out, hit = [], False
    for f in faults:
        if kind and f.kind != kind:
            out.append(f)
            continue
        hit = True
        values = {"at_s": f.at_s, **({"end_s": f.end_s} if f.end_s is not None else {}), **dict(f.values)}
        if name in SCHEMA[f.kind][1] and name not in values:      # another mode of the kind: it replaces
            for m in SCHEMA[f.kind][1]:
                values.pop(m, None)
        values[name] = value
        out.append(make_fault(f.kind, values, fail))
    if not hit:
        raise fail(kind or "at_s", f"the flight has no {kind + ' ' if kind else ''}fault to set it on")
    return tuple(out)
