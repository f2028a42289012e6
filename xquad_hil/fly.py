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
from .proc import stop_process
from .sim.airframe import Airframe, load_airframe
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
    from .control.load import KK2, load
    preset = {"SL_ON": float(sc.self_level)} if ctrl in KK2 else None
    return load(ctrl, params_file, params.items(), preset, sc.source)


def _profile_name(ctrl: str) -> str:
    """The bridge's profile for a controller: the KK-2's numbering for it, the slot's otherwise."""
    from .control.load import KK2
    return "kk2" if ctrl in KK2 else "controller"


def fly(scenario: str = "hover", controller: str | None = None, link: str = "udp",
        realtime: bool = False, airframe="paper-x", seed: int = 0,
        log_dir: Path | None = Path("logs"), recorder: bool = True, spawn: bool = False,
        status=None, rate_hz: float | None = None, duration_s: float | None = None,
        flightgear: str | None = None, joystick: str | None = None, params: dict | None = None,
        wind=None, sensors=None, observers=(), clock=None, gcs: str | None = None,
        speed: float | None = None, expect=(), timeout_s: float | None = None,
        controller_params=None, kk2_params: dict | None = None, faults=()) -> dict:
    """Fly a scenario with a controller of the slot (the emulated KK-2 by default); returns
    the summary: its figures (sweep.metrics.FIGURES, the tracking figures in `tracking`) and
    the verdicts of the scenario's expectations with `expect` ("max_tilt_deg<15", ...) added
    or replacing them.

    controller: kk2, none, pid, lqr, se3, FILE.py:Class, package.module:Class or
    rotorpy:MODULE_OR_FILE:Class (None: the scenario's).
    link: direct (the controller called in this process, no MAVLink); mem (the controller's
    MAVLink node in this process over an in-memory link); udp, tcp, serial (the controller
    in its own process, `xquad-hil controller`, over a real loopback link).
    params: parameter values (name -> value) set before take-off; controller_params: a
    TOML file of them (applied first). kk2_params: the same as params (older name).
    gcs: a ground station's link URL (QGroundControl: udpout://127.0.0.1:14550); it sees the
    vehicle, its parameters and STATUSTEXT, and its MANUAL_CONTROL takes over the sticks.
    speed: lockstep pacing, simulated seconds per wall second (None: as fast as it goes).
    timeout_s: wall-clock limit; past it the flight stops ("interrupted": "FlightTimeout").
    faults: sim.faults.Fault, flown beside the scenario's [[faults]] (docs/faults.md).
    """
    from .ci.expect import expectations
    from .clock import Clock
    from .control.tracking import Tracking
    from .hil.profiles import load_profile
    from .sweep.metrics import FIGURES, FlightMetrics, stick_scaling
    clock = clock or Clock()
    sc = load_scenario(scenario)
    if faults:
        sc = dataclasses.replace(sc, faults=(*sc.faults, *faults))
    exps = expectations(sc.expect, expect, FIGURES)
    ctrl = controller or sc.controller
    params = {**(kk2_params or {}), **(params or {})}
    loaded = _controller(ctrl, sc, controller_params, params)
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    check_faults(sc.faults, af, lockstep_link=link != "direct" and not realtime)
    nominal = af                          # what the controller is told (not the disturbance)
    if sc.thrust_mismatch is not None:
        af = with_thrust_mismatch(af, sc.thrust_mismatch)
    hover_thr = af.speed_to_throttle(af.hover_speed_rad_s())
    if joystick is not None:        # "0,1,2,3": axes for roll, pitch, throttle, yaw
        from .pilot import JoystickPilot, parse_axes
        pilot = JoystickPilot(*parse_axes(joystick))
    else:
        pilot = ScenarioPilot(sc, hover_thr)
    profile = load_profile(_profile_name(ctrl))
    extra = {"controller": ctrl, "observes": loaded.observes}
    metrics = FlightMetrics(sc, af, stick_scaling(params))
    limit = [WallLimit(timeout_s)] if timeout_s else []
    flight = Flight(sc, ctrl, loaded, link, seed, exps, metrics)
    if link == "direct":
        if gcs or flightgear:
            raise UserError("--link direct has no MAVLink: --gcs and --flightgear need a link "
                            "(--link mem flies the same flight)")
        return _fly_direct(flight, params, profile, af, nominal, pilot, log_dir, recorder, spawn, status,
                           rate_hz, duration_s, wind, sensors, [metrics, *limit, *observers], clock,
                           1.0 if realtime else speed, extra)
    from .session import SessionConfig, build_session
    from .sim.environment import WindConfig
    node = None
    if link == "mem":
        from .control.node import ControllerNode
        from .link import Link, mem_pair
        port, ctrl_port = mem_pair()
        closers = []
        rate = rate_hz or profile.sensor_rate_hz
        node = ControllerNode(loaded.new(nominal, rate), nominal, profile, rate)
        _set_params(node.slot, params)
    else:
        port, ctrl_url, closers = _loopback(link)
    rec_factory = None
    if recorder and log_dir is not None:
        from .record.process import process_factory
        rec_factory = process_factory(scenario=sc.name, spawn=spawn, extra=extra, paced_only=True)
    cfg = SessionConfig(profile.name, airframe=af, lockstep=not realtime, speed=1.0 if realtime else speed,
                        seed=seed, log_dir=log_dir, tag=sc.name, rate_hz=rate_hz, flightgear=flightgear,
                        wind=wind or WindConfig(), sensors=sensors, gcs_url=gcs,
                        connect_timeout_s=min(20.0, timeout_s) if timeout_s else 20.0,
                        crash_ends_flight=sc.crash_ends_flight, faults=sc.faults)
    sess = build_session(cfg, pilot=pilot, recorder_factory=rec_factory, port=port, status=status,
                         clock=clock, observers=[metrics, *limit, *observers])
    track = Tracking(pilot.reference, sc.reference, af, sess.recorder, energy=metrics)
    sess.scheduler.observers.insert(1, track)
    if sess.recorder is not None:
        from .hil.estimate import TelemetryTap
        sess.router.attach(sess.link, TelemetryTap(sess.node, sess.recorder.series))
    proc = None
    if node is not None:
        ctrl_link = Link(ctrl_port, system_id=1, component_id=1)
        sess.router.attach(ctrl_link, node)
        ctrl_link.send(node.heartbeat())
    else:
        cmd = [sys.executable, "-m", "xquad_hil", "controller", ctrl, "--quiet", "--exit-after-silence", "5",
               "--link", ctrl_url, "--profile", profile.name, "--airframe", nominal.source]
        if rate_hz:
            cmd += ["--rate", str(rate_hz)]
        if controller_params is not None:
            cmd += ["--controller-params", str(controller_params)]
        for k, v in _assignments(ctrl, sc, params).items():
            cmd += ["--param", f"{k}={v}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)
    t0 = clock.monotonic()
    interrupted = None
    try:
        sess.scheduler.run(duration_s=duration_s or sc.duration_s)
    except (KeyboardInterrupt, FlightTimeout) as e:   # Ctrl-C, SIGTERM, --timeout: the flight so far
        interrupted = e
    finally:
        t_end = clock.monotonic()
        wall = t_end - t0
        loop_wall = t_end - sess.scheduler.t_wall0 if sess.scheduler.t_wall0 else wall
        if proc is not None:
            stop_process(proc)
        sess.close()
        for c in closers:
            c()
    n, tm = sess.node, sess.scheduler.timing
    return {
        **flight.summary(sess.sim.truth, wall, loop_wall, n.c, track, n.armed, n.events,
                         node.fault if node is not None else None, node.slot if node is not None else None,
                         interrupted, sess.sim),
        "mode": "realtime" if realtime else "lockstep",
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


def _assignments(ctrl: str, sc, params: dict) -> dict:
    """--param values for the controller's own process: the scenario's switches and the user's."""
    from .control.load import KK2
    return {**({"SL_ON": float(sc.self_level)} if ctrl in KK2 else {}), **params}


def _set_params(slot, params: dict) -> None:
    """The user's values once more through the controller's own PARAM_SET path (the KK-2
    links roll and pitch gains so); they were checked when the controller was loaded."""
    for k, v in params.items():
        slot.set_param(k, float(v))


STOPPED = {"Terminated": "stopped by SIGTERM", "KeyboardInterrupt": "stopped by Ctrl-C"}


class Flight:
    """What both placements' summaries share: the scenario, the controller, the figures."""

    def __init__(self, sc, ctrl, loaded, link, seed, exps, metrics):
        self.sc, self.ctrl, self.loaded, self.link, self.seed = sc, ctrl, loaded, link, seed
        self.exps, self.metrics = exps, metrics

    def summary(self, s, wall, loop_wall, c, track, armed, events, fault, slot, interrupted, sim=None) -> dict:
        from .ci.expect import check
        from .sweep.metrics import TRACKING
        tracking = {k: _figure(v) for k, v in track.result().items()}
        figures = {k: _figure(v) for k, v in self.metrics.result().items()}
        figures.update({col: tracking[k] for col, k in TRACKING.items()})
        figures.update(crashed=s.crashed, landed=s.landed)
        verdicts = check(self.exps, figures)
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
            "met": all(v.met for v in verdicts),
            "controller_fault": str(fault) if fault is not None else None,
            "controller_traceback": fault.detail if fault is not None else None,
            "controller_late_loops": slot.late if slot is not None else None,
            "events": [f"{t:.2f} {k}: {txt}" for t, k, txt in events],
            "faults": [f.as_dict() for f in (sim.faults if sim is not None else ())],
            "battery": battery_summary(sim.injection) if sim is not None and sim.battery is not None else None,
            "interrupted": type(interrupted).__name__ if interrupted is not None else None,
            "stop_reason": STOPPED.get(type(interrupted).__name__, str(interrupted)) if interrupted else None,
        }


def _fly_direct(flight, params, profile, af, nominal, pilot, log_dir, recorder, spawn, status,
                rate_hz, duration_s, wind, sensors, observers, clock, speed, extra) -> dict:
    """`fly --link direct`: the controller called in this process (control/direct.py)."""
    from types import SimpleNamespace
    from .control.direct import DirectLoop
    from .control.slot import Slot
    from .control.tracking import Tracking
    from .runs import reserve_run
    from .sim.environment import WindConfig
    from .sim.sensors import SensorConfig
    from .sim.simulator import Simulator
    sc = flight.sc
    rate = rate_hz or profile.sensor_rate_hz
    sensors = sensors or SensorConfig(gps_rate_hz=profile.gps_rate_hz, gps_delay_s=profile.gps_delay_s)
    sim = Simulator(af, seed=flight.seed, wind=wind or WindConfig(), sensors=sensors,
                    crash_ends_flight=sc.crash_ends_flight, faults=sc.faults)
    slot = Slot(flight.loaded.new(nominal, rate), len(af.rotors), rate)
    _set_params(slot, params)
    run = rec = tel = None
    if recorder and log_dir is not None:
        from .record.recording import recorder_factory
        run, paths = reserve_run(Path(log_dir), sc.name, (".rrd",), now=clock.unix_s())
        sess = SimpleNamespace(sim=sim, node=SimpleNamespace(profile=profile), run=run, seed=flight.seed)
        rec = recorder_factory(sc.name, spawn, {**extra, "link": "direct"})(paths[".rrd"], sess)

        def tel(t_s, values, series=rec.series):
            for k, v in values.items():
                series(f"plots/ctrl/{k}", t_s, [float(v)])
    track = Tracking(pilot.reference, sc.reference, af, rec, energy=flight.metrics)
    if rec is not None and sim.battery is not None:
        from .record.battery import BatteryPlot
        observers = [*observers, BatteryPlot(sim, rec.series)]
    loop = DirectLoop(sim, slot, profile, rate_hz=rate, pilot=pilot,
                      observers=[observers[0], track, *observers[1:], *([rec] if rec is not None else [])],
                      clock=clock, speed=speed, status=status, telemetry=tel)
    t0 = clock.monotonic()
    interrupted = None
    try:
        loop.run(duration_s or sc.duration_s)
    except (KeyboardInterrupt, FlightTimeout) as e:
        interrupted = e
    finally:
        wall = clock.monotonic() - t0
        if rec is not None:
            rec.close()
    c = loop.c
    return {
        **flight.summary(sim.truth, wall, loop.wall_s or wall, c, track, loop.armed, loop.events, loop.fault,
                         slot, interrupted, sim),
        "mode": "lockstep", "loop_cpu_s": round(loop.cpu_s, 4), "dropped_answers": loop.dropped,
        "timing": {"overruns": 0, "skipped_sensor_steps": 0, "longest_stall_ms": 0.0, "closest_sends_ms": None},
        "link_stats": {"tx_msgs": 0, "rx_msgs": 0, "bad_frames": 0, "lockstep_timeouts": 0,
                       "nonfinite_controls": 0, "failsafes": c.failsafes, "fault_drops": c.fault_drops},
        "run": run, "tlog": None, "rrd": str(rec.path) if rec is not None else None, "gcs": None,
    }


def battery_summary(inj) -> dict:
    """The pack over the flight (sim.injection's): voltages (V), charge used (mAh), what is left (%)."""
    b = inj.battery_state
    return {"start_v": round(inj.started_v, 3), "end_v": round(b.voltage_v, 3), "min_v": round(inj.min_v, 3),
            "used_mah": round(b.consumed_mah, 1), "remaining_pct": round(b.remaining_pct, 1),
            "current_a": round(b.current_a, 2)}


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
    lines = [
        f"scenario {s['scenario']} ({s['controller']}, {s['observes']}-fed, {s['link']}, {s['mode']}, "
        f"seed {s['seed']})",
        f"  simulated {s['sim_duration_s']:.2f} s in {s['loop_wall_s']:.2f} s after the handshake "
        f"({s['wall_s']:.2f} s in all): {s['real_time_factor']}x real time, {s['exchanges_per_s']} exchanges/s",
        f"  max tilt {s['max_tilt_deg']:.1f} deg, max altitude {s['max_altitude_m']:.2f} m, "
        f"final position NED {s['final_pos_ned_m']} m",
        f"  {'CRASHED' if s['crashed'] else 'no crash'}, {'landed' if s['landed'] else 'airborne'}, "
        f"{'armed' if s['armed_at_end'] else 'disarmed'}",
        *track,
        f"  energy {s['energy_j']:.0f} J (rotor shafts)",
        *([f"  battery: {b['start_v']:.1f} -> {b['end_v']:.1f} V ({b['min_v']:.1f} V at the lowest), "
           f"{b['used_mah']:,.0f} mAh used, {b['remaining_pct']:.0f} % left"] if (b := s.get("battery")) else []),
        link,
        *(f"  event {e}" for e in s["events"]),
        *(f"  {'met' if v['met'] else 'MISSED'} {v['line']}" for v in s["expectations"]),
        f"  logs: {s['tlog'] or 'no tlog (direct)'}" + (f", {s['rrd']}" if s["rrd"] else ""),
    ]
    return "\n".join(lines)
