"""One sweep flight, as it runs inside a Dask worker (or anywhere: no Dask here).

A task is a plain dict (see `task`): the scenario and airframe file *contents*,
the flight's grid values and seed. The worker writes the contents to its own
temporary folder once per process, then flies through `fly.fly` with the controller in
this process (direct, or over the in-memory link): the same flight `fly` would fly.
A flight that raises, or runs past its wall limit, comes back as a failed row.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
import time
from pathlib import Path

_FILES: dict[str, Path] = {}          # content hash -> file in this process's temp folder
_DIR: list[str] = []


def task(spec, flight, record: bool = False) -> dict:
    """Everything a worker needs for one flight (plain, picklable, no paths)."""
    return {"index": flight.index, "id": flight.id, "values": list(flight.values), "seed": flight.seed,
            "scenario": (spec.scenario_name, spec.scenario_text),
            "airframe": (spec.airframe_name, spec.airframe_text),
            "duration_s": spec.duration_s, "rate_hz": spec.rate_hz, "wall_s": spec.wall_s,
            "record": record, "controller": spec.controller, "link": spec.link}


def _file(name: str, text: str) -> Path:
    h = hashlib.sha1(text.encode()).hexdigest()[:12]
    p = _FILES.get(h)
    if p is None or not p.exists():
        if not _DIR or not os.path.isdir(_DIR[0]):
            import atexit
            import shutil
            _DIR[:] = [tempfile.mkdtemp(prefix="xquad-sweep-")]
            atexit.register(shutil.rmtree, _DIR[0], True)
        d = Path(_DIR[0]) / h
        d.mkdir(exist_ok=True)
        p = d / f"{name}.toml"
        p.write_text(text)
        _FILES[h] = p
    return p


def flight_inputs(t: dict):
    """(scenario path, Airframe, controller params, WindConfig, SensorConfig or None, controller)
    of a task: bare names are the KK-2's, `ctrl.NAME` any controller's."""
    from ..hil.profiles import load_profile
    from ..pilot import load_scenario
    from ..sim.airframe import load_airframe
    from ..sim.sensors import SensorConfig
    from .spec import axis_fields
    sc_path = _file(*t["scenario"])
    af = load_airframe(_file(*t["airframe"]))
    fields = axis_fields()
    groups: dict[str, dict] = {"airframe": {}, "airframe.rotors": {}, "wind": {}, "sensors": {}}
    kk2 = {}
    ctrl = t.get("controller")
    for k, v in t["values"]:
        group, _, field = k.rpartition(".")
        if k == "controller":
            ctrl = v
        elif group == "ctrl" or not group:
            kk2[field] = v
        else:
            groups[group][field] = int(v) if fields[group][field] == "int" else float(v)
    if groups["airframe.rotors"]:
        af = dataclasses.replace(af, rotors=tuple(dataclasses.replace(r, **groups["airframe.rotors"])
                                                  for r in af.rotors))
    if groups["airframe"]:
        af = dataclasses.replace(af, **groups["airframe"])
    wind = grid_wind(load_scenario(sc_path).wind, groups["wind"])
    sensors = None
    if groups["sensors"]:      # the same base `fly` uses without overrides: GPS at the profile's rate
        sensors = SensorConfig(gps_rate_hz=load_profile("kk2").gps_rate_hz, **groups["sensors"])
    return sc_path, af, kk2, wind, sensors, ctrl


def grid_wind(base, values: dict):
    """The scenario's WindConfig with a flight's `wind.<field>` values; a turbulence intensity
    on the grid flies Dryden turbulence (its 0 is still air)."""
    if "turbulence_sigma_m_s" in values and base.turbulence == "none":
        values = {**values, "turbulence": "dryden"}
    return dataclasses.replace(base, **values)


def fly_one(t: dict) -> dict:
    """Fly one task; returns its row (metrics, status, error, wall_s) and, with record,
    the .rrd bytes under "rrd" (the client writes them: the worker may be another machine)."""
    from ..fly import fly
    from .metrics import FIGURES
    t0 = time.monotonic()
    row = {"index": t["index"], "id": t["id"], "status": "ok", "error": ""}
    rec_dir = tempfile.mkdtemp(prefix="xquad-sweep-rec-") if t["record"] else None
    try:
        sc_path, af, params, wind, sensors, ctrl = flight_inputs(t)
        s = fly(str(sc_path), ctrl, link=t.get("link", "mem"), airframe=af, seed=t["seed"], log_dir=rec_dir,
                recorder=bool(rec_dir), duration_s=t["duration_s"], rate_hz=t["rate_hz"],
                params=params, wind=wind, sensors=sensors, timeout_s=t["wall_s"])
        if s["interrupted"] == "FlightTimeout":
            row.update(status="timeout", error=s["stop_reason"])
        elif s["controller_fault"]:
            row.update(status="failed", error=s["controller_fault"])
        else:
            row.update({k: s[k] for k in FIGURES})
    except Exception as e:     # the sweep goes on: the row carries the error
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        row.update(status="failed", error=f"{type(e).__name__}: {first}" if first else type(e).__name__)
    row["wall_s"] = time.monotonic() - t0
    if rec_dir is not None:
        rrds = sorted(Path(rec_dir).glob("*.rrd"))
        if rrds:
            row["rrd"] = rrds[0].read_bytes()
        for p in Path(rec_dir).iterdir():
            p.unlink()
        os.rmdir(rec_dir)
    return row


def probe() -> str:
    """What a worker runs first: proves it can import this package, and its version."""
    from .. import __version__
    return __version__
