"""CSV reading for bench files: header names carry units; errors name file, line, column.

A thrust-stand export (RCbenchmark/Tyto) carries many more columns than a fit
needs (servos, accelerometers, powers, efficiencies, vibration): columns a
step does not use are ignored and listed, never parsed. Of two speed columns
the optical one is the rotor's own speed and wins; an electrical speed is the
commutation rate, which is the rotor speed times the pole pairs unless the
stand already divided by them (`motor_poles` says it did not).
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config import ConfigError
from ..sim.environment import G0_M_S2


class BenchError(ConfigError):
    """Bad bench input: one line naming file (and line and column where known)."""


# quantity -> {unit: factor to SI}
UNITS = {
    "speed": {"rpm": 2 * math.pi / 60, "rad/s": 1.0, "rad_s": 1.0, "hz": 2 * math.pi, "rps": 2 * math.pi},
    "thrust": {"n": 1.0, "g": G0_M_S2 * 1e-3, "gf": G0_M_S2 * 1e-3, "kgf": G0_M_S2, "kg": G0_M_S2},
    "torque": {"n·m": 1.0, "n m": 1.0, "nm": 1.0, "n_m": 1.0, "n.m": 1.0, "n*m": 1.0},
    "throttle": {"1": 1.0, "frac": 1.0, "%": 0.01, "pct": 0.01, "percent": 0.01},
    "pwm": {"us": 1.0, "µs": 1.0, "μs": 1.0},
    "time": {"s": 1.0, "ms": 1e-3},
    "voltage": {"v": 1.0},
    "current": {"a": 1.0},
    "angle": {"rad": 1.0, "deg": math.pi / 180},
}
ALIASES = {   # words seen in column names of common thrust-stand exports (RCbenchmark/Tyto, ...)
    "speed": ("speed", "rpm", "omega"), "thrust": ("thrust",), "torque": ("torque",),
    "pwm": ("esc signal", "pwm", "esc_us", "signal"), "throttle": ("throttle", "command"),
    "time": ("time", "t_s", "t"), "voltage": ("voltage",), "current": ("current",),
    "angle": ("angle", "theta"),
}


@dataclass(frozen=True)
class Column:
    name: str
    quantity: str
    factor: float        # multiply the raw value to get SI
    index: int


def _unit_of(name: str) -> str | None:
    n = name.lower().strip()
    m = re.search(r"\(([^)]*)\)|\[([^]]*)\]", n)
    if m:
        return (m.group(1) or m.group(2)).strip()
    for q in UNITS.values():
        for u in sorted(q, key=len, reverse=True):
            if n.endswith("_" + u) or n.endswith(" " + u):
                return u
    if n in ("rpm",):
        return "rpm"
    for sep in ("_", " "):
        if sep in n:
            return n.rsplit(sep, 1)[1] or None       # "speed_furlong": an (unknown) unit
    return None


def _speed_kind(name: str) -> str:
    n = name.lower()
    return "optical" if "optical" in n else "electrical" if "electrical" in n else "speed"


def classify(name: str, path: Path, col: int, strict: bool = True) -> Column | None:
    """The quantity and SI factor a header names; None when it names none we know.

    With strict=False a recognised quantity with an unknown unit is also None
    (the column is then ignored rather than refused)."""
    n = name.lower().strip()
    for q, words in ALIASES.items():
        if any(n == w or n.startswith(w + "_") or n.startswith(w + " ") or n.startswith(w + "(")
               or (w in n and q in ("speed", "thrust", "torque", "pwm")) for w in words):
            u = _unit_of(name)
            if u is None:
                if q == "throttle":
                    u = "1"
                elif not strict:
                    return None
                else:
                    raise BenchError(f"{path}: line 1, column {col + 1} ({name!r}): no unit; "
                                     f"name it like {q}_{next(iter(UNITS[q]))}")
            u = u.replace("rev/min", "rpm")
            if u not in UNITS[q]:
                if not strict:
                    return None
                raise BenchError(f"{path}: line 1, column {col + 1} ({name!r}): unknown unit {u!r} for "
                                 f"{q} (use {', '.join(UNITS[q])})")
            return Column(name, q, UNITS[q][u], col)
    return None


@dataclass
class BenchTable:
    """Columns by quantity in SI, plus what was left out and why."""
    data: dict[str, list[float]]
    columns: dict[str, str]                           # quantity -> header used
    ignored: list[str] = field(default_factory=list)  # headers not used
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def __getitem__(self, q: str) -> list[float]:
        return self.data[q]

    def __contains__(self, q: str) -> bool:
        return q in self.data

    def get(self, q: str, default=None):
        return self.data.get(q, default)


def check_poles(motor_poles: int | None) -> None:
    if motor_poles is not None and (motor_poles < 2 or motor_poles % 2):
        raise BenchError(f"--motor-poles {motor_poles}: a motor has an even number of magnet poles "
                         f"(2, 4, ... 14 for a typical outrunner)")


def _parse(path: Path, rows: list[list[str]], header: list[str], c: Column) -> list[float]:
    out = []
    for ln, row in enumerate(rows[1:], start=2):
        raw = row[c.index].strip()
        try:
            v = float(raw)
        except ValueError:
            raise BenchError(f"{path}: line {ln}, column {c.index + 1} ({c.name!r}): "
                             f"not a number: {raw!r}") from None
        if not math.isfinite(v):
            raise BenchError(f"{path}: line {ln}, column {c.index + 1} ({c.name!r}): {raw}")
        out.append(v * c.factor)
    return out


def _pick_speed(path: Path, speeds: dict[str, list[float]], names: dict[str, str],
                motor_poles: int | None, tab: BenchTable) -> list[float] | None:
    """One rotor speed (rad/s) from optical / electrical / plain speed columns."""
    pairs = motor_poles / 2 if motor_poles else None
    if "electrical" in speeds and pairs:
        speeds["electrical"] = [v / pairs for v in speeds["electrical"]]
        tab.notes.append(f"{names['electrical']!r} divided by {pairs:g} pole pairs (--motor-poles {motor_poles})")
    turning = {k: sum(1 for v in vals if abs(v) > 0) for k, vals in speeds.items()}
    if "optical" in speeds and "electrical" in speeds and turning["optical"] >= 3 and turning["electrical"] >= 3:
        ratios = sorted(e / o for e, o in zip(speeds["electrical"], speeds["optical"]) if abs(o) > 0 and abs(e) > 0)
        if ratios:
            r = ratios[len(ratios) // 2]
            k = round(r) if r >= 1 else 1 / round(1 / r) if r > 0 else 0
            near = k and abs(r / k - 1) < 0.05
            if abs(r - 1) > 0.1 and near:
                if r >= 1:
                    tab.warnings.append(
                        f"electrical speed is {r:.2f} x the optical speed (near {k:g}): the stand did not "
                        f"apply the pole count; optical used. For electrical only, pass --motor-poles "
                        f"{int(2 * k * (pairs or 1))}")
                else:
                    tab.warnings.append(
                        f"electrical speed is {r:.2f} x the optical speed (near 1/{round(1 / r)}): "
                        f"--motor-poles applied twice or too large; optical used")
            elif abs(r - 1) > 0.1:
                tab.warnings.append(f"electrical and optical speeds differ by a factor {r:.2f}: optical used; "
                                    f"check the optical sensor's blade count")
    for kind in ("optical", "speed", "electrical"):
        if kind in speeds and turning[kind] > 0:
            if kind == "electrical" and not pairs:
                tab.notes.append(f"{names['electrical']!r} taken as the rotor speed: the stand applied the "
                                 f"pole count (if not, pass --motor-poles N)")
            for other in speeds:
                if other != kind:
                    tab.ignored.append(names[other])
            tab.columns["speed"] = names[kind]
            return speeds[kind]
    if speeds:
        kind = next(iter(speeds))
        tab.columns["speed"] = names[kind]
        return speeds[kind]
    return None


def read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...] = (),
               min_rows: int = 3, motor_poles: int | None = None) -> BenchTable:
    """Columns by quantity, in SI. Columns of other quantities, or none we know, are ignored
    (listed in `ignored`); a used column with a bad unit or value is an error."""
    path = Path(path)
    check_poles(motor_poles)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise BenchError(f"{path}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        try:
            text = path.read_text(encoding="latin-1")
        except OSError as e:
            raise BenchError(f"{path}: cannot read: {e.strerror}") from None
    try:
        rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    except csv.Error as e:
        raise BenchError(f"{path}: not a valid CSV file: {e}") from None
    if not rows:
        raise BenchError(f"{path}: empty file")
    header = rows[0]
    for ln, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise BenchError(f"{path}: line {ln}: {len(row)} fields, header has {len(header)}")
    tab = BenchTable({}, {})
    wanted = required + optional
    speeds: dict[str, list[float]] = {}
    speed_names: dict[str, str] = {}
    for i, name in enumerate(header):
        c = classify(name, path, i, strict=False)
        if c is None or c.quantity not in wanted:
            if c is None and classify_known_quantity(name) in wanted:
                classify(name, path, i)          # raises the unit error for a needed column
            tab.ignored.append(name)
            continue
        if c.quantity == "speed":
            kind = _speed_kind(name)
            if kind in speeds:
                tab.ignored.append(name)
                continue
            speeds[kind], speed_names[kind] = _parse(path, rows, header, c), name
            continue
        if c.quantity in tab.data:
            tab.ignored.append(name)
            continue
        tab.data[c.quantity] = _parse(path, rows, header, c)
        tab.columns[c.quantity] = name
    w = _pick_speed(path, speeds, speed_names, motor_poles, tab)
    if w is not None:
        tab.data["speed"] = w
    for q in required:
        if q not in tab.data:
            raise BenchError(f"{path}: missing column for {q} (e.g. {q}_{next(iter(UNITS[q]))})"
                             + (f"; ignored: {', '.join(tab.ignored)}" if tab.ignored else ""))
    if len(rows) - 1 < min_rows:
        raise BenchError(f"{path}: {len(rows) - 1} data rows, need at least {min_rows} for a fit")
    return tab


def classify_known_quantity(name: str) -> str | None:
    """The quantity a header's words name, whatever its unit (None if none)."""
    n = name.lower().strip()
    for q, words in ALIASES.items():
        if any(n == w or n.startswith(w + "_") or n.startswith(w + " ") or n.startswith(w + "(")
               or (w in n and q in ("speed", "thrust", "torque", "pwm")) for w in words):
            return q
    return None
