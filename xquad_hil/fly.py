"""`xquad-hil fly`: the emulated KK-2 in its own process and the bridge,
connected over a real loopback link (UDP, TCP or a pty pair), flying a scenario.
"""
from __future__ import annotations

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
    raise ValueError(f"unknown link kind {kind!r} (udp, tcp, serial, mem)")


def fly(scenario: str = "hover", controller: str | None = None, link: str = "udp",
        realtime: bool = False, airframe="paper-x", seed: int = 0,
        log_dir: Path | None = Path("logs"), recorder: bool = True, spawn: bool = False,
        status=None, rate_hz: float | None = None, duration_s: float | None = None,
        flightgear: str | None = None, joystick: str | None = None, kk2_params: dict | None = None,
        wind=None, sensors=None, observers=(), clock=None, gcs: str | None = None,
        speed: float | None = None, expect=(), timeout_s: float | None = None) -> dict:
    """Fly a scenario with the emulated KK-2; returns the summary: its figures
    (sweep.metrics.FIGURES) and the verdicts of the scenario's expectations with `expect`
    ("max_tilt_deg<15", ...) added or replacing them.

    link: udp, tcp, serial (the KK-2 in its own process over a real loopback link) or
    mem (the KK-2 as a node in this process, over an in-memory link, no sockets).
    kk2_params: KK-2 parameter values set before take-off (as PARAM_SET would).
    gcs: a ground station's link URL (QGroundControl: udpout://127.0.0.1:14550); it sees the
    vehicle, its parameters and STATUSTEXT, and its MANUAL_CONTROL takes over the sticks.
    speed: lockstep pacing, simulated seconds per wall second (None: as fast as it goes).
    timeout_s: wall-clock limit; past it the flight stops ("interrupted": "FlightTimeout").
    """
    from .ci.expect import check, expectations
    from .clock import Clock
    from .session import SessionConfig, build_session
    from .sim.environment import WindConfig
    from .sweep.metrics import FIGURES, FlightMetrics
    from .sweep.worker import stick_scaling
    clock = clock or Clock()
    sc = load_scenario(scenario)
    exps = expectations(sc.expect, expect, FIGURES)
    ctrl = controller or sc.controller
    if ctrl not in ("kk2", "none"):
        raise UserError(f"controller {ctrl!r}: use kk2 or none")
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    if sc.thrust_mismatch is not None:
        af = with_thrust_mismatch(af, sc.thrust_mismatch)
    hover_thr = af.speed_to_throttle(af.hover_speed_rad_s())
    if joystick is not None:        # "0,1,2,3": axes for roll, pitch, throttle, yaw
        from .pilot import JoystickPilot, parse_axes
        pilot = JoystickPilot(*parse_axes(joystick))
    else:
        pilot = ScenarioPilot(sc, hover_thr)
    kk_node = None
    if link == "mem":
        from .link import Link, mem_pair
        from .kk2.node import Kk2Node, make_board
        port, kk_port = mem_pair()
        closers = []
        kk_node = Kk2Node(make_board("kk2", ctrl == "kk2", sc.self_level))
        for k, v in (kk2_params or {}).items():
            if not kk_node.set_param(k, float(v)):
                raise UserError(f"KK-2 parameter {k}={v!r}: no such parameter or not a number")
    else:
        port, kk_url, closers = _loopback(link)
    rec_factory = None
    if recorder and log_dir is not None:
        from .record.process import process_factory
        rec_factory = process_factory(scenario=sc.name, spawn=spawn, extra={"controller": ctrl},
                                      paced_only=True)
    metrics = FlightMetrics(sc, af, stick_scaling(kk2_params or {}))
    limit = [WallLimit(timeout_s)] if timeout_s else []
    cfg = SessionConfig("kk2", airframe=af, lockstep=not realtime, speed=1.0 if realtime else speed,
                        seed=seed, log_dir=log_dir, tag=sc.name, rate_hz=rate_hz, flightgear=flightgear,
                        wind=wind or WindConfig(), sensors=sensors, gcs_url=gcs,
                        connect_timeout_s=min(20.0, timeout_s) if timeout_s else 20.0,
                        crash_ends_flight=sc.crash_ends_flight)
    sess = build_session(cfg, pilot=pilot, recorder_factory=rec_factory, port=port, status=status,
                         clock=clock, observers=[metrics, *limit, *observers])
    kk = None
    if kk_node is not None:
        kk_link = Link(kk_port, system_id=1, component_id=1)
        sess.router.attach(kk_link, kk_node)
        kk_link.send(kk_node.heartbeat())
    else:
        cmd = [sys.executable, "-m", "xquad_hil", "kk2", "--quiet", "--exit-after-silence", "5",
               "--link", kk_url,
               "--feedback", "on" if ctrl == "kk2" else "off",
               "--self-level", "on" if sc.self_level else "off"]
        for k, v in (kk2_params or {}).items():
            cmd += ["--param", f"{k}={v}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        kk = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)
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
        if kk is not None:
            stop_process(kk)
        sess.close()
        for c in closers:
            c()
    s = sess.sim.truth
    n = sess.node
    figures = {k: _figure(v) for k, v in metrics.result().items()}
    figures.update(crashed=s.crashed, landed=s.landed)
    verdicts = check(exps, figures)
    return {
        "scenario": sc.name, "controller": ctrl, "link": link, "seed": seed,
        "mode": "realtime" if realtime else "lockstep",
        "sim_duration_s": round(s.t_s, 6), "wall_s": round(wall, 3),
        "loop_wall_s": round(loop_wall, 3),   # after the handshake (start-up of the KK-2 excluded)
        "real_time_factor": round(s.t_s / loop_wall, 2) if loop_wall > 0 else None,
        "exchanges": n.c.exchanges,
        "exchanges_per_s": round(n.c.exchanges / loop_wall, 1) if loop_wall > 0 else None,
        **figures,
        "final_pos_ned_m": [round(v, 3) for v in s.pos_ned_m],
        "final_truth": s,
        "armed_at_end": n.armed,
        "expectations": [v.as_dict() for v in verdicts],
        "met": all(v.met for v in verdicts),
        "events": [f"{t:.2f} {k}: {txt}" for t, k, txt in n.events],
        "timing": {"overruns": sess.scheduler.timing.overruns, "skipped_sensor_steps": n.c.skipped_steps,
                   "longest_stall_ms": round(sess.scheduler.timing.longest_stall_s * 1e3, 2)},
        "link_stats": {**sess.link.stats(), "lockstep_timeouts": n.c.lockstep_timeouts,
                       "nonfinite_controls": n.c.nonfinite_controls, "failsafes": n.c.failsafes},
        "run": sess.run,
        "tlog": str(sess.tlog_path) if sess.tlog_path else None,
        "rrd": str(sess.recorder.path) if sess.recorder is not None else None,
        "gcs": {**sess.gcs_face.counts, **sess.gcs_link.stats()} if sess.gcs_face is not None else None,
        "interrupted": type(interrupted).__name__ if interrupted is not None else None,
        "stop_reason": STOPPED.get(type(interrupted).__name__, str(interrupted)) if interrupted else None,
    }


STOPPED = {"Terminated": "stopped by SIGTERM", "KeyboardInterrupt": "stopped by Ctrl-C"}


def summary_text(s: dict) -> str:
    """The summary as `fly` prints it: a few lines."""
    ls = s["link_stats"]
    lines = [
        f"scenario {s['scenario']} ({s['controller']}, {s['link']}, {s['mode']}, seed {s['seed']})",
        f"  simulated {s['sim_duration_s']:.2f} s in {s['loop_wall_s']:.2f} s after the handshake "
        f"({s['wall_s']:.2f} s in all): {s['real_time_factor']}x real time, {s['exchanges_per_s']} exchanges/s",
        f"  max tilt {s['max_tilt_deg']:.1f} deg, max altitude {s['max_altitude_m']:.2f} m, "
        f"final position NED {s['final_pos_ned_m']} m",
        f"  {'CRASHED' if s['crashed'] else 'no crash'}, {'landed' if s['landed'] else 'airborne'}, "
        f"{'armed' if s['armed_at_end'] else 'disarmed'}",
        f"  link: {ls['tx_msgs']} sent, {ls['rx_msgs']} received, {ls['bad_frames']} bad frames, "
        f"{ls['lockstep_timeouts']} lockstep timeouts",
        *(f"  event {e}" for e in s["events"]),
        *(f"  {'met' if v['met'] else 'MISSED'} {v['line']}" for v in s["expectations"]),
        f"  logs: {s['tlog']}" + (f", {s['rrd']}" if s["rrd"] else ""),
    ]
    return "\n".join(lines)
