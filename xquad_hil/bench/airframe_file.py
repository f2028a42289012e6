"""Merge bench results into one airframe TOML (the schema `load_airframe` reads),
each value with where it came from; written atomically after loading it back."""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import UserError
from ..sim.airframe import AERO_KEYS, Aero, Airframe, load_airframe


def _fmt(v: float) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class Measured:
    """What the bench measured (None: the base airframe's), and where each value came from."""
    sources: dict = field(default_factory=dict)   # key (mass_kg, k_thrust, tau, ...) -> its source
    mass: float | None = None                # kg
    inertia: list | None = None              # 3x3 kg m^2, body FRD
    kt: float | None = None                  # N / (rad/s)^2
    kd: float | None = None                  # N m / (rad/s)^2
    tau: float | None = None                 # motor time constant, s
    curve: list | None = None                # [[throttle 0..1, rad/s], ...]
    max_speed: float | None = None           # rad/s
    arm_length_m: float | None = None        # the rotors' distance from the centre
    rotor_drag: float | None = None          # H-force k_d, N/((rad/s)(m/s)) per rotor (bench drag)
    body_drag: float | None = None           # quadratic drag, N/(m/s)^2 (bench drag; replaces parasitic)


def build_text(name: str, base: Airframe, measured: Measured) -> str:
    """The airframe TOML: the measured values over the base airframe's, each with its source."""
    ms = measured
    src = lambda k: ms.sources.get(k, f"from base airframe {base.name}")
    r0 = base.rotors[0]
    m = ms.mass if ms.mass is not None else base.mass_kg
    I = ms.inertia if ms.inertia is not None else [list(r) for r in base.inertia_kg_m2]
    curve = ms.curve if ms.curve is not None else [list(p) for p in base.throttle_curve]
    wmax = ms.max_speed if ms.max_speed is not None else r0.max_speed_rad_s
    kt, kd, tau, arm_length_m = ms.kt, ms.kd, ms.tau, ms.arm_length_m
    lines = ["# Airframe written by `xquad-hil bench airframe` from bench measurements.",
             f'name = "{name}"', f'description = "bench-measured airframe (base {base.name})"', "",
             f"mass_kg = {_fmt(m)}   # {src('mass_kg')}",
             f"# {src('inertia_kg_m2')}",
             "inertia_kg_m2 = [" + ",\n                 ".join(
                 "[" + ", ".join(_fmt(float(v)) for v in row) + "]" for row in I) + "]",
             f"crash_speed_m_s = {_fmt(base.crash_speed_m_s)}   # from base airframe {base.name}", "",
             "[drag]   # rotational: from base airframe " + base.name,
             f"translational_n_s2_m2 = {_fmt(ms.body_drag if ms.body_drag is not None else base.drag_n_s2_m2)}"
             f"   # {src('body_drag')}",
             f"rotational_n_m_s = {_fmt(base.rot_drag_n_m_s)}", "",
             "[propulsion]",
             f"k_thrust_n_s2_rad2 = {_fmt(kt if kt is not None else r0.k_thrust)}   # {src('k_thrust')}",
             f"k_torque_n_m_s2_rad2 = {_fmt(kd if kd is not None else r0.k_torque)}   # {src('k_torque')}",
             f"rotor_inertia_kg_m2 = {_fmt(r0.inertia_kg_m2)}   # from base airframe {base.name}",
             f"time_constant_s = {_fmt(tau if tau is not None else r0.time_constant_s)}   # {src('tau')}",
             f"min_speed_rad_s = {_fmt(min(r0.min_speed_rad_s, 0.5 * wmax))}   # from base airframe {base.name}",
             f"max_speed_rad_s = {_fmt(wmax)}   # {src('max_speed')}",
             f"# {src('throttle_curve')}",
             "throttle_curve = [" + ", ".join(f"[{_fmt(float(u))}, {_fmt(float(w))}]" for u, w in curve) + "]",
             ""]
    for r in base.rotors:
        x, y, z = r.position_frd_m
        if arm_length_m is not None:
            a = math.atan2(y, x)
            x, y = arm_length_m * math.cos(a), arm_length_m * math.sin(a)
        lines += ["[[rotor]]", f"index = {r.index}",
                  f"position_frd_m = [{_fmt(round(x, 6))}, {_fmt(round(y, 6))}, {_fmt(z)}]"
                  + ("   # measured arm length" if arm_length_m is not None else ""),
                  f'spin = "{"cw" if r.spin_dir > 0 else "ccw"}"', ""]
    return "\n".join(lines + _aero_lines(base, ms, src))


def _aero_lines(base: Airframe, ms: Measured, src) -> list[str]:
    """The [aero] section: the base airframe's, the measured rotor drag over it; none when
    neither has one. A measured body drag is the only quadratic drag (the parasitic set to 0)."""
    if base.aero is None and ms.rotor_drag is None:
        return []
    a = base.aero or Aero()
    if ms.rotor_drag is not None:
        a = replace(a, h_force_inplane_n_s2_rad_m=ms.rotor_drag)
    if ms.body_drag is not None:
        a = replace(a, parasitic_drag_frd_n_s2_m2=(0.0, 0.0, 0.0))
    out = ["[aero]   # from base airframe " + base.name + " but where noted"]
    for k in AERO_KEYS:
        v = getattr(a, k)
        note = {"h_force_inplane_n_s2_rad_m": "   # " + src("rotor_drag"),
                "parasitic_drag_frd_n_s2_m2": "   # in [drag] (bench drag)" if ms.body_drag is not None else ""
                }.get(k, "")
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, tuple):
            text = "[" + ", ".join(_fmt(float(x)) for x in v) + "]"
        else:
            text = _fmt(float(v))
        out.append(f"{k} = {text}{note}")
    return out + [""]


def write_checked(path: Path, text: str) -> Airframe:
    """Write text to path atomically, only if it loads as an airframe; returns it."""
    path = Path(path)
    if not path.parent.is_dir():           # a typo in the path must not grow a directory tree
        raise UserError(f"--out {path}: directory {path.parent} does not exist")
    if path.is_dir():
        raise UserError(f"--out {path}: is a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".toml", dir=path.parent)
    except OSError as e:
        raise UserError(f"--out {path}: cannot write in {path.parent}: {e.strerror}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        af = load_airframe(tmp)
        os.replace(tmp, path)
        return af
    except OSError as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise UserError(f"--out {path}: cannot write: {e.strerror}") from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _drag(log: Path, base: Airframe, kw: dict) -> dict:
    """rotor_drag, body_drag from a flight log, with the mass and K_T measured so far over the base's."""
    from .drag import drag_from_log
    af = replace(base, mass_kg=kw.get("mass", base.mass_kg),
                 rotors=tuple(replace(r, k_thrust=kw.get("kt", r.k_thrust)) for r in base.rotors))
    r = drag_from_log(log, af)
    return {"rotor_drag": r["rotor_drag_n_s2_rad_m"]["value"], "body_drag": r["body_drag_n_s2_m2"]["value"]}


def airframe_from(name: str, out: Path, base_name: str = "paper-x", *, inertia: Path | None = None,
                  pendulum: list[Path] = (), thrust: Path | None = None, motor_step: Path | None = None,
                  motor_poles: int | None = None, arm_length_m: float | None = None,
                  drag: Path | None = None) -> dict:
    """Merge bench results into an airframe TOML written atomically (`bench airframe`, `bench guide`)."""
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
    if drag:
        kw.update(_drag(drag, base, kw))
        sources["rotor_drag"] = sources["body_drag"] = f"bench drag {drag.name}"
    text = build_text(name, base, Measured(sources, **kw))
    af = write_checked(out, text)
    return {"written": str(out), "mass_kg": af.mass_kg, "hover_speed_rad_s": af.hover_speed_rad_s(),
            "inertia_diag_kg_m2": [af.inertia_kg_m2[i][i] for i in range(3)], "sources": sources}
