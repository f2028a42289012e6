"""`bench guide`: the bench procedure in the terminal, in the paper's order.

Each step says what to measure, with what, how many samples, and where the
file goes (with the shipped example to copy); then it waits for the file,
runs the step's analysis on it and shows the result. Steps can be skipped
(the base airframe's value is kept). At the end the results are merged into
the airframe file, exactly as `bench airframe` would. End of input or Ctrl-C
stops with one line and writes nothing.
"""
from __future__ import annotations

import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

from ..config import data_path
from ..errors import UserError


@dataclass(frozen=True)
class Step:
    key: str            # `bench airframe` option it feeds
    title: str
    measure: str        # what, with what, how many samples
    filename: str       # in the guide's folder
    example: str        # shipped example (data/examples), or "" for a flight log
    fly: str = ""       # the flight that makes the log (a flight step)


STEPS = (
    Step("inertia", "1. Mass and components (paper sections 3 and 4, Table 1)",
         "Weigh the whole vehicle, battery in, on a scale of 1 g resolution: 3 weighings, take the "
         "mean. Weigh each part (motor with propeller, ESC, arm, battery, board, receiver) and measure "
         "with a tape or caliper (1 mm) where its centre sits from the vehicle's centre (x forward, "
         "y right, z down) and its size. One [[component]] entry per part.",
         "components.toml", "paper-table1.toml"),
    Step("pendulum", "2. Check the inertia on a pendulum (optional; one file per axis)",
         "Hang the vehicle from two parallel wires (bifilar) or three (trifilar), the axis to measure "
         "vertical and midway between them. Measure the wire "
         "length and separation with a tape (1 mm). Twist it a few degrees and time 10 swings with a "
         "stopwatch; repeat 5-10 times and enter each time divided by 10 as a period.",
         "pendulum-x.toml", "bifilar-roll.toml"),
    Step("thrust", "3. Thrust and torque coefficients (thrust stand)",
         "Mount one motor with its propeller on a thrust stand (RCbenchmark/Tyto or a load cell) with an "
         "optical tachometer. Step the ESC signal 1100 to 2000 us in 100 us steps, let each settle 2 s, "
         "record 5 samples a step. Export the CSV as the stand writes it: unneeded columns are ignored.",
         "thrust.csv", "tyto-thrust.csv"),
    Step("motor_step", "4. Motor time constant (throttle step)",
         "On the stand, hold a mid throttle, then step it (for example 1400 to 1700 us) and log speed at "
         "200 Hz or faster for 0.5 s after the step (optical tachometer). 1 step is enough; a few give "
         "a check.",
         "motor-step.csv", "motor-step.csv"),
    Step("drag", "5. Rotor and body drag (a flight log of steady legs)",
         "In still air, 3 m up or more, fly straight level legs at 2, 4, 6 and 8 m/s, each out and "
         "back, each at a constant speed for 5 s or more (a position controller: a mission with a "
         "speed per leg; or by hand). Any log will do: the autopilot's (PX4 .ulg, ArduPilot .bin), "
         "the ground station's .tlog, or xquad-hil's .rrd or .tlog of the same legs flown in the "
         "simulator.",
         "drag-legs.tlog", "",
         "xquad-hil fly --scenario drag-legs --controller se3 --link direct --airframe AF"),
)


class Stop(Exception):
    """End of input or Ctrl-C."""


def _ask(prompt: str, inp) -> str:
    try:
        return inp(prompt).strip()
    except (EOFError, KeyboardInterrupt):
        raise Stop from None


def _analyse(step: Step, path: Path, poles: int | None) -> tuple[dict, str]:
    from .report import fmt_pm
    from .fits import motor_step, pendulum, thrust_stand
    from .inertia import analyse, load_components
    if step.key == "inertia":
        r = analyse(load_components(path))
        d = [r["inertia_kg_m2"][k][k] for k in range(3)]
        return r, f"mass {r['mass_kg']:.4g} kg, inertia diagonal {d[0]:.4g}, {d[1]:.4g}, {d[2]:.4g} kg m^2"
    if step.key == "pendulum":
        r = pendulum(path)
        v = r["inertia_kg_m2"]
        return r, f"I{r['axis'] * 2} {fmt_pm(v['value'], *v['ci95'])} kg m^2 (95 %)"
    if step.key == "thrust":
        r = thrust_stand(path, poles)
        kt = r["k_thrust_n_s2_rad2"]
        kd = r.get("k_torque_n_m_s2_rad2")
        return r, (f"K_T {fmt_pm(kt['value'], *kt['ci95'])} N/(rad/s)^2"
                   + (f", K_D {fmt_pm(kd['value'], *kd['ci95'])} N m/(rad/s)^2" if kd else "")
                   + f", max speed {r['max_speed_rad_s']:.4g} rad/s")
    if step.key == "drag":
        from ..sim.airframe import load_airframe
        from .drag import drag_from_log
        r = drag_from_log(path, load_airframe("paper-x"))
        kd, c = r["rotor_drag_n_s2_rad_m"], r["body_drag_n_s2_m2"]
        return r, (f"rotor drag k_d {fmt_pm(kd['value'], *kd['ci95'])} N/((rad/s)(m/s)), body drag "
                   f"{fmt_pm(c['value'], *c['ci95'])} N/(m/s)^2 (95 %, paper-x's mass and K_T; the "
                   f"file takes the ones measured above)")
    r = motor_step(path, poles)
    tau = r["time_constant_s"]
    return r, f"time constant {fmt_pm(tau['value'] * 1e3, *(x * 1e3 for x in tau['ci95']))} ms (95 %)"


def _closed(prompt: str) -> str:
    """input() when standard input is closed (not even /dev/null): the end of input."""
    raise EOFError


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def guide(out_path: Path, folder: Path = Path("bench"), inp=None, out=print, motor_poles: int | None = None,
          err=_stderr) -> int:
    """Walk the procedure; returns the exit code (0 written, 2 stopped or nothing measured).
    The dialogue and the result go to `out` (standard output), what went wrong and a stop to
    `err` (standard error)."""
    inp = inp or (input if sys.stdin is not None else _closed)
    folder, out_path = Path(folder), Path(out_path)
    out(f"xquad-hil bench guide: {len(STEPS)} steps in the paper's order; the files go in {folder}/.")
    out(textwrap.fill("At each step press Enter when the file is there, type a path to use another "
                      "file, or s to skip. Ctrl-C stops and writes nothing.", 79))
    got: dict[str, list[Path]] = {}
    try:
        for st in STEPS:
            out("")
            out(st.title)
            out(textwrap.fill(st.measure, 79, initial_indent="  ", subsequent_indent="  "))
            if st.example:
                ex = Path(st.example)
                example = data_path("examples", ex.stem, suffix=ex.suffix)
                out(f"  file: {folder / st.filename}  (format: docs/bench.md; example to copy: {example})")
            else:
                out(f"  file: {folder / st.filename}  (or .rrd, .ulg, .bin; docs/bench.md)")
                out(f"  in the simulator: {st.fly}")
            while True:
                raw = _ask("  [Enter] file ready, a path, or s to skip: ", inp)
                if raw.lower() in ("s", "skip"):
                    out("  skipped: the base airframe's value is kept")
                    break
                path = Path(raw) if raw else folder / st.filename
                if not path.exists():
                    err(f"  {path}: not there yet")
                    continue
                try:
                    _, summary = _analyse(st, path, motor_poles)
                except (UserError, ValueError) as e:
                    err(f"  {e}")
                    continue
                out(f"  {summary}")
                got.setdefault(st.key, []).append(path)
                if st.key != "pendulum":
                    break
                if _ask("  another pendulum axis? [y/N]: ", inp).lower() not in ("y", "yes"):
                    break
    except Stop:
        out("")                                  # end the prompt's line
        err("xquad-hil: bench guide: stopped; nothing written")
        return 2
    if not got:
        out("")
        err("xquad-hil: bench guide: no step measured: nothing written")
        return 2
    from .airframe_file import airframe_from
    res = airframe_from(out_path.stem, out_path, "paper-x", inertia=got.get("inertia", [None])[0],
                        pendulum=got.get("pendulum", []), thrust=got.get("thrust", [None])[0],
                        motor_step=got.get("motor_step", [None])[0], motor_poles=motor_poles,
                        drag=got.get("drag", [None])[0])
    out(f"\nwritten {out_path}: hover at {res['hover_speed_rad_s']:.0f} rad/s")
    cmd = ["xquad-hil bench airframe", f"--name {out_path.stem}", f"--out {out_path}"]
    for k, paths in got.items():
        cmd.append(f"--{k.replace('_', '-')} " + " ".join(str(p) for p in paths))
    out("same as: " + " ".join(cmd))
    return 0
