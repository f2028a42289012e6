"""Running a sweep on Dask distributed: one task per flight.

Default: a local cluster of one worker process per core (processes, one thread
each: the flights are pure Python and hold the GIL). With `scheduler`, an existing
cluster (`dask scheduler`, `dask worker`); workers need xquad-hil installed, not
the SPEC's files (their contents travel in each task).

Faults. A flight that raises or passes its wall limit comes back as a failed row
(the worker catches it). A worker that dies loses the flight it was running; the
flight is flown once more on another worker: on the local cluster the scheduler
gives up on the task at the first death (allowed-failures 0) and the client
resubmits it once; an external scheduler reschedules it itself (its own
`distributed.scheduler.allowed-failures`, default 3) and the client still resubmits
once if the scheduler gives up. Tasks also carry `retries=1` for errors outside
the flight (a task that could not run at all).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

from ..errors import UserError
from ..runs import write_atomic
from .cluster import SweepError, check_workers, connect
from .results import (columns, make_row, points, read_csv, summarize, summary_text, write_csv, write_results,
                      RANKABLE)
from .spec import Spec, expectations, plan
from .worker import fly_one, task


class Progress:
    """`done/total, flights/s, ETA` on one terminal line (stderr), at most 4 times a second."""

    def __init__(self, total: int, stream=sys.stderr, clock=time.monotonic):
        self.total, self.stream, self.clock = total, stream, clock
        self.t0 = clock()
        self.last = 0.0

    def __call__(self, done: int, final: bool = False) -> None:
        now = self.clock()
        if not final and now - self.last < 0.25:
            return
        self.last = now
        el = now - self.t0
        rate = done / el if el > 0 else 0.0
        eta = f"{(self.total - done) / rate:.0f} s" if rate > 0 else "?"
        self.stream.write(f"\r[sweep] {done}/{self.total} flights, {rate:.2f} flights/s, ETA {eta}   ")
        if final:
            self.stream.write("\n")
        self.stream.flush()


def _check_folder(out: Path, spec: Spec) -> None:
    """A results folder belongs to one SPEC: refuse to mix rows of two."""
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    mine = {"fingerprint": spec.fingerprint, "spec": spec.path, "name": spec.name}
    if meta.exists():
        try:
            theirs = json.loads(meta.read_text())
        except (OSError, ValueError):
            theirs = {}
        if theirs.get("fingerprint") != spec.fingerprint:
            raise SweepError(f"{out}: holds the results of another SPEC ({theirs.get('spec', '?')}); "
                             f"use another --out or remove the folder")
        return
    write_atomic(meta, json.dumps(mine, indent=1) + "\n")


def run_sweep(spec: Spec, out: Path, *, workers: int | None = None, scheduler: str | None = None,
              record: bool = False, rank: str = "rms_att_err_deg", progress=None, client=None,
              expect=()) -> dict:
    """Fly every flight of the plan not already in out/results.csv; returns the summary.

    progress: None, or a factory progress(total) -> callable(done, final=False).
    client: a distributed.Client to use (left open) instead of connecting.
    expect: `--expect` texts, added to (or replacing) the scenario's expectations.
    """
    if rank not in RANKABLE:
        raise SweepError(f"--rank {rank}: not a metric (have {', '.join(RANKABLE)})")
    exps = expectations(spec, expect)
    out = Path(out)
    _check_folder(out, spec)
    flights = plan(spec)
    cols = columns(spec.axes)
    csv_path = out / "results.csv"
    rows = {r["id"]: r for r in read_csv(csv_path, cols)}
    known = {f.id for f in flights}
    if set(rows) - known:
        raise SweepError(f"{csv_path}: has rows that are not in this SPEC's plan; use another --out")
    todo = [f for f in flights if f.id not in rows]
    resumed = len(rows)
    t0 = time.monotonic()
    n_workers = retried = 0
    if todo:
        if record:
            (out / "flights").mkdir(exist_ok=True)
        own = client is None
        cluster = None
        if own:
            client, cluster = connect(scheduler, workers)
        try:
            n_workers = check_workers(client, scheduler)
            retried = _fly_all(client, spec, todo, rows, cols, csv_path, out, record, progress, exps)
        finally:
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    ordered = sorted(rows.values(), key=lambda r: int(r["flight"]))
    write_results(csv_path, cols, ordered, exps)         # resumed rows judged by today's expectations
    grid = points(ordered, spec.axes)
    rrd = out / "sweep.rrd"
    from ..record.recording import write_sweep
    tmp = out / ".sweep.rrd.tmp"
    write_sweep(tmp, spec.name, spec.axes, list(RANKABLE), ordered)
    os.replace(tmp, rrd)
    wall = time.monotonic() - t0
    s = summarize(ordered, rank, sweep=spec.name, axes=spec.axes, flown=len(todo), resumed=resumed,
                  workers=n_workers, retried=retried, wall_s=round(wall, 3),
                  flights_per_s=round(len(todo) / wall, 3) if todo and wall > 0 else None,
                  results=str(csv_path), rrd=str(rrd), expectations=[e.text for e in exps],
                  passed=sum(r["verdict"] == "pass" for r in ordered), points=len(grid),
                  points_passed=sum(p["passed"] == p["flights"] for p in grid),
                  points_csv=str(out / "points.csv"))
    write_csv(out / "points.csv", [*spec.axes, "flights", "passed"], grid)
    write_atomic(out / "summary.json", json.dumps(s, indent=1) + "\n")
    return s


def _fly_all(client, spec, todo, rows, cols, csv_path, out, record, progress, exps) -> int:
    """Submit, collect, rewrite results.csv per batch; returns how many were resubmitted."""
    from distributed import as_completed
    by_key, retried = {}, set()

    def submit(f, attempt: int):
        fut = client.submit(fly_one, task(spec, f, record), key=f"xquad-flight-{f.id}-{attempt}-"
                            f"{os.getpid()}-{time.time_ns()}", retries=1, pure=False)
        by_key[fut.key] = f
        return fut

    ac = as_completed([submit(f, 0) for f in todo], with_results=False)
    done = 0
    progress = progress(len(todo)) if progress is not None else None
    for batch in ac.batches():
        for fut in batch:
            f = by_key.pop(fut.key)
            if fut.status == "finished":
                res = fut.result()
            else:
                err = _error_text(fut)
                if f.id not in retried:           # lost with its worker: once more, elsewhere
                    retried.add(f.id)
                    ac.add(submit(f, 1))
                    continue
                res = {"status": "lost", "error": f"lost twice: {err}", "wall_s": 0.0}
            fut.release()
            rrd = res.pop("rrd", None)
            if rrd is not None:
                write_atomic(out / "flights" / f"{f.index:05d}-{f.id}.rrd", rrd)
            rows[f.id] = make_row(f, res)
            done += 1
        write_results(csv_path, cols, list(rows.values()), exps)
        if progress is not None and done < len(todo):      # the last one is drawn as final
            progress(done)
    if progress is not None:
        progress(done, final=True)
    return len(retried)


def _error_text(fut) -> str:
    try:
        e = fut.exception(timeout=5)
    except Exception as x:      # cancelled, or the exception itself could not travel
        e = x
    first = str(e).strip().splitlines()[0] if e is not None and str(e).strip() else ""
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def default_out(spec: Spec) -> Path:
    return Path("logs") / f"sweep-{spec.name}"


def main(args) -> int:
    """`xquad-hil sweep` (the CLI's subcommand body)."""
    from ..config import ConfigError
    try:
        if args.bench:
            from .bench import bench, table
            r = bench()
            print(json.dumps(r) if args.json else table(r))
            return 0
        if args.spec is None:
            raise SweepError("sweep: give a SPEC.toml (or --bench)")
        if args.scheduler and args.workers:
            raise SweepError("--workers sets the local cluster's size; with --scheduler the cluster "
                             "has the workers you started")
        if args.workers is not None and args.workers < 1:
            raise SweepError(f"--workers {args.workers}: must be >= 1")
        from .spec import load_spec
        from ..sim.faults import parse_fault
        spec = load_spec(args.spec, tuple(parse_fault(f) for f in getattr(args, "fault", None) or ()))
        quiet = args.json or not sys.stderr.isatty()
        s = run_sweep(spec, args.out or default_out(spec), workers=args.workers, scheduler=args.scheduler,
                      record=args.record, rank=args.rank, progress=None if quiet else Progress,
                      expect=args.expect or ())
    except (UserError, ConfigError) as e:
        print(f"xquad-hil: error: {e}", file=sys.stderr)
        return 2
    print(summary_text(s))
    if args.json:
        print(json.dumps(s, default=lambda v: None if isinstance(v, float) and math.isnan(v) else str(v)))
    return 1 if s["expectations"] and s["passed"] < s["count"] else 0
