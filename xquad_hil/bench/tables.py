"""CSV reading for bench files: header names carry units; errors name file, line, column."""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError


class BenchError(ConfigError):
    """Bad bench input: one line naming file (and line and column where known)."""


# quantity -> {unit: factor to SI}
UNITS = {
    "speed": {"rpm": 2 * math.pi / 60, "rad/s": 1.0, "rad_s": 1.0, "hz": 2 * math.pi, "rps": 2 * math.pi},
    "thrust": {"n": 1.0, "g": 9.80665e-3, "gf": 9.80665e-3, "kgf": 9.80665, "kg": 9.80665},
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


def classify(name: str, path: Path, col: int) -> Column | None:
    n = name.lower().strip()
    if "optical" in n and "speed" in n:
        pass                              # prefer optical speed: same quantity
    for q, words in ALIASES.items():
        if any(n == w or n.startswith(w + "_") or n.startswith(w + " ") or n.startswith(w + "(")
               or (w in n and q in ("speed", "thrust", "torque", "pwm")) for w in words):
            u = _unit_of(name)
            if u is None:
                if q == "throttle":
                    u = "1"
                else:
                    raise BenchError(f"{path}: line 1, column {col + 1} ({name!r}): no unit; "
                                     f"name it like {q}_{next(iter(UNITS[q]))}")
            u = u.replace("rev/min", "rpm")
            if u not in UNITS[q]:
                raise BenchError(f"{path}: line 1, column {col + 1} ({name!r}): unknown unit {u!r} for "
                                 f"{q} (use {', '.join(UNITS[q])})")
            return Column(name, q, UNITS[q][u], col)
    return None


def read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...] = (),
               min_rows: int = 3) -> dict[str, list[float]]:
    """Columns by quantity, in SI. Unknown columns are an error unless listed as optional."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise BenchError(f"{path}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise BenchError(f"{path}: not a CSV text file: not UTF-8 (byte {e.start})") from None
    try:
        rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    except csv.Error as e:
        raise BenchError(f"{path}: not a valid CSV file: {e}") from None
    if not rows:
        raise BenchError(f"{path}: empty file")
    header = rows[0]
    cols: dict[str, Column] = {}
    for i, name in enumerate(header):
        c = classify(name, path, i)
        if c is None or (c.quantity not in required and c.quantity not in optional):
            raise BenchError(f"{path}: line 1, column {i + 1} ({name!r}): unknown column "
                             f"(expected {', '.join(required + optional)})")
        if c.quantity in cols:
            if "optical" in name.lower():
                cols[c.quantity] = c     # optical speed beats electrical
            continue
        cols[c.quantity] = c
    for q in required:
        if q not in cols:
            raise BenchError(f"{path}: missing column for {q} (e.g. {q}_{next(iter(UNITS[q]))})")
    data = {q: [] for q in cols}
    for ln, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise BenchError(f"{path}: line {ln}: {len(row)} fields, header has {len(header)}")
        for q, c in cols.items():
            raw = row[c.index].strip()
            try:
                v = float(raw)
            except ValueError:
                raise BenchError(f"{path}: line {ln}, column {c.index + 1} ({c.name!r}): "
                                 f"not a number: {raw!r}") from None
            if not math.isfinite(v):
                raise BenchError(f"{path}: line {ln}, column {c.index + 1} ({c.name!r}): {raw}")
            data[q].append(v * c.factor)
    if len(rows) - 1 < min_rows:
        raise BenchError(f"{path}: {len(rows) - 1} data rows, need at least {min_rows} for a fit")
    return data
