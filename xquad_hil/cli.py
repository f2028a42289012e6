"""`xquad-hil`: one entry point, subcommands. Each subcommand's options are declared by
its own function (`_fly_options`, ...) just above the `cmd_...` that runs it. Heavy
modules are imported lazily so `xquad-hil --help` stays fast."""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from .argtypes import number
from .clock import RT_FIFO

# Exit codes: 2 for a user error (bad option, file, URL), 3 for a wait that ran out,
# 130 for Ctrl-C, 143 for SIGTERM (128 + the signal number, as a shell reports it).
EXIT_SIGINT, EXIT_SIGTERM = 128 + signal.SIGINT, 128 + signal.SIGTERM


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (usage is one `--help` away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


SEED = number(int, 0, 2 ** 32 - 1)
BAUD = number(int, 50, 20_000_000)
SECONDS = number(float, 0, 1e6, lo_open=True)
COUNT = number(int, 1, 10 ** 9)
_positive_speed = number(float, 0, 1000, lo_open=True)


def _speed(v: str) -> float | None:
    if v == "max":
        return None
    try:
        return _positive_speed(v)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be 'max' or a number > 0 and <= 1000, got {v!r}") from None


PROFILE_PACE = object()      # hil --speed not given: 1, or max where the controller paces itself


def _onoff(v: str) -> bool:
    if v not in ("on", "off"):
        raise argparse.ArgumentTypeError("use on or off")
    return v == "on"


EXPECT_HELP = ("a limit on a figure of the flight, added to the scenario's [expect] or replacing its limit "
               "on that figure (repeatable): 'max_tilt_deg<15', 'settling_s<=3', 'crashed=false'")


def parser() -> argparse.ArgumentParser:
    """The command line: each subcommand's options are declared by its own function, beside
    the command (bench's in bench/cli.py)."""
    from . import __version__
    from .bench.cli import add_parser as bench_options
    p = _Parser(prog="xquad-hil", description=(
        "MAVLink hardware-in-the-loop bridge and simulator for X quadrotors. "
        "Start with `xquad-hil fly` (no hardware needed)."))
    p.add_argument("--version", action="version", version=f"xquad-hil {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for options in (_fly_options, _hil_options, _params_options, _ports_options, _controller_cmd_options,
                    _kk2_options, _view_options, _figures_options, _replay_options, _perf_options,
                    _sweep_options, bench_options):
        options(sub)
    return p


# Help words used alike by every subcommand: one word for one idea.
QUIET_HELP = "no live status line, start-up or stage lines or hints (results still print)"
NO_RERUN_HELP = "do not write the .rrd recording (the .tlog still is)"
SPAWN_HELP = "also stream live to a Rerun viewer"
LOG_DIR_HELP = "folder for the run's .tlog and .rrd (default: logs)"
SEED_HELP = "seed of the sensor noise and gusts (default: 0): the same seed flies the same flight"
AIRFRAME_HELP = "shipped name (paper-x, paper-x-3s, ardupilot-quad, gazebo-iris, ...) or a TOML path (default: paper-x)"
JSON_HELP = "print the result as one JSON object"
SILENCE_HELP = "leave when the bridge that talked to it has been silent S seconds (default: serve until stopped)"
CONNECT_HELP = "give up (exit 3) when no bridge talks within S seconds (default: wait forever)"
FLIGHTGEAR_HELP = "also stream the pose to FlightGear (native FDM), e.g. udpout://127.0.0.1:5502"


SPEC = "spec:"          # argparse dests of fly's options that set a FlightSpec key (flightspec.py)


FAULT_HELP = ("a fault, added to the scenario's [[faults]] (repeatable): 'KIND key=value ... at=T "
              "[end=T]', e.g. 'motor rotor=1 efficiency=0.7 at=5', 'gps loss at=12 end=20' (docs/faults.md)")


def _fault_option(p) -> None:
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help=FAULT_HELP)


def _faults(args) -> tuple:
    """--fault values as sim.faults.Fault (a bad one: one line naming its key, exit 2)."""
    from .sim.faults import parse_fault
    return tuple(parse_fault(f) for f in args.fault)


def fly_spec(args):
    """The FlightSpec of `fly`'s command line: --spec FILE (or the defaults), each option given
    setting its key; --param and --expect add to the file's."""
    from .flightspec import FlightSpec, load_spec
    spec = load_spec(args.spec) if args.spec is not None else FlightSpec()
    keys = {k[len(SPEC):]: v for k, v in vars(args).items() if k.startswith(SPEC)}
    if "controller.params" in keys:
        from .control.params import parse_assignment
        keys["controller.params"] = {**dict(spec.controller.params),
                                     **dict(parse_assignment(p) for p in keys["controller.params"])}
    if "expect" in keys:
        keys["expect"] = [*spec.expect, *keys["expect"]]
    if "faults" in keys:                      # --fault adds to the file's [[faults]]
        from .sim.faults import parse_fault
        keys["faults"] = (*spec.faults, *(parse_fault(f) for f in keys["faults"]))
    return spec.with_keys(keys, "the command line") if keys else spec


def _controller_options(p) -> None:
    p.add_argument("--controller-params", type=Path, metavar="FILE", help="the controller's parameters "
                   "from a TOML file of NAME = VALUE lines")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="set one of the controller's "
                   "parameters (repeatable), e.g. ROLL_P=60 (kk2) or kp_pos=1.0 (pid)")


def _param_values(args) -> dict:
    from .control.params import parse_assignment
    return dict(parse_assignment(p) for p in args.param or [])


def print_controller_error(e) -> None:
    """A controller's error: one line naming file and line, the user's traceback below."""
    print(f"xquad-hil: error: {' '.join(str(e).split())}", file=sys.stderr)
    if getattr(e, "detail", ""):
        print(e.detail.rstrip(), file=sys.stderr)


class Terminated(KeyboardInterrupt):
    """SIGTERM: unwinds like Ctrl-C (every `finally` closes its logs), exits 143."""


def _terminate(*_):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)    # a second TERM must not cut the cleanup short
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)
    from .errors import UserError
    try:
        return COMMANDS[args.cmd](args)
    except KeyboardInterrupt as e:
        if args.cmd not in ("kk2", "controller", "view"):   # they say their own stop line
            print("xquad-hil: stopped; logs closed", file=sys.stderr)
        return EXIT_SIGTERM if isinstance(e, Terminated) else EXIT_SIGINT
    except UserError as e:            # only our own: anything else is a bug and keeps its traceback
        print_controller_error(e)
        return e.exit_code


def _fly_options(sub) -> None:
    """`fly`: every option beside --spec sets one key of the flight spec (docs/flight-spec.md);
    given beside --spec FILE, it overrides the file's value."""
    f = sub.add_parser("fly", help="fly a scenario with a controller (the emulated KK-2 by default)")

    def key(*flags, dest, **kw):
        f.add_argument(*flags, dest=SPEC + dest, default=argparse.SUPPRESS, **kw)
    f.add_argument("--spec", type=Path, metavar="FILE", help="fly the flight a spec file describes "
                   "(TOML, docs/flight-spec.md; `--print-spec` writes one); options given beside it override it")
    f.add_argument("--print-spec", action="store_true", help="print the flight as a spec file (TOML) and "
                   "exit without flying")
    key("--scenario", dest="scenario.file", metavar="NAME", help="shipped name (hover, open-loop, roll-step, "
        "pitch-step, yaw-step, sticks-3d, manual, step, circle) or a TOML path (default: hover)")
    key("--controller", dest="controller.name", metavar="NAME", help="kk2, none (KK-2 sticks to mixer), pid, "
        "lqr, se3, FILE.py:Class, package.module:Class, rotorpy:MODULE_OR_FILE:Class or policy:FILE.npz "
        "(default: the scenario's); see docs/controllers.md, docs/gym.md")
    key("--controller-params", dest="controller.params_file", type=str, metavar="FILE",
        help="the controller's parameters from a TOML file of NAME = VALUE lines")
    key("--param", dest="controller.params", action="append", metavar="NAME=VALUE", help="set one of "
        "the controller's parameters (repeatable), e.g. ROLL_P=60 (kk2) or kp_pos=1.0 (pid)")
    key("--link", dest="link.kind", choices=("udp", "tcp", "serial", "mem", "direct"),
        help="udp, tcp, serial: the controller in its own process over a real loopback link; "
        "mem: both in this process over an in-memory link; direct: the controller called "
        "in this process, no MAVLink (no tlog) (default: udp)")
    key("--realtime", dest="pacing.realtime", action="store_const", const=True, help="real time at "
        "wall-clock speed (default: lockstep, as fast as it goes)")
    key("--speed", dest="pacing.speed", type=_speed, metavar="SPEED", help="lockstep paced at this much "
        "simulated time per wall second: 1 (flying by hand, with --gcs), 2, ..., or max (default: max)")
    key("--airframe", dest="airframe.file", metavar="NAME", help=AIRFRAME_HELP)
    key("--seed", dest="seed", type=SEED, metavar="N", help=SEED_HELP)
    key("--rate", dest="pacing.rate_hz", type=number(float, 0, 2000, lo_open=True), metavar="HZ",
        help="the loop's rate in Hz (default: the controller profile's; a trained policy: its env's rate_hz)")
    key("--log-dir", dest="logging.dir", type=str, metavar="DIR", help=LOG_DIR_HELP)
    key("--no-rerun", dest="logging.rerun", action="store_const", const=False, help=NO_RERUN_HELP)
    key("--spawn", dest="logging.spawn", action="store_const", const=True, help=SPAWN_HELP)
    f.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    f.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    key("--joystick", dest="scenario.joystick", nargs="?", const="0,1,2,3", metavar="AXES",
        help="fly with a game controller (needs the joystick extra: pygame); AXES are "
        "roll,pitch,throttle,yaw axis numbers, default 0,1,2,3; the scenario sets the duration")
    key("--flightgear", dest="link.flightgear", metavar="URL", help=FLIGHTGEAR_HELP)
    key("--gcs", dest="link.gcs", metavar="URL", help="show the vehicle to a ground station, e.g. "
        "udpout://127.0.0.1:14550 (QGroundControl): telemetry, KK-2 parameters, and "
        "its MANUAL_CONTROL as the sticks")
    key("--expect", dest="expect", action="append", metavar="LIMIT", help=EXPECT_HELP + "; exit 1 if one "
        "is missed (docs/ci.md)")
    f.add_argument("--junit", type=Path, metavar="FILE", help="write a JUnit XML report (one test case "
                   "per expectation) for CI")
    key("--timeout", dest="pacing.timeout_s", type=SECONDS, metavar="S", help="stop a flight still "
        "running after S wall seconds (exit 3)")
    key("--fault", dest="faults", action="append", metavar="SPEC", help=FAULT_HELP)


def cmd_fly(args) -> int:
    from .fly import fly, summary_text
    from .status import HilStatus, Progress
    from .errors import UserTimeout
    spec = fly_spec(args)
    if args.print_spec:
        from .flightspec import to_toml
        print(to_toml(spec), end="")
        return 0
    if args.junit is not None:
        from .ci.junit import check_target
        check_target(args.junit)
    progress = Progress(quiet=args.json or args.quiet)
    status = HilStatus(progress, hints=False) if spec.link.kind != "direct" else \
        (lambda loop: progress.show(f"[fly direct] t={loop.t_s:7.2f} s"))
    try:
        s = fly(spec, status=status)
    except UserTimeout as e:          # no controller answered: a CI report says so too
        if args.junit is not None:
            from .ci.junit import write_error
            write_error(args.junit, spec.scenario.file, str(e))
        raise
    finally:
        progress.clear()
    if args.junit is not None:
        from .ci.junit import write_report
        write_report(args.junit, s, summary_text(s))
    if s["interrupted"]:              # the flight so far, not judged (docs/output.md)
        print(f"xquad-hil: {s['stop_reason']}; logs closed; the flight so far, not judged:", file=sys.stderr)
    if args.json:
        print(json.dumps({**s, "final_truth": s["final_truth"]._asdict()}))
    else:
        print(summary_text(s))
    if s["controller_traceback"] is not None:    # in this process; in its own, the controller said it
        print(f"xquad-hil: error: {s['controller_fault']}", file=sys.stderr)
        if s["controller_traceback"].strip():
            print(s["controller_traceback"].rstrip(), file=sys.stderr)
    if s["interrupted"]:
        return {"Terminated": EXIT_SIGTERM, "KeyboardInterrupt": EXIT_SIGINT}.get(s["interrupted"], 3)
    for v in s["expectations"]:
        if not v["met"]:
            print(f"xquad-hil: missed: {v['line']}", file=sys.stderr)
    return 0 if s["met"] and s["sim_duration_s"] > 0 and not s["controller_fault"] else 1


def _hil_options(sub) -> None:
    h = sub.add_parser("hil", help="run the HIL bridge with a real flight controller until Ctrl-C")
    h.add_argument("--link", metavar="URL", help="the controller's link, e.g. serial:///dev/ttyACM0:921600, "
                   "tcpin://127.0.0.1:4560 (default: the profile's)")
    h.add_argument("--profile", required=True, metavar="NAME", help="px4, px4-sitl, ardupilot-sitl, kk2, "
                   "controller (any controller of the slot: `xquad-hil controller`), paper, or a TOML path")
    h.add_argument("--airframe", default="paper-x", metavar="NAME", help=AIRFRAME_HELP)
    h.add_argument("--rate", type=number(float, 0, 2000, lo_open=True), metavar="HZ",
                   help="sensor rate in Hz, up to 2000 (default: the profile's)")
    h.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                   help="lockstep on/off (default: the profile's)")
    h.add_argument("--speed", type=_speed, default=PROFILE_PACE, metavar="SPEED", help="lockstep paced at "
                   "this much simulated time per wall second: 1, 2, ..., or max (default: 1, a controller "
                   "flown by hand; ardupilot-sitl: max, ArduPilot's own --speedup paces it)")
    h.add_argument("--seed", type=SEED, default=0, metavar="N", help=SEED_HELP)
    h.add_argument("--log-dir", type=Path, default=Path("logs"), metavar="DIR", help=LOG_DIR_HELP)
    h.add_argument("--no-rerun", action="store_true", help=NO_RERUN_HELP)
    h.add_argument("--rt-priority", type=number(int, 0, 99), default=RT_FIFO, metavar="N",
                   help=f"real time: the SCHED_FIFO priority to ask for, 1-99 (default: {RT_FIFO}; "
                   "0: none, the best niceness only); without permission, the best niceness")
    h.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    h.add_argument("--spawn", action="store_true", help=SPAWN_HELP)
    h.add_argument("--force-layout", action="store_true", help="fly an airframe whose rotor spins "
                   "do not match the profile's mixer")
    h.add_argument("--duration", type=SECONDS, metavar="S", help="stop after this much simulated time (s), "
                   "counted from the controller's first answer (default: until Ctrl-C, or the scenario's end)")
    h.add_argument("--connect-timeout", type=SECONDS, default=60.0, metavar="S",
                   help="give up (exit 3) when no controller answers within S seconds (default: 60)")
    h.add_argument("--flightgear", metavar="URL", help=FLIGHTGEAR_HELP)
    h.add_argument("--gcs", metavar="URL", help="a ground station's link, e.g. udpout://127.0.0.1:14550 "
                   "(QGroundControl): PX4's own traffic relayed; with kk2, the vehicle's telemetry, "
                   "parameters and MANUAL_CONTROL as sticks")
    h.add_argument("--scenario", metavar="NAME", help="pilot sticks from a scenario (kk2, paper, controller); "
                   "stops at its end unless --duration")
    _fault_option(h)
    h.add_argument("--joystick", nargs="?", const="0,1,2,3", metavar="AXES",
                   help="pilot sticks from a game controller, like fly --joystick")
    h.add_argument("--px4-params", nargs="?", const="derive", metavar="FILE",
                   help="set PX4 parameters before flight: derived from --airframe, or from a "
                   "QGroundControl .params FILE (see `xquad-hil px4-params`)")
    h.add_argument("--px4-estimate", nargs="?", const="auto", metavar="URL",
                   help="record PX4's own estimate beside the truth (plots/px4/*): from PX4's onboard "
                   "link, SITL default udpin://127.0.0.1:14540; HITL: the board's own link")
    h.add_argument("--px4-params-link", metavar="URL", help="where to set them (default: SITL "
                   "udpin://127.0.0.1:14540, PX4's API link; HITL: the board's own link)")
    h.add_argument("--ardupilot-params", nargs="?", const="derive", metavar="FILE",
                   help="ardupilot-sitl: set ArduCopter parameters before flight, derived from --airframe "
                   "or from a .parm FILE (see `xquad-hil ardupilot-params`; FRAME_CLASS/TYPE need "
                   "them at boot: pass the file to arducopter --defaults)")
    h.add_argument("--ardupilot-mavlink", metavar="URL", help="ardupilot-sitl: ArduPilot's MAVLink, for "
                   "its estimate, PreArm messages, parameters and the tlog (default: SITL's SERIAL1 of "
                   "the instance the --link port names, tcpout://127.0.0.1:5762 + 10 x instance)")
    h.add_argument("--signing-key", type=Path, metavar="FILE", help="MAVLink 2 signing: file with 64 hex "
                   "digits or a passphrase; unsigned or wrongly signed frames are rejected")


def cmd_hil(args) -> int:
    from .session import SessionConfig, build_session
    from .hil.profiles import load_profile
    prof = load_profile(args.profile)
    rec = None
    if not args.no_rerun:             # in its own process: Rerun's import (0.5 s) and work run beside
        from .record.process import process_factory
        rec = process_factory(spawn=args.spawn)
    key = None
    if args.signing_key:
        from .link.link import load_signing_key
        key = load_signing_key(args.signing_key)
    speed = args.speed
    if speed is PROFILE_PACE:         # ArduPilot paces its frames itself (--speedup): follow it
        speed = None if prof.wire == "ardupilot-json" else 1.0
    faults = _faults(args)
    if args.scenario is not None:             # its [[faults]] too
        from .pilot import load_scenario
        faults = (*load_scenario(args.scenario).faults, *faults)
    if faults:
        from .sim.airframe import load_airframe
        from .sim.faults import check_faults
        check_faults(faults, load_airframe(args.airframe),
                     lockstep_link=prof.lockstep if args.lockstep is None else args.lockstep)
    cfg = SessionConfig(args.profile, link_url=args.link, airframe=args.airframe, rate_hz=args.rate,
                        lockstep=args.lockstep, speed=speed, seed=args.seed, log_dir=args.log_dir,
                        force_layout=args.force_layout, gcs_url=args.gcs, signing_key=key,
                        flightgear=args.flightgear, connect_timeout_s=args.connect_timeout,
                        rt_priority=args.rt_priority, faults=faults)
    from .errors import UserError
    ardupilot = prof.wire == "ardupilot-json"
    for flag, val, ok in (("--ardupilot-params", args.ardupilot_params, ardupilot),
                          ("--ardupilot-mavlink", args.ardupilot_mavlink, ardupilot),
                          ("--px4-params", args.px4_params, not ardupilot),
                          ("--px4-estimate", args.px4_estimate, not ardupilot)):
        if val is not None and not ok:
            raise UserError(f"{flag} does not go with the {prof.name} profile")
    pilot, scenario_s = None, None
    if args.scenario is not None or args.joystick is not None:
        from .config import ConfigError
        from .pilot import pilot_from_args
        from .sim.airframe import load_airframe
        if prof.sticks == "none":
            raise ConfigError(f"the {prof.name} profile takes no sticks from the bridge "
                              f"(arm and fly it from its ground station)")
        pilot, scenario_s = pilot_from_args(args.scenario, args.joystick, load_airframe(args.airframe))
    from .status import HilStatus, Progress, hil_banner
    progress = Progress(quiet=args.quiet)
    sess = build_session(cfg, recorder_factory=rec, status=HilStatus(progress), pilot=pilot)
    stopped = False
    if not sess.scheduler.lockstep and _px4_sitl(prof, args.link or prof.default_link):
        from .hil.px4_clock import nolockstep_hint
        hint = nolockstep_hint()
        if hint and not args.quiet:          # a warning: also when stderr is no terminal
            progress.clear()
            print(hint, file=sys.stderr, flush=True)
    try:
        progress.line(hil_banner(prof, sess.link.port, sess.scheduler.lockstep))
        if args.px4_params is not None:
            from .hil.px4_params import start
            start(args.px4_params, args.airframe, prof, sess, args.px4_params_link,
                  report=lambda s: _say(progress, s))
        if args.px4_estimate is not None:
            _px4_estimate(sess, prof, args.px4_estimate)
        if prof.wire == "ardupilot-json":
            _ardupilot(sess, args)
        sess.scheduler.run(duration_s=args.duration or scenario_s)
    except KeyboardInterrupt:
        stopped = True
        raise
    finally:
        sess.close()
        progress.clear()
        if sess.node.c.exchanges or stopped:     # an error that ends a run before any step says it all
            print(hil_summary(sess, stopped), flush=True)             # the result: --quiet too
    return 0


def _say(progress, text: str) -> None:
    """A line on stderr with the tool's prefix, off the live status line."""
    if progress is not None:
        progress.clear()
    print(f"xquad-hil: {text}", file=sys.stderr, flush=True)


def _px4_sitl(prof, url: str) -> bool:
    """PX4 SITL on this host: a PX4 profile whose controller comes over loopback TCP."""
    return "px4" in prof.name and url.startswith(("tcpin://127.", "tcp://127.", "tcpin://localhost",
                                                   "tcp://localhost"))


def _ardupilot(sess, args) -> None:
    """ArduPilot's MAVLink beside its JSON wire: watch, estimate, parameters, tlog."""
    from .hil.ardupilot_link import attach
    params = None
    if args.ardupilot_params is not None:
        from .hil import ardupilot_params as ap
        params = ap.for_airframe(args.airframe, args.profile) if args.ardupilot_params == "derive" \
            else ap.read_parm(args.ardupilot_params)
    attach(sess, args.ardupilot_mavlink, params, report=lambda s: _say(None, s))


def _px4_estimate(sess, prof, url: str) -> None:
    """Attach PX4's estimate to the recording (SITL: its onboard link; HITL: the board link)."""
    from .errors import UserError
    from .hil.estimate import EstimateTap
    if sess.recorder is None:
        raise UserError("--px4-estimate records into the .rrd: leave out --no-rerun")
    if url == "auto":
        url = "udpin://127.0.0.1:14540" if prof.default_link.startswith("tcp") else None
    tap = EstimateTap(sess.node, sess.recorder.series)
    sess.router.attach(sess.extra_link(url) if url else sess.link, tap)


def hil_summary(sess, stopped: bool = False) -> str:
    """The run so far, in a few lines; after Ctrl-C or SIGTERM it names the stage it stopped in."""
    n, c, tm = sess.node, sess.node.c, sess.scheduler.timing
    drops = c.nonfinite_controls + c.foreign_msgs + c.surplus_actuators + c.time_backwards
    lines = [f"simulated {n.t_s:.2f} s: {c.exchanges} steps, {c.actuator_msgs} actuator messages, "
             f"{'stopped in stage' if stopped else 'stage'} {n.stage}",
             f"  {c.failsafes} failsafes, {c.lockstep_timeouts} lockstep timeouts, {drops} dropped messages "
             f"({c.nonfinite_controls} non-finite, {c.surplus_actuators} surplus, {c.time_backwards} "
             f"time backwards, {c.foreign_msgs} foreign), {tm.overruns} overruns"]
    if not sess.scheduler.lockstep:
        lines.append(f"  real time: longest stall {tm.longest_stall_s * 1e3:.1f} ms, {c.skipped_steps} sensor steps "
                     f"skipped (physics caught up, never sent stale), closest sensor sends "
                     f"{tm.closest_sends_s * 1e3:.2f} ms apart")
        probe = sess.scheduler.probe
        if probe is not None and probe.worst[1]:
            lines.append(f"  worst stall: {probe.worst[1]}")
    if getattr(n, "frame", None) is not None:         # ArduPilot's JSON wire
        lines.append(f"  ArduPilot: frame {n.frame} at {n.frame_rate_hz} Hz, {n.channels} channels; "
                     f"{c.repeated_frames} repeated frames, {c.bad_packets} bad packets, "
                     f"{c.restarts} restarts")
    if sess.sim.battery is not None:
        from .fly import battery_line, battery_summary
        lines.append(battery_line(battery_summary(sess.sim.injection)))
    lines += [f"  event {t:.2f} {k}: {txt}" for t, k, txt in n.events[-10:]]
    lines.append(f"  logs: {sess.tlog_path}" + (f", {sess.recorder.path}" if sess.recorder else ""))
    return "\n".join(lines)


def _params_out(args, derive, fmt) -> int:
    """Parameters for an airframe, to --out (atomically) or stdout."""
    from .hil.px4_params import write_qgc
    from .sim.airframe import load_airframe
    af = load_airframe(args.airframe)
    text = fmt(derive(af, args.profile), af.name)
    if args.out:
        write_qgc(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    return 0


def _params_options(sub) -> None:
    for name, what, fmt, default in (
            ("ardupilot-params", "ArduCopter", ".parm file (arducopter --defaults, MAVProxy, Mission Planner)",
             "ardupilot-sitl"),
            ("px4-params", "PX4", "QGroundControl .params file", "px4-sitl")):
        c = sub.add_parser(name, help=f"{what} parameters that fit an airframe, as a {fmt}")
        c.add_argument("airframe", metavar="AIRFRAME",
                       help="shipped name (paper-x, ardupilot-quad, gazebo-iris, ...) or a TOML path")
        c.add_argument("--out", type=Path, metavar="FILE", help="write here (default: print)")
        c.add_argument("--profile", default=default, metavar="NAME", help=f"{what} profile giving the output "
                       f"order{' and PWM range' if what == 'ArduCopter' else ''} (default: {default})")


def cmd_ardupilot_params(args) -> int:
    from .hil.ardupilot_params import for_airframe, format_parm
    return _params_out(args, for_airframe, format_parm)


def cmd_px4_params(args) -> int:
    from .hil.px4_params import for_airframe, format_qgc
    return _params_out(args, for_airframe, format_qgc)


def _ports_options(sub) -> None:
    po = sub.add_parser("ports", help="list serial ports and probe each for a MAVLink heartbeat")
    po.add_argument("devices", nargs="*", metavar="DEVICE", help="devices to probe (default: every serial "
                    "port found)")
    po.add_argument("--baud", type=BAUD, default=921600, metavar="BAUD", help="baud rate (default: 921600)")
    po.add_argument("--probe-s", type=number(float, 0, 600, lo_open=True), default=1.5, metavar="S",
                    help="how long to listen on each, s (default: 1.5)")
    po.add_argument("--json", action="store_true", help=JSON_HELP)


def cmd_ports(args) -> int:
    import os
    from .errors import UserError
    from .link.discovery import probe_all
    for d in args.devices:
        if not os.path.exists(d):
            raise UserError(f"{d}: no such device")
    from .hil.codec import heartbeat
    res = probe_all(args.devices or None, args.baud, args.probe_s, heartbeat)
    if args.json:
        print(json.dumps(res))
    else:
        if not res:
            print("no serial ports found")
        for r in res:
            print(f"{r['device']:24s} {r['description'][:30]:30s} {r['answer']}")
    failed = [r for r in res if args.devices and r["answer"].startswith("cannot open")]
    for r in failed:               # a device the user named that cannot be opened is an error
        print(f"xquad-hil: error: {r['device']}: {r['answer']}", file=sys.stderr)
    return 2 if failed else 0


def _kk2_options(sub) -> None:
    k = sub.add_parser("kk2", help="run the emulated KK-2 controller on a link")
    k.add_argument("--link", required=True, metavar="URL", help="e.g. udpout://127.0.0.1:14600 (the "
                   "bridge: xquad-hil hil --profile kk2)")
    k.add_argument("--profile", default="kk2", metavar="NAME", help="the profile whose [controller] table "
                   "sets the board (default: kk2)")
    k.add_argument("--feedback", type=_onoff, default=None, metavar="on|off", help="off: sticks through the "
                   "mixer only, no gyro feedback (default: the profile's; kk2: on)")
    k.add_argument("--self-level", type=_onoff, default=None, metavar="on|off", help="the board's "
                   "self-level mode (default: the profile's; kk2: on)")
    k.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    k.add_argument("--exit-after-silence", type=SECONDS, default=None, metavar="S", help=SILENCE_HELP)
    k.add_argument("--param", action="append", metavar="NAME=VALUE", help="set a KK-2 parameter at start "
                   "(repeatable), e.g. ROLL_P=60")
    k.add_argument("--connect-timeout", type=SECONDS, default=None, metavar="S", help=CONNECT_HELP)


def cmd_kk2(args) -> int:
    from .errors import UserError
    from .control.node import serve
    from .kk2.node import board_node
    board_params = {}
    for p in args.param or []:
        name, _, value = p.partition("=")
        try:
            board_params[name] = float(value)
        except ValueError:
            raise UserError(f"--param {p!r}: expected NAME=NUMBER") from None
    from .status import Kk2Status, Progress
    progress = Progress(quiet=args.quiet)
    status = Kk2Status(progress)
    try:
        serve(args.link, board_node(args.profile, args.feedback, args.self_level, board_params),
              connect_timeout_s=args.connect_timeout, exit_after_silence_s=args.exit_after_silence,
              status=status, ready=status.started, what="KK-2")
    except KeyboardInterrupt:
        progress.clear()
        print(status.summary(), flush=True)          # the result: --quiet too
        raise
    finally:
        progress.clear()
    return 0


def _controller_cmd_options(sub) -> None:
    c = sub.add_parser("controller", help="serve any controller as a MAVLink HIL peer on a link")
    c.add_argument("spec", metavar="CONTROLLER", help="kk2, none, pid, lqr, se3, FILE.py:Class, "
                   "package.module:Class, rotorpy:MODULE_OR_FILE:Class or policy:FILE.npz")
    c.add_argument("--link", required=True, metavar="URL", help="e.g. udpout://127.0.0.1:14600 (the "
                   "bridge: xquad-hil hil --profile controller, or kk2 for kk2)")
    c.add_argument("--profile", metavar="NAME", help="the bridge's profile, for the output numbering and "
                   "rate (default: kk2 for kk2 and none, controller otherwise)")
    c.add_argument("--airframe", default="paper-x", metavar="NAME", help="the airframe the controller is "
                   "told: " + AIRFRAME_HELP)
    c.add_argument("--rate", type=number(float, 0, 2000, lo_open=True), metavar="HZ", help="loop rate in Hz "
                   "(default: the profile's sensor rate)")
    _controller_options(c)
    c.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    c.add_argument("--exit-after-silence", type=SECONDS, default=None, metavar="S", help=SILENCE_HELP)
    c.add_argument("--connect-timeout", type=SECONDS, default=None, metavar="S", help=CONNECT_HELP)


def cmd_controller(args) -> int:
    from .controllers import KK2, load
    from .control.node import ControllerNode, serve
    from .hil.profiles import load_profile
    from .sim.airframe import load_airframe
    from .status import Progress
    values = _param_values(args)
    loaded = load(args.spec, args.controller_params, values.items())
    prof = load_profile(args.profile or ("kk2" if args.spec in KK2 else "controller"))
    af = load_airframe(args.airframe)
    rate = args.rate or prof.sensor_rate_hz
    progress = Progress(quiet=args.quiet)

    def fault(e) -> None:             # the user's bug: said at once; the motors stay stopped
        progress.clear()
        print_controller_error(e)
    node = ControllerNode(loaded.new(af, rate), af, prof, rate, on_fault=fault)
    for k, v in values.items():
        node.set_param(k, float(v))

    def status(n, link, now) -> None:
        progress.show(f"[{args.spec}] {'armed' if n.armed else 'disarmed'}: {n.loops} loops, "
                      f"{link.rx_msgs} in, {link.tx_msgs} out")
    try:
        serve(args.link, node, connect_timeout_s=args.connect_timeout, exit_after_silence_s=args.exit_after_silence,
              status=status, ready=lambda _link: progress.line(f"xquad-hil controller: {args.spec} "
                                                         f"({loaded.observes}-fed) on {args.link} (Ctrl-C to stop)"))
    finally:
        progress.clear()
    return 1 if node.fault is not None else 0


def _view_options(sub) -> None:
    v = sub.add_parser("view", help="open a recording in the Rerun viewer")
    v.add_argument("file", type=Path, metavar="RUN.rrd", help="the recording")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print the "
                   "URL that opens the recording (for machines without a display)")
    v.add_argument("--open", action="store_true", help="with --web: also open that URL in a browser")
    v.add_argument("--port", type=number(int, 1, 65535), metavar="PORT", help="with --web: HTTP port of the "
                   "viewer page (default: 9090, or any free port when it is taken)")
    v.add_argument("--grpc-port", type=number(int, 1, 65535), metavar="PORT", help="with --web: port of the "
                   "gRPC proxy that streams the recording (default: 9876, or any free port when it is taken)")


def cmd_view(args) -> int:
    from .errors import UserError
    from .record.view import view
    if not args.web and (args.open or args.port is not None or args.grpc_port is not None):
        raise UserError("--open, --port and --grpc-port go with --web")
    return view(args.file, web=args.web, open_browser=args.open, port=args.port, grpc_port=args.grpc_port,
                out=lambda s: print(s, flush=True), err=lambda s: print(s, file=sys.stderr, flush=True))


def _figures_options(sub) -> None:
    fg = sub.add_parser("figures", help="the paper's figures (Figs 8-16, 18; 17 is 10 of a "
                        "sticks-3d flight) as PNG files and CSV series")
    fg.add_argument("file", type=Path, metavar="RUN.rrd|RUN.tlog", help="a recording or a tlog")
    fg.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the PNGs and CSVs")


def cmd_figures(args) -> int:
    from .record.figures import figures
    written = figures(args.file, args.out)
    for p in written:
        print(f"wrote {p}")
    return 0


def _replay_options(sub) -> None:
    r = sub.add_parser("replay", help="turn a MAVLink tlog into a Rerun recording (same layout)")
    r.add_argument("file", type=Path, metavar="FLIGHT.tlog", help="ours, PX4's or QGroundControl's")
    r.add_argument("--out", type=Path, metavar="FILE", help="the recording (default: FILE with .replay.rrd)")
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    r.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    r.add_argument("--airframe", default="paper-x", metavar="NAME", help="airframe drawn in the 3D view: "
                   + AIRFRAME_HELP)


def cmd_replay(args) -> int:
    from .record.replay import replay
    from .status import Progress
    progress = Progress(quiet=args.quiet)
    try:
        out = replay(args.file, args.out or args.file.with_suffix(".replay.rrd"), args.airframe,
                     force=args.force, progress=lambda f: progress.show(f"replay {args.file.name}: {f:4.0%} read"))
    finally:
        progress.clear()
    print(f"wrote {out}")
    return 0


def _perf_options(sub) -> None:
    pf = sub.add_parser("perf", help="speed self-check: can this machine and link hold the rate?")
    pf.add_argument("--json", action="store_true", help="one JSON object: figures, targets and verdicts")
    pf.add_argument("--strict", action="store_true", help="exit 1 if any target is missed (for CI)")
    for flag, kind, default, metavar, what in (
            ("--baud", BAUD, 921600, "BAUD", "baud rate of the serial figure"),
            ("--round-trips", COUNT, 2000, "N", "round trips per link"),
            ("--loop-seconds", SECONDS, 20.0, "S", "simulated seconds per closed-loop run"),
            ("--loop-runs", COUNT, 3, "N", "closed-loop runs (the median is judged)"),
            ("--rt-seconds", SECONDS, 10.0, "S", "wall seconds per paced 250 Hz run"),
            ("--rt-long-seconds", SECONDS, 60.0, "S", "wall seconds of the 1 kHz run"),
            ("--idle-seconds", SECONDS, 3.0, "S", "wall seconds per idle-CPU figure"),
            ("--log-steps", COUNT, 24000, "N", "steps for the logging figure"),
            ("--memory-minutes", SECONDS, 10.0, "MIN", "simulated minutes for peak memory")):
        pf.add_argument(flag, type=kind, default=default, metavar=metavar, help=f"{what} (default: {default:g})")
    pf.add_argument("--only", choices=("gym",), help="only these figures (gym: the Gymnasium envs, docs/gym.md)")


def cmd_perf(args) -> int:
    from .perf.cli import main as perf
    return perf(args)


def _sweep_options(sub) -> None:
    sw = sub.add_parser("sweep", help="fly a campaign (grid x seeds) from a SPEC.toml on a Dask cluster")
    sw.add_argument("spec", nargs="?", type=Path, metavar="SPEC", help="the SPEC (see docs/sweep.md)")
    sw.add_argument("--out", type=Path, metavar="DIR", help="results folder (default: logs/sweep-<name>); "
                    "a rerun resumes")
    sw.add_argument("--workers", type=COUNT, metavar="N", help="local cluster size (default: one per core)")
    sw.add_argument("--scheduler", metavar="URL", help="an existing Dask cluster, tcp://HOST:PORT "
                    "(default: a local cluster)")
    sw.add_argument("--record", action="store_true", help="also one .rrd per flight in DIR/flights")
    sw.add_argument("--rank", default="rms_att_err_deg", metavar="METRIC", help="best/worst by this figure "
                    "(default: rms_att_err_deg)")
    sw.add_argument("--json", action="store_true", help="the summary as JSON on the last line")
    sw.add_argument("--bench", action="store_true", help="measure speed and scaling instead")
    sw.add_argument("--expect", action="append", metavar="LIMIT", help=EXPECT_HELP + "; judged on every "
                    "flight, exit 1 if one does not pass")
    _fault_option(sw)


def cmd_sweep(args) -> int:
    from .sweep.run import main as sweep
    return sweep(args)


def cmd_bench(args) -> int:
    from .bench.cli import run
    from .status import Progress
    if args.bench_cmd == "guide":              # a dialogue: its prompts are the progress
        return run(args)
    progress = Progress(quiet=getattr(args, "json", False))
    what = getattr(args, "file", None) or getattr(args, "out", None) or ""
    progress.show(f"bench {args.bench_cmd}: reading and fitting {getattr(what, 'name', what)} ...")
    try:
        return run(args)
    finally:
        progress.clear()


COMMANDS = {"fly": cmd_fly, "hil": cmd_hil, "kk2": cmd_kk2, "controller": cmd_controller, "bench": cmd_bench, "view": cmd_view,
            "replay": cmd_replay, "perf": cmd_perf, "ports": cmd_ports,
            "px4-params": cmd_px4_params, "ardupilot-params": cmd_ardupilot_params, "figures": cmd_figures, "sweep": cmd_sweep}

if __name__ == "__main__":
    raise SystemExit(main())
