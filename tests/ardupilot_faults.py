"""ArduCopter SITL with a weak motor (issue 35): `ardupilot-quad` in xquad-hil with a `motor`
fault against ArduPilot's built-in quad (its X, `--model x`) with SIM_ENGINE_MUL on the same
motor. Used by tests/hil/test_ardupilot_faults.py; runnable by hand:

    ARDUPILOT_ROOT=/path/to/ardupilot python tests/ardupilot_faults.py [--flights=5] [--out=FILE.json]

The same build, the same parameters on both sides (copter.parm, FRAME_TYPE 1, INS_GYR_CAL 1),
the same script from a ground station on tcp 5760 + 10 N: ready, GUIDED, arm, take off to
2.5 m, hover; at FAULT_AT_S of ArduPilot's clock (which is the simulation's: the JSON line's
timestamp is xquad-hil's simulated time) motor 1 weakens; HOVER_S more of hover. Flights
alternate between the two simulators.

Like with like: SIM_ENGINE_MUL scales motor 1's command above PWM 1000 (AP_HAL_SITL
SITL_State.cpp, before the physics: pwm' = 1000 + (pwm - 1000) x mul), where xquad-hil's
`efficiency=e` leaves the command and gives e of the thrust. Held in hover, the weak motor must
still give a quarter of the weight, so ArduPilot raises its command to what a healthy motor
would give at hover / mul; the efficiency that asks the same command is
(w(a_hover) / w(a_hover / mul))^2 on the airframe's throttle curve: `equivalent_efficiency`.
"""
from __future__ import annotations

import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import ardupilot_flight as af
import px4_flight as pf
from peers import loaded, one_peer_at_a_time

MOTOR = 1                  # ArduPilot's motor 1 = SERVO1 = SIM_ENGINE_FAIL bit 0; our rotor 1 (front-right)
ENGINE_MUL = 0.7
FAULT_AT_S = 70.0          # ArduPilot's clock: ready at about 41.5 s, taken off and settled by then
HOVER_S = 20.0             # of hover with the fault
SETTLE_S = 5.0             # the transient, left out of the steady figures
PARAMS = "FRAME_TYPE 1\nINS_GYR_CAL 1\n"   # on copter.parm, both sides: the built-in's X, gyros calibrated
SIMS = ("builtin-x", "xquad")


def equivalent_efficiency(airframe, mul: float = ENGINE_MUL) -> float:
    """The `motor efficiency` that, in hover, asks the weak motor for the same command as
    SIM_ENGINE_MUL `mul` does: (w(a_h) / w(a_h / mul))^2, a_h the hover throttle (0..1 of PWM
    1000..2000), w the airframe's throttle curve (rad/s), thrust K_T w^2."""
    w_h = airframe.hover_speed_rad_s()
    a_h = airframe.speed_to_throttle(w_h)
    return (w_h / airframe.throttle_to_speed(a_h / mul)) ** 2


class FaultGcs(af.Gcs):
    """The ArduPilot ground station, its rows also stamped with ArduPilot's clock (ms)."""

    def __init__(self, url: str):
        super().__init__(url)
        self.att: list = []        # (boot ms, roll, pitch, yaw) rad, ArduPilot's estimate
        self.height: list = []     # (boot ms, up m) ArduPilot's estimate, -z of LOCAL_POSITION_NED
        self.truth_rpy: list = []  # (boot ms, roll, pitch, yaw) rad, SIM_STATE
        self.truth_alt: list = []  # (boot ms, alt m MSL) SIM_STATE

    def _take(self, msg, t: float) -> None:
        super()._take(msg, t)
        k = msg.get_type()
        if msg.get_srcSystem() != 1:
            return
        if k == "ATTITUDE":
            self.att.append((msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw))
        elif k == "LOCAL_POSITION_NED":
            self.height.append((msg.time_boot_ms, -msg.z))
        elif k == "SIM_STATE":
            self.truth_rpy.append((self.boot_ms, msg.roll, msg.pitch, msg.yaw))
            self.truth_alt.append((self.boot_ms, msg.alt))

    def until_boot_s(self, t_s: float) -> None:
        left = t_s - self.boot_ms * 1e-3
        if left > 0:
            self.wait_sim(left)


def _tilt(roll: float, pitch: float) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))


def _wrap_deg(a: float) -> float:
    return math.degrees(math.atan2(math.sin(a), math.cos(a)))


def figures(att, height, truth_rpy, t_fault_s: float, hover_s: float = HOVER_S, settle_s: float = SETTLE_S) -> dict:
    """From rows (boot ms, ...): over the hover with the fault, the largest tilt (deg, the
    transient included), the steady tilt (mean over the settled part), the yaw's drift (deg,
    the end against the fault's start) and its widest swing, the lowest height and the settled
    mean (m), and the drop from the height before the fault (m; the heights are from
    ArduPilot's EKF origin, a centimetre off home either way); the truth's (SIM_STATE) tilt beside the estimate's."""
    t0, ts, t1 = (1000 * v for v in (t_fault_s, t_fault_s + settle_s, t_fault_s + hover_s))

    def win(rows, a, b):
        return pf.got([r for r in rows if a <= r[0] <= b], "rows in the fault's hover", rows)
    a, a_s = win(att, t0, t1), win(att, ts, t1)
    tr, tr_s = win(truth_rpy, t0, t1), win(truth_rpy, ts, t1)
    h, h_s = win(height, t0, t1), win(height, ts, t1)
    before = [r for r in att if t0 - 1000 <= r[0] <= t0]
    yaw0 = before[-1][3] if before else a[0][3]
    h0 = [r[1] for r in height if r[0] < t0][-1]
    swing = [_wrap_deg(r[3] - yaw0) for r in a]
    return {"max_tilt_deg": max(_tilt(r[1], r[2]) for r in a),
            "steady_tilt_deg": statistics.fmean(_tilt(r[1], r[2]) for r in a_s),
            "max_tilt_truth_deg": max(_tilt(r[1], r[2]) for r in tr),
            "steady_tilt_truth_deg": statistics.fmean(_tilt(r[1], r[2]) for r in tr_s),
            "yaw_drift_deg": swing[-1],
            "yaw_swing_deg": max(swing, key=abs),
            "height_min_m": min(r[1] for r in h),
            "height_drop_m": h0 - min(r[1] for r in h),
            "steady_height_m": statistics.fmean(r[1] for r in h_s)}


def motor_flight(sim: str, root: Path, work: Path, instance: int = 1, speedup: float = 3.0,
                 efficiency: float | None = None) -> dict:
    """One flight of the script with the weak motor on `sim` ("xquad": `motor rotor=1
    efficiency=...`, default the equivalent of ENGINE_MUL; "builtin-x": SIM_ENGINE_MUL).
    The caller holds the peer lock (`pair`)."""
    from xquad_hil.sim.airframe import load_airframe
    out: dict = {"sim": sim}
    hil_args: tuple = ()
    if sim == "xquad":
        e = equivalent_efficiency(load_airframe("ardupilot-quad")) if efficiency is None else efficiency
        out["fault"] = f"motor rotor={MOTOR} efficiency={round(e, 4):g} at={FAULT_AT_S:g}"
        hil_args = ("--fault", out["fault"])
    else:
        out["fault"] = f"SIM_ENGINE_MUL {ENGINE_MUL:g}, SIM_ENGINE_FAIL {1 << (MOTOR - 1)} at {FAULT_AT_S:g} s"
    work.mkdir(parents=True, exist_ok=True)
    (work / "params.parm").write_text(PARAMS)
    with af.Rig(sim, root, work, instance, speedup, params=str(work / "params.parm"),
                airframe="ardupilot-quad", hil_args=hil_args):
        gcs = FaultGcs(f"tcp:127.0.0.1:{5760 + 10 * instance}")
        try:
            _script(gcs, sim, out)
        finally:
            gcs.m.close()
    out.update(figures(gcs.att, gcs.height, gcs.truth_rpy, out["fault_at_s"]))
    if sim == "xquad":
        out["xquad_out"] = (work / "xquad.out").read_text(errors="replace")
    return out


def _script(gcs: FaultGcs, sim: str, out: dict) -> None:
    r = gcs.r
    if not gcs.pump(loaded(60), lambda: gcs.heartbeats > 0):
        raise RuntimeError("no heartbeat from ArduPilot")
    for mid, hz in ((32, 50), (30, 50), (33, 50), (1, 10), (193, 10), (24, 10), (242, 1), (108, 50)):
        gcs.interval(mid, hz)
    if sim != "xquad" and not gcs.set_param("SIM_ENGINE_MUL", ENGINE_MUL):   # no effect until the mask
        raise RuntimeError("ArduPilot did not confirm SIM_ENGINE_MUL")
    if not gcs.pump(loaded(120), lambda: gcs.ready):
        raise RuntimeError("ArduPilot not ready to arm: " + "; ".join(t for _, _, t in r.text[-5:]))
    out["ready_s"] = gcs.boot_ms * 1e-3
    gcs.set_mode(af.GUIDED)
    if gcs.command(400, 1) != 0:
        raise RuntimeError("arm refused: " + "; ".join(t for _, _, t in r.text[-5:]))
    gcs.pump(loaded(3), lambda: r.armed)
    gcs.command(22, 0, 0, 0, 0, 0, 0, af.TAKEOFF_ALT_M)
    gcs.until_boot_s(FAULT_AT_S)
    if sim != "xquad":
        if not gcs.set_param("SIM_ENGINE_FAIL", 1 << (MOTOR - 1)):
            raise RuntimeError("ArduPilot did not confirm SIM_ENGINE_FAIL")
        out["fault_at_s"] = gcs.boot_ms * 1e-3        # its echo: the mask acts from the next frame on
    else:
        out["fault_at_s"] = FAULT_AT_S                # xquad-hil's own schedule, on the same clock
    out["takeoff_height_m"] = [h for t, h in gcs.height if t <= out["fault_at_s"] * 1000][-1]
    gcs.until_boot_s(out["fault_at_s"] + HOVER_S)
    out["armed_at_end"] = r.armed
    out["text"] = [t for _, _, t in r.text]


def pair(root: Path, sims=SIMS, instance: int = 1, speedup: float = 3.0) -> list[dict]:
    """One flight on each simulator, in turn, in one hold of the peer lock (its waits are long
    beside other peer flights; the flights still run one at a time)."""
    out = []
    with one_peer_at_a_time():
        for sim in sims:
            t = time.monotonic()
            f = motor_flight(sim, root, Path(tempfile.mkdtemp(prefix=f"ardupilot-fault-{sim}-")),
                              instance, speedup, None)
            f["wall_s"] = time.monotonic() - t
            out.append(f)
    return out


FIGURES = ("max_tilt_deg", "steady_tilt_deg", "max_tilt_truth_deg", "steady_tilt_truth_deg", "yaw_drift_deg",
           "yaw_swing_deg", "height_min_m", "height_drop_m", "steady_height_m")


def spread(flights: list[dict]) -> dict:
    """Per figure and simulator: (median, min, max) over the flights."""
    out: dict = {}
    for sim in sorted({f["sim"] for f in flights}):
        rows = [f for f in flights if f["sim"] == sim]
        out[sim] = {k: (statistics.median(f[k] for f in rows), min(f[k] for f in rows), max(f[k] for f in rows))
                    for k in FIGURES}
    return out


def overlap(a: tuple, b: tuple) -> float:
    """How far two (median, min, max) spreads are apart: <= 0 when their ranges overlap (the
    issue's "within the spread"), else the gap between them in the figure's unit."""
    return max(a[1] - b[2], b[1] - a[2])


def main(argv: list[str]) -> int:
    root = af.ardupilot_root()
    if root is None:
        print("ardupilot_faults: set ARDUPILOT_ROOT to an ArduPilot tree with build/sitl/bin/arducopter",
              file=sys.stderr)
        return 2
    opt = dict(a[2:].split("=", 1) for a in argv if a.startswith("--") and "=" in a)
    n = int(opt.get("flights", 5))
    sims = opt.get("sims", ",".join(SIMS)).split(",")
    flights: list[dict] = []
    for i in range(n):
        for f in pair(root, sims, int(opt.get("instance", 1)), float(opt.get("speedup", 3))):
            flights.append(f)
            print(f"{i + 1}/{n} {f['sim']}: " + ", ".join(f"{k} {f[k]:.4f}" for k in FIGURES) +
                  f" (fault at {f['fault_at_s']:.3f} s, {f['wall_s']:.0f} s wall)", flush=True)
        if "out" in opt:
            Path(opt["out"]).write_text(json.dumps(
                [{k: v for k, v in g.items() if k != "xquad_out"} for g in flights], indent=1))
    for sim, figs in spread(flights).items():
        print(f"== {sim}")
        for k, (med, lo, hi) in figs.items():
            print(f"  {k:24s} {med:8.4f} ({lo:.4f} .. {hi:.4f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
