"""Composition: a typed session configuration -> simulator, links, nodes, router
and scheduler. Shared by `hil` and `fly`; owns closing everything it opened.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .clock import RT_FIFO, Clock
from .hil.node import HilNode
from .hil.outputs import OutputMap
from .hil.profiles import load_profile, map_outputs
from .hil.scheduler import Pacing, Scheduler
from .link import Link, Router, open_port
from .link.tlog import TlogWriter
from .runs import reserve_run
from .sim.airframe import Airframe, load_airframe
from .sim.environment import WindConfig
from .sim.sensors import SensorConfig
from .sim.simulator import Simulator


@dataclass(frozen=True)
class SessionConfig:
    """Everything a HIL session is built from (the command line's choices)."""
    profile: str
    link_url: str | None = None          # None: the profile's default link
    airframe: str | Airframe = "paper-x"
    rate_hz: float | None = None         # sensor rate; None: the profile's
    lockstep: bool | None = None         # None: the profile's
    speed: float | None = 1.0            # simulated per wall second; None: as fast as it goes
    seed: int = 0
    noise: bool = True
    wind: WindConfig = WindConfig()
    sensors: SensorConfig | None = None  # None: defaults, GPS at the profile's rate
    log_dir: Path | None = Path("logs")  # None: no tlog, no recording
    tag: str | None = None               # run name suffix; None: the profile's name
    force_layout: bool = False
    gcs_url: str | None = None
    signing_key: bytes | None = None
    flightgear: str | None = None
    connect_timeout_s: float | None = None
    crash_ends_flight: bool = True       # False: a crashed vehicle may lift off again
    faults: tuple = ()                   # sim.faults.Fault, scheduled in simulated time
    rt_priority: int = RT_FIFO           # real time: the SCHED_FIFO priority asked for (0: none)


@dataclass
class Session:
    sim: Simulator
    node: HilNode
    link: Link
    router: Router
    scheduler: Scheduler
    run: str | None
    tlog_path: Path | None
    recorder: object = None
    closers: list = field(default_factory=list)
    seed: int = 0
    extra_links: dict = field(default_factory=dict)

    def extra_link(self, url: str) -> Link:
        """A link to the controller's other MAVLink face (PX4's API port), opened once,
        as a ground station would; nodes attach to it through the router."""
        link = self.extra_links.get(url)
        if link is None:
            link = self.extra_links[url] = Link(open_port(url), system_id=255, component_id=190)
            self.router.add_link(link)
        return link
    gcs_link: Link | None = None
    gcs_face: object = None              # hil.gcs.GcsFace when the profile's gcs = "telemetry"

    def close(self) -> None:
        errors = []
        for c in [self.router.close, *self.closers]:
            try:
                c()
            except Exception as e:     # close everything even if one fails
                errors.append(e)
        if errors:
            raise errors[0]


def output_map(profile, af: Airframe, force: bool = False) -> OutputMap:
    return OutputMap(tuple(map_outputs(profile, af, force=force)), profile.output_min,
                     profile.output_max, len(af.rotors), profile.armed_from == "mode_flag_128")


def _hint(profile, url: str) -> str:
    if profile.name == "kk2":
        return "kk2"
    return "usb" if url.startswith("serial:") else "sitl"


def _check_json_wire(cfg: SessionConfig, url: str, lockstep: bool) -> None:
    """ArduPilot's JSON wire: what the command line may not ask of it."""
    from .errors import UserError
    if not url.startswith("udpin://"):
        raise UserError(f"{url}: ArduPilot's JSON wire needs a udpin:// link (it sends its servo "
                        f"packets to udp 9002 + 10 x instance)")
    if not lockstep:
        raise UserError("ArduPilot's JSON wire is lockstep only: ArduPilot waits for each answer")
    if cfg.gcs_url or cfg.signing_key:
        raise UserError("--gcs and --signing-key are for MAVLink HIL: a ground station connects "
                        "to ArduPilot itself (tcp 5760 + 10 x instance)")


def build_session(cfg: SessionConfig, *, pilot=None, port=None, recorder_factory=None, status=None,
                  clock: Clock | None = None, observers=()) -> Session:
    """Wire one session. `port`: an already open port for the controller's link (loopback
    pairs, in-memory links); `recorder_factory(path, session)` makes the .rrd observer."""
    clock = clock or Clock()
    profile = load_profile(cfg.profile)
    af = cfg.airframe if isinstance(cfg.airframe, Airframe) else load_airframe(cfg.airframe)
    omap = output_map(profile, af, cfg.force_layout)
    lockstep = profile.lockstep if cfg.lockstep is None else cfg.lockstep
    sensors = cfg.sensors or SensorConfig(gps_rate_hz=profile.gps_rate_hz, gps_delay_s=profile.gps_delay_s)
    sim = Simulator(af, seed=cfg.seed, noise=cfg.noise, wind=cfg.wind, sensors=sensors,
                    crash_ends_flight=cfg.crash_ends_flight)
    sim.schedule(cfg.faults)
    url = cfg.link_url or profile.default_link
    node, face = _node(cfg, profile, sim, omap, pilot, url, lockstep)
    port = port if port is not None else open_port(url)    # first: a bad URL leaves no empty logs
    try:
        gcs_port = open_port(cfg.gcs_url) if cfg.gcs_url else None
    except BaseException:
        port.close()
        raise
    w = _wire(cfg, profile, node, face, port, gcs_port, clock, recorder_factory is not None)
    if face is not None:
        observers = [*observers, face]
    pacing = Pacing(lockstep, cfg.speed, cfg.connect_timeout_s, cfg.rt_priority)
    sched = Scheduler(w.router, clock, node, w.link, pacing=pacing, status=status, observers=observers,
                      flushers=[w.tlog] if w.tlog is not None else [])
    sess = Session(sim, node, w.link, w.router, sched, w.run, w.tlog_path, closers=w.closers, seed=cfg.seed,
                   gcs_link=w.gcs, gcs_face=face)
    if sim.battery is not None and profile.battery_rate_hz and profile.battery_link:
        from .hil.battery_out import BatteryOut
        try:
            sched.observers.append(BatteryOut(sess.extra_link(profile.battery_link), sim, profile.battery_rate_hz,
                                              tap=w.tlog))
        except BaseException:
            sess.close()
            raise
    if cfg.flightgear:
        from .record.flightgear import FlightGearOut
        fg = FlightGearOut(cfg.flightgear)
        sched.observers.append(fg)
        sess.closers.insert(0, fg.close)
    if recorder_factory is not None and cfg.log_dir is not None:
        try:
            rec = recorder_factory(Path(cfg.log_dir) / f"{w.run}.rrd", sess)
        except BaseException:
            sess.close()                   # the port and the tlog opened above
            raise
        sched.observers.append(rec)
        sess.recorder = rec
        sess.closers.insert(0, rec.close)
        if sim.battery is not None:
            from .record.battery import BatteryPlot
            sched.observers.append(BatteryPlot(sim, rec.series))
    return sess


def _node(cfg: SessionConfig, profile, sim, omap, pilot, url: str, lockstep: bool):
    """(the bridge's node for the profile's wire, the ground station's face or None). With a
    telemetry ground station, its MANUAL_CONTROL takes over the pilot's sticks."""
    face = None
    if cfg.gcs_url and profile.gcs == "telemetry":
        from .hil.gcs import GcsFace
        face = GcsFace()
        face.battery = lambda: sim.battery
        pilot = face.pilot(fallback=pilot)
    rate = cfg.rate_hz or profile.sensor_rate_hz
    if profile.wire == "ardupilot-json":
        _check_json_wire(cfg, url, lockstep)
        from .hil.json_face import JsonFace
        return JsonFace(sim, profile, omap, rate_hz=rate), face
    return HilNode(sim, profile, omap, rate_hz=rate, pilot=pilot, lockstep=lockstep,
                   hint=_hint(profile, url)), face


@dataclass
class _Wiring:
    router: Router
    link: object
    run: str | None = None
    tlog_path: Path | None = None
    tlog: TlogWriter | None = None
    gcs: Link | None = None
    closers: list = field(default_factory=list)


def _wire(cfg: SessionConfig, profile, node, face, port, gcs_port, clock, with_rrd: bool) -> _Wiring:
    """The run's names and tlog, the controller's link and the ground station's, attached to
    the router. On any error everything opened here (and both ports) is closed."""
    router = Router()
    w = _Wiring(router, None)
    try:
        if cfg.log_dir is not None:
            w.run, paths = reserve_run(Path(cfg.log_dir), cfg.tag or profile.name,
                                       (".tlog", ".rrd") if with_rrd else (".tlog",), now=clock.unix_s())
            w.tlog_path = paths[".tlog"]
            w.tlog = TlogWriter(w.tlog_path, lambda: node.time_usec, exclusive=False)
            w.closers.append(w.tlog.close)
        if profile.wire == "ardupilot-json":
            from .hil.json_face import JsonLink
            link = JsonLink(port)
        else:
            link = Link(port, system_id=1, component_id=51, signing_key=cfg.signing_key,
                        signing_unix_s=clock.unix_s())
        w.link = link
        link.tap = w.tlog
        router.attach(link, node)
        if face is not None:
            w.gcs = Link(gcs_port, system_id=face.sysid, component_id=1)
            face.connect(link, w.gcs)
            router.attach(link, face)
            router.attach(w.gcs, face)
        elif cfg.gcs_url:
            from .hil.relay import GcsRelay
            w.gcs = Link(gcs_port, system_id=1, component_id=51)
            relay = GcsRelay(link, w.gcs)
            router.attach(link, relay)
            router.attach(w.gcs, relay)
    except BaseException:
        port.close()
        if gcs_port is not None:
            gcs_port.close()
        router.close()
        for c in w.closers:
            c()
        raise
    return w
