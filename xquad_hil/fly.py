"""`xquad-hil fly`: a controller (the emulated KK-2 by default) and the simulator flying
a scenario: the controller in its own process over a real loopback link (UDP, TCP or a
pty pair), as a node in this process over an in-memory link, or called directly.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tty
from pathlib import Path

from .errors import UserError
from .proc import stop_process
from .sim.airframe import Airframe, load_airframe
from .link.ports import TcpPort, UdpPort, parse_url
from .pilot import ScenarioPilot, load_scenario
from .sim.simulator import with_thrust_mismatch


class FlightStats:
    """Summary figures gathered while flying (an observer of the HIL node's steps)."""

    def __init__(self):
        self._cos_min = 1.0       # cos of the largest tilt seen (z body against down)
        self.max_alt_m = 0.0

    def step(self, sample) -> None:
        tr = sample.truth
        _, qx, qy, _ = tr.q_ned_frd
        c = 1 - 2 * (qx * qx + qy * qy)
        if c < self._cos_min:
            self._cos_min = c
        if -tr.pos_ned_m[2] > self.max_alt_m:
            self.max_alt_m = -tr.pos_ned_m[2]

    @property
    def tilt(self) -> float:
        return math.degrees(math.acos(max(-1.0, min(1.0, self._cos_min))))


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
    raise ValueError(f"unknown link kind {kind!r} (udp, tcp, serial, mem)")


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
        speed: float | None = None, controller_params=None, kk2_params: dict | None = None) -> dict:
    """Fly a scenario with a controller of the slot (the emulated KK-2 by default); returns
    the summary.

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
    """
    from .clock import Clock
    from .control.tracking import Tracking
    from .hil.profiles import load_profile
    clock = clock or Clock()
    sc = load_scenario(scenario)
    ctrl = controller or sc.controller
    params = {**(kk2_params or {}), **(params or {})}
    loaded = _controller(ctrl, sc, controller_params, params)
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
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
    if link == "direct":
        if gcs or flightgear:
            raise UserError("--link direct has no MAVLink: --gcs and --flightgear need a link "
                            "(--link mem flies the same flight)")
        return _fly_direct(sc, loaded, params, profile, af, nominal, pilot, seed, log_dir, recorder,
                           spawn, status, rate_hz, duration_s, wind, sensors, observers, clock,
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
    stats = FlightStats()
    cfg = SessionConfig(profile.name, airframe=af, lockstep=not realtime, speed=1.0 if realtime else speed,
                        seed=seed, log_dir=log_dir, tag=sc.name, rate_hz=rate_hz, flightgear=flightgear,
                        wind=wind or WindConfig(), sensors=sensors, connect_timeout_s=20.0, gcs_url=gcs)
    sess = build_session(cfg, pilot=pilot, recorder_factory=rec_factory, port=port, status=status,
                         clock=clock, observers=[stats, *observers])
    track = Tracking(pilot.reference, sc.reference, af, sess.recorder)
    sess.scheduler.observers.insert(1, track)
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
        for k, v in loaded_assignments(loaded, ctrl, sc, params).items():
            cmd += ["--param", f"{k}={v}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)
    t0 = clock.monotonic()
    interrupted = None
    try:
        sess.scheduler.run(duration_s=duration_s or sc.duration_s)
    except KeyboardInterrupt as e:      # Ctrl-C or SIGTERM: the summary so far, logs closed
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
    n = sess.node
    fault = node.fault if node is not None else None
    return {
        **_summary(sc, ctrl, loaded, link, seed, sess.sim.truth, wall, loop_wall, n.c, stats, track, n.armed,
                   n.events, fault, node.slot if node is not None else None),
        "mode": "realtime" if realtime else "lockstep",
        "link_stats": {**sess.link.stats(), "lockstep_timeouts": n.c.lockstep_timeouts,
                       "nonfinite_controls": n.c.nonfinite_controls, "failsafes": n.c.failsafes},
        "run": sess.run,
        "tlog": str(sess.tlog_path) if sess.tlog_path else None,
        "rrd": str(sess.recorder.path) if sess.recorder is not None else None,
        "gcs": {**sess.gcs_face.counts, **sess.gcs_link.stats()} if sess.gcs_face is not None else None,
        "interrupted": type(interrupted).__name__ if interrupted is not None else None,
    }


def loaded_assignments(loaded, ctrl: str, sc, params: dict) -> dict:
    """--param values for the controller's own process: the scenario's switches and the user's."""
    from .control.load import KK2
    return {**({"SL_ON": float(sc.self_level)} if ctrl in KK2 else {}), **params}


def _set_params(slot, params: dict) -> None:
    """The user's values once more through the controller's own PARAM_SET path (the KK-2
    links roll and pitch gains so); they were checked when the controller was loaded."""
    for k, v in params.items():
        slot.set_param(k, float(v))


def _summary(sc, ctrl, loaded, link, seed, s, wall, loop_wall, c, stats, track, armed, events, fault,
             slot) -> dict:
    """The summary figures both placements share."""
    return {
        "scenario": sc.name, "controller": ctrl, "observes": loaded.observes, "link": link, "seed": seed,
        "sim_duration_s": round(s.t_s, 6), "wall_s": round(wall, 3),
        "loop_wall_s": round(loop_wall, 3),   # after the handshake (start-up of the controller excluded)
        "real_time_factor": round(s.t_s / loop_wall, 2) if loop_wall > 0 else None,
        "exchanges": c.exchanges,
        "exchanges_per_s": round(c.exchanges / loop_wall, 1) if loop_wall > 0 else None,
        "max_tilt_deg": round(stats.tilt, 2), "max_altitude_m": round(stats.max_alt_m, 3),
        "final_pos_ned_m": [round(v, 3) for v in s.pos_ned_m],
        "final_truth": s,
        "crashed": s.crashed, "landed": s.landed, "armed_at_end": armed,
        "tracking": {k: (round(v, 4) if math.isfinite(v) else None) for k, v in track.result().items()},
        "controller_fault": str(fault) if fault is not None else None,
        "controller_traceback": fault.detail if fault is not None else None,
        "controller_late_loops": slot.late if slot is not None else None,
        "events": [f"{t:.2f} {k}: {txt}" for t, k, txt in events],
    }


def _fly_direct(sc, loaded, params, profile, af, nominal, pilot, seed, log_dir, recorder, spawn, status,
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
    rate = rate_hz or profile.sensor_rate_hz
    sensors = sensors or SensorConfig(gps_rate_hz=profile.gps_rate_hz, gps_delay_s=profile.gps_delay_s)
    sim = Simulator(af, seed=seed, wind=wind or WindConfig(), sensors=sensors)
    slot = Slot(loaded.new(nominal, rate), len(af.rotors), rate)
    _set_params(slot, params)
    stats = FlightStats()
    run = rec = None
    loop = None
    if recorder and log_dir is not None:
        from .record.recording import recorder_factory
        run, paths = reserve_run(Path(log_dir), sc.name, (".rrd",), now=clock.unix_s())
        sess = SimpleNamespace(sim=sim, node=SimpleNamespace(profile=profile), run=run, seed=seed)
        rec = recorder_factory(sc.name, spawn, {**extra, "link": "direct"})(paths[".rrd"], sess)
    track = Tracking(pilot.reference, sc.reference, af, rec)
    tel = None
    if rec is not None:
        def tel(t_s, values, series=rec.series):
            for k, v in values.items():
                series(f"plots/ctrl/{k}", t_s, [float(v)])
    loop = DirectLoop(sim, slot, profile, rate_hz=rate, pilot=pilot,
                      observers=[stats, track, *observers, *([rec] if rec is not None else [])],
                      clock=clock, speed=speed, status=status, telemetry=tel)
    t0 = clock.monotonic()
    interrupted = None
    try:
        loop.run(duration_s or sc.duration_s)
    except KeyboardInterrupt as e:
        interrupted = e
    finally:
        wall = clock.monotonic() - t0
        if rec is not None:
            rec.close()
    c = loop.c
    return {
        **_summary(sc, loaded.spec, loaded, "direct", seed, sim.truth, wall, loop.wall_s or wall, c, stats,
                   track, loop.armed, loop.events, loop.fault, slot),
        "mode": "lockstep",
        "loop_cpu_s": round(loop.cpu_s, 4),
        "link_stats": {"tx_msgs": 0, "rx_msgs": 0, "bad_frames": 0, "lockstep_timeouts": 0,
                       "nonfinite_controls": 0, "failsafes": c.failsafes},
        "run": run, "tlog": None, "rrd": str(rec.path) if rec is not None else None, "gcs": None,
        "interrupted": type(interrupted).__name__ if interrupted is not None else None,
    }
