"""Strict TOML reading shared by airframes, profiles, scenarios and bench files.

Every error is a one-line `ConfigError` naming the file and the dotted key.
No silent defaults: a key is either required or documented as optional.
"""
from __future__ import annotations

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
    if p.suffix or os.sep in str(name_or_path) or p.exists():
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


class Table:
    """A view of one TOML table that records which keys were read.

    Call `done()` after reading: any key left unread is an unknown key.
    """

    def __init__(self, data: dict[str, Any], file: Path | str, prefix: str = ""):
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: {prefix or 'top level'}: expected a table")
        self.data, self.file, self.prefix, self._seen = data, file, prefix, set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def fail(self, k: str, why: str) -> ConfigError:
        return ConfigError(f"{self.file}: {self.key(k)}: {why}")

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k: str, default: Any = ...) -> Any:
        if k not in self.data:
            if default is ...:
                raise self.fail(k, "missing key")
            return default
        self._seen.add(k)
        return self.data[k]

    def num(self, k: str, default: Any = ..., *, min: float | None = None,
            max: float | None = None, positive: bool = False, integer: bool = False) -> float:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(k, f"expected a number, got {type(v).__name__} {v!r}")
        if integer and not isinstance(v, int):
            raise self.fail(k, f"expected an integer, got {v!r}")
        if not math.isfinite(v):
            raise self.fail(k, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.fail(k, f"must be > 0, got {v!r}")
        if min is not None and v < min:
            raise self.fail(k, f"must be >= {min}, got {v!r}")
        if max is not None and v > max:
            raise self.fail(k, f"must be <= {max}, got {v!r}")
        return int(v) if integer else float(v)

    def int(self, k: str, default: Any = ..., **kw) -> int:
        return self.num(k, default, integer=True, **kw)

    def str(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, str):
            raise self.fail(k, f"expected a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(k, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def bool(self, k: str, default: Any = ...) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise self.fail(k, f"expected true or false, got {v!r}")
        return v

    def vec(self, k: str, n: int | None = None, default: Any = ...) -> tuple[float, ...]:
        v = self.raw(k, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, list) or (n is not None and len(v) != n):
            raise self.fail(k, f"expected a list of {n or 'some'} numbers, got {v!r}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.fail(k, f"expected finite numbers, got {x!r}")
        return tuple(float(x) for x in v)

    def sub(self, k: str, default: Any = ...) -> "Table":
        v = self.raw(k, default)
        if v is default and default is not ...:
            return Table({}, self.file, self.key(k) + ".")
        if not isinstance(v, dict):
            raise self.fail(k, f"expected a table ([{self.key(k)}]), got {v!r}")
        return Table(v, self.file, self.key(k) + ".")

    def subs(self, k: str) -> list["Table"]:
        v = self.raw(k)
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.fail(k, "expected an array of tables ([[...]])")
        return [Table(x, self.file, f"{self.key(k)}[{i}].") for i, x in enumerate(v)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self._seen)
        if extra:
            raise self.fail(extra[0], "unknown key")
