"""Strict TOML reading shared by airframes, profiles, scenarios and bench files.

Every error is a one-line `ConfigError` naming the file and each dotted key wrong in it
(every missing and unknown key of the file at once, a misspelt one with its near miss).
No silent defaults: a key is either required or documented as optional.
"""
from __future__ import annotations

import difflib
import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import UserError


class ConfigError(UserError):
    """A bad configuration file: the message is one line naming file and key."""


def data_path(kind: str, name_or_path: str | os.PathLike, suffix: str = ".toml") -> Path:
    """Resolve a shipped data file by name (`paper-x`) or return the given path.

    kind: sub-folder of the package data (`airframes`, `scenarios`, `examples`)
    or `firmware_profiles`.
    """
    p = Path(name_or_path)
    if p.suffix or os.sep in str(name_or_path) or p.is_file():     # a folder of that name is not it
        if not p.exists():
            raise ConfigError(f"{p}: file not found")
        return p
    cand = _shipped(kind) / f"{name_or_path}{suffix}"
    if not cand.is_file():
        raise ConfigError(f"{name_or_path}: no such {kind[:-1] if kind.endswith('s') else kind}"
                          f" (shipped: {', '.join(shipped_names(kind, suffix))})")
    return Path(str(cand))


def _shipped(kind: str):
    """The package folder holding one kind of shipped file (found after a plain pip install)."""
    base = resources.files("xquad_hil")
    return base / "firmware_profiles" if kind == "firmware_profiles" else base / "data" / kind


def shipped_names(kind: str, suffix: str = ".toml") -> list[str]:
    return sorted(f.name[: -len(suffix)] for f in _shipped(kind).iterdir() if f.name.endswith(suffix))


def load_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None


class Report:
    """The problems of one file, gathered by its tables and raised together (`Table.done`)."""

    def __init__(self, file: Path | str):
        self.file = file
        self.missing: list[str] = []            # dotted keys
        self.unknown: list[tuple[str, str | None]] = []   # (dotted key, the near miss or None)
        self.bad: list[str] = []                # "key: why"

    def error(self, also: str | None = None) -> ConfigError | None:
        """One ConfigError listing every problem (None if none); `also` (a problem a check
        found) is added unless a missing or bad value stood in for one it was checked with."""
        meant = {near for _, near in self.unknown}
        lines = [f"{k}: unknown key" + (f" (did you mean {near}?)" if near else "") for k, near in self.unknown]
        lines += [f"{k}: missing key" for k in self.missing if k not in meant]
        lines += self.bad
        if also is not None and not (self.missing or self.bad):
            lines.append(also)
        if not lines:
            return None
        if len(lines) == 1:
            return ConfigError(f"{self.file}: {lines[0]}")
        return ConfigError(f"{self.file}: {len(lines)} problems: " + "; ".join(lines))


def near_miss(k: str, known) -> str | None:
    """The known key a misspelt one most likely meant (None: none close)."""
    found = difflib.get_close_matches(k, sorted(known), n=1, cutoff=0.75)
    return found[0] if found else None


class Table:
    """A view of one TOML table that records which keys were read.

    A missing key, an unknown key or a bad value is recorded in the file's Report and
    reading goes on (a stand-in value is returned), so that `done()` on the file's top table
    raises one ConfigError naming every problem; `fail()` (a check across keys) adds its
    own. Call `done()` after reading each table: a key left unread is an unknown key, named
    with its near miss among the keys asked for.
    """

    def __init__(self, data: dict[str, Any], file: Path | str, prefix: str = "",
                 report: Report | None = None, absent: bool = False):
        self.top = report is None
        self.report = Report(file) if report is None else report
        self.absent = absent            # a missing table (reported once): its keys are not
        if not isinstance(data, dict):
            if self.top:
                raise ConfigError(f"{file}: {prefix or 'top level'}: expected a table")
            self.report.bad.append(f"{prefix.rstrip('.')}: expected a table")
            data, self.absent = {}, True
        self.data, self.file, self.prefix, self._seen, self._asked = data, file, prefix, set(), set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def fail(self, k: str, why: str) -> ConfigError:
        """The file's error with this problem added (raise it)."""
        return self.report.error(f"{self.key(k)}: {why}")

    def bad(self, k: str, why: str, stand_in: Any = None) -> Any:
        """Record a bad value (reading goes on with `stand_in`)."""
        self.report.bad.append(f"{self.key(k)}: {why}")
        return stand_in

    def has(self, k: str) -> bool:
        self._asked.add(k)
        return k in self.data

    def raw(self, k: str, default: Any = ...) -> Any:
        self._asked.add(k)
        if k not in self.data:
            if default is ...:
                if not self.absent:
                    self.report.missing.append(self.key(k))
                return MISSING
            return default
        self._seen.add(k)
        return self.data[k]

    def num(self, k: str, default: Any = ..., *, min: float | None = None,
            max: float | None = None, positive: bool = False, integer: bool = False) -> float:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        stand_in = _stand_in(min, max, integer)
        if v is MISSING:
            return stand_in
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return self.bad(k, f"expected a number, got {type(v).__name__} {v!r}", stand_in)
        if integer and not isinstance(v, int):
            return self.bad(k, f"expected an integer, got {v!r}", stand_in)
        if not math.isfinite(v):
            return self.bad(k, f"must be finite, got {v!r}", stand_in)
        if positive and v <= 0:
            return self.bad(k, f"must be > 0, got {v!r}", stand_in)
        if min is not None and v < min:
            return self.bad(k, f"must be >= {min}, got {v!r}", stand_in)
        if max is not None and v > max:
            return self.bad(k, f"must be <= {max}, got {v!r}", stand_in)
        return int(v) if integer else float(v)

    def int(self, k: str, default: Any = ..., **kw) -> int:
        return self.num(k, default, integer=True, **kw)

    def str(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        stand_in = choices[0] if choices else ""
        if v is MISSING:
            return stand_in
        if not isinstance(v, str):
            return self.bad(k, f"expected a string, got {type(v).__name__} {v!r}", stand_in)
        if choices is not None and v not in choices:
            return self.bad(k, f"must be one of {', '.join(choices)}, got {v!r}", stand_in)
        return v

    def bool(self, k: str, default: Any = ...) -> bool:
        v = self.raw(k, default)
        if v is MISSING:
            return False
        if not isinstance(v, bool):
            return self.bad(k, f"expected true or false, got {v!r}", False)
        return v

    def vec(self, k: str, n: int | None = None, default: Any = ...) -> tuple[float, ...]:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        stand_in = (1.0,) * (n or 1)
        if v is MISSING:
            return stand_in
        if not isinstance(v, list) or (n is not None and len(v) != n):
            return self.bad(k, f"expected a list of {n or 'some'} numbers, got {v!r}", stand_in)
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                return self.bad(k, f"expected finite numbers, got {x!r}", stand_in)
        return tuple(float(x) for x in v)

    def sub(self, k: str, default: Any = ...) -> "Table":
        v = self.raw(k, default)
        if v is MISSING or (v is default and default is not ...):
            return Table({}, self.file, self.key(k) + ".", self.report, absent=v is MISSING or self.absent)
        return Table(v, self.file, self.key(k) + ".", self.report)

    def subs(self, k: str) -> list["Table"]:
        v = self.raw(k)
        if v is MISSING:
            return []
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            return self.bad(k, "expected an array of tables ([[...]])", [])
        return [Table(x, self.file, f"{self.key(k)}[{i}].", self.report) for i, x in enumerate(v)]

    def check(self) -> None:
        """Raise the file's problems so far (before a value read is used to open a file)."""
        if self.report.missing or self.report.bad:
            raise self.report.error()

    def done(self) -> None:
        """Record the keys left unread; on the file's top table, raise every problem found."""
        for k in sorted(set(self.data) - self._seen):
            near = near_miss(k, self._asked - self._seen)
            self.report.unknown.append((self.key(k), self.key(near) if near else None))
        if self.top and (e := self.report.error()) is not None:
            raise e


MISSING = type("Missing", (), {"__repr__": lambda self: "MISSING"})()


def _stand_in(lo: float | None, hi: float | None, integer: bool) -> float:
    """A value inside [lo, hi] standing in for a missing or bad one (never reported, never used
    once the file's error is raised): 1 when allowed, so that checks do not divide by 0."""
    v = 1.0 if (lo is None or lo <= 1.0) and (hi is None or hi >= 1.0) else (lo if lo is not None else hi)
    return int(math.ceil(v)) if integer else v
