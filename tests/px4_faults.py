"""PX4 SITL meets xquad-hil's battery and faults (issue 35): its own failsafes, read from a
ground station on udp 14550. Used by tests/hil/test_px4_faults.py; runnable by hand:

    PX4_ROOT=/path/to/PX4-Autopilot python tests/px4_faults.py battery|gps

battery: paper-x-3s on a small pack (BATTERY_STATUS over PX4's API port, SIM_BAT_ENABLE 0,
COM_LOW_BAT_ACT 3): PX4's own BATTERY_STATUS against ours, then its low-battery failsafe.
gps: an AUTO.LOITER hover, `gps loss` injected by xquad-hil: PX4's failsafe and landing.
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

import px4_flight as pf

try:
    from peers import one_peer_at_a_time          # branch newcomer: one peer flight at a time
except ImportError:                               # before it: flights are not serialized
    one_peer_at_a_time = contextlib.nullcontext

# PX4 custom_mode: main mode << 16 | sub mode << 24 (px4_custom_mode.h)
MODES = {(1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER",
         (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND", (4, 7): "AUTO.RTGS",
         (4, 8): "AUTO.FOLLOW", (4, 9): "AUTO.PRECLAND"}
SMALL_PACK_MAH = 100.0
# PX4's thresholds raised so that its failsafe comes with charge left to land on (the defaults
# 15 / 7 / 5 % leave a 100 mAh pack too little for a landing: the LiPo table falls off a cliff there)
MOTOR_AT_S = 40.0
GPS_LOSS_AT_S = 40.0       # simulated s: PX4 ready, taken off and in AUTO.LOITER by then
GPS_ENV = {"PX4_PARAM_NAV_RCL_ACT": "0"}
BATTERY_ENV = {"PX4_PARAM_SIM_BAT_ENABLE": "0", "PX4_PARAM_COM_LOW_BAT_ACT": "3",
               "PX4_PARAM_BAT_LOW_THR": "0.5", "PX4_PARAM_BAT_CRIT_THR": "0.4", "PX4_PARAM_BAT_EMERGEN_THR": "0.25"}


def mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return MODES.get((main, sub if main == 4 else 0), f"mode {main}.{sub}")


class FaultGcs(pf.Gcs):
    """The ground station, also keeping PX4's mode changes and its BATTERY_STATUS."""

    def __init__(self):
        super().__init__()
        self.modes: list[tuple[float, str]] = []
        self.battery: list[tuple[float, float, float]] = []     # (wall t, V, remaining %)
        self.yaw: list[tuple[float, float]] = []                # (wall t, yaw rad)

    def _take(self, msg, t: float) -> None:
        super()._take(msg, t)
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            return
        k = msg.get_type()
        if k == "HEARTBEAT" and msg.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            m = mode_name(msg.custom_mode)
            if not self.modes or self.modes[-1][1] != m:
                self.modes.append((t, m))
        elif k == "ATTITUDE":
            self.yaw.append((t, msg.yaw))
        elif k == "BATTERY_STATUS":
            v = sum(c for c in msg.voltages if c != 65535) / 1000.0
            self.battery.append((t, v, float(msg.battery_remaining)))


def ours_from_tlog(path: Path) -> list[tuple[float, float, float]]:
    """xquad-hil's BATTERY_STATUS as it sent it: (wall t s, V, remaining %)."""
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (msg := m.recv_match(type="BATTERY_STATUS")) is not None:
        out.append((msg._timestamp, sum(c for c in msg.voltages if c != 65535) / 1000.0,
                    float(msg.battery_remaining)))
    return out


def statustext_times(path: Path, prefix: str) -> list[float]:
    """When xquad-hil said a STATUSTEXT starting with `prefix` (its tlog's stamps: the bridge's
    epoch plus simulated time, the wall clock while lockstep keeps pace)."""
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (msg := m.recv_match(type="STATUSTEXT")) is not None:
        if msg.text.startswith(prefix):
            out.append(msg._timestamp)
    return out


def _ready(gcs: FaultGcs) -> None:
    r = gcs.r
    if not gcs.pump(90, lambda: bool(r.lpos)):
        raise RuntimeError("no LOCAL_POSITION_NED from PX4 within 90 s")
    for mid, hz in ((32, 10), (30, 10), (147, 4), (245, 2)):
        gcs.interval(mid, hz)
    if not gcs.pump(120, lambda: r.prearm_ok and r.home is not None):
        raise RuntimeError("PX4 not ready to arm: " + "; ".join(t for _, _, t in r.text[-5:]))


def _take_off(gcs: FaultGcs) -> float:
    r = gcs.r
    if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        raise RuntimeError("arm refused: " + "; ".join(t for _, _, t in r.text[-5:]))
    gcs.pump(5, lambda: r.armed)               # its heartbeat says so
    nan = float("nan")
    t = time.time()
    gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan)
    return t


@contextlib.contextmanager
def _px4_env(env: dict):
    """PX4 started with these PX4_PARAM_ values (its rcS sets them before anything starts);
    the Rig starts PX4 with this process's environment."""
    env0 = dict(os.environ)
    os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(env0)


def _flight(root: Path, work: Path, env: dict, extra: tuple, script) -> dict:
    """PX4 and xquad-hil (one peer flight at a time), a ground station flying `script(gcs, out)`;
    what it saw, xquad-hil's own BATTERY_STATUS and the end of its output."""
    gcs = FaultGcs()
    out: dict = {}
    try:
        with one_peer_at_a_time(), _px4_env(env), pf.Rig("xquad", root, work, "derive", extra=extra):
            _ready(gcs)
            script(gcs, out)
            gcs.pump(3.0)
    finally:
        gcs.m.close()
    out.update(modes=gcs.modes, text=[(t, s) for t, _, s in gcs.r.text], px4_battery=gcs.battery,
               landed_state=gcs.r.landed_state, armed=gcs.r.armed, lpos=gcs.r.lpos, att=gcs.r.att, yaw=gcs.yaw)
    tl = sorted((work / "logs").glob("*.tlog"))
    out["ours"] = ours_from_tlog(tl[-1]) if tl else []
    out.setdefault("fault_t", statustext_times(tl[-1], "fault: ") if tl else [])
    out["xquad_out"] = (work / "xquad.out").read_text(errors="replace")
    return out


def _until_landed(gcs: FaultGcs, out: dict, limit_s: float) -> None:
    """Take off, then wait (up to limit_s) for PX4 to land and disarm on its own."""
    out["t_takeoff"] = _take_off(gcs)
    out["disarmed"] = gcs.pump(limit_s, lambda: not gcs.r.armed and time.time() > out["t_takeoff"] + 10)


def battery_flight(root: Path, work: Path) -> dict:
    """paper-x-3s on a 100 mAh pack: take off and hover until PX4's own low-battery failsafe
    returns, lands and disarms it."""
    text = (Path(pf.REPO) / "xquad_hil/data/airframes/paper-x-3s.toml").read_text()
    af = work / "small-pack.toml"
    work.mkdir(parents=True, exist_ok=True)
    af.write_text(text.replace("capacity_mah = 2200.0", f"capacity_mah = {SMALL_PACK_MAH}")
                  .replace('name = "paper-x-3s"', 'name = "paper-x-small-pack"'))

    def script(gcs, out):
        out["params"] = gcs.read_params("SIM_BAT_ENABLE", "BAT_CRIT_THR")
        _until_landed(gcs, out, 240)
    return _flight(root, work, BATTERY_ENV, ("--airframe", str(af)), script)


def px4_gps_injection_flight(root: Path, work: Path) -> dict:
    """The same hover with PX4's own injection instead (SYS_FAILURE_EN 1, MAV_CMD_INJECT_FAILURE
    GPS off), sent once PX4 has held AUTO.LOITER for 1 s, as ours came."""
    def script(gcs, out):
        out["t_takeoff"] = _take_off(gcs)
        gcs.pump(120, lambda: len(gcs.modes) > 2 and gcs.modes[-1][1] == "AUTO.LOITER"
                 and gcs.modes[-1][0] > out["t_takeoff"])
        gcs.pump(1.0)
        out["fault_t"] = [time.time()]
        out["inject_ack"] = gcs.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS,
                                        mavlink.FAILURE_TYPE_OFF, 0)
        out["disarmed"] = gcs.pump(240, lambda: not gcs.r.armed)
    return _flight(root, work, {**GPS_ENV, "PX4_PARAM_SYS_FAILURE_EN": "1"}, (), script)


def motor_flight(root: Path, work: Path, fault: str, hover_s: float = 12.0) -> dict:
    """Hover in AUTO.LOITER with a motor fault from xquad-hil at MOTOR_AT_S (simulated): PX4's
    attitude over `hover_s` after it, then a commanded landing (if it is still up)."""
    def script(gcs, out):
        t = out["t_takeoff"] = _take_off(gcs)
        fault_wall = t + MOTOR_AT_S - 5.0 + hover_s  # xquad-hil's clock started about 5 s before take-off
        gcs.pump(max(fault_wall - time.time(), 0.0), lambda: not gcs.r.armed)   # down already: a crash
        nan = float("nan")
        gcs.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
        out["disarmed"] = gcs.pump(60, lambda: not gcs.r.armed)
    return _flight(root, work, GPS_ENV, ("--fault", f"{fault} at={MOTOR_AT_S}"), script)


def gps_flight(root: Path, work: Path, at_s: float = GPS_LOSS_AT_S) -> dict:
    """Hover in AUTO.LOITER; xquad-hil's `gps loss` at at_s (simulated): PX4's failsafe lands it."""
    return _flight(root, work, GPS_ENV, ("--fault", f"gps loss at={at_s}"),
                   lambda gcs, out: _until_landed(gcs, out, 240))


def compare_battery(px4: list, ours: list, after_t: float, window_s: float = 1.5) -> dict:
    """PX4's reported voltage and remaining % against ours: for each of PX4's samples after
    `after_t`, the closest of ours sent within `window_s` of it (the two clocks are the same
    wall clock, but lockstep time may lag it): the largest relative voltage error and the
    largest remaining difference (points of %) over the flight."""
    worst_v = worst_pct = 0.0
    n = 0
    for t, v, pct in px4:
        if t < after_t:
            continue
        near = [(abs(v - vo) / vo, abs(pct - po)) for to, vo, po in ours if abs(to - t) <= window_s]
        if not near:
            continue
        ev, ep = min(near)
        worst_v, worst_pct = max(worst_v, ev), max(worst_pct, ep)
        n += 1
    return {"samples": n, "max_rel_voltage_err": worst_v, "max_remaining_err_pct": worst_pct}


def hover_after_fault(flight: dict, window_s: float = 10.0) -> dict:
    """PX4's attitude and height over window_s after the fault (from 2 s in: the transient
    first): the largest tilt (deg), the yaw's drift (deg) and the height's range (m)."""
    import math
    t0, = flight["fault_t"]
    a = [r for r in flight["att"] if t0 + 2.0 <= r[0] <= t0 + window_s]
    y = [v for t, v in flight["yaw"] if t0 + 2.0 <= t <= t0 + window_s]
    h = [-r[3] for r in flight["lpos"] if t0 + 2.0 <= r[0] <= t0 + window_s]
    if not a or not h:
        return {}
    tilt = max(math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p))))) for _, r, p in a)
    drift = math.degrees(math.atan2(math.sin(y[-1] - y[0]), math.cos(y[-1] - y[0]))) if y else float("nan")
    return {"max_tilt_deg": tilt, "yaw_drift_deg": drift, "height_min_m": min(h), "height_max_m": max(h)}


def main(argv: list[str]) -> int:
    root = pf.px4_root()
    if root is None:
        print("px4_faults: set PX4_ROOT to a PX4 tree with build/px4_sitl_default", file=sys.stderr)
        return 2
    what = argv[0] if argv else "battery"
    work = Path(tempfile.mkdtemp(prefix=f"px4-faults-{what}-"))
    res = {"battery": battery_flight, "gps": gps_flight, "px4-gps": px4_gps_injection_flight,
           "motor70": lambda r, w: motor_flight(r, w, "motor rotor=1 efficiency=0.7"),
           "motor-stop": lambda r, w: motor_flight(r, w, "motor rotor=1 stop")}[what](root, work)
    res["compare"] = compare_battery(res["px4_battery"], res["ours"], res["t_takeoff"])
    t0 = res["t_takeoff"]
    print(json.dumps({k: v for k, v in res.items()
                      if k not in ("px4_battery", "ours", "xquad_out", "lpos", "att", "yaw")},
                     default=str, indent=1))
    print("modes:", [(round(t - t0, 1), m) for t, m in res["modes"]])
    if what.startswith("motor") and res.get("fault_t"):
        print("after the fault:", hover_after_fault(res))
    print("text:", [(round(t - t0, 1), s) for t, s in res["text"] if t > t0 - 5])
    print(res["xquad_out"][-1500:])
    print("work:", work)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
