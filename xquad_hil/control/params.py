"""A controller's parameters: one frozen dataclass, the one source for its TOML
file (`--controller-params FILE`), its `--param NAME=VALUE` options, its MAVLink
parameters and a sweep's `ctrl.NAME` grid keys.

    @dataclass(frozen=True)
    class Params:
        kp_roll: float = param(6.0, min=0.0, max=50.0, unit="1/s")
        hold_gps: bool = param(True)

Types are float, int and bool (a MAVLink parameter is a float32; a bool is 0 or 1).
Names are at most 16 characters (MAVLink's param_id).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError, load_toml, near_miss

TYPES = {"float": float, "int": int, "bool": bool, float: float, int: int, bool: bool}
MAX_NAME = 16


def param(default, *, min: float | None = None, max: float | None = None, unit: str = ""):
    """A parameter field with its range (inclusive) and unit."""
    return dataclasses.field(default=default, metadata={"min": min, "max": max, "unit": unit})


@dataclass(frozen=True)
class Spec:
    name: str
    kind: type                 # float, int or bool
    default: object
    min: float | None
    max: float | None
    unit: str


def specs(cls) -> list[Spec]:
    """The declared parameters of a Params dataclass, in declaration order."""
    if not (dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen):
        raise TypeError(f"{cls!r}: a controller's Params must be a frozen dataclass")
    out = []
    for f in dataclasses.fields(cls):
        kind = TYPES.get(f.type)
        if kind is None:
            raise TypeError(f"{cls.__qualname__}.{f.name}: type {f.type!r} (use float, int or bool)")
        if len(f.name) > MAX_NAME:
            raise TypeError(f"{cls.__qualname__}.{f.name}: longer than {MAX_NAME} characters "
                            f"(a MAVLink parameter name)")
        if f.default is dataclasses.MISSING:
            raise TypeError(f"{cls.__qualname__}.{f.name}: needs a default")
        md = f.metadata
        out.append(Spec(f.name, kind, f.default, md.get("min"), md.get("max"), md.get("unit", "")))
    return out


def _check(s: Spec, v, where: str):
    """v as the field's type, or a ConfigError naming `where`."""
    if s.kind is bool:
        if isinstance(v, bool):
            return v
        if isinstance(v, (int, float)) and v in (0, 1):
            return bool(v)
        raise ConfigError(f"{where}: expected true or false, got {v!r}")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be finite, got {v!r}")
    if s.kind is int:
        if v != int(v):
            raise ConfigError(f"{where}: expected an integer, got {v!r}")
        v = int(v)
    else:
        v = float(v)
    if s.min is not None and v < s.min or s.max is not None and v > s.max:
        lo = "-inf" if s.min is None else f"{s.min:g}"
        hi = "inf" if s.max is None else f"{s.max:g}"
        raise ConfigError(f"{where}: must be in [{lo}, {hi}]{' ' + s.unit if s.unit else ''}, got {v!r}")
    return v


def build(cls, values: dict, source: str, base=None):
    """Params from `values` (name -> value) over `base` (default: the declared defaults);
    an unknown name, wrong type or out-of-range value is one ConfigError naming source and name."""
    by_name = {s.name: s for s in specs(cls)}
    out, problems, guess = {}, [], False
    for k, v in values.items():
        s = by_name.get(k)
        if s is None:
            near = near_miss(k, by_name)
            guess |= near is None
            problems.append(f"{k}: unknown parameter of {cls.__qualname__}"
                            + (f" (did you mean {near}?)" if near else ""))
            continue
        try:
            out[k] = _check(s, v, k)
        except ConfigError as e:
            problems.append(str(e))
    if problems:
        have = f" ({cls.__qualname__} has {', '.join(by_name) or 'none'})" if guess else ""
        raise ConfigError(f"{source}: " + (problems[0] if len(problems) == 1 else
                                          f"{len(problems)} problems: " + "; ".join(problems)) + have)
    return dataclasses.replace(base if base is not None else cls(), **out)


def load_file(cls, path: str | Path, base=None):
    """Params from a TOML file of `name = value` lines."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    return build(cls, load_toml(path), str(path), base)


def parse_assignment(text: str) -> tuple[str, object]:
    """`NAME=VALUE` (VALUE a number, true or false) -> (name, value)."""
    name, eq, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not eq or not name:
        raise ConfigError(f"--param {text!r}: expected NAME=VALUE")
    if value in ("true", "false"):
        return name, value == "true"
    try:
        return name, float(value) if any(c in value for c in ".eEni") else int(value)
    except ValueError:
        raise ConfigError(f"--param {text!r}: VALUE must be a number, true or false") from None


def as_mavlink(params) -> list[tuple[str, float]]:
    """(name, value as float) of each parameter, declaration order."""
    return [(s.name, float(getattr(params, s.name))) for s in specs(type(params))]


def set_mavlink(params, name: str, value: float):
    """A PARAM_SET: the new Params, or None when the name is unknown or the value out of range."""
    s = {x.name: x for x in specs(type(params))}.get(name)
    if s is None or not math.isfinite(value):
        return None
    if s.kind is int:
        value = round(value)
    try:
        return build(type(params), {name: value}, "PARAM_SET", params)
    except ConfigError:
        return None
