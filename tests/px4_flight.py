"""Fly a real PX4 SITL with either simulator and measure what a PX4 user sees.

Used by tests/hil/test_px4.py and runnable by hand to compare xquad-hil with
jMAVSim, PX4's own simulator, on the same PX4 build:

    PX4_ROOT=/path/to/PX4-Autopilot python tests/px4_flight.py xquad jmavsim \
        [--px4-params[=FILE]] [--seed=N] [--hovers=N] [--out=PREFIX] [--nolockstep] [--runs=N]
        [--airframe=NAME] [--bridge="MORE HIL ARGS"]

--runs=N flies the simulators in turn, N rounds (xquad, jmavsim, xquad, ...), each flight
holding the machine's peer lock (tests/peers.py). --airframe: xquad-hil's vehicle (default
paper-x; `jmavsim-quad` is jMAVSim's own), also the one --px4-params derives for.

PX4_FLIGHT_PIN_PX4=0 PX4_FLIGHT_PIN_SIM=1 keep PX4 and the simulator on CPUs of their own
(taskset lists: on a small machine PX4 SITL's own SCHED_FIFO threads otherwise share the
simulator's cores).

--nolockstep flies PX4 built without lockstep (build/px4_sitl_nolockstep: a board's
free-running clock) with both simulators in real time and xquad-hil's default
logging, and reads the sensor stream's gaps while airborne from PX4's own ulog.

The script is the one of issue 16, from a ground station on udp 14550: wait
until PX4 is ready, sit 10 s on the ground, arm, take off to PX4's default
2.5 m, hover 10 s, land; then a waypoint mission ending in return to launch.
It records PX4's own LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT and
every STATUSTEXT. For xquad-hil the simulator's truth comes from its tlog
(HIL_STATE_QUATERNION, stamped with wall time like our own records).

Heights are PX4's estimate, up positive: height_m = -z of LOCAL_POSITION_NED.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from peers import loaded, one_peer_at_a_time
from xquad_hil.hil.px4_clock import HINT_MIN_WAIT_S, ekf_wait_s, host_monotonic_s

REPO = Path(__file__).resolve().parent.parent
JMAVSIM_JAR = Path(os.environ.get("JMAVSIM_JAR", "/tmp/jmavsim/out/production/jmavsim_run.jar"))
GCS_URL = "udpin:127.0.0.1:14550"
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK
# PX4 custom modes (main mode << 16 | sub mode << 24)
PX4_AUTO, PX4_AUTO_MISSION = 4, 4
MISSION_OFFSETS_NE_M = ((15.0, 0.0), (15.0, 15.0), (0.0, 15.0))
MISSION_ALT_M = 5.0
ACCEPT_RADIUS_M = 1.0      # NAV_ACC_RAD for the waypoints: the pass error is what it says


def px4_root(build: str = "px4_sitl_default") -> Path | None:
    r = os.environ.get("PX4_ROOT")
    if r and (Path(r) / "build" / build / "bin/px4").exists():
        return Path(r)
    return None


NOLOCKSTEP_BUILD = "px4_sitl_nolockstep"


@dataclass
class Record:
    """What the ground station saw, each row stamped with wall time (s)."""
    lpos: list = field(default_factory=list)      # (t, x, y, z, vx, vy, vz) NED m, m/s
    att: list = field(default_factory=list)       # (t, roll, pitch) rad
    thrust: list = field(default_factory=list)    # (t, ATTITUDE_TARGET thrust 0..1): PX4's collective
    gpos: list = field(default_factory=list)      # (t, lat deg, lon deg, alt MSL m, time_boot_ms)
    text: list = field(default_factory=list)      # (t, severity, text)
    armed: bool = False
    landed_state: int = 0
    prearm_ok: bool = False
    home: tuple | None = None                     # (lat, lon, alt, x, y, z)
    reached: list = field(default_factory=list)   # (t, seq)
    mission_requests: list = field(default_factory=list)
    acks: list = field(default_factory=list)      # (command, result)
    mission_ack: int | None = None
    params: dict = field(default_factory=dict)


class Gcs:
    """A ground station on PX4's udp 14550 link: reads every message and dispatches it."""

    def __init__(self, url: str = GCS_URL):
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.r = Record()
        self.target = (1, 1)
        self.boot_ms = 0                  # the autopilot's own clock (ATTITUDE time_boot_ms)

    def wait_sim(self, seconds: float) -> None:
        """Read until the autopilot's clock has advanced `seconds`: the script's waits are
        simulated time, whatever the machine's load (lockstep runs slower when it is loaded)."""
        end = self.boot_ms + 1000 * seconds
        self.pump(loaded(2 * seconds) + 10, lambda: self.boot_ms >= end)

    def pump(self, seconds: float, until=None) -> bool:
        """Read for up to `seconds`; stop early (True) once until() holds."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            msg = self.m.recv_msg()
            if msg is None:
                time.sleep(0.002)
                continue
            self._take(msg, time.time())
        return until() if until is not None else True

    def _take(self, msg, t: float) -> None:
        r, k = self.r, msg.get_type()
        if msg.get_srcSystem() != self.target[0]:
            return
        if k == "LOCAL_POSITION_NED":
            r.lpos.append((t, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        elif k == "ATTITUDE":
            r.att.append((t, msg.roll, msg.pitch))
            self.boot_ms = msg.time_boot_ms
        elif k == "ATTITUDE_TARGET":
            r.thrust.append((t, msg.thrust))
        elif k == "GLOBAL_POSITION_INT":
            r.gpos.append((t, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.time_boot_ms))
        elif k == "STATUSTEXT":
            r.text.append((t, msg.severity, msg.text))
        elif k == "HEARTBEAT" and msg.get_srcComponent() == 1:
            r.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif k == "SYS_STATUS":
            r.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_BIT)
        elif k == "EXTENDED_SYS_STATE":
            r.landed_state = msg.landed_state
        elif k == "HOME_POSITION":
            r.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3, msg.x, msg.y, msg.z)
        elif k == "MISSION_ITEM_REACHED":
            r.reached.append((t, msg.seq))
        elif k in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            r.mission_requests.append(msg.seq)
        elif k == "MISSION_ACK":
            r.mission_ack = msg.type
        elif k == "COMMAND_ACK":
            r.acks.append((msg.command, msg.result))
        elif k == "PARAM_VALUE":
            r.params[msg.param_id] = msg.param_value

    # -- commands ---------------------------------------------------------------
    def command(self, cmd: int, *p: float, wait_s: float = loaded(3.0)) -> int | None:
        """COMMAND_LONG and its ACK result (None if none came)."""
        p = list(p) + [0.0] * (7 - len(p))
        n = len(self.r.acks)
        self.m.mav.command_long_send(*self.target, cmd, 0, *p)
        self.pump(wait_s, lambda: any(c == cmd for c, _ in self.r.acks[n:]))
        res = [res for c, res in self.r.acks[n:] if c == cmd]
        return res[0] if res else None

    def interval(self, msg_id: int, hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, wait_s=loaded(1.0))

    def read_params(self, *names: str) -> dict:
        """Each parameter as the autopilot answers now (None where it does not in time)."""
        out = {}
        for name in names:
            self.r.params.pop(name, None)
            self.m.mav.param_request_read_send(*self.target, name.encode(), -1)
            self.pump(loaded(2.0), lambda: name in self.r.params)
            out[name] = self.r.params.get(name)
        return out

    def set_param(self, name: str, value: float, int_type: bool = False) -> bool:
        t = mavlink.MAV_PARAM_TYPE_INT32 if int_type else mavlink.MAV_PARAM_TYPE_REAL32
        v = value
        if int_type:        # PX4 sends and takes integers bytewise in the float field
            import struct
            v = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        for _ in range(3):        # UDP: a PARAM_SET or its echo can be lost (RTL_RETURN_ALT once was)
            self.r.params.pop(name, None)
            self.m.mav.param_set_send(*self.target, name.encode(), v, t)
            if self.pump(loaded(1.0), lambda: name in self.r.params):
                return abs(self.r.params[name] - v) <= 1e-4 * max(1.0, abs(v))
        return False

    def upload_mission(self, items) -> bool:
        """Mission protocol: MISSION_COUNT, answer each MISSION_REQUEST_INT, wait for the ACK."""
        r = self.r
        r.mission_requests.clear()
        r.mission_ack = None
        self.m.mav.mission_count_send(*self.target, len(items), 0)
        sent = set()
        end = time.monotonic() + loaded(15)
        while r.mission_ack is None and time.monotonic() < end:
            self.pump(0.05, lambda: bool(r.mission_requests) or r.mission_ack is not None)
            while r.mission_requests:
                seq = r.mission_requests.pop(0)
                self.m.mav.send(items[seq])
                sent.add(seq)
        return r.mission_ack == mavlink.MAV_MISSION_ACCEPTED and len(sent) == len(items)


def wait_for_line(out: Path, word: bytes, timeout_s: float) -> None:
    """Until a process's output file holds `word` (RuntimeError naming it after timeout_s)."""
    t_end = time.time() + timeout_s
    while word not in (out.read_bytes() if out.exists() else b""):
        if time.time() > t_end:
            raise RuntimeError(f"{out.name}: no {word.decode()!r} within {timeout_s:.0f} s")
        time.sleep(0.1)


def restart_ekf2(build: Path, px4_dir: Path, px4_out: Path, sim_out: Path | None = None,
                 timeout_s: float = loaded(30.0)) -> None:
    """PX4 without lockstep takes the host's uptime as its first IMU interval, which holds
    EKF2 back for uptime / 20 on a host up under 71.6 min (xquad_hil/hil/px4_clock.py):
    once the sensors flow, start ekf2 afresh. The sensors flow once PX4 says "Simulator
    connected", and for xquad-hil once its stage reaches "actuators" (`sim_out`: it may
    first wait for its recorder to start: a restart before that, with no sensors in,
    left PX4's height 0.6 m off for the first seconds on a loaded machine)."""
    t_end = time.time() + timeout_s
    for out, word in ((px4_out, b"Simulator connected"), (sim_out, b"xquad-hil: actuators")):
        while out is not None and word not in (out.read_bytes() if out.exists() else b""):
            if time.time() > t_end:
                raise RuntimeError(f"{out.name}: no {word.decode()!r} within {timeout_s:.0f} s")
            time.sleep(0.2)
    time.sleep(1.0)                        # the first samples are in
    for verb in ("stop", "start"):
        subprocess.run([str(build / "bin/px4-ekf2"), verb], cwd=px4_dir, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=20)


# -- processes ---------------------------------------------------------------
class Rig:
    """PX4 SITL + a simulator, each in its own process group, in a temporary work dir."""

    def __init__(self, sim: str, root: Path, work: Path, px4_params: Path | None = None,
                 seed: int = 0, extra: tuple[str, ...] = (), nolockstep: bool = False):
        self.sim_name, self.root, self.work = sim, root, work
        self.procs: list[subprocess.Popen] = []
        work.mkdir(parents=True, exist_ok=True)
        if sim == "xquad":
            env = dict(os.environ, PYTHONPATH=str(REPO))
            cmd = [sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl",
                   "--log-dir", str(work / "logs"), "--seed", str(seed), *extra]
            if nolockstep:                 # real time, default logging (tlog and recording)
                cmd += ["--no-lockstep"]
            else:
                cmd += ["--px4-estimate"] if "--record" in extra else ["--no-rerun"]
            cmd = [c for c in cmd if c != "--record"]
            if px4_params is not None:     # "derive": from the airframe; else a .params file
                cmd += ["--px4-params"] + ([] if str(px4_params) == "derive" else [str(px4_params)])
        elif sim == "jmavsim":
            env = dict(os.environ)
            cmd = ["java", "--add-exports", "java.base/java.lang=ALL-UNNAMED",
                   "--add-exports", "java.desktop/sun.awt=ALL-UNNAMED",
                   "--add-exports", "java.desktop/sun.java2d=ALL-UNNAMED", "-Djava.awt.headless=true",
                   "-XX:GCTimeRatio=20", "-jar", str(JMAVSIM_JAR),
                   "-tcp", "127.0.0.1:4560", "-r", "250", "-no-gui"] + ([] if nolockstep else ["-lockstep"])
        else:
            raise ValueError(f"unknown simulator {sim!r}")
        self._spawn(cmd, env, work / f"{sim}.out", cwd=JMAVSIM_JAR.parent if sim == "jmavsim" else work)
        if sim == "xquad":                 # listening on tcp 4560 once it says what it waits for
            wait_for_line(work / "xquad.out", b"xquad-hil hil: ", loaded(10))
        else:
            time.sleep(loaded(3.0))
        build = root / "build" / (NOLOCKSTEP_BUILD if nolockstep else "px4_sitl_default")
        (work / "px4").mkdir(exist_ok=True)
        env = dict(os.environ, PX4_SYS_AUTOSTART="10016", PX4_SIM_MODEL="none_iris")
        self._spawn([str(build / "bin/px4"), "-d", str(build / "etc"), "-w", str(work / "px4")],
                    env, work / "px4.out", cwd=work / "px4")
        if nolockstep and ekf_wait_s(host_monotonic_s()) >= HINT_MIN_WAIT_S:
            restart_ekf2(build, work / "px4", work / "px4.out", work / "xquad.out" if sim == "xquad" else None)


    def _spawn(self, cmd, env, out: Path, cwd: Path) -> None:
        cpu = os.environ.get("PX4_FLIGHT_PIN_SIM" if "px4" not in Path(cmd[0]).name else "PX4_FLIGHT_PIN_PX4")
        if cpu:                            # e.g. PX4 on CPU 0, the simulator on CPU 1
            cmd = ["taskset", "-c", cpu, *cmd]
        f = open(out, "wb")
        self.procs.append(subprocess.Popen(cmd, env=env, cwd=cwd, stdout=f, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL, start_new_session=True))
        f.close()

    def close(self) -> None:
        for p in reversed(self.procs):        # PX4 first, then the simulator
            if p.poll() is None:
                # SIGTERM, not SIGINT: a shell's background job ignores SIGINT, and so would
                # the simulator (it then never wrote its summary and was killed)
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- the script ----------------------------------------------------------------
def _window(rows, t0, t1):
    return [r for r in rows if t0 <= r[0] <= t1]


def got(rows: list, what: str, stream: list | None = None) -> list:
    """`rows`, or a RuntimeError saying what the harness did not get (and, given the whole
    `stream` of that message, how many came in all and when the last did)."""
    if rows:
        return rows
    heard = "" if stream is None else f" ({len(stream)} in all" + (
        f", the last {time.time() - stream[-1][0]:.1f} s ago)" if stream else ")")
    raise RuntimeError(f"no {what}{heard}")


def _mean_sd(v):
    m = sum(v) / len(v)
    return m, math.sqrt(sum((x - m) ** 2 for x in v) / max(1, len(v) - 1))


def _tilt_deg(a) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(a[1]) * math.cos(a[2])))))


TAKEOFF_ALT_M = 2.5        # PX4's MIS_TAKEOFF_ALT default, above home
SETTLED_M = 0.1


def take_off_figures(r: Record, t_cmd: float, t0: float, t1: float, thr_hover_param) -> dict:
    """The take-off, from PX4's stream: command at t_cmd, hover window t0..t1.

    Height above home (HOME_POSITION z). Lift-off: first estimate 0.1 m above home.
    Settled: from lift-off until the height stays within 0.1 m of 2.5 m to the end of the
    hover window (NaN: outside at its end). Thrust: ATTITUDE_TARGET's collective; its hover mean
    is the thrust PX4 hovers at, the one its hover-thrust estimator converges to, so
    MPC_THR_HOVER's distance from it is how wrong PX4's guess was at take-off.
    """
    out: dict = {}
    hz = r.home[5] if r.home is not None else 0.0
    rows = [(row[0], -(row[3] - hz), -row[6]) for row in _window(r.lpos, t_cmd, t1)]
    lift = next((t for t, h, _ in rows if h > 0.1), None)
    if lift is None:
        return out
    out["takeoff_liftoff_s"] = lift - t_cmd
    out["takeoff_overshoot_m"] = max(h for _, h, _ in rows) - TAKEOFF_ALT_M
    out["takeoff_climb_rate_max_m_s"] = max(v for _, _, v in rows)
    out["takeoff_rise_s"] = next((t for t, h, _ in rows if h >= TAKEOFF_ALT_M - SETTLED_M), math.nan) - lift
    last_out = max((i for i, (t, h, _) in enumerate(rows) if abs(h - TAKEOFF_ALT_M) > SETTLED_M), default=-1)
    out["takeoff_settle_s"] = rows[last_out + 1][0] - lift if last_out + 1 < len(rows) else math.nan
    out["takeoff_max_tilt_deg"] = max((_tilt_deg(a) for a in _window(r.att, lift, lift + 3.0)),
                                      default=math.nan)
    hover = [v for _, v in _window(r.thrust, t0, t1)]
    if hover:
        m = sum(hover) / len(hover)
        out["hover_thrust_mean"] = m
        if thr_hover_param is not None:
            out["hover_thrust_guess_error"] = abs(thr_hover_param - m)
    return out


def _mission_items(home, gcs: Gcs):
    lat0, lon0 = home[0], home[1]
    r_e = 6378137.0
    items = []
    seq = 0

    def item(cmd, lat, lon, alt, p1=0.0, p2=0.0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        nonlocal seq
        it = mavlink.MAVLink_mission_item_int_message(
            *gcs.target, seq, frame, cmd, 1 if seq == 0 else 0, 1,
            p1, p2, 0.0, float("nan"), int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0)
        items.append(it)
        seq += 1

    item(mavlink.MAV_CMD_NAV_TAKEOFF, lat0, lon0, MISSION_ALT_M)
    wps = []
    for n, e in MISSION_OFFSETS_NE_M:
        lat = lat0 + math.degrees(n / r_e)
        lon = lon0 + math.degrees(e / (r_e * math.cos(math.radians(lat0))))
        item(mavlink.MAV_CMD_NAV_WAYPOINT, lat, lon, MISSION_ALT_M, 0.0, ACCEPT_RADIUS_M)
        wps.append((n, e))
    item(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, frame=mavlink.MAV_FRAME_MISSION)
    return items, wps


DRAG_LEGS = ((2.0, 20.0), (4.0, 40.0), (6.0, 60.0), (8.0, 80.0))   # speed m/s, leg length m (north)


def drag_legs_mission(home, target, alt_m: float = MISSION_ALT_M, home_item: bool = False) -> list:
    """`bench drag`'s legs as a mission (tests/hil/test_*_drag.py): take off, then per leg a
    ground-speed change, a waypoint DRAG_LEGS' length north and one back; land. home_item:
    ArduPilot's item 0 (home, which it overwrites), and 0 for the yaw (param4), which it
    refuses as NaN (PX4's "unchanged")."""
    out = []
    p4 = 0.0 if home_item else float("nan")

    def item(cmd, north_m=0.0, p1=0.0, p2=0.0, p3=0.0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, alt=alt_m):
        lat = home[0] + math.degrees(north_m / 6378137.0)
        out.append(mavlink.MAVLink_mission_item_int_message(
            *target, len(out), frame, cmd, int(not out and not home_item), 1, p1, p2, p3, p4,
            int(round(lat * 1e7)), int(round(home[1] * 1e7)), alt, 0))
    if home_item:
        item(mavlink.MAV_CMD_NAV_WAYPOINT, frame=mavlink.MAV_FRAME_GLOBAL, alt=0.0)
    item(mavlink.MAV_CMD_NAV_TAKEOFF)
    for v, d in DRAG_LEGS:
        item(mavlink.MAV_CMD_DO_CHANGE_SPEED, p1=1, p2=v, p3=-1, frame=mavlink.MAV_FRAME_MISSION)
        item(mavlink.MAV_CMD_NAV_WAYPOINT, d, 0.0, 2.0)
        item(mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 2.0)
    item(mavlink.MAV_CMD_NAV_LAND)
    return out


def assert_drag_recovered(log: Path, airframe: str) -> dict:
    """`bench drag` of an autopilot's log of the drag legs: the airframe's k_d and c inside the
    95 % intervals, the k_d interval narrower than 10 %; the fit (printed, for pytest -s)."""
    from xquad_hil import load_airframe
    from xquad_hil.bench.drag import drag_from_log
    af = load_airframe(airframe)
    r = drag_from_log(log, af)
    kd, c = r["rotor_drag_n_s2_rad_m"], r["body_drag_n_s2_m2"]
    print(f"{r['source']}: k_d {kd}, c {c}, legs {r['legs']}")
    assert len(r["legs"]) >= 6
    assert kd["ci95"][0] <= af.aero.h_force_inplane_n_s2_rad_m <= kd["ci95"][1]
    assert c["ci95"][0] <= af.drag_n_s2_m2 <= c["ci95"][1]
    assert kd["ci95"][1] - kd["ci95"][0] < 0.1 * kd["value"]
    return r


def take_off_hover_land(gcs: Gcs, thr_hover_param) -> dict:
    """Arm, take off to PX4's default 2.5 m, wait 12 s, hover 10 s, land, 5 s on the ground."""
    r = gcs.r
    out: dict = {}
    if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        raise RuntimeError("arm refused: " + "; ".join(t for _, _, t in r.text[-5:]))
    out["armed"] = gcs.pump(3, lambda: r.armed)
    nan = float("nan")
    t_tko = time.time()
    out["takeoff_ack"] = gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan)
    gcs.wait_sim(12.0)
    t0 = time.time()
    gcs.wait_sim(10.0)
    t1 = time.time()
    h = [-row[3] for row in got(_window(r.lpos, t0, t1), "LOCAL_POSITION_NED from PX4 in the hover", r.lpos)]
    out["hover_window_wall_s"] = (t0, t1)
    out["hover_height_mean_m"], out["hover_height_sd_m"] = _mean_sd(h)
    out["hover_max_tilt_deg"] = max(_tilt_deg(a) for a in got(_window(r.att, t0, t1),
                                                               "ATTITUDE from PX4 in the hover", r.att))
    out.update(take_off_figures(r, t_tko, t0, t1, thr_hover_param))
    out["land_ack"] = gcs.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
    out["landed_disarmed"] = gcs.pump(loaded(40), lambda: not r.armed)
    t0 = time.time()
    gcs.wait_sim(5.0)
    a = [-row[3] for row in got(_window(r.lpos, t0, time.time()),
                                "LOCAL_POSITION_NED from PX4 in the 5 s after landing", r.lpos)]
    out["after_landing_height_m"] = sum(a) / len(a)
    return out


def fly(gcs: Gcs, *, mission: bool = True, hovers: int = 1, log=print) -> dict:
    """Run the issue's script on a booted PX4; return the figures (and raw record)."""
    r = gcs.r
    out: dict = {}
    t_start = time.time()
    if not gcs.pump(loaded(60), lambda: bool(r.lpos)):
        raise RuntimeError(f"no LOCAL_POSITION_NED from PX4 within {loaded(60):.0f} s")
    for mid, hz in ((32, 50), (30, 50), (33, 50), (83, 50), (245, 5), (242, 1)):
        gcs.interval(mid, hz)
    for name, v in (("RTL_RETURN_ALT", MISSION_ALT_M), ("RTL_DESCEND_ALT", MISSION_ALT_M),
                    ("COM_DISARM_LAND", 2.0)):
        if not gcs.set_param(name, v):
            raise RuntimeError(f"PX4 did not confirm {name} = {v}")
    if not gcs.pump(loaded(90), lambda: r.prearm_ok and r.home is not None):
        raise RuntimeError(f"PX4 not ready to arm within {loaded(90):.0f} s: " +
                           "; ".join(t for _, _, t in r.text[-5:]))
    out["ready_after_s"] = time.time() - t_start
    out.update(gcs.read_params("MPC_THR_HOVER", "EKF2_GPS_DELAY"))   # EKF2_GPS_DELAY: ms, SITL sets 10
    # On the ground, ready, 10 s: how far does the height estimate move?
    t0 = time.time()
    gcs.wait_sim(10.0)
    g = got(_window(r.lpos, t0, time.time()), "LOCAL_POSITION_NED from PX4 in 10 s on the ground", r.lpos)
    zs = [-row[3] for row in g]
    out["ground_height_first_m"], out["ground_height_last_m"] = zs[0], zs[-1]
    out["ground_height_move_m"] = max(zs) - min(zs)
    out["preflight_text"] = [t for _, _, t in r.text]
    # Take-off to PX4's default (MIS_TAKEOFF_ALT 2.5 m), hover, land; `hovers` times. The
    # figures are the first hover's; the height sd also per hover and its median.
    sds = []
    for i in range(hovers):
        h = take_off_hover_land(gcs, out["MPC_THR_HOVER"])
        if i == 0:
            out.update(h)
        sds.append(h["hover_height_sd_m"])
    out["hover_height_sd_runs_m"] = sds
    out["hover_height_sd_median_m"] = statistics.median(sds)
    out["home"] = r.home
    if mission:
        out.update(fly_mission(gcs, log))
    out["all_text"] = [t for _, _, t in r.text]
    return out


def fly_mission(gcs: Gcs, log=print) -> dict:
    r = gcs.r
    out: dict = {}
    items, wps = _mission_items(r.home, gcs)
    out["mission_uploaded"] = gcs.upload_mission(items)
    if not out["mission_uploaded"]:
        return out
    hx, hy = r.home[3], r.home[4]
    base = 1 << 0  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    gcs.command(mavlink.MAV_CMD_DO_SET_MODE, base, PX4_AUTO, PX4_AUTO_MISSION)
    t0 = time.time()
    n_reached = len(r.reached)
    if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        out["mission_armed"] = False
        return out
    out["mission_armed"] = True
    gcs.pump(loaded(15), lambda: r.armed)
    done = gcs.pump(loaded(150), lambda: not r.armed)
    out["mission_landed_disarmed"] = done
    out["mission_s"] = time.time() - t0
    track = got(_window(r.lpos, t0, time.time()), "LOCAL_POSITION_NED from PX4 in the mission", r.lpos)
    errs = []
    for n, e in wps:
        wn, we = hx + n, hy + e
        errs.append(min(math.hypot(row[1] - wn, row[2] - we) for row in track))
    out["waypoint_pass_error_m"] = errs
    out["waypoint_pass_error_max_m"] = max(errs)
    out["waypoints_reached"] = sorted({s for _, s in r.reached[n_reached:]})
    last = track[-1]
    out["rtl_land_from_home_m"] = math.hypot(last[1] - hx, last[2] - hy)
    out["mission_window_wall_s"] = (t0, time.time())
    return out


# -- truth (xquad-hil) ---------------------------------------------------------------
def truth_from_tlog(path: Path) -> list[tuple]:
    """HIL_STATE_QUATERNION rows from an xquad-hil tlog: (wall t s, lat deg, lon deg, alt m, time_usec)."""
    m = mavutil.mavlink_connection(str(path), dialect="common")
    rows = []
    while True:
        msg = m.recv_match(type="HIL_STATE_QUATERNION")
        if msg is None:
            break
        rows.append((msg._timestamp, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.time_usec))
    return rows


def estimate_vs_truth(gpos, truth, t0: float, t1: float) -> dict:
    """PX4's GLOBAL_POSITION_INT against the simulator's truth at the same simulated time.

    In lockstep PX4's clock is HIL_SENSOR's time_usec itself, so its time_boot_ms
    is time_usec / 1000 modulo 2^32: that matches an estimate to the truth of the
    same instant (wall-clock matching lags by PX4's stream scheduling, about 0.2 s).
    The truth is interpolated to that millisecond between the two HIL_STATE_QUATERNION
    around it (4 or 8 ms apart: 200 Hz on 250 Hz steps). Taking the nearest one within 3 ms
    instead dropped about half the estimates in some runs: PX4's 50 Hz stream keeps one
    phase against that 4-4-4-8 ms pattern.
    """
    import bisect
    tt = [(row[4] / 1000.0) % 2.0 ** 32 for row in truth]
    order = sorted(range(len(tt)), key=tt.__getitem__)
    keys = [tt[i] for i in order]
    dz, dh = [], []
    for t, lat, lon, alt, boot_ms in _window(gpos, t0, t1):
        j = bisect.bisect_right(keys, boot_ms)          # keys[j - 1] <= boot_ms < keys[j]
        if not 0 < j < len(keys) or keys[j] - keys[j - 1] > 10.0:
            continue
        a, b = truth[order[j - 1]], truth[order[j]]
        w = (boot_ms - keys[j - 1]) / (keys[j] - keys[j - 1])
        tr = (None, *(a[c] + w * (b[c] - a[c]) for c in (1, 2, 3)))
        dz.append(alt - tr[3])
        n = math.radians(lat - tr[1]) * 6378137.0
        e = math.radians(lon - tr[2]) * 6378137.0 * math.cos(math.radians(lat))
        dh.append(math.hypot(n, e))
    if not dz:
        return {}
    return {"est_truth_matched": len(dz), "est_minus_truth_alt_mean_m": sum(dz) / len(dz),
            "est_minus_truth_alt_max_abs_m": max(abs(v) for v in dz),
            "est_truth_horizontal_max_m": max(dh)}


def ulog_sensor_stream(work: Path, topic: str = "sensor_combined", field: str = "timestamp",
                       name: str = "sensor") -> dict:
    """The sensor stream as PX4 logged it (sensor_combined, stamped by PX4 on arrival when
    it runs without lockstep), while airborne by PX4's land detector, over every log of
    the run (PX4 starts a file at each arming): its largest gap and its closest pair (a
    burst of stale samples reads as intervals far below a period). `topic`/`field`: another
    stream (vehicle_angular_velocity's timestamp_sample: each gyro sample), figures `name`_..."""
    from pyulog import ULog
    logs = sorted((work / "px4").rglob("*.ulg"))
    d: list[float] = []
    for path in logs:
        u = ULog(str(path), [topic, "vehicle_land_detected"])
        try:
            t = u.get_dataset(topic).data[field]
            ld = u.get_dataset("vehicle_land_detected").data
        except (KeyError, IndexError, ValueError):
            continue
        spans, up, settled = [], None, False
        for ts, landed in zip(ld["timestamp"], ld["landed"]):
            settled = settled or bool(landed)      # before its first "landed" it has not decided
            if settled and not landed and up is None:
                up = ts
            elif landed and up is not None:
                spans.append((up, ts))
                up = None
        if up is not None:
            spans.append((up, t[-1]))
        d += [(b - a) * 1e-3 for a, b in zip(t, t[1:]) if any(s0 <= a and b <= s1 for s0, s1 in spans)]
    out = {"ulogs": [str(p) for p in logs]}
    if d:
        out.update({f"{name}_gap_max_airborne_ms": max(d), f"{name}_gap_min_airborne_ms": min(d),
                    f"{name}_gaps_over_15ms": sum(x > 15.0 for x in d), f"{name}_samples_airborne": len(d) + 1})
    return out


def bridge_timing(summary: str) -> dict:
    """The bridge's own real-time figures, from the summary `hil` prints at its end: the
    latest tick, the steps skipped, the shortest time between two sensor sends (a burst of
    stale samples would be far below a period), and the worst stall's account."""
    import re
    m = re.search(r"longest stall ([0-9.]+) ms, (\d+) sensor steps skipped .*?closest sensor sends "
                  r"([0-9.]+) ms apart", summary, re.S)
    out = {}
    if m:
        out = {"bridge_longest_stall_ms": float(m.group(1)), "bridge_skipped_steps": int(m.group(2)),
               "bridge_closest_sends_ms": float(m.group(3))}
    w = re.search(r"worst stall: (.*)", summary)
    if w:
        out["bridge_worst_stall"] = w.group(1).strip()
    return out


def run(sim: str, root: Path, work: Path, *, mission: bool = True, px4_params: Path | None = None,
        seed: int = 0, hovers: int = 1, extra=(), nolockstep: bool = False) -> dict:
    with one_peer_at_a_time():
        return _run(sim, root, work, mission, px4_params, seed, hovers, extra, nolockstep)


def _run(sim, root, work, mission, px4_params, seed, hovers, extra, nolockstep) -> dict:
    gcs = Gcs()          # bound before PX4 starts: its preflight STATUSTEXT is heard
    with Rig(sim, root, work, px4_params, seed, extra, nolockstep=nolockstep):
        try:
            res = fly(gcs, mission=mission, hovers=hovers)
        finally:
            gcs.m.close()
    res["sim"] = sim
    if nolockstep:
        res.update(ulog_sensor_stream(work))
        if sim == "xquad":
            res.update(bridge_timing((work / "xquad.out").read_text(errors="replace")))
    # PX4 reports its arming checks as events (which pymavlink does not decode) and on its console.
    lines = (work / "px4.out").read_text(errors="replace").splitlines()
    res["px4_warnings"] = sorted({ln.split("]", 1)[-1].strip() for ln in lines
                                  if ln.startswith(("WARN", "ERROR")) and "param" not in ln})
    if sim == "xquad":
        tl = sorted((work / "logs").glob("*.tlog"))
        if tl:
            truth = truth_from_tlog(tl[-1])
            res.update({f"hover_{k}": v for k, v in
                        estimate_vs_truth(gcs.r.gpos, truth, *res["hover_window_wall_s"]).items()})
            if "mission_window_wall_s" in res:
                res.update({f"mission_{k}": v for k, v in
                            estimate_vs_truth(gcs.r.gpos, truth, *res["mission_window_wall_s"]).items()})
                last = truth[-1]
                h = res["home"]
                res["rtl_land_from_home_truth_m"] = math.hypot(
                    math.radians(last[1] - h[0]) * 6378137.0,
                    math.radians(last[2] - h[1]) * 6378137.0 * math.cos(math.radians(h[0])))
    return res


SUMMARY = ("ready_after_s", "MPC_THR_HOVER", "EKF2_GPS_DELAY", "ground_height_first_m",
           "ground_height_move_m", "hover_height_mean_m", "hover_height_sd_m", "hover_height_sd_median_m",
           "hover_max_tilt_deg", "after_landing_height_m", "waypoint_pass_error_max_m",
           "rtl_land_from_home_m", "rtl_land_from_home_truth_m", "hover_est_minus_truth_alt_mean_m",
           "hover_est_minus_truth_alt_max_abs_m", "hover_est_truth_horizontal_max_m",
           "mission_est_minus_truth_alt_max_abs_m", "mission_est_truth_horizontal_max_m",
           "takeoff_liftoff_s", "takeoff_climb_rate_max_m_s", "takeoff_rise_s", "takeoff_settle_s",
           "takeoff_overshoot_m", "takeoff_max_tilt_deg", "hover_thrust_mean", "hover_thrust_guess_error",
           "sensor_gap_max_airborne_ms", "sensor_gap_min_airborne_ms", "sensor_gaps_over_15ms",
           "bridge_longest_stall_ms", "bridge_skipped_steps", "bridge_closest_sends_ms")


def main(argv: list[str]) -> int:
    nolockstep = "--nolockstep" in argv
    build = NOLOCKSTEP_BUILD if nolockstep else "px4_sitl_default"
    root = px4_root(build)
    if root is None:
        print(f"px4_flight: set PX4_ROOT to a PX4 tree with build/{build}", file=sys.stderr)
        return 2
    sims = [a for a in argv if not a.startswith("--")] or ["xquad", "jmavsim"]
    params = next((a.split("=", 1)[1] if "=" in a else "derive" for a in argv
                   if a.startswith("--px4-params")), None)
    keep = next((a.split("=", 1)[1] for a in argv if a.startswith("--out=")), None)
    seed = int(next((a.split("=", 1)[1] for a in argv if a.startswith("--seed=")), 0))
    hovers = int(next((a.split("=", 1)[1] for a in argv if a.startswith("--hovers=")), 1))
    runs = int(next((a.split("=", 1)[1] for a in argv if a.startswith("--runs=")), 1))
    # --bridge=ARGS: more arguments for xquad-hil's `hil`, e.g. --bridge="--rt-priority 98"
    bridge = tuple(next((a.split("=", 1)[1] for a in argv if a.startswith("--bridge=")), "").split())
    airframe = next((a.split("=", 1)[1] for a in argv if a.startswith("--airframe=")), None)
    if airframe:
        bridge += ("--airframe", airframe)
    for n, sim in enumerate([s for _ in range(runs) for s in sims]):
        work = Path(tempfile.mkdtemp(prefix=f"px4-{sim}-"))
        res = run(sim, root, work, px4_params=params if sim == "xquad" else None, seed=seed + n // len(sims),
                  hovers=hovers, nolockstep=nolockstep, extra=bridge if sim == "xquad" else ())
        print(f"== {sim} ({work})", flush=True)
        for k in SUMMARY:
            if k in res:
                v = res[k]
                print(f"  {k:40s} {v:.3f}" if isinstance(v, float) else f"  {k:40s} {v}")
        print("  preflight STATUSTEXT:", res.get("preflight_text"))
        print("  PX4 warnings:", res.get("px4_warnings"))
        print("  waypoint errors:", res.get("waypoint_pass_error_m"), "reached", res.get("waypoints_reached"))
        print("  hover height sd per hover:", res.get("hover_height_sd_runs_m"))
        if keep:
            with open(f"{keep}.{sim}.{n // len(sims)}.json", "w") as f:
                json.dump({k: v for k, v in res.items()}, f, indent=1, default=str)
        if os.environ.get("PX4_FLIGHT_KEEP") != "1":
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
