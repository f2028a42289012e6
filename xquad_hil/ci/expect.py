"""Expectations: limits on a flight's figures, and their verdicts.

A figure is any number of the flight's summary named in `record.metrics.FIGURES`
(crashed, max_tilt_deg, settling_s, ...): a figure added there can be expected at once.
A scenario's `[expect]` table gives limits; `--expect` adds or replaces them:

    [expect]
    crashed = false                        # equal; true and false are 1 and 0
    max_tilt_deg = { max = 15 }            # value <= 15
    settling_s = { min = 0.1, max = 3 }    # both

    --expect 'max_tilt_deg<15'   'max_tilt_deg<=15'   'energy_j>=100'   'crashed=false'

A figure without a value (a metric that does not apply: settling_s of a step that never
settled) misses every limit on it.
"""
from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass
from typing import Iterable, Mapping

from ..config import Table, near_miss
from ..errors import UserError

OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "=": operator.eq}
_CLI = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=|==|<|>|=)\s*(\S+)\s*$")
_TABLE_OPS = {"max": "<=", "min": ">="}


@dataclass(frozen=True)
class Limit:
    op: str                  # a key of OPS
    value: float | bool      # bool only with "="

    @property
    def text(self) -> str:
        v = str(self.value).lower() if isinstance(self.value, bool) else f"{self.value:g}"
        return f"{self.op} {v}"


@dataclass(frozen=True)
class Expectation:
    """Limits on one figure, all of which must hold."""
    figure: str
    limits: tuple[Limit, ...]
    source: str              # "scenario" or "--expect"

    @property
    def text(self) -> str:
        return " and ".join(f"{self.figure} {lim.text}" for lim in self.limits)


@dataclass(frozen=True)
class Verdict:
    expectation: Expectation
    value: float | bool | None     # the figure's value; None: it has none
    met: bool

    @property
    def line(self) -> str:
        """One line: figure, limit, value."""
        v = self.value
        v = "no value" if v is None else str(v).lower() if isinstance(v, bool) else f"{v:g}"
        return f"{self.expectation.figure}: expected {self.expectation.text}, got {v}"

    def as_dict(self) -> dict:
        return {"figure": self.expectation.figure, "limit": self.expectation.text,
                "source": self.expectation.source, "value": self.value, "met": self.met, "line": self.line}


def _unknown(name: str, known: Iterable[str]) -> str:
    near = near_miss(name, known)
    return f"no figure {name!r} " + (f"(did you mean {near}?)" if near else f"(have {', '.join(known)})")


def _number(v) -> float | bool | None:
    """A TOML value or CLI word as a limit value; None if it is neither a number nor true/false."""
    if isinstance(v, bool):
        return v
    if isinstance(v, str):
        if v in ("true", "false"):
            return v == "true"
        try:
            v = float(v)
        except ValueError:
            return None
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def from_table(t: Table, known: tuple[str, ...]) -> tuple[Expectation, ...]:
    """A scenario's [expect] table; a ConfigError names the file and the key."""
    out = []
    for name in list(t.data):
        v = t.raw(name)
        if name not in known:
            t.bad(name, _unknown(name, known))
            continue
        if isinstance(v, dict):
            sub = t.sub(name)
            lims = tuple(Limit(_TABLE_OPS[k], sub.num(k)) for k in ("min", "max") if sub.has(k))
            sub.done()
            if not lims:
                raise t.fail(name, "expected { min = N }, { max = N } or both")
        else:
            x = _number(v)
            if x is None:
                raise t.fail(name, f"expected true, false, a number or {{ min = N, max = N }}, got {v!r}")
            lims = (Limit("=", x),)
        out.append(Expectation(name, lims, "scenario"))
    t.done()
    return tuple(out)


def parse(text: str, known: tuple[str, ...]) -> Expectation:
    """One `--expect FIGURE<OP>VALUE`; a UserError (one line) names what is wrong."""
    m = _CLI.match(text)
    if not m:
        raise UserError(f"--expect {text!r}: expected FIGURE<OP>VALUE with OP one of < <= > >= =, "
                        f"e.g. 'max_tilt_deg<15' or 'crashed=false'")
    name, op, word = m.groups()
    if name not in known:
        raise UserError(f"--expect {text!r}: {_unknown(name, known)}")
    x = _number(word)
    if x is None:
        raise UserError(f"--expect {text!r}: {word!r} is not a number, true or false")
    if isinstance(x, bool) and op not in ("=", "=="):
        raise UserError(f"--expect {text!r}: true and false go with '='")
    return Expectation(name, (Limit("=" if op == "==" else op, x),), "--expect")


def combine(base: Iterable[Expectation], extra: Iterable[Expectation]) -> tuple[Expectation, ...]:
    """The scenario's expectations with the command line's: a figure given on the command line
    replaces the scenario's limits on it; several `--expect` of one figure all hold."""
    merged: dict[str, Expectation] = {}
    for e in extra:
        old = merged.get(e.figure)
        merged[e.figure] = e if old is None else Expectation(e.figure, old.limits + e.limits, e.source)
    return tuple(e for e in base if e.figure not in merged) + tuple(merged.values())


def expectations(scenario_expect: Iterable[Expectation], cli: Iterable[str],
                 known: tuple[str, ...]) -> tuple[Expectation, ...]:
    """A flight's expectations: the scenario's, with `--expect` texts added or replacing."""
    return combine(scenario_expect, [parse(t, known) for t in cli])


def value_of(v) -> float | bool | None:
    """A summary or results-row value as a figure value: None for no value (None, NaN, "")."""
    if v is None or v == "" or isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, str):
        return _number(v)
    return v


def check(exps: Iterable[Expectation], figures: Mapping) -> list[Verdict]:
    """Each expectation judged against the figures (a summary, or a results row)."""
    out = []
    for e in exps:
        v = value_of(figures.get(e.figure))
        met = v is not None and all(OPS[lim.op](float(v), float(lim.value)) for lim in e.limits)
        out.append(Verdict(e, v, met))
    return out
