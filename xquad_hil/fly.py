"""`xquad-hil fly`: a controller (the emulated KK-2 by default) and the simulator flying
a scenario: the controller in its own process over a real loopback link (UDP, TCP or a
pty pair), as a node in this process over an in-memory link, or called directly.
"""
from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import time
import tty
from pathlib import Path

from .errors import UserError, UserTimeout
from .flightspec import FlightSpec, airframe_of
from .proc import stop_process
from .link.ports import TcpPort, UdpPort, parse_url
from .pilot import ScenarioPilot, load_scenario
from .sim.faults import check_faults
from .sim.simulator import with_thrust_mismatch


class FlightTimeout(UserTimeout):
    """The flight ran past its wall-clock limit (`fly --timeout`, a sweep's limits.wall_s)."""


class WallLimit:
    """Observer that stops a flight after `limit_s` of wall time (checked every 64 steps)."""

    def __init__(self, limit_s: float, clock=time.monotonic):
        self.limit_s, self.clock = limit_s, clock
        self.t0 = clock()
        self.n = 0

    def step(self, s) -> None:
        self.n += 1
        if self.n & 63 == 0 and self.clock() - self.t0 > self.limit_s:
            raise FlightTimeout(f"timed out: wall limit {self.limit_s:g} s passed at "
                                f"t={s.truth.t_s:.2f} s simulated")


def _figure(v):
    """A metric as the summary carries it: None for no value (JSON has no NaN)."""
    return None if isinstance(v, float) and math.isnan(v) else v


def _loopback(kind: str):
    """(bridge port, controller URL, things to close) for a loopback link."""
    if kind == "udp":
        p = UdpPort(parse_url("udpin://127.0.0.1:0"))
        return p, f"udpout://127.0.0.1:{p.local_port}", []
    if kind == "tcp":
        p = TcpPort(parse_url("tcpin://127.0.0.1:0"))
        port = p.listener.getsockname()[1]
        return p, f"tcpout://127.0.0.1:{port}", []
    if kind == "serial":
        from .link.ports import FdPort
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        return FdPort(parse_url(f"fd://{master}")), f"serial://{os.ttyname(slave)}:921600", \
            [lambda: os.close(slave)]
    raise ValueError(f"unknown link kind {kind!r} (udp, tcp, serial, mem, direct)")


def _controller(ctrl: str, sc, params_file, params: dict):
    """The controller named by --controller (or the scenario), its parameters checked."""
    from .controllers import KK2, load
    preset = {"SL_ON": float(sc.self_level)} if ctrl in KK2 else None
    return load(ctrl, params_file, params.items(), preset, sc.source)


def _profile_name(ctrl: str) -> str:
    """The bridge's profile for a controller: the KK-2's numbering for it, the slot's otherwise."""
    from .controllers import KK2
    return "kk2" if ctrl in KK2 else "controller"


def fly(spec: FlightSpec, *, status=None, observers=(), clock=None) -> dict:
    """Fly one flight (flightspec.py: its scenario, controller, link, pacing, ...); returns
    the summary: its figures (record.metrics.FIGURES, the tracking figures in `tracking`) and
    the verdicts of the scenario's expectations with the spec's `expect` added or replacing them.

    link.kind: direct (the controller called in this process, no MAVLink); mem (the
    controller's MAVLink node in this process over an in-memory link); udp, tcp, serial (the
    controller in its own process, `xquad-hil controller`, over a real loopback link).
    status: the live status line; observers: more observers of each step (after the
    summary's own); clock: the wall clock (clock.Clock). A wall-clock limit
    (pacing.timeout_s) stops the flight ("interrupted": "FlightTimeout").
    """
    from .clock import Clock
    flight = Flight(spec, clock or Clock(), observers)
    if spec.link.kind == "direct":
        if spec.link.gcs or spec.link.flightgear:
            raise UserError("--link direct has no MAVLink: --gcs and --flightgear need a link "
                            "(--link mem flies the same flight)")
        return _fly_direct(flight, status)
    return _fly_linked(flight, status)


class Flight:
    """One flight's parts, built from its spec: the scenario, the controller, the airframe
    (and the nominal one the controller is told), the pilot, the figures' observers."""

    def __init__(self, spec: FlightSpec, clock, observers=()):
        from .ci.expect import expectations
        from .control.tracking import Tracking
        from .hil.profiles import load_profile
        from .record.metrics import FIGURES, FlightMetrics, stick_scaling
        self.spec, self.clock, self.link, self.seed = spec, clock, spec.link.kind, spec.seed
        sc = load_scenario(spec.scenario.file)
        if spec.faults:                       # the spec's faults fly beside the scenario's [[faults]]
            sc = dataclasses.replace(sc, faults=(*sc.faults, *spec.faults))
        self.sc = sc
        self.exps = expectations(sc.expect, spec.expect, FIGURES)
        self.ctrl = spec.controller.name or sc.controller
        self.params = dict(spec.controller.params)
        self.loaded = _controller(self.ctrl, sc, spec.controller.params_file, self.params)
        af = self.nominal = airframe_of(spec.airframe)     # what the controller is told (not the disturbance)
        check_faults(sc.faults, af, lockstep_link=self.link != "direct" and not spec.pacing.realtime)
        if sc.thrust_mismatch is not None:
            af = with_thrust_mismatch(af, sc.thrust_mismatch)
        self.af = af
        self.wind = spec.wind if spec.wind is not None else sc.wind   # the spec's, else the scenario's
        self.pilot = _pilot(spec.scenario.joystick, sc, af)
        self.profile = load_profile(_profile_name(self.ctrl))
        self.extra = {"controller": self.ctrl, "observes": self.loaded.observes}
        self.metrics = FlightMetrics(sc, af, stick_scaling(self.params))
        limit = [WallLimit(spec.pacing.timeout_s)] if spec.pacing.timeout_s else []
        self.observers = [self.metrics, *limit, *observers]
        self.duration_s = spec.scenario.duration_s or sc.duration_s
        self.speed = 1.0 if spec.pacing.realtime else spec.pacing.speed
        self.log_dir = Path(spec.logging.dir) if spec.logging.dir else None
        self.recording = spec.logging.rerun and self.log_dir is not None
        self.tracking = lambda recorder: Tracking(self.pilot.reference, sc.reference, af, recorder,
                                                  energy=self.metrics)

    def fly(self, run, close) -> tuple[float, float, BaseException | None]:
        """run(duration_s) the flight, then close(), whatever ends it: (wall clock at the start,
        at the end before closing, the interruption: Ctrl-C, SIGTERM, the timeout, or None)."""
        t0 = self.clock.monotonic()
        interrupted = None
        try:
            run(self.duration_s)
        except (KeyboardInterrupt, FlightTimeout) as e:   # Ctrl-C, SIGTERM, --timeout: the flight so far
            interrupted = e
        finally:
            t_end = self.clock.monotonic()
            close()
        return t0, t_end, interrupted

    def summary(self, sim, wall, loop_wall, c, track, armed, events, fault, slot, interrupted) -> dict:
        """The flight's summary from its simulator at the end (sim.Simulator) and the rest."""
        from .ci.expect import check
        from .record.metrics import TRACKING
        s = sim.truth
        tracking = {k: _figure(v) for k, v in track.result().items()}
        figures = {k: _figure(v) for k, v in self.metrics.result().items()}
        figures.update({col: tracking[k] for col, k in TRACKING.items()})
        figures.update(crashed=s.crashed, landed=s.landed)
        figures = rounded(figures)
        verdicts = check(self.exps, figures)
        fault_text = str(fault) if fault is not None else _fault_told(events)
        return {
            "scenario": self.sc.name, "controller": self.ctrl, "observes": self.loaded.observes,
            "link": self.link, "seed": self.seed,
            "sim_duration_s": round(s.t_s, 6), "wall_s": round(wall, 3),
            "loop_wall_s": round(loop_wall, 3),   # after the handshake (start-up of the controller excluded)
            "real_time_factor": round(s.t_s / loop_wall, 2) if loop_wall > 0 else None,
            "exchanges": c.exchanges,
            "exchanges_per_s": round(c.exchanges / loop_wall, 1) if loop_wall > 0 else None,
            **figures,
            "tracking": {k: round(v, 4) if isinstance(v, float) else v for k, v in tracking.items()},
            "final_pos_ned_m": [round(v, 3) for v in s.pos_ned_m],
            "final_truth": s,
            "armed_at_end": armed,
            "expectations": [v.as_dict() for v in verdicts],
            "met": interrupted is None and all(v.met for v in verdicts),
            "verdict": _verdict(interrupted, verdicts),
            "controller_fault": fault_text,
            "controller_traceback": fault.detail if fault is not None else None,
            "controller_late_loops": slot.late if slot is not None else None,
            "events": [f"{t:.2f} {k}: {txt}" for t, k, txt in events],
            "faults": [f.as_dict() for f in self.sc.faults],
            "battery": battery_summary(sim.injection) if sim.battery is not None else None,
            "interrupted": type(interrupted).__name__ if interrupted is not None else None,
            "stop_reason": STOPPED.get(type(interrupted).__name__, str(interrupted)) if interrupted else None,
        }


def _assignments(ctrl: str, sc, params: dict) -> dict:
    """--param values for the controller's own process: the scenario's switches and the user's."""
    from .controllers import KK2
    return {**({"SL_ON": float(sc.self_level)} if ctrl in KK2 else {}), **params}


def _set_params(slot, params: dict) -> None:
    """The user's values once more through the controller's own PARAM_SET path (the KK-2
    links roll and pitch gains so); they were checked when the controller was loaded."""
    for k, v in params.items():
        slot.set_param(k, float(v))


STOPPED = {"Terminated": "stopped by SIGTERM", "KeyboardInterrupt": "stopped by Ctrl-C"}


def _pilot(joystick: str | None, sc, af):
    """The stick source: a game controller ("0,1,2,3": axes for roll, pitch, throttle, yaw), or
    the scenario played from the airframe's hover throttle."""
    if joystick is not None:
        from .pilot import JoystickPilot, parse_axes
        return JoystickPilot(*parse_axes(joystick))
    return ScenarioPilot(sc, af.speed_to_throttle(af.hover_speed_rad_s()))


FAULT = "controller fault: "      # how a controller's node says its fault (control/node.py)


def _fault_told(events) -> str | None:
    """A controller's fault as its own process said it over the link (STATUSTEXT), else None."""
    return next((txt[len(FAULT):] for _, k, txt in events if k == "controller" and txt.startswith(FAULT)), None)


def _verdict(interrupted, verdicts) -> str:
    """met, missed, or why the flight was not judged: timed out, stopped by Ctrl-C or SIGTERM."""
    if interrupted is not None:
        return "timed out" if isinstance(interrupted, FlightTimeout) else \
            STOPPED.get(type(interrupted).__name__, str(interrupted))
    return "met" if all(v.met for v in verdicts) else "missed"


def rounded(figures: dict) -> dict:
    """Each float figure rounded to its precision (record.metrics.PRECISION)."""
    from .record.metrics import PRECISION
    return {k: round(v, PRECISION[k]) if isinstance(v, float) and k in PRECISION else v
            for k, v in figures.items()}


def _fly_direct(flight: Flight, status) -> dict:
    """`fly --link direct`: the controller called in this process (control/direct.py)."""
    from .control.direct import DirectLoop
    from .control.slot import Slot
    from .sim.sensors import SensorConfig
    from .sim.simulator import Simulator
    spec, sc, profile, af = flight.spec, flight.sc, flight.profile, flight.af
    rate = spec.pacing.rate_hz or profile.sensor_rate_hz
    sensors = spec.sensors or SensorConfig(gps_rate_hz=profile.gps_rate_hz, gps_delay_s=profile.gps_delay_s)
    sim = Simulator(af, seed=flight.seed, wind=flight.wind, sensors=sensors, crash_ends_flight=sc.crash_ends_flight)
    sim.schedule(sc.faults)
    slot = Slot(flight.loaded.new(flight.nominal, rate), len(af.rotors), rate)
    _set_params(slot, flight.params)
    run, rec, tel = _direct_recording(flight, sim) if flight.recording else (None, None, None)
    track = flight.tracking(rec)
    metrics, *rest = flight.observers
    if rec is not None and sim.battery is not None:
        from .record.battery import BatteryPlot
        rest.append(BatteryPlot(sim, rec.series))
    loop = DirectLoop(sim, slot, profile, rate_hz=rate, pilot=flight.pilot,
                      observers=[metrics, track, *rest, *([rec] if rec is not None else [])],
                      clock=flight.clock, speed=flight.speed, status=status, telemetry=tel)
    t0, t_end, interrupted = flight.fly(loop.run, rec.close if rec is not None else lambda: None)
    wall, c = t_end - t0, loop.c
    return {
        **flight.summary(sim, wall, loop.wall_s or wall, c, track, loop.armed, loop.events, loop.fault,
                         slot, interrupted),
        "mode": "lockstep", "loop_cpu_s": round(loop.cpu_s, 4), "dropped_answers": loop.dropped,
        "timing": {"overruns": 0, "skipped_sensor_steps": 0, "longest_stall_ms": 0.0, "closest_sends_ms": None},
        "link_stats": {"tx_msgs": 0, "rx_msgs": 0, "bad_frames": 0, "lockstep_timeouts": 0,
                       "nonfinite_controls": 0, "failsafes": c.failsafes, "fault_drops": c.fault_drops},
        "run": run, "tlog": None, "rrd": str(rec.path) if rec is not None else None, "gcs": None,
    }


def _direct_recording(flight: Flight, sim):
    """(run name, the .rrd recorder, the controller's telemetry into it) of a direct flight."""
    from types import SimpleNamespace
    from .record.recording import recorder_factory
    from .runs import reserve_run
    sc = flight.sc
    run, paths = reserve_run(flight.log_dir, sc.name, (".rrd",), now=flight.clock.unix_s())
    sess = SimpleNamespace(sim=sim, node=SimpleNamespace(profile=flight.profile), run=run, seed=flight.seed)
    rec = recorder_factory(sc.name, flight.spec.logging.spawn, {**flight.extra, "link": "direct"})(paths[".rrd"], sess)

    def tel(t_s, values, series=rec.series):
        for k, v in values.items():
            series(f"plots/ctrl/{k}", t_s, [float(v)])
    return run, rec, tel


def _fly_linked(flight: Flight, status) -> dict:
    """`fly --link mem|udp|tcp|serial`: the bridge's session and the controller over a link."""
    spec = flight.spec
    sess, node, proc, closers = _linked_session(flight, status)
    track = flight.tracking(sess.recorder)
    sess.scheduler.observers.insert(1, track)

    def close():
        if proc is not None:
            stop_process(proc)
        sess.close()
        for c in closers:
            c()
    t0, t_end, interrupted = flight.fly(lambda d: sess.scheduler.run(duration_s=d), close)
    wall = t_end - t0
    loop_wall = t_end - sess.scheduler.t_wall0 if sess.scheduler.t_wall0 else wall
    n, tm = sess.node, sess.scheduler.timing
    return {
        **flight.summary(sess.sim, wall, loop_wall, n.c, track, n.armed, n.events,
                         node.fault if node is not None else None, node.slot if node is not None else None,
                         interrupted),
        "mode": "realtime" if spec.pacing.realtime else "lockstep",
        "timing": {"overruns": tm.overruns, "skipped_sensor_steps": n.c.skipped_steps,
                   "longest_stall_ms": round(tm.longest_stall_s * 1e3, 2),
                   "closest_sends_ms": round(tm.closest_sends_s * 1e3, 3) if tm.period_err_s else None},
        "link_stats": {**sess.link.stats(), "lockstep_timeouts": n.c.lockstep_timeouts,
                       "nonfinite_controls": n.c.nonfinite_controls, "failsafes": n.c.failsafes,
                       "fault_drops": n.c.fault_drops},
        "run": sess.run,
        "tlog": str(sess.tlog_path) if sess.tlog_path else None,
        "rrd": str(sess.recorder.path) if sess.recorder is not None else None,
        "gcs": {**sess.gcs_face.counts, **sess.gcs_link.stats()} if sess.gcs_face is not None else None,
    }


def _linked_session(flight: Flight, status):
    """(session, the controller's node in this process or None, its process or None, things
    to close): the bridge's session with the controller attached (mem) or started (udp, ...)."""
    from .session import SessionConfig, build_session
    spec, profile = flight.spec, flight.profile
    node = None
    if flight.link == "mem":
        from .control.node import ControllerNode
        from .link import mem_pair
        port, ctrl_port = mem_pair()
        closers = []
        rate = spec.pacing.rate_hz or profile.sensor_rate_hz
        node = ControllerNode(flight.loaded.new(flight.nominal, rate), flight.nominal, profile, rate)
        _set_params(node.slot, flight.params)
    else:
        port, ctrl_url, closers = _loopback(flight.link)
    rec_factory = None
    if flight.recording:
        from .record.process import process_factory
        rec_factory = process_factory(scenario=flight.sc.name, spawn=spec.logging.spawn, extra=flight.extra,
                                      paced_only=True)
    timeout_s = spec.pacing.timeout_s
    cfg = SessionConfig(profile.name, airframe=flight.af, lockstep=not spec.pacing.realtime, speed=flight.speed,
                        seed=flight.seed, log_dir=flight.log_dir, tag=flight.sc.name, rate_hz=spec.pacing.rate_hz,
                        flightgear=spec.link.flightgear, wind=flight.wind, sensors=spec.sensors,
                        gcs_url=spec.link.gcs, connect_timeout_s=min(20.0, timeout_s) if timeout_s else 20.0,
                        crash_ends_flight=flight.sc.crash_ends_flight, faults=flight.sc.faults)
    sess = build_session(cfg, pilot=flight.pilot, recorder_factory=rec_factory, port=port, status=status,
                         clock=flight.clock, observers=flight.observers)
    proc = None
    try:
        if sess.recorder is not None:
            from .hil.estimate import TelemetryTap
            sess.router.attach(sess.link, TelemetryTap(sess.node, sess.recorder.series))
        if node is not None:
            from .link import Link
            ctrl_link = Link(ctrl_port, system_id=1, component_id=1)
            sess.router.attach(ctrl_link, node)
            ctrl_link.send(node.heartbeat())
        else:
            proc = _start_controller(flight, ctrl_url)
    except BaseException:                 # the session's logs and ports, and the pty's other end
        sess.close()
        for c in closers:
            c()
        raise
    return sess, node, proc, closers


def _start_controller(flight: Flight, url: str):
    """`xquad-hil controller` in its own process on the link's other end."""
    spec = flight.spec
    cmd = [sys.executable, "-m", "xquad_hil", "controller", flight.ctrl, "--quiet", "--exit-after-silence", "5",
           "--link", url, "--profile", flight.profile.name, "--airframe", flight.nominal.source]
    if spec.pacing.rate_hz:
        cmd += ["--rate", str(spec.pacing.rate_hz)]
    if spec.controller.params_file is not None:
        cmd += ["--controller-params", str(spec.controller.params_file)]
    for k, v in _assignments(flight.ctrl, flight.sc, flight.params).items():
        cmd += ["--param", f"{k}={v}"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)


def battery_summary(inj) -> dict:
    """The pack over the flight (sim.injection's): voltages (V), charge used (mAh), what is left (%)."""
    b = inj.battery_state
    return {"start_v": round(inj.started_v, 3), "end_v": round(b.voltage_v, 3), "min_v": round(inj.min_v, 3),
            "used_mah": round(b.consumed_mah, 1), "remaining_pct": round(b.remaining_pct, 1),
            "current_a": round(b.current_a, 2)}


def battery_line(b: dict) -> str:
    """`  battery: 12.5 -> 11.2 V (11.1 V at the lowest), 1,240 mAh used, 44 % left`"""
    return (f"  battery: {b['start_v']:.1f} -> {b['end_v']:.1f} V ({b['min_v']:.1f} V at the lowest), "
            f"{b['used_mah']:,.0f} mAh used, {b['remaining_pct']:.0f} % left")


def summary_text(s: dict) -> str:
    """The summary as `fly` prints it: a few lines."""
    ls, tr = s["link_stats"], s["tracking"]
    track = []
    if tr["rms_pos_err_m"] is not None:
        track.append(f"  tracking: position error rms {tr['rms_pos_err_m']:.3f} m, max {tr['max_pos_err_m']:.3f} m; "
                     f"attitude error rms {tr['rms_att_err_deg']:.2f} deg"
                     + (f"; step settled in {tr['settling_s']:.2f} s" if tr["settling_s"] is not None else "")
                     + (f", overshoot {tr['overshoot_pct']:.1f} %" if tr["overshoot_pct"] is not None else ""))
    link = (f"  link: direct (no MAVLink), {s['controller_late_loops']} loops longer than the period"
            if s["link"] == "direct" else
            f"  link: {ls['tx_msgs']} sent, {ls['rx_msgs']} received, {ls['bad_frames']} bad frames, "
            f"{ls['lockstep_timeouts']} lockstep timeouts")
    judged = [f"  {'met' if v['met'] else 'MISSED'} {v['line']}" for v in s["expectations"]]
    if s["interrupted"] and s["expectations"]:
        judged = [f"  not judged ({s['verdict']}): {len(s['expectations'])} expectations"]
    lines = [
        f"scenario {s['scenario']} ({s['controller']}, {s['observes']}-fed, {s['link']}, {s['mode']}, "
        f"seed {s['seed']})",
        f"  simulated {s['sim_duration_s']:.2f} s in {s['loop_wall_s']:.2f} s after the handshake "
        f"({s['wall_s']:.2f} s in all): {s['real_time_factor']}x real time, {s['exchanges_per_s']} exchanges/s",
        f"  max tilt {s['max_tilt_deg']:.1f} deg, max altitude {s['max_altitude_m']:.2f} m, "
        f"final position NED {s['final_pos_ned_m']} m",
        f"  {states_text(s['crashed'], s['landed'], s['armed_at_end'])}",
        *track,
        f"  energy {s['energy_j']:.0f} J (rotor shafts)",
        *([battery_line(s["battery"])] if s.get("battery") else []),
        link,
        *(f"  event {e}" for e in s["events"]),
        *judged,
        f"  logs: {s['tlog'] or 'no tlog (direct)'}" + (f", {s['rrd']}" if s["rrd"] else ""),
    ]
    return "\n".join(lines)


def states_text(crashed: bool, landed: bool, armed: bool) -> str:
    """The vehicle's end states in words that do not contradict each other: a wreck is on the
    ground, not landed; armed is the controller's word, not the vehicle's."""
    if crashed:
        return "CRASHED, " + ("on the ground" if landed else "airborne again") + \
            (", the controller still armed" if armed else ", the controller disarmed")
    return f"no crash, {'landed' if landed else 'airborne'}, {'armed' if armed else 'disarmed'}"
