"""`xquad-hil bench ...`: each step reads a file, prints a table (or --json), and
`bench airframe` merges results into an airframe TOML."""
from __future__ import annotations

import json
from pathlib import Path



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
    a = bs.add_parser("airframe", help="merge bench results into an airframe TOML")
    a.add_argument("--name", required=True)
    a.add_argument("--out", type=Path, required=True)
    a.add_argument("--base", default="paper-x", help="airframe for values not measured")
    a.add_argument("--inertia", type=Path)
    a.add_argument("--pendulum", type=Path, nargs="*", default=[], help="override diagonal terms")
    a.add_argument("--thrust", type=Path)
    a.add_argument("--motor-step", type=Path)
    a.add_argument("--arm-length-m", type=number(float, 0, 10, lo_open=True))
    a.add_argument("--json", action="store_true")
    sub_guide = bs.add_parser("guide", help="walk through the measurements in the terminal")
    sub_guide.add_argument("--out", type=Path, required=True)


def _print(obj: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(obj))
        return
    def show(k, v, ind=""):
        if isinstance(v, dict):
            if "value" in v and "ci95" in v:
                print(f"{ind}{k:32s} {v['value']:.6g}   95% [{v['ci95'][0]:.6g}, {v['ci95'][1]:.6g}]")
                return
            print(f"{ind}{k}")
            for kk, vv in v.items():
                show(kk, vv, ind + "  ")
        elif isinstance(v, list) and v and isinstance(v[0], list):
            print(f"{ind}{k}")
            for row in v:
                print(f"{ind}  " + "  ".join(f"{x:12.6g}" for x in row))
        elif k == "warnings":
            for w in v:
                print(f"{ind}warning: {w}")
        else:
            print(f"{ind}{k:32s} {v}")
    for k, v in obj.items():
        show(k, v)


def run(args) -> int:
    from .fits import motor_step, pendulum, thrust_stand
    from .inertia import analyse, load_components
    c = args.bench_cmd
    if c == "inertia":
        _print(analyse(load_components(args.file)), args.json)
    elif c == "thrust":
        _print(thrust_stand(args.file), args.json)
    elif c == "pendulum":
        _print(pendulum(args.file), args.json)
    elif c == "motor-step":
        _print(motor_step(args.file), args.json)
    elif c == "airframe":
        _print(airframe(args), args.json)
    elif c == "guide":
        from .guide import guide
        return guide(args.out)
    return 0


def airframe(args) -> dict:
    from ..sim.airframe import load_airframe
    from .airframe_file import build_text, write_checked
    from .fits import motor_step, pendulum, thrust_stand
    from .inertia import analyse, load_components
    base = load_airframe(args.base)
    kw, sources = {}, {}
    if args.inertia:
        r = analyse(load_components(args.inertia))
        kw["mass"], kw["inertia"] = r["mass_kg"], r["inertia_kg_m2"]
        sources["mass_kg"] = sources["inertia_kg_m2"] = f"bench inertia {args.inertia.name}"
    for p in args.pendulum:
        r = pendulum(p)
        I = kw.get("inertia") or [list(row) for row in base.inertia_kg_m2]
        k = "xyz".index(r["axis"])
        I[k][k] = r["inertia_kg_m2"]["value"]
        kw["inertia"] = I
        sources["inertia_kg_m2"] = sources.get("inertia_kg_m2", "base") + f"; I{r['axis']*2} from pendulum {p.name}"
    if args.thrust:
        r = thrust_stand(args.thrust)
        kw["kt"] = r["k_thrust_n_s2_rad2"]["value"]
        sources["k_thrust"] = f"bench thrust {args.thrust.name}"
        if "k_torque_n_m_s2_rad2" in r:
            kw["kd"] = r["k_torque_n_m_s2_rad2"]["value"]
            sources["k_torque"] = f"bench thrust {args.thrust.name}"
        kw["max_speed"] = r["max_speed_rad_s"]
        sources["max_speed"] = f"bench thrust {args.thrust.name}"
        if "throttle_curve" in r:
            kw["curve"] = r["throttle_curve"]
            sources["throttle_curve"] = f"bench thrust {args.thrust.name}"
    if args.motor_step:
        kw["tau"] = motor_step(args.motor_step)["time_constant_s"]["value"]
        sources["tau"] = f"bench motor-step {args.motor_step.name}"
    if args.arm_length_m is not None:
        kw["arm_length_m"] = args.arm_length_m
    text = build_text(args.name, base, sources=sources, **kw)
    af = write_checked(args.out, text)
    return {"written": str(args.out), "mass_kg": af.mass_kg, "hover_speed_rad_s": af.hover_speed_rad_s(),
            "inertia_diag_kg_m2": [af.inertia_kg_m2[i][i] for i in range(3)], "sources": sources}
