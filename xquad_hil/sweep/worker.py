"""One sweep flight, as it runs inside a Dask worker (or anywhere: no Dask here).

A task is a plain dict (see `task`): the scenario and airframe file *contents*,
the flight's grid values and seed. The worker writes the contents to its own
temporary folder once per process, applies the flight's grid values to the sweep's
FlightSpec and flies it through `fly.fly` with the controller in this process (direct, or
over the in-memory link): the same flight `fly --spec` would fly.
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
    """Everything a worker needs for one flight (plain, picklable, no paths): the scenario and
    airframe texts, the sweep's base FlightSpec, this row's grid values and seed."""
    return {"index": flight.index, "id": flight.id, "values": list(flight.values), "seed": flight.seed,
            "scenario": (spec.scenario_name, spec.scenario_text),
            "airframe": (spec.airframe_name, spec.airframe_text),
            "record": record, "flight": base_flight(spec)}


def base_flight(spec):
    """The FlightSpec every flight of a sweep shares (its files named by the worker)."""
    from ..flightspec import FlightSpec
    return FlightSpec.of(spec.scenario_name, controller=spec.controller, link=spec.link,
                         duration_s=spec.duration_s, rate_hz=spec.rate_hz, timeout_s=spec.wall_s, log_dir=None,
                         faults=spec.faults)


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


def flight_spec(t: dict, log_dir: str = ""):
    """A task's flight: the base spec on this process's copies of the files, with its seed,
    its grid values applied and, with log_dir, recorded there."""
    spec = t["flight"].with_keys({"scenario.file": str(_file(*t["scenario"])),
                                  "airframe.file": str(_file(*t["airframe"])), "seed": t["seed"],
                                  "logging.dir": log_dir, "logging.rerun": bool(log_dir)})
    return with_values(spec, t["values"])


def with_values(spec, values):
    """`spec` with a row's grid values: bare names are the KK-2's parameters, `ctrl.NAME` any
    controller's, `controller` the controller, `airframe.X`, `airframe.rotors.X`, `wind.X`
    and `sensors.X` their fields (sensors on the KK-2 profile's GPS rate), `fault.at_s` and
    `fault.KIND.KEY` the spec's faults (sim.faults.with_value)."""
    from ..hil.profiles import load_profile
    from ..sim.sensors import SensorConfig
    from .spec import axis_fields
    fields = axis_fields()
    keys: dict = {}
    params, override, sensors, wind = dict(spec.controller.params), dict(spec.airframe.override), {}, {}
    faults = spec.faults
    for k, v in values:
        if k.startswith("fault."):
            from ..sim.faults import with_value
            faults = keys["faults"] = with_value(faults, k[len("fault."):], v)
            continue
        group, _, field = k.rpartition(".")
        if k == "controller":
            keys["controller.name"] = v
            continue
        if group == "ctrl" or not group:
            params[field] = v
            continue
        v = int(v) if fields[group][field] == "int" else float(v)
        if group == "sensors":
            sensors[field] = v
        elif group == "wind":
            wind[field] = v
        else:
            override[f"rotors.{field}" if group == "airframe.rotors" else field] = v
    keys.update({"controller.params": params, "airframe.override": override})
    if sensors:      # the same base `fly` uses without overrides: GPS at the profile's rate
        keys["sensors"] = SensorConfig(gps_rate_hz=load_profile("kk2").gps_rate_hz, **sensors)
    if wind:
        keys["wind"] = grid_wind(spec, wind)
    return spec.with_keys(keys, "the sweep's grid")


def grid_wind(spec, values: dict):
    """The flight's wind (the spec's, else its scenario's [wind]) with a row's `wind.<field>`
    values; a turbulence intensity on the grid flies Dryden turbulence (its 0 is still air)."""
    from ..pilot import load_scenario
    base = spec.wind if spec.wind is not None else load_scenario(spec.scenario.file).wind
    if "turbulence_sigma_m_s" in values and base.turbulence == "none":
        values = {**values, "turbulence": "dryden"}
    return dataclasses.replace(base, **values)


def fly_one(t: dict) -> dict:
    """Fly one task; returns its row (metrics, status, error, wall_s) and, with record,
    the .rrd bytes under "rrd" (the client writes them: the worker may be another machine)."""
    from ..fly import fly
    from ..record.metrics import FIGURES
    t0 = time.monotonic()
    row = {"index": t["index"], "id": t["id"], "status": "ok", "error": ""}
    rec_dir = tempfile.mkdtemp(prefix="xquad-sweep-rec-") if t["record"] else None
    try:
        s = fly(flight_spec(t, rec_dir or ""))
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
