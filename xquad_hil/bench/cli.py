"""`xquad-hil bench ...`: each step reads a file, prints a table (or --json), and
`bench airframe` merges results into an airframe TOML."""
from __future__ import annotations

import json
import math
from pathlib import Path

from ..errors import UserError

POLES_HELP = ("magnet poles of the motor, when the speed is electrical RPM without the pole "
              "count applied (divided by N/2); an optical speed column is used in preference")


def fmt_num(v) -> str:
    """4 significant digits: 0.8190000000000002 prints as 0.819."""
    if isinstance(v, bool) or not isinstance(v, float):
        return str(v)
    return f"{v:.4g}"


def fmt_pm(value: float, lo: float, hi: float) -> str:
    """value +- half the 95 % interval, the half-width to 2 significant digits and the
    value to the same decimal place: 1.421e-05 +- 2.6e-08 prints as (1.4210 +- 0.0026)e-05."""
    half = (hi - lo) / 2
    if not (math.isfinite(half) and half > 0):
        return fmt_num(float(value))
    e_half = math.floor(math.log10(half))
    big = abs(value) if value else half
    e = math.floor(math.log10(big))
    if -3 <= e < 5:
        dec = max(0, 1 - e_half)
        return f"{value:.{dec}f} ± {half:.{dec}f}"
    dec = max(0, e - e_half + 1)
    return f"({value / 10 ** e:.{dec}f} ± {half / 10 ** e:.{dec}f})e{e:+03d}"


def add_parser(sub) -> None:
    from ..cli import number
    b = sub.add_parser("bench", help="bench-test procedure: measurements -> airframe file")
    bs = b.add_subparsers(dest="bench_cmd", required=True)
    for name, help_, arg in (("inertia", "components (mass, shape, position) -> mass, inertia", "COMPONENTS.toml"),
                             ("thrust", "thrust-stand log -> K_T, K_D, throttle curve", "STAND.csv"),
                             ("pendulum", "bifilar/trifilar periods -> inertia about one axis", "SWINGS.toml"),
                             ("motor-step", "throttle step -> motor time constant", "STEP.csv")):
        p = bs.add_parser(name, help=help_)
        p.add_argument("file", type=Path, metavar=arg)
        p.add_argument("--json", action="store_true")
        if name in ("thrust", "motor-step"):
            p.add_argument("--motor-poles", type=number(int, 2, 100), metavar="N", help=POLES_HELP)
    a = bs.add_parser("airframe", help="merge bench results into an airframe TOML")
    a.add_argument("--name", required=True)
    a.add_argument("--out", type=Path, required=True)
    a.add_argument("--base", default="paper-x", help="airframe for values not measured")
    a.add_argument("--inertia", type=Path)
    a.add_argument("--pendulum", type=Path, nargs="*", default=[], help="override diagonal terms")
    a.add_argument("--thrust", type=Path)
    a.add_argument("--motor-step", type=Path)
    a.add_argument("--motor-poles", type=number(int, 2, 100), metavar="N", help=POLES_HELP)
    a.add_argument("--arm-length-m", type=number(float, 0, 10, lo_open=True))
    a.add_argument("--json", action="store_true")
    sub_guide = bs.add_parser("guide", help="walk through the procedure step by step: what to measure, "
                              "with what, how many samples, where each file goes")
    sub_guide.add_argument("--out", type=Path, required=True, help="airframe TOML to write at the end")
    sub_guide.add_argument("--dir", type=Path, default=Path("bench"),
                           help="folder for the measurement files (default ./bench)")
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
    elif c == "airframe":
        _print(airframe(args), args.json)
    elif c == "guide":
        from .guide import guide
        return guide(args.out, args.dir, motor_poles=args.motor_poles)
    return 0


def airframe(args) -> dict:
    return airframe_from(args.name, args.out, args.base, inertia=args.inertia, pendulum=args.pendulum,
                         thrust=args.thrust, motor_step=args.motor_step, motor_poles=args.motor_poles,
                         arm_length_m=args.arm_length_m)


def airframe_from(name: str, out: Path, base_name: str = "paper-x", *, inertia: Path | None = None,
                  pendulum: list[Path] = (), thrust: Path | None = None, motor_step: Path | None = None,
                  motor_poles: int | None = None, arm_length_m: float | None = None) -> dict:
    """Merge bench results into an airframe TOML written atomically (`bench airframe`, `bench guide`)."""
    from ..sim.airframe import load_airframe
    from .airframe_file import build_text, write_checked
    from .fits import motor_step as fit_step, pendulum as fit_pendulum, thrust_stand
    from .inertia import analyse, load_components
    base = load_airframe(base_name)
    kw, sources = {}, {}
    if inertia:
        r = analyse(load_components(inertia))
        kw["mass"], kw["inertia"] = r["mass_kg"], r["inertia_kg_m2"]
        sources["mass_kg"] = sources["inertia_kg_m2"] = f"bench inertia {inertia.name}"
    for p in pendulum:
        r = fit_pendulum(p)
        I = kw.get("inertia") or [list(row) for row in base.inertia_kg_m2]
        k = "xyz".index(r["axis"])
        I[k][k] = r["inertia_kg_m2"]["value"]
        kw["inertia"] = I
        sources["inertia_kg_m2"] = sources.get("inertia_kg_m2", "base") + f"; I{r['axis']*2} from pendulum {p.name}"
    if thrust:
        r = thrust_stand(thrust, motor_poles)
        kw["kt"] = r["k_thrust_n_s2_rad2"]["value"]
        sources["k_thrust"] = f"bench thrust {thrust.name}"
        if "k_torque_n_m_s2_rad2" in r:
            kw["kd"] = r["k_torque_n_m_s2_rad2"]["value"]
            sources["k_torque"] = f"bench thrust {thrust.name}"
        kw["max_speed"] = r["max_speed_rad_s"]
        sources["max_speed"] = f"bench thrust {thrust.name}"
        if "throttle_curve" in r:
            kw["curve"] = r["throttle_curve"]
            sources["throttle_curve"] = f"bench thrust {thrust.name}"
    if motor_step:
        kw["tau"] = fit_step(motor_step, motor_poles)["time_constant_s"]["value"]
        sources["tau"] = f"bench motor-step {motor_step.name}"
    if arm_length_m is not None:
        if not arm_length_m > 0:
            raise UserError("--arm-length-m must be > 0")
        kw["arm_length_m"] = arm_length_m
    text = build_text(name, base, sources=sources, **kw)
    af = write_checked(out, text)
    return {"written": str(out), "mass_kg": af.mass_kg, "hover_speed_rad_s": af.hover_speed_rad_s(),
            "inertia_diag_kg_m2": [af.inertia_kg_m2[i][i] for i in range(3)], "sources": sources}
