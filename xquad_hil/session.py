"""Composition: build a simulator, profile mapping, link, node and scheduler
from command-line choices. Shared by `hil` and `fly`; owns closing everything.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .sim.airframe import load_airframe
from .hil.node import HilNode, Scheduler
from .link import Link, open_port
from .link.link import TlogWriter
from .hil.profiles import load_profile, map_outputs
from .runs import reserve_run
from .sim.sensors import SensorConfig
from .sim.simulator import Simulator


@dataclass
class Session:
    sim: Simulator
    node: HilNode
    link: Link
    scheduler: Scheduler
    tlog_path: Path | None
    recorder: object = None
    closers: list = field(default_factory=list)
    seed: int = 0

    def close(self) -> None:
        errors = []
        for c in [self.link.close, *(r for r in self.closers)]:
            try:
                c()
            except Exception as e:     # close everything even if one fails
                errors.append(e)
        if errors:
            raise errors[0]


def build_session(link_url: str, profile_name: str, airframe_name: str = "paper-x", *,
                  rate_hz: float | None = None, lockstep: bool | None = None,
                  speed: float | None = 1.0, seed: int = 0, log_dir: Path | None = Path("logs"),
                  run: str | None = None, pilot=None, recorder_factory=None, force_layout=False,
                  noise: bool = True, airframe=None, status=None, port=None, gcs_url: str | None = None,
                  signing_key: bytes | None = None, flightgear: str | None = None) -> Session:
    profile = load_profile(profile_name)
    af = airframe if airframe is not None else load_airframe(airframe_name)
    pairs = map_outputs(profile, af, force=force_layout)
    rate = rate_hz or profile.sensor_rate_hz
    sim = Simulator(af, seed=seed, noise=noise,
                    sensors=SensorConfig(gps_rate_hz=profile.gps_rate_hz))
    port = port if port is not None else open_port(link_url)    # first: a bad URL leaves no empty logs
    tlog_path = None
    tlog = None
    if log_dir is not None:
        run = run or reserve_run(log_dir, profile.name, (".tlog", ".rrd") if recorder_factory else (".tlog",))[0]
        tlog_path = Path(log_dir) / f"{run}.tlog"
        tlog = TlogWriter(tlog_path)
    link = Link(port, system_id=1, component_id=51, tlog=tlog, signing_key=signing_key)
    gcs = Link(open_port(gcs_url), system_id=1, component_id=51) if gcs_url else None
    node = HilNode(sim, profile, pairs, rate_hz=rate, pilot=pilot)
    sched = Scheduler(link, node, lockstep=profile.lockstep if lockstep is None else lockstep,
                      speed=speed, status=status, gcs=gcs)
    sess = Session(sim, node, link, sched, tlog_path, seed=seed)
    if gcs is not None:
        sess.closers.append(gcs.close)
    if flightgear:
        from .record.flightgear import FlightGearOut
        fg = FlightGearOut(flightgear)
        node.observers.append(fg)
        sess.closers.append(fg.close)
    if recorder_factory is not None and log_dir is not None:
        try:
            rec = recorder_factory(Path(log_dir) / f"{run}.rrd", sess)
        except BaseException:
            sess.close()                   # the port and the tlog opened above
            raise
        node.observers.append(rec)
        sess.recorder = rec
        sess.closers.append(rec.close)
    return sess
