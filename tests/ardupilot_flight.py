"""Fly a real ArduCopter SITL with either simulator and measure what an ArduPilot user sees.

Used by tests/hil/test_ardupilot.py and runnable by hand to compare xquad-hil with ArduPilot's
own built-in multicopter physics on the same build and the same script:

    ARDUPILOT_ROOT=/path/to/ardupilot python tests/ardupilot_flight.py xquad builtin \
        [--instance=N] [--speedup=S] [--out=PREFIX] [--airframe=NAME] [--runs=N]

--runs=N flies the simulators in turn, N rounds, each flight holding the machine's peer lock
(tests/peers.py). Like with like: `xquad builtin-x --airframe=ardupilot-quad` flies ArduPilot's
own vehicle in both, in X.

Simulators: xquad, builtin (arducopter --model quad), builtin-x (its X layout) and
builtin-no-rotor-drag (its quad without the rotors' momentum drag, which paper-x has not).

The script, from a ground station on ArduPilot's tcp 5760 + 10 N: wait until it is ready to
arm (prearm checks, EKF, GPS), sit 10 s on the ground, GUIDED, arm, take off to 2.5 m, hover
10 s, LAND; then an AUTO mission (take-off, three waypoints 15 m apart at 5 m, RTL). Heights
are ArduPilot's estimate, up positive: -z of LOCAL_POSITION_NED. The simulation's truth, for
either simulator, is ArduPilot's SIM_STATE (what its physics backend, ours or its own, gave it).
CPU per step: each process's utime + stime over the hover, divided by the frames it took.
Waits are in ArduPilot's own clock (time_boot_ms), so a loaded machine changes no figure
but the wall time. After the flight, ArduPilot's own dataflash log gives what it planned in the
mission: its position controller's target (PSCN/PSCE, 10 Hz) beside its estimate, the same
rows for either simulator.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

from pymavlink import mavutil

import px4_flight as pf
from peers import loaded, one_peer_at_a_time

REPO = Path(__file__).resolve().parent.parent
HOME = (47.397742, 8.545594, 488.0)        # xquad-hil's Home(): the same for both simulators
GUIDED, AUTO, LAND = 4, 3, 9
TAKEOFF_ALT_M, MISSION_ALT_M = 2.5, 5.0
MISSION_OFFSETS_NE_M = pf.MISSION_OFFSETS_NE_M
# EKF_STATUS_REPORT flags a position-holding copter needs: attitude, horizontal and vertical
# velocity, horizontal relative and absolute position, vertical position, predicted absolute
EKF_READY = 0x01 | 0x02 | 0x04 | 0x08 | 0x10 | 0x20 | 0x200
EKF_CONST_POS = 0x80
SCRIPT_PARAMS = (("RTL_ALT", 500.0), ("WPNAV_SPEED", 500.0), ("WPNAV_RADIUS", 100.0), ("AUTO_OPTIONS", 3.0))
FRAME_HZ = 1200


def ardupilot_root() -> Path | None:
    r = os.environ.get("ARDUPILOT_ROOT")
    if r and (Path(r) / "build/sitl/bin/arducopter").exists():
        return Path(r)
    return None


class Gcs(pf.Gcs):
    """The PX4 script's ground station on ArduPilot's SERIAL0, plus its own messages."""

    def __init__(self, url: str, deadline_s: float = loaded(30.0)):
        end = time.monotonic() + deadline_s
        while True:                        # arducopter listens a moment after it starts
            try:
                self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                                    autoreconnect=True)
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)
        self.r = pf.Record()
        self.target = (1, 1)
        self.ekf_flags = 0
        self.gps_fix = 0
        self.truth: list = []              # (t, lat, lon, alt) from SIM_STATE
        self.truth_att: list = []          # (t, roll rad, pitch rad) from SIM_STATE
        self.boot_ms = 0
        self.heartbeats = 0

    def _take(self, msg, t: float) -> None:
        k = msg.get_type()
        if k == "EKF_STATUS_REPORT":
            self.ekf_flags = msg.flags
        elif k == "GPS_RAW_INT":
            self.gps_fix = msg.fix_type
        elif k == "SIM_STATE":
            self.truth.append((t, msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt))   # its lat, lon: degE7 floats
            self.truth_att.append((t, msg.roll, msg.pitch))
        elif k == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
            self.heartbeats += 1
        super()._take(msg, t)

    @property
    def ready(self) -> bool:
        return (self.r.prearm_ok and self.r.home is not None and self.gps_fix >= 3
                and self.ekf_flags & EKF_READY == EKF_READY and not self.ekf_flags & EKF_CONST_POS)

    def set_mode(self, mode: int) -> int | None:
        return self.command(176, 1, mode)          # MAV_CMD_DO_SET_MODE, custom mode enabled


# -- processes ---------------------------------------------------------------------
def cpu_s(pid: int) -> float:
    """utime + stime of a process and its descendants (s): xquad-hil with its recorder, which
    runs in a session of its own."""
    stat = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                f = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            stat[int(d.name)] = (int(f[1]), int(f[11]) + int(f[12]))     # ppid, ticks
    keep, total = {pid}, 0
    for p in sorted(stat):                     # children have larger pids here (no wrap-around)
        if p in keep or stat[p][0] in keep:
            keep.add(p)
            total += stat[p][1]
    return total / os.sysconf("SC_CLK_TCK")


# SIM_Frame's rotor momentum drag, linear in airspeed (its mdrag_coef 0.2: about 0.24 /s per unit
# mass on its 3 kg quad in hover); with 0, SIM_Frame puts all the drag of its reference flight
# (45 deg at 15.08 m/s) into its quadratic body drag: the kind of drag paper-x has
NO_ROTOR_DRAG_FRAME = '{"mdrag_coef": 0.0}\n'


def builtin_model(sim: str, work: Path) -> tuple[str, list[str]]:
    """arducopter's --model for one of its built-in simulators, and the defaults files it adds.
    Files go into `work`; a frame file into work/ap, arducopter's working directory, since SITL
    reads every path (even an absolute one) below that."""
    if sim == "builtin":
        return "quad", []
    if sim == "builtin-x":                        # its X variant, for comparison with the same layout
        (work / "x.parm").write_text("FRAME_TYPE 1\n")
        return "x", [str(work / "x.parm")]
    if sim == "builtin-no-rotor-drag":            # its quad without the rotors' momentum drag
        (work / "ap").mkdir(parents=True, exist_ok=True)
        (work / "ap" / "no-rotor-drag.json").write_text(NO_ROTOR_DRAG_FRAME)
        return "quad:no-rotor-drag.json", []
    raise ValueError(f"unknown simulator {sim!r}")


class Rig(pf.Rig):
    """ArduCopter SITL (+ xquad-hil for sim "xquad"), each in its own session, in `work`.
    Stopped in reverse order (pf.Rig.close): ArduPilot first, while the simulator still
    answers (it acts on SIGTERM between frames), then xquad-hil (Ctrl-C: logs closed)."""

    def __init__(self, sim: str, root: Path, work: Path, instance: int, speedup: float = 1.0,
                 params: str | None = "derive", record: bool = False, seed: int = 0,
                 airframe: str = "paper-x"):
        self.procs: list[subprocess.Popen] = []
        self.work = work
        (work / "ap").mkdir(parents=True, exist_ok=True)      # arducopter's working directory
        parm = root / "Tools/autotest/default_params/copter.parm"
        defaults = [str(parm)]
        binary = root / "build/sitl/bin/arducopter"
        home = ",".join(repr(v) for v in HOME) + ",0"
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.xquad = None
        if sim == "xquad":
            extra = work / "xquad.parm"
            if params == "derive":
                subprocess.run([sys.executable, "-m", "xquad_hil", "ardupilot-params", airframe,
                                "--out", str(extra)], check=True, cwd=REPO, env=env,
                               stdout=subprocess.DEVNULL)
            else:                             # copter.parm with the X layout only
                extra.write_text("FRAME_TYPE 1\n" if params is None else Path(params).read_text())
            defaults.append(str(extra))
            cmd = [sys.executable, "-m", "xquad_hil", "hil", "--profile", "ardupilot-sitl",
                   "--link", f"udpin://127.0.0.1:{9002 + 10 * instance}", "--log-dir", str(work / "logs"),
                   "--seed", str(seed), "--connect-timeout", "120", "--airframe", airframe]
            if not record:
                cmd.append("--no-rerun")
            self._spawn(cmd, env, work / "xquad.out", REPO)
            self.xquad = self.procs[-1]
            pf.wait_for_line(work / "xquad.out", b"xquad-hil hil: ", loaded(10))   # listening on udp 9002 + 10 N
            model = "JSON:127.0.0.1"
        else:
            model, extra = builtin_model(sim, work)
            defaults += extra
        self.t_start = time.time()
        self._spawn([str(binary), "--model", model, "--speedup", f"{speedup:g}", "-w",
                     "--defaults", ",".join(defaults), "--home", home, f"-I{instance}"],
                    dict(os.environ), work / "arducopter.out", work / "ap")
        self.ardupilot = self.procs[-1]

    def cpu(self) -> dict:
        out = {"ardupilot": cpu_s(self.ardupilot.pid)}
        if self.xquad is not None:
            out["xquad"] = cpu_s(self.xquad.pid)
        return out


# -- the script -----------------------------------------------------------------------
def _height(r, t0, t1, when: str):
    return [-row[3] for row in pf.got(pf._window(r.lpos, t0, t1), f"LOCAL_POSITION_NED from ArduPilot {when}",
                                      r.lpos)]


def _truth_ne(truth, t0, t1):
    """SIM_STATE rows in t0..t1 as (t, north m, east m) from HOME."""
    lat0 = math.radians(HOME[0])
    return [(t, math.radians(lat - HOME[0]) * 6378137.0,
             math.radians(lon - HOME[1]) * 6378137.0 * math.cos(lat0)) for t, lat, lon, _ in
            pf._window(truth, t0, t1)]


def take_off_hover_land(gcs: Gcs, rig: Rig) -> dict:
    r = gcs.r
    out: dict = {}
    out["guided_ack"] = gcs.set_mode(GUIDED)
    if gcs.command(400, 1) != 0:                    # MAV_CMD_COMPONENT_ARM_DISARM
        raise RuntimeError("arm refused: " + "; ".join(t for _, _, t in r.text[-5:]))
    out["armed"] = gcs.pump(loaded(3), lambda: r.armed)
    out["takeoff_ack"] = gcs.command(22, 0, 0, 0, 0, 0, 0, TAKEOFF_ALT_M)     # MAV_CMD_NAV_TAKEOFF
    gcs.wait_sim(12.0)
    t0, cpu0, boot0 = time.time(), rig.cpu(), gcs.boot_ms
    gcs.wait_sim(10.0)
    t1, cpu1, boot1 = time.time(), rig.cpu(), gcs.boot_ms
    frames = (boot1 - boot0) * 1e-3 * FRAME_HZ
    out["hover_frames"] = frames
    out["hover_sim_per_wall"] = (boot1 - boot0) * 1e-3 / (t1 - t0)
    for k in cpu0:
        out[f"cpu_us_per_step_{k}"] = (cpu1[k] - cpu0[k]) / frames * 1e6
    h = _height(r, t0, t1, "in the hover")
    out["hover_height_mean_m"], out["hover_height_sd_m"] = pf._mean_sd(h)
    out["hover_height_error_m"] = abs(out["hover_height_mean_m"] - TAKEOFF_ALT_M)
    out["hover_max_tilt_deg"] = max(pf._tilt_deg(a) for a in pf.got(pf._window(r.att, t0, t1),
                                                                      "ATTITUDE from ArduPilot in the hover", r.att))
    out["hover_max_tilt_truth_deg"] = max(pf._tilt_deg(a) for a in pf.got(
        pf._window(gcs.truth_att, t0, t1), "SIM_STATE's attitude in the hover", gcs.truth_att))
    out.update(attitude_error(r.att, gcs.truth_att, t0, t1))
    out["hover_window_wall_s"] = (t0, t1)
    out["land_ack"] = gcs.set_mode(LAND)
    out["landed_disarmed"] = gcs.pump(loaded(60), lambda: not r.armed)
    t0 = time.time()
    gcs.wait_sim(5.0)
    a = _height(r, t0, time.time(), "in the 5 s after landing")
    out["after_landing_height_m"] = sum(a) / len(a)
    return out


def _mission(gcs: Gcs):
    """ArduPilot's mission: item 0 is home (it overwrites it), then take-off, waypoints, RTL."""
    from pymavlink.dialects.v20 import common as mavlink
    lat0, lon0 = gcs.r.home[0], gcs.r.home[1]
    items, wps = [], []

    def item(cmd, lat, lon, alt, p2=0.0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        items.append(mavlink.MAVLink_mission_item_int_message(
            *gcs.target, len(items), frame, cmd, 0, 1, 0.0, p2, 0.0, 0.0,
            int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0))
    item(mavlink.MAV_CMD_NAV_WAYPOINT, lat0, lon0, 0.0, frame=mavlink.MAV_FRAME_GLOBAL)
    item(mavlink.MAV_CMD_NAV_TAKEOFF, lat0, lon0, MISSION_ALT_M)
    for n, e in MISSION_OFFSETS_NE_M:
        lat = lat0 + math.degrees(n / 6378137.0)
        lon = lon0 + math.degrees(e / (6378137.0 * math.cos(math.radians(lat0))))
        item(mavlink.MAV_CMD_NAV_WAYPOINT, lat, lon, MISSION_ALT_M)
        wps.append((n, e))
    item(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0.0)
    return items, wps


def fly_mission(gcs: Gcs) -> dict:
    r = gcs.r
    out: dict = {}
    items, wps = _mission(gcs)
    out["mission_uploaded"] = gcs.upload_mission(items)
    if not out["mission_uploaded"]:
        return out
    hx, hy = r.home[3], r.home[4]
    out["mission_waypoints_local_ne_m"] = [(hx + n, hy + e) for n, e in wps]
    out["auto_ack"] = gcs.set_mode(AUTO)
    t0 = time.time()
    out["mission_armed"] = gcs.command(400, 1) == 0
    if not out["mission_armed"]:
        return out
    gcs.pump(loaded(5), lambda: r.armed)
    out["mission_landed_disarmed"] = gcs.pump(loaded(200), lambda: not r.armed)
    t1 = time.time()
    out["mission_s"] = t1 - t0
    track = pf.got(pf._window(r.lpos, t0, t1), "LOCAL_POSITION_NED from ArduPilot in the mission", r.lpos)
    errs = [min(math.hypot(row[1] - (hx + n), row[2] - (hy + e)) for row in track) for n, e in wps]
    out["waypoint_pass_error_m"] = errs
    out["waypoint_pass_error_max_m"] = max(errs)
    out["waypoints_reached"] = sorted({s for t, s in r.reached if t >= t0})
    last = track[-1]
    out["rtl_land_from_home_m"] = math.hypot(last[1] - hx, last[2] - hy)
    tr = _truth_ne(gcs.truth, t0, t1)
    if tr:
        hn, he = _truth_ne([(0, r.home[0], r.home[1], 0)], -1, 1)[0][1:]
        out["rtl_land_from_home_truth_m"] = math.hypot(tr[-1][1] - hn, tr[-1][2] - he)
        out["waypoint_pass_error_truth_max_m"] = max(
            min(math.hypot(n_ - (hn + n), e_ - (he + e)) for _, n_, e_ in tr) for n, e in wps)
    out["mission_window_wall_s"] = (t0, t1)
    return out


class PlanRow(NamedTuple):
    """One row of ArduPilot's position controller log (PSCN + PSCE), m, EKF-origin NED."""
    target_n: float
    target_e: float
    est_n: float
    est_e: float


def plan_figures(logs: Path, waypoints_ne_m) -> dict:
    """From ArduPilot's dataflash log of the flight (the last .BIN in `logs`): in the AUTO
    mission, how close its position target passes each waypoint (what it planned: the
    s-curve turns inside WPNAV_RADIUS, so the plan itself passes about that far off), how
    close its estimate passes, and the largest horizontal distance between estimate and
    target (how well the vehicle follows the plan). All in its EKF-origin NED frame, where
    HOME_POSITION's x, y put the waypoints."""
    from pymavlink import DFReader
    bins = sorted(logs.glob("*.BIN"))
    if not bins or not waypoints_ne_m:
        return {}
    log = DFReader.DFReader_binary(str(bins[-1]))
    north: dict = {}
    rows, auto = [], False
    while (m := log.recv_match(type=["MODE", "PSCN", "PSCE"])) is not None:
        k = m.get_type()
        if k == "MODE":
            auto = auto or m.Mode == AUTO          # from the mission's start to the log's end (disarm)
        elif auto and k == "PSCN":
            north[m.TimeUS] = m
        elif auto and m.TimeUS in north:
            n = north.pop(m.TimeUS)
            rows.append(PlanRow(n.TPN, m.TPE, n.PN, m.PE))
    if not rows:
        return {}

    def worst_pass(ne):
        return max(min(math.hypot(*(a - b for a, b in zip(ne(row), wp))) for row in rows)
                   for wp in waypoints_ne_m)
    return {"waypoint_plan_pass_max_m": worst_pass(lambda r: (r.target_n, r.target_e)),
            "waypoint_log_pass_max_m": worst_pass(lambda r: (r.est_n, r.est_e)),
            "mission_track_error_max_m": max(math.hypot(r.est_n - r.target_n, r.est_e - r.target_e)
                                             for r in rows)}


def attitude_error(att, truth_att, t0: float, t1: float) -> dict:
    """ArduPilot's estimated roll and pitch (ATTITUDE) against the truth of the same loop (the
    SIM_STATE received just before it): the mean of the error (deg, its length) and how far
    the error wanders from that mean (deg, the largest)."""
    import bisect
    tt = [row[0] for row in truth_att]
    err = []
    for t, roll, pitch in pf._window(att, t0, t1):
        j = bisect.bisect_right(tt, t) - 1
        if j >= 0 and t - tt[j] <= 0.02:
            err.append((roll - truth_att[j][1], pitch - truth_att[j][2]))
    if not err:
        return {}
    mr, mp = (sum(e[k] for e in err) / len(err) for k in (0, 1))
    return {"hover_att_error_mean_deg": math.degrees(math.hypot(mr, mp)),
            "hover_att_error_wander_deg": math.degrees(max(math.hypot(a - mr, b - mp) for a, b in err))}


def estimate_vs_truth(gcs: Gcs, t0: float, t1: float) -> dict:
    """GLOBAL_POSITION_INT against the SIM_STATE received just before it (same ArduPilot loop)."""
    import bisect
    tt = [row[0] for row in gcs.truth]
    dh, dz = [], []
    for t, lat, lon, alt, _ in pf._window(gcs.r.gpos, t0, t1):
        j = bisect.bisect_right(tt, t) - 1
        if j < 0 or t - tt[j] > 0.05:
            continue
        _, tl, tn, ta = gcs.truth[j]
        n = math.radians(lat - tl) * 6378137.0
        e = math.radians(lon - tn) * 6378137.0 * math.cos(math.radians(lat))
        dh.append(math.hypot(n, e))
        dz.append(alt - ta)
    if not dh:
        return {}
    return {"est_truth_matched": len(dh), "est_truth_horizontal_max_m": max(dh),
            "est_minus_truth_alt_mean_m": sum(dz) / len(dz), "est_minus_truth_alt_max_abs_m": max(map(abs, dz))}


def fly(gcs: Gcs, rig: Rig, mission: bool = True) -> dict:
    r = gcs.r
    out: dict = {}
    if not gcs.pump(loaded(60), lambda: gcs.heartbeats > 0):
        raise RuntimeError(f"no heartbeat from ArduPilot within {loaded(60):.0f} s")
    for mid, hz in ((32, 50), (30, 50), (33, 50), (1, 10), (193, 10), (24, 10), (242, 1), (108, 50)):
        gcs.interval(mid, hz)
    for name, v in SCRIPT_PARAMS:
        if not gcs.set_param(name, v):
            raise RuntimeError(f"ArduPilot did not confirm {name} = {v}")
    if not gcs.pump(loaded(120), lambda: gcs.ready):
        raise RuntimeError(f"ArduPilot not ready to arm within {loaded(120):.0f} s (EKF flags {gcs.ekf_flags:#x}, GPS "
                           f"fix {gcs.gps_fix}): " + "; ".join(t for _, _, t in r.text[-5:]))
    out["ready_after_wall_s"] = time.time() - rig.t_start
    out["ready_after_s"] = gcs.boot_ms * 1e-3          # ArduPilot's own clock from its start
    out.update(gcs.read_params("MOT_THST_HOVER", "FRAME_TYPE", "ATC_RAT_RLL_P", "INS_GYROFFS_X"))
    t0 = time.time()
    gcs.wait_sim(10.0)
    g = pf.got(pf._window(r.lpos, t0, time.time()), "LOCAL_POSITION_NED from ArduPilot in 10 s on the ground",
               r.lpos)
    out["ground_drift_m"] = max(math.hypot(a[1] - b[1], a[2] - b[2]) for a in g for b in g[::10])
    zs = [-row[3] for row in g]
    out["ground_height_move_m"] = max(zs) - min(zs)
    out["preflight_text"] = [t for _, _, t in r.text]
    out.update(take_off_hover_land(gcs, rig))
    out.update({f"hover_{k}": v for k, v in estimate_vs_truth(gcs, *out["hover_window_wall_s"]).items()})
    out["home"] = r.home
    if mission:
        out.update(fly_mission(gcs))
        if "mission_window_wall_s" in out:
            out.update({f"mission_{k}": v for k, v in
                        estimate_vs_truth(gcs, *out["mission_window_wall_s"]).items()})
    out["all_text"] = [t for _, _, t in r.text]
    return out


def run(sim: str, root: Path, work: Path, *, instance: int = 1, speedup: float = 1.0, params="derive",
        mission: bool = True, record: bool = False, airframe: str = "paper-x") -> dict:
    with one_peer_at_a_time():
        return _run(sim, root, work, instance, speedup, params, mission, record, airframe)


def _run(sim, root, work, instance, speedup, params, mission, record, airframe) -> dict:
    with Rig(sim, root, work, instance, speedup, params, record, airframe=airframe) as rig:
        gcs = Gcs(f"tcp:127.0.0.1:{5760 + 10 * instance}")
        try:
            res = fly(gcs, rig, mission)
        finally:
            gcs.m.close()
    res.update(plan_figures(work / "ap" / "logs", res.get("mission_waypoints_local_ne_m")))
    res["sim"] = sim
    if sim == "xquad":
        res["xquad_out"] = (work / "xquad.out").read_text(errors="replace")
    return res


SUMMARY = ("ready_after_s", "ready_after_wall_s", "MOT_THST_HOVER", "FRAME_TYPE", "ATC_RAT_RLL_P", "INS_GYROFFS_X",
           "ground_drift_m",
           "ground_height_move_m", "hover_height_mean_m", "hover_height_error_m", "hover_height_sd_m",
           "hover_max_tilt_deg", "hover_max_tilt_truth_deg", "hover_att_error_mean_deg",
           "hover_att_error_wander_deg", "after_landing_height_m", "waypoint_pass_error_max_m",
           "waypoint_pass_error_truth_max_m", "waypoint_plan_pass_max_m", "waypoint_log_pass_max_m",
           "mission_track_error_max_m", "rtl_land_from_home_m", "rtl_land_from_home_truth_m",
           "hover_est_truth_horizontal_max_m", "hover_est_minus_truth_alt_max_abs_m",
           "mission_est_truth_horizontal_max_m", "mission_est_minus_truth_alt_max_abs_m",
           "hover_sim_per_wall", "cpu_us_per_step_xquad", "cpu_us_per_step_ardupilot", "mission_s")


def main(argv: list[str]) -> int:
    root = ardupilot_root()
    if root is None:
        print("ardupilot_flight: set ARDUPILOT_ROOT to an ArduPilot tree with build/sitl/bin/arducopter",
              file=sys.stderr)
        return 2
    opt = dict(a[2:].split("=", 1) for a in argv if a.startswith("--") and "=" in a)
    sims = [a for a in argv if not a.startswith("--")] or ["xquad", "builtin"]
    runs = int(opt.get("runs", 1))
    for n, sim in enumerate([s for _ in range(runs) for s in sims]):
        work = Path(tempfile.mkdtemp(prefix=f"ardupilot-{sim}-"))
        res = run(sim, root, work, instance=int(opt.get("instance", 1)), speedup=float(opt.get("speedup", 1)),
                  params=opt.get("params", "derive"), record="--record" in argv,
                  airframe=opt.get("airframe", "paper-x"))
        print(f"== {sim} ({work})", flush=True)
        for k in SUMMARY:
            if k in res:
                v = res[k]
                print(f"  {k:40s} {v:.4f}" if isinstance(v, float) else f"  {k:40s} {v}")
        print("  waypoint errors:", res.get("waypoint_pass_error_m"), "reached", res.get("waypoints_reached"))
        print("  STATUSTEXT:", res.get("all_text"))
        if "out" in opt:
            with open(f"{opt['out']}.{sim}.{n // len(sims)}.json", "w") as f:
                json.dump(res, f, indent=1, default=str)
        if os.environ.get("ARDUPILOT_FLIGHT_KEEP") != "1":
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
