"""CPU beside a real PX4 SITL: xquad-hil and jMAVSim, each against the same PX4 build.

Runs only where PX4_ROOT names a built PX4 tree (build/px4_sitl_default). Each
simulator in turn serves an unmodified PX4 SITL (none_iris, autostart 10016) idle on
the ground, lockstep at 1x and 250 Hz; xquad-hil as `hil --profile px4-sitl` with its
default logging (tlog and recording; the recorder's process counted), jMAVSim headless.
After PX4 has booted and its estimator settled, the CPU of the simulator's processes
and of PX4 is read over `seconds` of wall time; at 1x in lockstep both simulators step
250 times a second, so CPU per step is CPU time / (250 * seconds).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .meters import cpu_s, recorder_of

RATE_HZ = 250.0
BOOT_S = 15.0            # PX4 boots, its EKF aligns, the recorder has its file open


def px4_paths() -> tuple[Path, Path | None] | None:
    """(px4 build dir, jMAVSim jar or None), or None without a built PX4_ROOT."""
    root = os.environ.get("PX4_ROOT")
    if not root or not (Path(root) / "build/px4_sitl_default/bin/px4").exists():
        return None
    jar = Path(os.environ.get("JMAVSIM_JAR", Path(root) / "Tools/simulation/jmavsim/jMAVSim/out/production/"
                              "jmavsim_run.jar"))
    return Path(root) / "build/px4_sitl_default", jar if jar.exists() else None


def _spawn(cmd, cwd: Path, env=None) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _stop(p: subprocess.Popen, sig=signal.SIGTERM) -> None:
    if p.poll() is None:
        os.killpg(p.pid, sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _sim_cmd(sim: str, work: Path, jar: Path | None) -> list[str]:
    if sim == "xquad":
        return [sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl", "--quiet",
                "--log-dir", str(work / "logs")]
    return ["java", "-Djava.awt.headless=true", "-XX:GCTimeRatio=20", "-jar", str(jar),
            "-tcp", "127.0.0.1:4560", "-r", str(int(RATE_HZ)), "-lockstep", "-no-gui"]


def one(sim: str, build: Path, jar: Path | None, seconds: float) -> dict:
    """CPU per step of one simulator and of PX4 beside it (us per step, % of a core)."""
    work = Path(tempfile.mkdtemp(prefix=f"xquad-perf-px4-{sim}-"))
    s = _spawn(_sim_cmd(sim, work, jar), cwd=jar.parent if sim == "jmavsim" else work)
    time.sleep(1.0 if sim == "xquad" else 3.0)               # listening on tcp 4560
    (work / "px4").mkdir()
    env = dict(os.environ, PX4_SYS_AUTOSTART="10016", PX4_SIM_MODEL="none_iris")
    px4 = _spawn([str(build / "bin/px4"), "-d", str(build / "etc"), "-w", str(work / "px4")], work / "px4", env)
    try:
        time.sleep(BOOT_S)
        if s.poll() is not None or px4.poll() is not None:
            return {"error": f"{sim} or PX4 ended before the measurement"}
        pids = [s.pid] + (recorder_of(s.pid) if sim == "xquad" else [])
        c0, p0, t0 = sum(map(cpu_s, pids)), cpu_s(px4.pid), time.monotonic()
        time.sleep(seconds)
        c1, p1, wall = sum(map(cpu_s, pids)), cpu_s(px4.pid), time.monotonic() - t0
    finally:
        _stop(px4, signal.SIGINT)
        _stop(s)
    steps = RATE_HZ * wall
    return {"us_per_step": round((c1 - c0) / steps * 1e6, 1), "cpu_pct_core": round((c1 - c0) / wall * 100, 2),
            "px4_cpu_pct_core": round((p1 - p0) / wall * 100, 2), "seconds": round(wall, 1),
            "processes": len(pids)}


def beside_px4(seconds: float = 30.0) -> dict | None:
    """Both simulators against the same PX4 build, one after the other; None without PX4."""
    paths = px4_paths()
    if paths is None:
        return None
    build, jar = paths
    out = {"xquad": one("xquad", build, jar, seconds), "seconds": seconds}
    if jar is not None:
        out["jmavsim"] = one("jmavsim", build, jar, seconds)
        x, j = out["xquad"].get("us_per_step"), out["jmavsim"].get("us_per_step")
        if x and j:
            out["ratio_to_jmavsim"] = round(x / j, 2)
    return out
