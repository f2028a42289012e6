"""One flight, described: `FlightSpec`, a frozen dataclass read from strict TOML (config.py)
and written back as TOML (`xquad-hil fly --print-spec`, `--spec FILE.toml`). `fly`, the
command line, a sweep's worker, the `xquad_fly` fixture and `perf` each build one and hand it
to `fly.fly`. The format, key by key: docs/flight-spec.md.

    seed = 0
    expect = ["max_tilt_deg<15"]   # --expect: added to the scenario's [expect]
    [scenario]                     # file: a shipped name or a path; duration_s, joystick optional
    [airframe]                     # file; [airframe.override]: fields set (a sweep's grid values)
    [controller]                   # name (absent: the scenario's), params_file; [controller.params]
    [link]                         # kind; gcs, flightgear: URLs
    [pacing]                       # realtime, speed (absent: as fast as it goes), rate_hz, timeout_s
    [wind]                         # sim.environment.WindConfig's fields (absent: the scenario's [wind])
    [sensors]                      # sim.sensors.SensorConfig's fields (absent: the profile's GPS)
    [logging]                      # dir (absent: nothing written), rerun, spawn
    [[faults]]                     # kind, at_s, end_s, its keys (docs/faults.md): beside the scenario's

Adding a section: a frozen dataclass of plain fields (str, float, int, bool, a tuple of
numbers, or one of those or None: absent in TOML), a field of FlightSpec holding it, and a
row of SECTIONS: `plain(TheClass)`. A section that is not a plain table, such as the faults'
list of tables (`[[faults]]`, a tuple of frozen dataclasses), gives its own
`read(document_table, name)` (`document_table.subs(name)` hands it one Table per fault) and
`write(value)` (a list of dicts: written as `[[name]]` tables) in its row instead. Paths are
as given: relative ones are read from the working folder.
"""
from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .config import ConfigError, Table, load_toml
from .sim.environment import TURBULENCE, WindConfig
from .sim.sensors import SensorConfig

LINKS = ("udp", "tcp", "serial", "mem", "direct")


def _opt(default=None, **checks):
    """A field with its checks for the reader: min, max, positive, choices."""
    return field(default=default, metadata=checks)


@dataclass(frozen=True)
class ScenarioSpec:
    """[scenario]: what the pilot does and for how long."""
    file: str = "hover"                       # a shipped name or a TOML path
    duration_s: float | None = _opt(positive=True)   # None: the scenario's own length
    joystick: str | None = None               # "roll,pitch,throttle,yaw" axes: a game controller flies


@dataclass(frozen=True)
class AirframeSpec:
    """[airframe]: the vehicle (its mass, rotors and aerodynamics are in its file)."""
    file: object = "paper-x"                  # a shipped name or a TOML path (in Python: an Airframe too)
    override: tuple[tuple[str, float], ...] = ()   # [airframe.override]: field -> value, rotors.FIELD for every rotor


@dataclass(frozen=True)
class ControllerSpec:
    """[controller]: who flies, with which parameters."""
    name: str | None = None                   # kk2, none, pid, lqr, se3, FILE.py:Class, ...; None: the scenario's
    params_file: str | None = None            # a TOML file of NAME = VALUE, applied first
    params: tuple[tuple[str, object], ...] = ()   # [controller.params]: NAME = VALUE (number or bool), then these


@dataclass(frozen=True)
class LinkSpec:
    """[link]: where the controller runs and who else watches."""
    kind: str = _opt("udp", choices=LINKS)
    gcs: str | None = None                    # a ground station's URL, e.g. udpout://127.0.0.1:14550
    flightgear: str | None = None             # FlightGear's URL, e.g. udpout://127.0.0.1:5502


@dataclass(frozen=True)
class PacingSpec:
    """[pacing]: the step rate and how fast simulated time runs against the wall clock."""
    realtime: bool = False                    # real time (default: lockstep)
    speed: float | None = _opt(positive=True, max=1000.0)   # lockstep, simulated s per wall s; None: max
    rate_hz: float | None = _opt(positive=True, max=2000.0)  # sensor and loop rate; None: the profile's
    timeout_s: float | None = _opt(positive=True)            # wall-clock limit of the flight


@dataclass(frozen=True)
class LoggingSpec:
    """[logging]: what the flight writes."""
    dir: str = "logs"                         # run folder; "": nothing written (no tlog, no .rrd)
    rerun: bool = True                        # the .rrd recording beside the .tlog
    spawn: bool = False                       # also stream live to a Rerun viewer


@dataclass(frozen=True)
class FlightSpec:
    """Everything a flight is. Built with `FlightSpec.of(...)`, `load_spec(path)`,
    `with_keys({...})`; never changed in place."""
    seed: int = 0
    expect: tuple[str, ...] = ()              # "max_tilt_deg<15", ...: added to the scenario's [expect]
    scenario: ScenarioSpec = ScenarioSpec()
    airframe: AirframeSpec = AirframeSpec()
    controller: ControllerSpec = ControllerSpec()
    link: LinkSpec = LinkSpec()
    pacing: PacingSpec = PacingSpec()
    wind: WindConfig | None = None            # None: the scenario's [wind] (still air without one)
    sensors: SensorConfig | None = None       # None: defaults, GPS at the controller profile's rate and delay
    logging: LoggingSpec = LoggingSpec()
    faults: tuple = ()                        # sim.faults.Fault: [[faults]], flown beside the scenario's

    @classmethod
    def of(cls, scenario: str = "hover", controller: str | None = None, **keywords) -> "FlightSpec":
        """A spec from the flat names `fly` took before (KEYWORDS: link="mem", seed=3, ...)."""
        unknown = sorted(set(keywords) - set(KEYWORDS))
        if unknown:
            raise TypeError(f"FlightSpec.of: unknown keyword {unknown[0]!r} (known: {', '.join(KEYWORDS)})")
        params = {**dict(keywords.pop("kk2_params", None) or {}), **dict(keywords.pop("params", None) or {})}
        if "log_dir" in keywords and keywords["log_dir"] is None:
            keywords["log_dir"] = ""
        keys = {KEYWORDS[k]: v for k, v in keywords.items()}
        keys["scenario.file"] = scenario
        if controller is not None:
            keys["controller.name"] = controller
        if params:
            keys["controller.params"] = params
        return cls().with_keys(keys)

    def with_keys(self, keys: dict, source: str = "the flight's options") -> "FlightSpec":
        """This spec with dotted keys set ("link.kind": "mem", "controller.params": {...},
        "wind": WindConfig(...)), checked as a file's would be. None removes a key."""
        d = to_dict(self)
        for k, v in keys.items():
            *path, last = k.split(".")
            node = d
            for p in path:
                node = node.setdefault(p, {})
            write = SECTIONS.get(last, (None, None))[1] if not path else None
            if write is not None and isinstance(v, tuple):
                v = write(v)                        # a list section (faults): its TOML tables
            elif dataclasses.is_dataclass(v) and not isinstance(v, type) and last != "file":
                v = to_dict(v)
            elif isinstance(v, Path):
                v = str(v)
            if v is None:
                node.pop(last, None)
            else:
                node[last] = dict(v) if isinstance(v, dict) else list(v) if isinstance(v, tuple) else v
        return from_dict(d, source)


# The keyword names of `FlightSpec.of` (and of `fly` before the spec) -> the spec's keys.
KEYWORDS = {"controller": "controller.name", "link": "link.kind", "realtime": "pacing.realtime",
            "airframe": "airframe.file", "seed": "seed", "log_dir": "logging.dir", "recorder": "logging.rerun",
            "spawn": "logging.spawn", "rate_hz": "pacing.rate_hz", "duration_s": "scenario.duration_s",
            "flightgear": "link.flightgear", "joystick": "scenario.joystick", "params": "controller.params",
            "kk2_params": "controller.params", "wind": "wind", "sensors": "sensors", "gcs": "link.gcs",
            "speed": "pacing.speed", "expect": "expect", "timeout_s": "pacing.timeout_s",
            "controller_params": "controller.params_file", "faults": "faults"}


# -- reading ---------------------------------------------------------------------------

def _read_value(t: Table, k: str, kind, checks: dict):
    """One plain field of a section, by its annotated type."""
    args = typing.get_args(kind)
    if type(None) in args:                          # X | None: absent is None
        kind = next(a for a in args if a is not type(None))
        args = typing.get_args(kind)
    if kind is bool:
        return t.bool(k)
    if kind is int:
        return t.int(k, **checks)
    if kind is float:
        return t.num(k, **checks)
    if kind is str:
        return t.str(k, choices=checks.get("choices"))
    if typing.get_origin(kind) is tuple and args and args[-1] is Ellipsis and args[0] is str:
        v = t.raw(k)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise t.fail(k, f"expected a list of strings, got {v!r}")
        return tuple(v)
    if typing.get_origin(kind) is tuple:
        return t.vec(k, None if args[-1] is Ellipsis else len(args))
    raise TypeError(f"{k}: no reader for {kind!r}")    # a section's author adds one


def read_plain(cls, t: Table, limits: dict | None = None):
    """A section whose fields are all plain (see the module's docstring); absent keys take
    the dataclass's defaults. `limits`: checks for fields that carry none (sim's configs)."""
    hints, kw = typing.get_type_hints(cls), {}
    for f in dataclasses.fields(cls):
        if t.has(f.name):
            checks = {**(limits or {}).get(f.name, {}), **f.metadata}
            kw[f.name] = _read_value(t, f.name, hints[f.name], checks)
    t.done()
    return cls(**kw)


def _read_pairs(t: Table, k: str, numbers_only: bool, nested: str | None = None) -> tuple:
    """A sub-table of NAME = VALUE (a number, or true/false unless numbers_only); one level
    of `nested.NAME` keys allowed (airframe.override's rotors.FIELD)."""
    if not t.has(k):
        return ()
    sub, out = t.sub(k), []
    for name, v in sub.data.items():
        if nested is not None and name == nested and isinstance(v, dict):
            out += [(f"{nested}.{n}", x) for n, x in _read_pairs(sub, nested, numbers_only)]
            continue
        if isinstance(v, bool) and numbers_only or not isinstance(v, (int, float)) or \
                (isinstance(v, float) and not math.isfinite(v)):
            raise sub.fail(name, f"expected {'a number' if numbers_only else 'a number, true or false'}, "
                                 f"got {v!r}")
        sub.raw(name)
        out.append((name, v))
    sub.done()
    return tuple(out)


def _read_airframe(t: Table) -> AirframeSpec:
    from .sim.airframe import Airframe, Rotor
    f = t.raw("file", "paper-x")
    if not isinstance(f, (str, Airframe)):
        raise t.fail("file", f"expected a string (a shipped name or a path), got {f!r}")
    allowed = {**_numeric(Airframe), **{f"rotors.{n}": k for n, k in _numeric(Rotor, ("index", "spin_dir")).items()}}
    override = []
    for name, v in _read_pairs(t, "override", numbers_only=True, nested="rotors"):
        if name not in allowed:
            raise ConfigError(f"{t.file}: {t.key('override.' + name)}: unknown key "
                              f"(an airframe's number: {', '.join(sorted(allowed))})")
        if allowed[name] is int and not isinstance(v, int):
            raise ConfigError(f"{t.file}: {t.key('override.' + name)}: expected an integer, got {v!r}")
        override.append((name, allowed[name](v)))
    t.done()
    return AirframeSpec(f, tuple(override))


def _numeric(cls, skip=()) -> dict[str, type]:
    """The number fields of a dataclass: name -> float or int."""
    kinds = {"float": float, "int": int, float: float, int: int}
    return {f.name: kinds[f.type] for f in dataclasses.fields(cls) if f.name not in skip and f.type in kinds}


def _read_controller(t: Table) -> ControllerSpec:
    name = t.str("name") if t.has("name") else None
    params_file = t.str("params_file") if t.has("params_file") else None
    params = _read_pairs(t, "params", numbers_only=False)
    t.done()
    return ControllerSpec(name, params_file, params)


_NONNEG = {"min": 0.0}
SENSOR_LIMITS = {f.name: _NONNEG for f in dataclasses.fields(SensorConfig)} | \
    {"gps_rate_hz": {"positive": True}, "gps_pos_tau_s": {"positive": True}}
WIND_LIMITS = {"gust_sigma_m_s": _NONNEG, "gust_tau_s": {"positive": True}, "turbulence": {"choices": TURBULENCE},
               "turbulence_sigma_m_s": _NONNEG}


def plain(cls, limits: dict | None = None, read=None) -> tuple:
    """A SECTIONS row for a table: read(document, name) by `read(table)` (default: its
    dataclass's plain fields), written from its fields (write None)."""
    read = read or (lambda t: read_plain(cls, t, limits))
    return (lambda doc, name: read(doc.sub(name)), None)


def _read_faults(doc: Table, name: str) -> tuple:
    """[[faults]]: the spec's own faults (sim.faults), one table each."""
    from .sim.faults import faults_from_table
    return faults_from_table(doc, name)


def _write_faults(faults) -> list[dict]:
    return [{k: v for k, v in f.as_dict().items() if v is not None} for f in faults]


# name -> (read(document table, name) -> value, write(value) -> dict or list of dicts, or None:
# from the dataclass's fields).
SECTIONS = {
    "scenario": plain(ScenarioSpec),
    "airframe": plain(AirframeSpec, read=_read_airframe),
    "controller": plain(ControllerSpec, read=_read_controller),
    "link": plain(LinkSpec),
    "pacing": plain(PacingSpec),
    "wind": plain(WindConfig, WIND_LIMITS),
    "sensors": plain(SensorConfig, SENSOR_LIMITS),
    "logging": plain(LoggingSpec),
    "faults": (_read_faults, _write_faults),
}


def from_dict(d: dict, source: str) -> FlightSpec:
    """A FlightSpec from a TOML document's dict; ConfigError names `source` and the key."""
    t = Table(d, source)
    kw = {}
    if t.has("seed"):
        kw["seed"] = t.int("seed", min=0, max=2 ** 32 - 1)
    if t.has("expect"):
        kw["expect"] = _read_value(t, "expect", tuple[str, ...], {})
    for name, (read, _) in SECTIONS.items():
        if t.has(name):
            kw[name] = read(t, name)
    t.done()
    return FlightSpec(**kw)


def load_spec(path: str | Path) -> FlightSpec:
    """A flight spec file (`fly --spec FILE.toml`)."""
    return from_dict(load_toml(Path(path)), str(path))


# -- writing ---------------------------------------------------------------------------

def to_dict(obj) -> dict:
    """A spec (or one of its sections) as the TOML document's dict: None left out, pairs
    as tables, tuples as lists."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        write = SECTIONS.get(f.name, (None, None))[1] if isinstance(obj, FlightSpec) else None
        if v is None:
            continue
        if write is not None:
            if v != ():                          # no faults: no [[faults]]
                out[f.name] = write(v)
        elif dataclasses.is_dataclass(v) and not isinstance(v, type) and f.name != "file":
            out[f.name] = to_dict(v)
        elif f.name in ("params", "override"):
            if v:                                # none: no table (absent is the same)
                out[f.name] = _nest(v)
        elif isinstance(v, tuple):
            out[f.name] = [list(x) if isinstance(x, tuple) else x for x in v]
        else:
            out[f.name] = v
    return out


def _nest(pairs) -> dict:
    out: dict = {}
    for k, v in pairs:
        head, dot, rest = k.partition(".")
        if dot:
            out.setdefault(head, {})[rest] = v
        else:
            out[k] = v
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else "inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"a flight spec cannot hold {type(v).__name__} {v!r} as TOML "
                      f"(an airframe built in Python has no file: write it out first)")


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _write_table(lines: list, name: str, d: dict, header: str = "[{}]") -> None:
    """A table's keys, then its sub-tables, then its lists of tables ([[name]])."""
    if name:
        lines.append("\n" + header.format(name))
    lines += [f"{_key(k)} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict) and not _tables(v)]
    for k, v in d.items():
        if isinstance(v, dict):
            _write_table(lines, f"{name}.{_key(k)}" if name else _key(k), v)
    for k, v in d.items():
        if _tables(v):
            for x in v:
                _write_table(lines, f"{name}.{_key(k)}" if name else _key(k), x, "[[{}]]")


def to_toml(spec: FlightSpec) -> str:
    """The spec as a TOML document that `load_spec` reads back to an equal spec."""
    lines = ["# xquad-hil flight spec (docs/flight-spec.md): xquad-hil fly --spec FILE.toml"]
    _write_table(lines, "", to_dict(spec))
    return "\n".join(lines) + "\n"


# -- what a flight is built from ---------------------------------------------------------

def airframe_of(spec: AirframeSpec):
    """The Airframe a spec names, its overrides applied (rotors.FIELD: every rotor's)."""
    from .sim.airframe import Airframe, load_airframe
    af = spec.file if isinstance(spec.file, Airframe) else load_airframe(spec.file)
    rotors = {k[len("rotors."):]: v for k, v in spec.override if k.startswith("rotors.")}
    plain = {k: v for k, v in spec.override if not k.startswith("rotors.")}
    if rotors:
        af = dataclasses.replace(af, rotors=tuple(dataclasses.replace(r, **rotors) for r in af.rotors))
    if plain:
        af = dataclasses.replace(af, **plain)
    return af
