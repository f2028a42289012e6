"""results.csv: one row per flight in plan order, rewritten atomically (a temporary
file renamed over the old one) each time rows arrive, so a killed sweep leaves a
whole file and a rerun resumes from it. Numbers are written with `repr` (they
read back exactly); an empty cell is "no value" (a failed flight, a metric that
does not apply).
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ..runs import write_atomic
from ..record.metrics import FIGURES, METRICS

HEAD = ("flight", "id")
TAIL = ("seed", "status", *FIGURES, "verdict", "missed", "wall_s", "error")
RANKABLE = (*METRICS, "wall_s")


def columns(axes: list[str]) -> list[str]:
    return [*HEAD, *axes, *TAIL]


def _cell(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def make_row(flight, result: dict) -> dict[str, str]:
    """The CSV row (strings) of one flight's result from a worker."""
    row = {"flight": str(flight.index), "id": flight.id, "seed": str(flight.seed)}
    row.update({k: _cell(v) for k, v in flight.values})
    for k in ("status", *FIGURES, "error"):
        row[k] = _cell(result.get(k))
    row["wall_s"] = f"{result.get('wall_s', 0.0):.3f}"
    return row


def judge(rows: list[dict], exps) -> None:
    """Set each row's verdict (pass: flown and every expectation met, else fail) and missed
    (the figures it missed, ';'-joined). Judged afresh from the figures on every write, so
    resumed rows meet today's expectations."""
    from ..ci.expect import check
    for r in rows:
        missed = [v.expectation.figure for v in check(exps, r) if not v.met] if r["status"] == "ok" else []
        r["verdict"] = "pass" if r["status"] == "ok" and not missed else "fail"
        r["missed"] = ";".join(missed)


def points(rows: list[dict], axes: list[str]) -> list[dict]:
    """Per grid point (one combination of axis values, every seed): flights and passes."""
    out: dict[tuple, dict] = {}
    for r in sorted(rows, key=lambda r: int(r["flight"])):
        p = out.setdefault(tuple(r[a] for a in axes), {**{a: r[a] for a in axes}, "flights": 0, "passed": 0})
        p["flights"] += 1
        p["passed"] += r["verdict"] == "pass"
    return list(out.values())


def write_csv(path: Path, cols: list[str], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_atomic(path, buf.getvalue())


def write_results(path: Path, cols: list[str], rows: list[dict], exps) -> None:
    """results.csv: the rows judged against the expectations (see `judge`), in plan order."""
    judge(rows, exps)
    write_csv(path, cols, sorted(rows, key=lambda r: int(r["flight"])))


def read_csv(path: Path, cols: list[str]) -> list[dict]:
    """Rows of an earlier run (for resume); a file of another layout is an error."""
    from ..config import ConfigError
    if not Path(path).exists():
        return []
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        if r.fieldnames != cols:
            raise ConfigError(f"{path}: columns {r.fieldnames} are not this SPEC's; use another --out")
        return list(r)


def number(v: str):
    if v == "":
        return None
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f


def summarize(rows: list[dict], metric: str, **extra) -> dict:
    """Count, failures, and the best and worst rows by `metric` (lower is better)."""
    ok = [r for r in rows if r["status"] == "ok"]
    scored = [r for r in ok if r.get(metric, "") != ""]
    scored.sort(key=lambda r: (float(r[metric]), int(r["flight"])))
    by_status: dict[str, int] = {}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1

    def conv(r):
        return None if r is None else {k: number(v) if k not in ("id", "error", "status") else v
                                       for k, v in r.items()}
    return {**extra, "count": len(rows), "failures": len(rows) - len(ok), "by_status": by_status,
            "rank": metric, "best": conv(scored[0] if scored else None),
            "worst": conv(scored[-1] if scored else None)}


def summary_text(s: dict) -> str:
    lines = [f"sweep {s['sweep']}: {s['count']} flights, {s['failures']} failed "
             f"({', '.join(f'{k} {v}' for k, v in sorted(s['by_status'].items()))}); "
             f"{s['flown']} flown now, {s['resumed']} from an earlier run, "
             f"{s['wall_s']:.1f} s on {s['workers']} workers"]
    for k in ("best", "worst"):
        r = s[k]
        if r is None:
            lines.append(f"  {k} by {s['rank']}: none (no flight has it)")
            continue
        vals = ", ".join(f"{a}={r[a]}" for a in s["axes"] + ["seed"])
        lines.append(f"  {k} by {s['rank']}: {r[s['rank']]} (flight {r['flight']}: {vals})")
    lines.append(f"  expectations ({'; '.join(s['expectations']) or 'none'}): {s['passed']} of {s['count']} "
                 f"flights passed; {s['points_passed']} of {s['points']} grid points passed on every seed "
                 f"({s['points_csv']})")
    lines.append(f"  results: {s['results']}")
    lines.append(f"  plots: {s['rrd']}")
    return "\n".join(lines)
