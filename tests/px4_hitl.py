"""PX4's HITL path, flown without a board: PX4 SITL (the no-lockstep build) started as a
board in HITL starts, its MAVLink on a serial line that the bridge opens as a board's.

    PX4_ROOT=/path/to/PX4-Autopilot python tests/px4_hitl.py [--fault=0.01] [--seed=N]
        [--per-write] [--no-clean] [--no-mission] [--mav-mode=MODE] [--wire-baud=N] [--sitl]
        [--out=PREFIX]

- PX4 runs tests/px4_hitl.rcS (no simulator module; SYS_HITL 1, `sensors start -h`,
  `commander start -h`, `pwm_out_sim start -m hil`, airframe 1001) in a temporary work dir;
- its MAVLink instance opens one end of tests/pty_wire.py's cable at 921,600 baud
  (`mavlink start -d /dev/pts/A -b 921600`), and the bridge the other end, as a board's
  port: `xquad-hil hil --profile px4 --link serial:///dev/pts/B:921600 --px4-params`;
- the ground station (tests/px4_flight.py's Gcs, on udp 14550) flies tests/px4_flight.py's
  script: ready, 10 s on the ground, arm, take off, hover 10 s, land; the mission with RTL.

Besides px4_flight's figures it measures the serial link: bytes per second each way at the
cable (in the hover and at the busiest second), the HIL_SENSOR and HIL_GPS rates the bridge
held and the HIL_ACTUATOR_CONTROLS rate it received (from its tlog, in the hover), the
largest gap in PX4's IMU input while airborne (PX4's own ulog), and with `--fault` the bytes
the cable damaged and the bad frames the bridge counted. `--sitl` flies the SITL path too
(px4_sitl_default, lockstep, tests/px4_flight.py) and prints both side by side.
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

from pymavlink import mavutil

import px4_flight as pf
from peers import one_peer_at_a_time

HERE = Path(__file__).resolve().parent
RCS = HERE / "px4_hitl.rcS"
BAUD = 921600
WIRE_BYTES_S = BAUD / 10            # what 8N1 at 921,600 baud carries, B/s
WIRE_RT_PRIORITY = 80               # the cable stands for a kernel driver: above PX4's telemetry
                                    # threads (50) and the bridge (10), below its controllers (99)
HOVER_SD_MAX_M, HOVER_TILT_MAX_DEG, HOVER_MEAN_TOL_M = 0.015, 0.5, 0.03    # the strict hover's bars


class HitlRig(pf.Rig):
    """The cable, the bridge on one end, PX4 (HITL start-up) on the other; in a work dir."""

    def __init__(self, root: Path, work: Path, *, fault: float = 0.0, seed: int = 0,
                 extra: tuple[str, ...] = (), wire_baud: int = BAUD, mav_mode: str = "normal",
                 per_write: bool = False):
        self.root, self.work, self.sim_name = root, work, "xquad"
        self.procs: list[subprocess.Popen] = []
        work.mkdir(parents=True, exist_ok=True)
        self.stats = work / "wire.jsonl"
        try:
            self._start(root, work, fault, seed, extra, wire_baud, mav_mode, per_write)
        except BaseException:
            self.close()                 # no process outlives a start that failed
            raise

    def _start(self, root, work, fault, seed, extra, wire_baud, mav_mode, per_write) -> None:
        cmd = [sys.executable, str(HERE / "pty_wire.py"), "--baud", str(wire_baud), "--fault", str(fault),
               "--seed", str(seed), "--stats", str(self.stats), "--rt-priority", str(WIRE_RT_PRIORITY)]
        wire = subprocess.Popen(cmd + (["--per-write"] if per_write else []), stdout=subprocess.PIPE,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(wire)
        line = wire.stdout.readline().decode().split()
        if len(line) != 2:
            raise RuntimeError("pty_wire did not name its two devices")
        self.px4_dev, self.bridge_dev = line
        env = dict(os.environ, PYTHONPATH=str(pf.REPO))
        self._spawn([sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4",
                     "--link", f"serial://{self.bridge_dev}:{BAUD}", "--px4-params",
                     "--log-dir", str(work / "logs"), "--seed", str(seed), *extra],
                    env, work / "xquad.out", cwd=self._dir("bridge"))
        build = root / "build" / pf.NOLOCKSTEP_BUILD
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PX4_SIM", "PX4_SYS"))}
        env.update(HITL_DEVICE=self.px4_dev, HITL_BAUD=str(BAUD), HITL_MAV_MODE=mav_mode)
        self._spawn([str(build / "bin/px4"), "-d", "-s", str(RCS), "-w", str(work / "px4"),
                     str(build / "etc")], env, work / "px4.out", cwd=self._dir("px4"))
        # No simulator module says "Simulator connected": the bridge's stage says the
        # sensors flow (PX4 sends actuators only once its controllers run on them).
        try:
            pf.restart_ekf2(build, work / "px4", None, work / "xquad.out")
        except RuntimeError:
            if b"server already running" in (work / "px4.out").read_bytes():
                raise RuntimeError("another PX4 (instance 0) runs on this machine: one at a time") from None
            raise

    def _dir(self, name: str) -> Path:
        # each process in a folder of its own: `--profile px4` run beside a folder named
        # px4 would read that folder as the profile's path
        (self.work / name).mkdir(exist_ok=True)
        return self.work / name


# -- the link's budget ------------------------------------------------------------
def wire_budget(stats: Path, t0: float, t1: float) -> dict:
    """Bytes per second each way at the cable (A: PX4's end, B: the bridge's): the mean over
    t0..t1 (wall s) and the busiest 1 s of the run; the bytes the fault damaged."""
    rows = [json.loads(s) for s in stats.read_text().splitlines() if s.strip()]
    out: dict = {}
    if len(rows) < 2:
        return out
    inside = [r for r in rows if t0 <= r["t"] <= t1] or rows
    a, b = inside[0], inside[-1]
    dt = max(1e-9, b["t"] - a["t"])
    for key, name in (("ab", "px4_to_bridge"), ("ba", "bridge_to_px4")):
        out[f"wire_{name}_B_s"] = (b[key]["bytes_in"] - a[key]["bytes_in"]) / dt
        out[f"wire_{name}_peak_B_s"] = max((r2[key]["bytes_in"] - r1[key]["bytes_in"]) / (r2["t"] - r1["t"])
                                          for r1, r2 in zip(rows, rows[1:]) if r2["t"] > r1["t"])
        last = rows[-1][key]
        out[f"wire_{name}_bytes"] = last["bytes_in"]
        out[f"wire_{name}_damaged"] = last["dropped"] + last["changed"]
        out[f"wire_{name}_overflowed"] = last["overflowed"]
    out["wire_capacity_B_s"] = WIRE_BYTES_S
    return out


def tlog_rates(tlog: Path, t0: float, t1: float) -> dict:
    """Message rates over t0..t1 from the bridge's tlog (its stamps keep to the wall clock in
    real time): HIL_SENSOR and HIL_GPS as sent, HIL_ACTUATOR_CONTROLS as received, and the
    longest time between two actuator messages received."""
    m = mavutil.mavlink_connection(str(tlog), dialect="common")
    t: dict[str, list[float]] = {"HIL_SENSOR": [], "HIL_GPS": [], "HIL_ACTUATOR_CONTROLS": []}
    flags = set()
    while (msg := m.recv_match(type=list(t))) is not None:
        if t0 <= msg._timestamp <= t1:
            t[msg.get_type()].append(msg._timestamp)
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                flags.add((msg.mode, msg.flags))
    span = t1 - t0
    act = t["HIL_ACTUATOR_CONTROLS"]
    return {"hil_sensor_hz": len(t["HIL_SENSOR"]) / span, "hil_gps_hz": len(t["HIL_GPS"]) / span,
            "actuator_hz": len(act) / span,
            "actuator_gap_max_ms": max((b - a for a, b in zip(act, act[1:])), default=math.nan) * 1e3,
            "actuator_mode_flags": sorted(flags)}


def bridge_bad_frames(summary: str) -> int | None:
    """The bad frames the bridge counted on its link (its summary's `link` event)."""
    import re
    m = re.search(r"(\d+) bad frames", summary)
    return int(m.group(1)) if m else None


def run(root: Path, work: Path, *, fault: float = 0.0, seed: int = 0, mission: bool = True,
        hovers: int = 1, **rig) -> dict:
    with one_peer_at_a_time():          # udp 14550 and PX4's instance 0 are the machine's
        gcs = pf.Gcs()                  # bound before PX4 starts: its preflight STATUSTEXT is heard
        t_start = time.time()
        try:
            with HitlRig(root, work, fault=fault, seed=seed, **rig) as rig:
                try:
                    res = pf.fly(gcs, mission=mission, hovers=hovers)
                except RuntimeError as e:   # PX4 never ready, or refused: the link's figures still count
                    res = {"flight_error": str(e)}
                t_end = time.time()         # before the processes stop
        finally:
            gcs.m.close()
    res.update(path="hitl", fault=fault)
    res.update(pf.ulog_sensor_stream(work))
    res.update(pf.ulog_sensor_stream(work, "vehicle_angular_velocity", "timestamp_sample", "gyro"))
    summary = (work / "xquad.out").read_text(errors="replace")
    res.update(pf.bridge_timing(summary))
    res["bridge_bad_frames"] = bridge_bad_frames(summary)
    t0, t1 = res.get("hover_window_wall_s", (t_start + 20.0, t_end))     # else: the run on the ground
    res.update(wire_budget(rig.stats, t0, t1))
    tl = sorted((work / "logs").glob("*.tlog"))
    if tl:
        res.update(tlog_rates(tl[-1], t0, t1))
    lines = (work / "px4.out").read_text(errors="replace").splitlines()
    res["px4_warnings"] = sorted({ln.split("]", 1)[-1].strip() for ln in lines
                                  if ln.startswith(("WARN", "ERROR")) and "param" not in ln})
    return res


FIGURES = ("flight_error", "ready_after_s", "ground_height_move_m", "hover_height_mean_m", "hover_height_sd_m",
           "hover_max_tilt_deg", "after_landing_height_m", "waypoint_pass_error_max_m",
           "rtl_land_from_home_m", "sensor_gap_max_airborne_ms", "sensor_gaps_over_15ms",
           "gyro_gap_max_airborne_ms", "gyro_gap_min_airborne_ms", "gyro_gaps_over_15ms",
           "bridge_longest_stall_ms", "bridge_skipped_steps", "bridge_closest_sends_ms",
           "hil_sensor_hz", "hil_gps_hz", "actuator_hz", "actuator_gap_max_ms",
           "wire_bridge_to_px4_B_s", "wire_px4_to_bridge_B_s", "wire_bridge_to_px4_peak_B_s",
           "wire_px4_to_bridge_peak_B_s", "wire_bridge_to_px4_damaged", "wire_px4_to_bridge_damaged",
           "wire_bridge_to_px4_overflowed", "wire_px4_to_bridge_overflowed", "bridge_bad_frames")


def table(results: dict[str, dict]) -> str:
    """The figures side by side, one column per flight."""
    names = list(results)
    lines = [f"{'':34s}" + "".join(f"{n:>16s}" for n in names)]
    for k in FIGURES:
        if any(k in r for r in results.values()):
            cells = []
            for n in names:
                v = results[n].get(k)
                cells.append(f"{v:16.4f}" if isinstance(v, float) else f"{str(v):>16s}")
            lines.append(f"{k:34s}" + "".join(cells))
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    root = pf.px4_root(pf.NOLOCKSTEP_BUILD)
    if root is None:
        print(f"px4_hitl: set PX4_ROOT to a PX4 tree with build/{pf.NOLOCKSTEP_BUILD}", file=sys.stderr)
        return 2
    opt = {a.split("=", 1)[0]: a.split("=", 1)[1] if "=" in a else "" for a in argv}
    seed = int(opt.get("--seed", 0))
    mission = "--no-mission" not in opt
    rig = {k: int(opt[f"--{k.replace('_', '-')}"]) if k == "wire_baud" else opt[f"--{k.replace('_', '-')}"]
           for k in ("wire_baud", "mav_mode") if f"--{k.replace('_', '-')}" in opt}
    if "--per-write" in opt:
        rig["per_write"] = True
    flights = ([] if "--no-clean" in opt else [("hitl", 0.0)]) + \
        ([("hitl-fault", float(opt["--fault"]))] if "--fault" in opt else [])
    results = {}
    for name, fault in flights:
        work = Path(tempfile.mkdtemp(prefix=f"px4-{name}-"))
        results[name] = run(root, work, fault=fault, seed=seed, mission=mission, **rig)
        print(f"== {name} ({work}): warnings {results[name]['px4_warnings']}", flush=True)
        if os.environ.get("PX4_FLIGHT_KEEP") != "1":
            shutil.rmtree(work, ignore_errors=True)
    if "--sitl" in opt and pf.px4_root() is not None:
        work = Path(tempfile.mkdtemp(prefix="px4-sitl-"))
        results["sitl"] = pf.run("xquad", pf.px4_root(), work, px4_params="derive", seed=seed,
                                 mission=mission)
        shutil.rmtree(work, ignore_errors=True)
    print(table(results))
    if "--out" in opt:
        with open(opt["--out"] + ".json", "w") as f:
            json.dump(results, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
