"""`xquad-hil`: one entry point, subcommands. Heavy modules are imported lazily
so `xquad-hil --help` stays fast."""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path


def _speed(v: str) -> float | None:
    if v == "max":
        return None
    f = float(v)
    if not f > 0:
        raise argparse.ArgumentTypeError("speed must be > 0 or 'max'")
    return f


def _onoff(v: str) -> bool:
    if v not in ("on", "off"):
        raise argparse.ArgumentTypeError("use on or off")
    return v == "on"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="xquad-hil", description=(
        "MAVLink hardware-in-the-loop bridge and simulator for X quadrotors. "
        "Start with `xquad-hil fly` (no hardware needed)."))
    sub = p.add_subparsers(dest="cmd", required=True)

    f = sub.add_parser("fly", help="fly a scenario with the emulated KK-2 over a real loopback link")
    f.add_argument("--scenario", default="hover", help="shipped name (hover, open-loop, roll-step, "
                   "pitch-step, yaw-step, sticks-3d) or a TOML path")
    f.add_argument("--controller", choices=("kk2", "none"), help="override the scenario's controller")
    f.add_argument("--link", choices=("udp", "tcp", "serial", "mem"), default="udp",
                   help="udp, tcp, serial: the KK-2 in its own process over a real loopback link; "
                   "mem: both in this process over an in-memory link")
    f.add_argument("--realtime", action="store_true", help="real time at wall-clock speed "
                   "(default: lockstep, as fast as it goes)")
    f.add_argument("--airframe", default="paper-x")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--log-dir", type=Path, default=Path("logs"))
    f.add_argument("--no-rerun", action="store_true", help="do not write the .rrd recording")
    f.add_argument("--spawn", action="store_true", help="also stream live to a Rerun viewer")
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    f.add_argument("--joystick", nargs="?", const="0,1,2,3", metavar="AXES",
                   help="fly with a game controller (needs the joystick extra: pygame); AXES are "
                   "roll,pitch,throttle,yaw axis numbers, default 0,1,2,3; the scenario sets the duration")
    f.add_argument("--flightgear", metavar="URL", help="also stream the pose to FlightGear (native FDM), "
                   "e.g. udpout://127.0.0.1:5502")

    h = sub.add_parser("hil", help="run the HIL bridge with a real flight controller until Ctrl-C")
    h.add_argument("--link", help="link URL, e.g. serial:///dev/ttyACM0:921600, tcpin://127.0.0.1:4560 "
                   "(default: the profile's)")
    h.add_argument("--profile", required=True, help="px4, px4-sitl, kk2, paper, or a TOML path")
    h.add_argument("--airframe", default="paper-x")
    h.add_argument("--rate", type=float, help="sensor rate in Hz (default: the profile's)")
    h.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                   help="lockstep on/off (default: the profile's)")
    h.add_argument("--speed", type=_speed, default=1.0, help="sim time per wall time: 1, 2, ... or max")
    h.add_argument("--seed", type=int, default=0)
    h.add_argument("--log-dir", type=Path, default=Path("logs"))
    h.add_argument("--no-rerun", action="store_true")
    h.add_argument("--spawn", action="store_true")
    h.add_argument("--force-layout", action="store_true", help="fly an airframe whose rotor spins "
                   "do not match the profile's mixer")
    h.add_argument("--duration", type=float, help="stop after this much simulated time (s), counted "
                   "from the controller's first answer")
    h.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                   help="give up (exit 3) when no controller answers within S seconds (default 60)")
    h.add_argument("--flightgear", metavar="URL", help="also stream the pose to FlightGear, "
                   "e.g. udpout://127.0.0.1:5502")
    h.add_argument("--gcs", help="relay the controller's other traffic to a ground station, "
                   "e.g. udpout://127.0.0.1:14550 (QGroundControl)")
    h.add_argument("--px4-params", nargs="?", const="derive", metavar="FILE",
                   help="set PX4 parameters before flight: derived from --airframe, or from a "
                   "QGroundControl .params FILE (see `xquad-hil px4-params`)")
    h.add_argument("--px4-params-link", metavar="URL", help="where to set them (default: SITL "
                   "udpin://127.0.0.1:14540, PX4's API link; HITL: the board's own link)")
    h.add_argument("--signing-key", type=Path, help="MAVLink 2 signing: file with 64 hex digits "
                   "or a passphrase; unsigned or wrongly signed frames are rejected")

    pp = sub.add_parser("px4-params", help="PX4 parameters that fit an airframe, as a "
                        "QGroundControl .params file")
    pp.add_argument("airframe", help="shipped name (paper-x, paper-table2) or a TOML path")
    pp.add_argument("--out", type=Path, help="write here (default: print)")
    pp.add_argument("--profile", default="px4-sitl", help="PX4 profile giving the output order")

    po = sub.add_parser("ports", help="list serial ports and probe each for a MAVLink heartbeat")
    po.add_argument("devices", nargs="*", help="devices to probe (default: every serial port found)")
    po.add_argument("--baud", type=int, default=921600)
    po.add_argument("--probe-s", type=float, default=1.5, help="how long to listen on each")
    po.add_argument("--json", action="store_true")

    k = sub.add_parser("kk2", help="run the emulated KK-2 controller on a link")
    k.add_argument("--link", required=True, help="e.g. udpout://127.0.0.1:14600")
    k.add_argument("--profile", default="kk2")
    k.add_argument("--feedback", type=_onoff, default=None, help="off: sticks through the mixer only")
    k.add_argument("--self-level", type=_onoff, default=None)
    k.add_argument("--param", action="append", metavar="NAME=VALUE", help="set a KK-2 parameter at start "
                   "(repeatable), e.g. ROLL_P=60")
    k.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="give up (exit 3) when no bridge talks within S seconds (default: wait forever)")
    v = sub.add_parser("view", help="open a recording in the Rerun viewer")
    v.add_argument("file", type=Path)
    v.add_argument("--web", action="store_true", help="serve the web viewer on localhost instead")
    v.add_argument("--port", type=int, default=9090, help="web viewer port (with --web)")

    r = sub.add_parser("replay", help="turn a MAVLink tlog into a Rerun recording (same layout)")
    r.add_argument("file", type=Path)
    r.add_argument("--out", type=Path, help="default: FILE with .rrd")
    r.add_argument("--airframe", default="paper-x", help="airframe drawn in the 3D view")

    pf = sub.add_parser("perf", help="speed self-check: can this machine and link hold the rate?")
    pf.add_argument("--json", action="store_true", help="one JSON object: figures, targets and verdicts")
    pf.add_argument("--strict", action="store_true", help="exit 1 if any target is missed (for CI)")
    pf.add_argument("--baud", type=int, default=921600)
    pf.add_argument("--round-trips", type=int, default=2000)
    pf.add_argument("--loop-seconds", type=float, default=20.0, help="simulated seconds per closed-loop run")
    pf.add_argument("--loop-runs", type=int, default=3, help="closed-loop runs (the median is judged)")
    pf.add_argument("--rt-seconds", type=float, default=10.0, help="wall seconds per paced 250 Hz run")
    pf.add_argument("--rt-long-seconds", type=float, default=60.0, help="wall seconds of the 1 kHz run")
    pf.add_argument("--idle-seconds", type=float, default=3.0, help="wall seconds per idle-CPU figure")
    pf.add_argument("--log-steps", type=int, default=24000, help="steps for the logging figure")
    pf.add_argument("--memory-minutes", type=float, default=10.0, help="simulated minutes for peak memory")

    from .bench.cli import add_parser as add_bench
    add_bench(sub)
    return p


def _terminate_as_interrupt(*_):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    from .config import ConfigError
    from .errors import ConnectTimeout
    from .link.ports import LinkError
    from .hil.profiles import LayoutMismatch
    try:
        return COMMANDS[args.cmd](args)
    except ConnectTimeout as e:
        print(f"xquad-hil: error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        if args.cmd != "kk2":
            print("stopped; logs closed", file=sys.stderr)
        return 130
    except (ConfigError, LinkError, LayoutMismatch, RuntimeError, ValueError) as e:
        print(f"xquad-hil: error: {e}", file=sys.stderr)
        return 2


def cmd_fly(args) -> int:
    from .fly import fly
    s = fly(args.scenario, args.controller, args.link, args.realtime, args.airframe, args.seed,
            args.log_dir, recorder=not args.no_rerun, spawn=args.spawn, flightgear=args.flightgear,
            joystick=args.joystick)
    if args.json:
        print(json.dumps(s))
    else:
        print(f"scenario {s['scenario']} ({s['controller']}, {s['link']}, {s['mode']}, seed {s['seed']})")
        print(f"  simulated {s['sim_duration_s']:.2f} s in {s['loop_wall_s']:.2f} s after the handshake "
              f"({s['wall_s']:.2f} s in all): {s['real_time_factor']}x real time, "
              f"{s['exchanges_per_s']} exchanges/s")
        print(f"  max tilt {s['max_tilt_deg']:.1f} deg, max altitude {s['max_altitude_m']:.2f} m, "
              f"final position NED {s['final_pos_ned_m']} m")
        print(f"  {'CRASHED' if s['crashed'] else 'no crash'}, "
              f"{'landed' if s['landed'] else 'airborne'}, {'armed' if s['armed_at_end'] else 'disarmed'}")
        ls = s["link_stats"]
        print(f"  link: {ls['tx_msgs']} sent, {ls['rx_msgs']} received, {ls['bad_frames']} bad frames, "
              f"{ls['lockstep_timeouts']} lockstep timeouts")
        for e in s["events"]:
            print(f"  event {e}")
        print(f"  logs: {s['tlog']}" + (f", {s['rrd']}" if s["rrd"] else ""))
    return 0 if s["sim_duration_s"] > 0 else 1


def status_line(node, sched, now: float | None = None) -> str:
    """One line: stage, achieved sensor rate, period error, link load, and the likely cause."""
    import time
    now = time.monotonic() if now is None else now
    c, port = node.c, sched.link.port
    last = getattr(sched, "_last_status", None)
    sched._last_status = (now, c.sensor_msgs, port.tx_bytes + port.rx_bytes)
    rate = bps = 0.0
    if last is not None and now > last[0]:
        rate = (c.sensor_msgs - last[1]) / (now - last[0])
        bps = (port.tx_bytes + port.rx_bytes - last[2]) / (now - last[0])
    pe = sched.timing.period_err_s[-250:]
    err = f", period error p99 {sorted(pe)[int(0.99 * (len(pe) - 1))] * 1e6:.0f} us" if pe else ""
    cap = port.capacity_bytes_s
    load = f", link {bps / cap * 100:.0f} % of {cap:.0f} B/s" if cap != float("inf") else f", link {bps:.0f} B/s"
    stage = node.stage
    if cap != float("inf") and bps > 0.9 * cap:
        stage = "link saturated"
    why = "" if stage == "armed" else f" -- {node.diagnosis(sched.link.stats())}"
    return (f"[{node.t_s:8.1f} s] {stage}: sensors {rate:.0f} Hz{err}, overruns {sched.timing.overruns}{load}{why}")


def _status_line(node, sched) -> None:
    print("\r" + status_line(node, sched) + "   ", end="", file=sys.stderr, flush=True)


def cmd_hil(args) -> int:
    from .session import SessionConfig, build_session
    from .hil.profiles import load_profile
    prof = load_profile(args.profile)
    rec = None
    if not args.no_rerun:             # Rerun's import (0.5 s) runs beside the link coming up
        from .record.background import background_factory
        rec = background_factory(spawn=args.spawn)
    key = None
    if args.signing_key:
        from .link.link import load_signing_key
        key = load_signing_key(args.signing_key)
    cfg = SessionConfig(args.profile, link_url=args.link, airframe=args.airframe, rate_hz=args.rate,
                        lockstep=args.lockstep, speed=args.speed, seed=args.seed, log_dir=args.log_dir,
                        force_layout=args.force_layout, gcs_url=args.gcs, signing_key=key,
                        flightgear=args.flightgear, connect_timeout_s=args.connect_timeout)
    sess = build_session(cfg, recorder_factory=rec, status=_status_line)
    print(f"xquad-hil hil: {prof.name} on {args.link or prof.default_link}, "
          f"{'lockstep' if sess.scheduler.lockstep else 'real time'}; waiting for the controller's "
          f"heartbeat (Ctrl-C to stop)", file=sys.stderr)
    if args.px4_params is not None:
        from .hil.px4_params import start
        start(args.px4_params, args.airframe, prof, sess, args.px4_params_link,
              report=lambda s: print("\n" + s, file=sys.stderr, flush=True))
    try:
        sess.scheduler.run(duration_s=args.duration)
    finally:
        sess.close()
        print(f"\nlogs: {sess.tlog_path}" + (f", {sess.recorder.path}" if sess.recorder else ""),
              file=sys.stderr)
    return 0


def cmd_px4_params(args) -> int:
    from .hil.px4_params import for_airframe, format_qgc, write_qgc
    from .sim.airframe import load_airframe
    af = load_airframe(args.airframe)
    text = format_qgc(for_airframe(af, args.profile), af.name)
    if args.out:
        write_qgc(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    return 0


def cmd_ports(args) -> int:
    from .link.discovery import probe_all
    res = probe_all(args.devices or None, args.baud, args.probe_s)
    if args.json:
        print(json.dumps(res))
    else:
        if not res:
            print("no serial ports found")
        for r in res:
            print(f"{r['device']:24s} {r['description'][:30]:30s} {r['answer']}")
    return 0


def cmd_kk2(args) -> int:
    from .kk2.node import run
    board_params = {}
    for p in args.param or []:
        name, _, value = p.partition("=")
        try:
            board_params[name] = float(value)
        except ValueError:
            raise ValueError(f"--param {p!r}: expected NAME=NUMBER") from None
    run(args.link, args.profile, args.feedback, args.self_level, connect_timeout_s=args.connect_timeout,
        params=board_params)
    return 0


def _rerun_cmd() -> list[str]:
    """The viewer binary itself (not the `rerun` wrapper script, which would outlive a kill)."""
    import shutil
    try:
        import rerun_cli
        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.exists():
            return [str(exe)]
    except ImportError:
        pass
    return [shutil.which("rerun") or "rerun"]


def cmd_view(args) -> int:
    import subprocess
    if not args.file.exists():
        raise ValueError(f"{args.file}: file not found")
    cmd = _rerun_cmd() + [str(args.file)]
    if args.web:
        print(f"serving the web viewer at http://127.0.0.1:{args.port} (Ctrl-C to stop)", flush=True)
        cmd = _rerun_cmd() + ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(args.port),
                              str(args.file)]
    p = subprocess.Popen(cmd)
    try:
        return p.wait()
    finally:                       # Ctrl-C or SIGTERM: do not leave the viewer behind
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()


def cmd_replay(args) -> int:
    from .record.replay import replay
    out = replay(args.file, args.out or args.file.with_suffix(".rrd"), args.airframe)
    print(f"wrote {out}")
    return 0


def cmd_perf(args) -> int:
    from .perf import Progress, missed, run, table
    r = run(args, Progress(False if args.json else None))
    print(json.dumps(r) if args.json else table(r))
    return 1 if args.strict and missed(r) else 0


def cmd_bench(args) -> int:
    from .bench.cli import run
    return run(args)


COMMANDS = {"fly": cmd_fly, "hil": cmd_hil, "kk2": cmd_kk2, "bench": cmd_bench, "view": cmd_view,
            "replay": cmd_replay, "perf": cmd_perf, "ports": cmd_ports,
            "px4-params": cmd_px4_params}

if __name__ == "__main__":
    raise SystemExit(main())
