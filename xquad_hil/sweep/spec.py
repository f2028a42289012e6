"""The sweep SPEC (strict TOML) and its flight plan.

    name = "roll-gains"            # optional; default: the file's stem
    scenario = "roll-step"         # a shipped scenario or a file (relative to the SPEC)
    airframe = "paper-x"           # optional, default paper-x; a shipped airframe or a file
    seeds = [0, 1, 2]              # optional, default [0]; each combination flies once per seed
    duration_s = 6.0               # optional; the scenario's own length otherwise
    rate_hz = 400                  # optional; the KK-2 profile's sensor rate otherwise
    controller = "pid"             # optional; the scenario's otherwise; a list is an axis:
                                   #   controller = ["kk2", "pid", "my.py:Mine"]
    link = "direct"                # optional, default direct (the controller called in process); mem
    [grid]                         # cartesian product of the lists, in the file's key order
    ROLL_P = [40, 60, 80, 100]     # a KK-2 parameter, as on its PARAM protocol
    "ctrl.kp_pos" = [0.5, 1.0]     # any controller's parameter (every controller flown must have it)
    "airframe.mass_kg" = [1.0, 1.1]
    "airframe.rotors.k_thrust" = [1.1e-5, 1.2e-5]   # every rotor's field
    "wind.gust_sigma_m_s" = [0.0, 2.0]
    "wind.turbulence_sigma_m_s" = [0, 1, 2]       # Dryden turbulence's sigma_w (docs/model.md)
    "sensors.gyro_noise_rad_s" = [0.01, 0.02]
    "fault.motor.efficiency" = [1.0, 0.8, 0.6]   # KIND.KEY of every [[faults]] entry of that kind
    "fault.at_s" = [5.0, 10.0]     # every fault's start (end_s likewise)
    [random]                       # optional: `count` draws instead of the full product;
    count = 20                     #   each draw takes every grid axis from its list and
    seed = 0                       #   every [random.uniform] axis uniformly in [lo, hi]
    [random.uniform]
    "airframe.mass_kg" = [1.0, 1.3]
    [limits]
    wall_s = 60.0                  # optional: a flight still running after this is timed out
    [[faults]]                     # optional: faults every flight flies (docs/faults.md), beside
    kind = "motor"                 #   the scenario's; `sweep --fault` adds more; "fault." axes
    at_s = 5.0                     #   set these (not the scenario's own)
    rotor = 1
    efficiency = 1.0

The scenario and airframe files are read here, once: their *contents* travel
with every task, so a worker on another machine needs no shared folder.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError, Table, data_path, load_toml

AXIS_GROUPS = ("airframe", "wind", "sensors")
CTRL = "ctrl."                 # grid keys of the controller's own parameters
FAULT = "fault."               # grid keys of the SPEC's faults: fault.at_s, fault.KIND.KEY
LINKS = ("direct", "mem")


@dataclass(frozen=True)
class Flight:
    """One row of the plan: grid values (axis -> number) and a seed."""
    index: int                 # position in the plan, the row order of results.csv
    values: tuple[tuple[str, float], ...]
    seed: int
    draw: int | None = None    # random sampling: the draw number (part of the identity)

    @property
    def id(self) -> str:
        """Stable identity (resume matches on it): a hash of values, seed and draw."""
        key = json.dumps({"v": [[k, v] for k, v in self.values], "s": self.seed, "d": self.draw})
        return hashlib.sha1(key.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class Spec:
    path: str
    name: str
    scenario_name: str
    scenario_text: str
    airframe_name: str
    airframe_text: str
    seeds: tuple[int, ...]
    duration_s: float | None
    rate_hz: float | None
    grid: tuple[tuple[str, tuple], ...]      # ("controller", names) first when the SPEC lists several
    random_count: int | None
    random_seed: int
    uniform: tuple[tuple[str, tuple[float, float]], ...]
    wall_s: float | None
    controller: str | None = None            # one controller for every flight (None: the scenario's)
    link: str = "direct"
    faults: tuple = ()                       # sim.faults.Fault: [[faults]] and --fault, every flight's

    @property
    def axes(self) -> list[str]:
        """Every swept axis, in order: grid keys, then uniform-only keys."""
        out = [k for k, _ in self.grid]
        return out + [k for k, _ in self.uniform if k not in out]

    @property
    def fingerprint(self) -> str:
        """What a results folder belongs to: everything that decides the rows."""
        d = dataclasses.asdict(self)
        for k in ("path", "name"):
            d.pop(k)
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def axis_fields() -> dict[str, dict[str, type]]:
    """Numeric fields a grid may set: group -> field -> type."""
    from ..sim.airframe import Airframe, Rotor
    from ..sim.environment import WindConfig
    from ..sim.sensors import SensorConfig

    def numeric(cls, skip=()):
        return {f.name: "float" if f.type == "float | None" else f.type for f in dataclasses.fields(cls)
                if f.name not in skip and f.type in ("float", "int", "float | None", float, int)}
    return {"airframe": numeric(Airframe), "airframe.rotors": numeric(Rotor, ("index", "spin_dir")),
            "wind": numeric(WindConfig), "sensors": numeric(SensorConfig)}


def kk2_param_names() -> list[str]:
    from ..kk2.node import Kk2Node, make_board
    return [n for n, _ in Kk2Node(make_board("kk2")).params()]


def check_axis(t: Table, k: str, fields: dict, kk2: list[str], ctrl_params: dict | None = None,
               faults: tuple = ()) -> str:
    """The axis's value type ("float" or "int"), or a ConfigError naming it.
    ctrl_params: controller name -> its Params field names and types (for `ctrl.NAME`);
    faults: the SPEC's own (for `fault.at_s`, `fault.KIND.KEY`)."""
    if k.startswith(FAULT):
        from ..sim.faults import SCHEMA
        kind, _, name = k[len(FAULT):].rpartition(".")
        if not kind and name not in ("at_s", "end_s"):
            raise t.fail(k, "a fault axis is fault.at_s, fault.end_s or fault.KIND.KEY")
        if kind and (kind not in SCHEMA or name not in SCHEMA[kind][0]):
            raise t.fail(k, f"no fault key {kind}.{name} (docs/faults.md)")
        if not any(not kind or f.kind == kind for f in faults):
            raise t.fail(k, f"the SPEC has no {kind + ' ' if kind else ''}fault to set it on: give one in its "
                         "[[faults]] (or with --fault)")
        return "int" if kind and SCHEMA[kind][0][name] == "rotor" else "float"
    if k.startswith(CTRL):
        name = k[len(CTRL):]
        for c, have in (ctrl_params or {}).items():
            if name not in have:
                raise t.fail(k, f"controller {c} has no parameter {name!r} (have {', '.join(have)})")
        kinds = {have[name] for have in (ctrl_params or {}).values()}
        return "int" if kinds == {int} else "float"
    group, _, field = k.rpartition(".")
    if not group:
        if k not in kk2:
            raise t.fail(k, f"not a KK-2 parameter (have {', '.join(kk2[:6])}, ...); "
                         f"other axes are airframe.<field>, airframe.rotors.<field>, wind.<field>, "
                         f"sensors.<field>")
        return "float"
    if group not in fields:
        raise t.fail(k, f"unknown group {group!r} (use airframe, airframe.rotors, wind, sensors)")
    if field not in fields[group]:
        raise t.fail(k, f"{group} has no number field {field!r} (have {', '.join(fields[group])})")
    return fields[group][field]


def _number_list(t: Table, k: str) -> tuple[float, ...]:
    v = t.raw(k)
    if not isinstance(v, list) or not v:
        raise t.fail(k, f"expected a non-empty list of numbers, got {v!r}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise t.fail(k, f"expected finite numbers, got {x!r}")
    if len(set(v)) != len(v):
        raise t.fail(k, f"duplicate value in {v!r}")
    return tuple(v)


def _resolve(kind: str, value: str, spec_dir: Path) -> tuple[str, str]:
    """(name, text) of a shipped name or a file path (relative to the SPEC's folder)."""
    p = Path(value)
    if (p.suffix or "/" in value) and not p.is_absolute() and (spec_dir / p).exists():
        p = spec_dir / p
    path = data_path(kind, p if p.suffix or "/" in value else value)
    try:
        return p.stem if p.suffix else value, path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None


def load_spec(path: str | Path, cli_faults: tuple = ()) -> Spec:
    """Read and validate a SPEC; a ConfigError names the file and the key. cli_faults:
    `sweep --fault`'s, added to its [[faults]]."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    t = Table(load_toml(path), path)
    name = t.str("name", path.stem)
    files = {}
    for key, kind, default in (("scenario", "scenarios", ...), ("airframe", "airframes", "paper-x")):
        try:
            files[key] = _resolve(kind, t.str(key, default), path.parent)
        except ConfigError as e:
            if str(e).startswith(f"{path}: "):
                raise
            raise t.fail(key, str(e)) from None
    (sc_name, sc_text), (af_name, af_text) = files["scenario"], files["airframe"]
    seeds = tuple(t.raw("seeds", [0]))
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise t.fail("seeds", f"expected a non-empty list of integers >= 0, got {list(seeds)!r}")
    if len(set(seeds)) != len(seeds):
        raise t.fail("seeds", f"duplicate seed in {list(seeds)!r}")
    dur = t.num("duration_s", None, positive=True)
    rate = t.num("rate_hz", None, positive=True)
    fields, kk2 = axis_fields(), kk2_param_names()
    ctrl_raw = t.raw("controller", None)
    controllers = _controllers(t, ctrl_raw, sc_text, path)
    link = t.str("link", "direct", choices=LINKS)
    ctrl_params = {c: _param_kinds(t, c) for c in controllers}
    from ..sim.faults import faults_from_table
    faults = (*(faults_from_table(t) if t.has("faults") else ()), *cli_faults)
    g = t.sub("grid", {})
    grid = [("controller", tuple(ctrl_raw))] if isinstance(ctrl_raw, list) else []
    for k in list(g.data):
        kind = check_axis(g, k, fields, kk2, ctrl_params, faults)
        vals = _number_list(g, k)
        _check_fault_values(g, k, vals, faults)
        if kind == "int" and not all(isinstance(v, int) for v in vals):
            raise g.fail(k, f"expected integers, got {list(vals)!r}")
        grid.append((k, vals))
    g.done()
    count, rseed, uniform = None, 0, []
    if t.has("random"):
        r = t.sub("random")
        count = r.int("count", min=1)
        rseed = r.int("seed", 0, min=0)
        u = r.sub("uniform", {})
        for k in list(u.data):
            if check_axis(u, k, fields, kk2, ctrl_params, faults) == "int":
                raise u.fail(k, "an integer field: sample it from a [grid] list")
            lo, hi = u.vec(k, 2)
            _check_fault_values(u, k, (lo, hi), faults)
            if not lo < hi:
                raise u.fail(k, f"expected [low, high] with low < high, got {[lo, hi]}")
            if k in dict(grid):
                raise u.fail(k, "also a [grid] axis: give it in one place")
            uniform.append((k, (lo, hi)))
        u.done()
        r.done()
    lim = t.sub("limits", {})
    wall = lim.num("wall_s", None, positive=True)
    lim.done()
    t.done()
    spec = Spec(str(path), name, sc_name, sc_text, af_name, af_text, seeds, dur, rate, tuple(grid),
                count, rseed, tuple(uniform), wall, ctrl_raw if isinstance(ctrl_raw, str) else None, link,
                faults)
    _check_files(spec)
    if faults:                         # a rotor the airframe lacks, a battery fault without a pack
        from ..sim.faults import check_faults
        try:
            check_faults(faults, _load(spec, "airframe"))
        except ConfigError as e:
            raise ConfigError(f"{path}: {e}") from None
    return spec


def _check_fault_values(t: Table, k: str, vals, faults) -> None:
    """Each value of a fault axis set on the SPEC's faults, checked as a fault spec is."""
    if not k.startswith(FAULT):
        return
    from ..sim.faults import with_value
    for v in vals:
        try:
            with_value(faults, k[len(FAULT):], v)
        except ConfigError as e:
            raise t.fail(k, str(e).split(": ", 1)[1]) from None


def _controllers(t: Table, raw, sc_text: str, path: Path) -> list[str]:
    """The controllers a SPEC flies: its `controller` (a name or a list), else the scenario's."""
    if raw is None:
        import tomllib
        try:
            raw = tomllib.loads(sc_text).get("controller", "kk2")
        except tomllib.TOMLDecodeError:
            raw = "kk2"                 # the scenario's own check says what is wrong with it
        return [raw] if isinstance(raw, str) else ["kk2"]
    names = raw if isinstance(raw, list) else [raw]
    if not names or not all(isinstance(c, str) and c for c in names):
        raise t.fail("controller", f"expected a controller name or a non-empty list of them, got {raw!r}")
    if len(set(names)) != len(names):
        raise t.fail("controller", f"duplicate controller in {names!r}")
    return names


def _param_kinds(t: Table, ctrl: str) -> dict[str, type]:
    """A controller's parameter names and types (it is loaded here: a bad one fails before any worker)."""
    from ..control import params as P
    from ..controllers import load
    try:
        return {s.name: s.kind for s in P.specs(type(load(ctrl).params))}
    except ConfigError as e:
        raise t.fail("controller", str(e)) from None


def _load(spec: Spec, kind: str):
    """The SPEC's scenario or airframe, loaded from its text; a ConfigError names the SPEC."""
    import tempfile
    from ..pilot import load_scenario
    from ..sim.airframe import load_airframe
    loader, name, text = {"scenario": (load_scenario, spec.scenario_name, spec.scenario_text),
                          "airframe": (load_airframe, spec.airframe_name, spec.airframe_text)}[kind]
    with tempfile.TemporaryDirectory(prefix="xquad-spec-") as d:
        p = Path(d) / f"{name}.toml"
        p.write_text(text)
        try:
            return loader(p)
        except ConfigError as e:
            raise ConfigError(f"{spec.path}: {kind} {name}: {str(e).replace(str(p) + ': ', '')}") from None


def _check_files(spec: Spec) -> None:
    """The scenario and airframe must load here, so a bad file fails before any worker starts."""
    for kind in ("scenario", "airframe"):
        _load(spec, kind)


def expectations(spec: Spec, cli=()) -> tuple:
    """What every flight of the sweep must meet: the scenario's [expect], with `--expect` texts."""
    from ..ci.expect import expectations as combine
    from ..record.metrics import FIGURES
    return combine(_load(spec, "scenario").expect, cli, FIGURES)


def plan(spec: Spec) -> list[Flight]:
    """Every flight, in results.csv order: combinations (or draws) outer, seeds inner."""
    combos: list[tuple[tuple[tuple[str, float], ...], int | None]] = []
    if spec.random_count is None:
        keys = [k for k, _ in spec.grid]
        for vals in itertools.product(*(v for _, v in spec.grid)):
            combos.append((tuple(zip(keys, vals)), None))
    else:
        import numpy as np
        rng = np.random.default_rng(spec.random_seed)
        for d in range(spec.random_count):
            vals = [(k, v[int(rng.integers(len(v)))]) for k, v in spec.grid]
            vals += [(k, float(rng.uniform(lo, hi))) for k, (lo, hi) in spec.uniform]
            combos.append((tuple(vals), d))
    out = []
    for vals, draw in combos:
        for s in spec.seeds:
            out.append(Flight(len(out), vals, s, draw))
    return out
