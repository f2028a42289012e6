"""`bench guide`: the procedure in the terminal, each entry validated as typed."""
from __future__ import annotations

import math
from pathlib import Path

from ..sim.airframe import load_airframe
from .airframe_file import build_text, write_checked

STEPS = [
    ("mass_kg", "Weigh the whole vehicle, battery in (kg)", 0.05, 50.0),
    ("arm_length_m", "Measure centre to motor shaft (m)", 0.03, 2.0),
    ("ixx", "Roll inertia Ixx (kg m^2; from `bench pendulum` or `bench inertia`)", 1e-5, 10.0),
    ("iyy", "Pitch inertia Iyy (kg m^2)", 1e-5, 10.0),
    ("izz", "Yaw inertia Izz (kg m^2)", 1e-5, 10.0),
    ("kt", "Thrust coefficient K_T (N/(rad/s)^2; from `bench thrust`)", 1e-8, 1e-2),
    ("kd", "Torque coefficient K_D (N m/(rad/s)^2; from `bench thrust`)", 1e-11, 1e-3),
    ("tau", "Motor time constant (s; from `bench motor-step`)", 1e-3, 1.0),
    ("wmax", "Maximum rotor speed (rad/s)", 50.0, 10000.0),
]


def ask(prompt: str, lo: float, hi: float, inp=input, out=print) -> float:
    while True:
        raw = inp(f"{prompt} [{lo:g} .. {hi:g}]: ").strip()
        try:
            v = float(raw)
        except ValueError:
            out(f"  not a number: {raw!r}")
            continue
        if not math.isfinite(v) or not lo <= v <= hi:
            out(f"  must be between {lo:g} and {hi:g}")
            continue
        return v


def guide(out_path: Path, inp=input, out=print) -> int:
    out("xquad-hil bench guide: answer each step; Ctrl-C stops without writing anything.")
    v = {k: ask(p, lo, hi, inp, out) for k, p, lo, hi in STEPS}
    if v["izz"] > v["ixx"] + v["iyy"] or v["ixx"] > v["iyy"] + v["izz"] or v["iyy"] > v["ixx"] + v["izz"]:
        out("  inertia breaks the triangle inequality: nothing written")
        return 2
    base = load_airframe("paper-x")
    src = {k: "entered in bench guide" for k in ("mass_kg", "inertia_kg_m2", "k_thrust", "k_torque",
                                                   "tau", "max_speed")}
    curve = [[0.0, 0.0], [1.0, v["wmax"]]]
    src["throttle_curve"] = "linear to the entered maximum speed (bench guide)"
    text = build_text(out_path.stem, base, mass=v["mass_kg"], kt=v["kt"], kd=v["kd"], tau=v["tau"],
                      inertia=[[v["ixx"], 0, 0], [0, v["iyy"], 0], [0, 0, v["izz"]]],
                      curve=curve, max_speed=v["wmax"], arm_length_m=v["arm_length_m"] / 1.0, sources=src)
    af = write_checked(out_path, text)
    hover = af.hover_speed_rad_s()
    out(f"written {out_path}: hover at {hover:.0f} rad/s ({hover / v['wmax'] * 100:.0f} % of maximum)")
    if hover > 0.8 * v["wmax"]:
        out("  warning: hover above 80 % of maximum speed: little control margin")
    return 0
