"""`xquad-hil bench ...`: each step reads a file, prints a table (or --json), and
`bench airframe` merges results into an airframe TOML."""
from __future__ import annotations

import json
from pathlib import Path

from .report import fmt_num, fmt_pm

POLES_HELP = ("magnet poles of the motor, when the speed is electrical RPM without the pole "
              "count applied (divided by N/2); an optical speed column is used in preference")


def add_parser(sub) -> None:
    from ..argtypes import number
    b = sub.add_parser("bench", help="bench-test procedure: measurements -> airframe file")
    bs = b.add_subparsers(dest="bench_cmd", required=True)
    for name, help_, arg in (("inertia", "components (mass, shape, position) -> mass, inertia", "COMPONENTS.toml"),
                             ("thrust", "thrust-stand log -> K_T, K_D, throttle curve", "STAND.csv"),
                             ("pendulum", "bifilar/trifilar periods -> inertia about one axis", "SWINGS.toml"),
                             ("motor-step", "throttle step -> motor time constant", "STEP.csv")):
        p = bs.add_parser(name, help=help_)
        p.add_argument("file", type=Path, metavar=arg, help="the measurements (docs/bench.md)")
        p.add_argument("--json", action="store_true", help="print the result as one JSON object")
        if name in ("thrust", "motor-step"):
            p.add_argument("--motor-poles", type=number(int, 2, 100), metavar="N", help=POLES_HELP)
    d = bs.add_parser("drag", help="flight log of steady legs -> rotor (linear) and body (quadratic) drag")
    d.add_argument("file", type=Path, metavar="LOG", help="the drag-legs flight: .rrd, .tlog, PX4 .ulg or "
                   "ArduPilot .bin (docs/bench.md)")
    d.add_argument("--airframe", required=True, metavar="AF", help="the airframe flown (its mass and K_T "
                   "give the thrust): a shipped name or a TOML path")
    d.add_argument("--out", type=Path, metavar="FILE.toml", help="write the airframe with the measured drag")
    d.add_argument("--json", action="store_true", help="print the result as one JSON object")
    a = bs.add_parser("airframe", help="merge bench results into an airframe TOML")
    a.add_argument("--name", required=True, help="the airframe's name in the file")
    a.add_argument("--out", type=Path, required=True, metavar="FILE", help="the airframe TOML to write")
    a.add_argument("--base", default="paper-x", metavar="NAME", help="airframe for values not measured "
                   "(default: paper-x)")
    a.add_argument("--inertia", type=Path, metavar="COMPONENTS.toml", help="mass and inertia from components")
    a.add_argument("--pendulum", type=Path, nargs="*", default=[], metavar="SWINGS.toml",
                   help="pendulum swings: override diagonal terms of the inertia")
    a.add_argument("--thrust", type=Path, metavar="STAND.csv", help="K_T, K_D, throttle curve and top speed "
                   "from a thrust-stand log")
    a.add_argument("--motor-step", type=Path, metavar="STEP.csv", help="the motor time constant from a "
                   "throttle step")
    a.add_argument("--drag", type=Path, metavar="LOG", help="rotor and body drag from a drag-legs flight log "
                   "(flown with the base airframe, or one of the measured mass and K_T)")
    a.add_argument("--motor-poles", type=number(int, 2, 100), metavar="N", help=POLES_HELP)
    a.add_argument("--arm-length-m", type=number(float, 0, 10, lo_open=True), metavar="M",
                   help="the rotors' distance from the centre, m (default: the base airframe's)")
    a.add_argument("--json", action="store_true", help="print the result as one JSON object")
    sub_guide = bs.add_parser("guide", help="walk through the procedure step by step: what to measure, "
                              "with what, how many samples, where each file goes")
    sub_guide.add_argument("--out", type=Path, required=True, help="airframe TOML to write at the end")
    sub_guide.add_argument("--dir", type=Path, default=Path("bench"),
                           help="folder for the measurement files (default: ./bench)")
    sub_guide.add_argument("--motor-poles", type=number(int, 2, 100), metavar="N", help=POLES_HELP)


def _print(obj: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(obj))
        return

    def show(k, v, ind=""):
        if isinstance(v, dict):
            if "value" in v and "ci95" in v:
                print(f"{ind}{k:32s} {fmt_pm(v['value'], *v['ci95'])}   (95 %)")
                return
            print(f"{ind}{k}")
            for kk, vv in v.items():
                show(kk, vv, ind + "  ")
        elif isinstance(v, list) and v and isinstance(v[0], list):
            print(f"{ind}{k}")
            for row in v:
                print(f"{ind}  " + "  ".join(f"{fmt_num(float(x)):>10s}" for x in row))
        elif k == "warnings":
            for w in v:
                print(f"{ind}warning: {w}")
        elif k == "notes":
            for w in v:
                print(f"{ind}note: {w}")
        elif k == "ignored_columns":
            print(f"{ind}ignored (not needed): {', '.join(v)}")
        elif isinstance(v, list):
            print(f"{ind}{k:32s} [" + ", ".join(fmt_num(float(x)) if isinstance(x, (int, float)) else str(x)
                                               for x in v) + "]")
        else:
            print(f"{ind}{k:32s} {fmt_num(v)}")
    for k, v in obj.items():
        show(k, v)


def run(args) -> int:
    from .fits import motor_step, pendulum, thrust_stand
    from .inertia import analyse, load_components
    c = args.bench_cmd
    if c == "inertia":
        _print(analyse(load_components(args.file)), args.json)
    elif c == "thrust":
        _print(thrust_stand(args.file, args.motor_poles), args.json)
    elif c == "pendulum":
        _print(pendulum(args.file), args.json)
    elif c == "motor-step":
        _print(motor_step(args.file, args.motor_poles), args.json)
    elif c == "drag":
        _print(drag(args), args.json)
    elif c == "airframe":
        _print(airframe(args), args.json)
    elif c == "guide":
        from .guide import guide
        return guide(args.out, args.dir, motor_poles=args.motor_poles)
    return 0


def airframe(args) -> dict:
    from .airframe_file import airframe_from
    return airframe_from(args.name, args.out, args.base, inertia=args.inertia, pendulum=args.pendulum,
                         thrust=args.thrust, motor_step=args.motor_step, motor_poles=args.motor_poles,
                         arm_length_m=args.arm_length_m, drag=args.drag)


def drag(args) -> dict:
    """`bench drag LOG --airframe AF [--out FILE]`: the fit, and the airframe with it written."""
    from ..sim.airframe import load_airframe
    from .airframe_file import Measured, build_text, write_checked
    from .drag import drag_from_log
    af = load_airframe(args.airframe)
    r = drag_from_log(args.file, af)
    if args.out is not None:
        src = f"bench drag {args.file.name}"
        text = build_text(args.out.stem, af, Measured(
            {"rotor_drag": src, "body_drag": src}, rotor_drag=r["rotor_drag_n_s2_rad_m"]["value"],
            body_drag=r["body_drag_n_s2_m2"]["value"]))
        write_checked(args.out, text)
        r["written"] = str(args.out)
    return r
