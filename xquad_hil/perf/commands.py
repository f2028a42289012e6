"""The commands as a user starts them: `hil` until its link answers, the idle CPU of
`hil` and `kk2` waiting for their other end, `--help`, and the memory of a long `fly`."""
from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from ..proc import stop_process
from .meters import cpu_s, recorder_of
from .peers import free_tcp_port, free_udp_addr


def _idle_pct(pid: int, seconds: float) -> float | None:
    """CPU of a process and its recorder (% of one core) over `seconds`."""
    pids = [pid, *recorder_of(pid)]
    try:
        c0, t0 = sum(cpu_s(p) for p in pids), time.perf_counter()
        time.sleep(seconds)
        return round((sum(cpu_s(p) for p in pids) - c0) / (time.perf_counter() - t0) * 100, 3)
    except OSError:
        return None


def hil_startup(log_dir: Path, runs: int = 3, idle_s: float = 3.0) -> tuple[dict, float | None]:
    """Time from starting `xquad-hil hil --profile px4-sitl` (recording on) until its TCP
    link accepts and sends the first heartbeat; then its CPU while it waits for PX4."""
    ts, idle = [], None
    for k in range(runs):
        port = free_tcp_port()
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "hil", "--profile", "px4-sitl", "--link",
                              f"tcpin://127.0.0.1:{port}", "--log-dir", str(log_dir)],
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            got = None
            while got is None and time.perf_counter() - t0 < 10 and p.poll() is None:
                try:
                    c = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                except OSError:
                    time.sleep(0.002)
                    continue
                c.settimeout(5.0)
                try:
                    if c.recv(1):
                        got = time.perf_counter() - t0
                except OSError:
                    pass
                c.close()
            if got is not None:
                ts.append(got)
            if k == runs - 1:
                time.sleep(1.0)              # the recorder finishes starting in the background
                idle = _idle_pct(p.pid, idle_s)
        finally:
            stop_process(p)
    return {"hil_answering_s": round(statistics.median(ts), 3) if ts else None,
            "hil_runs_s": [round(t, 3) for t in ts]}, idle


def kk2_idle(idle_s: float = 3.0) -> float | None:
    """CPU of `xquad-hil kk2` waiting for a bridge that never comes (% of one core)."""
    host, port = free_udp_addr()
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "kk2", "--link", f"udpout://{host}:{port}"],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        return _idle_pct(p.pid, idle_s)
    finally:
        stop_process(p)


def help_time() -> float:
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "xquad_hil", "--help"], stdout=subprocess.DEVNULL, check=True)
        ts.append(time.perf_counter() - t0)
    return round(statistics.median(ts), 3)


def memory(minutes: float, log_dir: Path) -> dict:
    """Peak and early/late RSS of a `fly` of that many simulated minutes (its process and its
    recorder's, summed)."""
    sc = log_dir / "perf-long.toml"
    sc.write_text(f'name = "perf-long"\nduration_s = {minutes * 60.0}\ncontroller = "kk2"\nself_level = true\n'
                  '[altitude_hold]\nkp_1_s = 1.0\nmax_rate_m_s = 1.0\nkv = 0.15\nki = 0.05\n'
                  '[[step]]\nt_s = 0.0\ngesture = "arm"\n[[step]]\nt_s = 1.5\nthrottle = "hold"\n'
                  'target_down_m = -2.0\n')
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--scenario", str(sc), "--log-dir",
                          str(log_dir), "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    samples = []
    peaks: dict[int, float] = {}          # the bridge's and its recorder's own peaks
    while p.poll() is None:
        rss = 0.0
        for pid in (p.pid, *recorder_of(p.pid)):
            try:
                with open(f"/proc/{pid}/status") as f:
                    for line in f:
                        if line.startswith("VmRSS:"):
                            rss += int(line.split()[1]) / 1024
                        elif line.startswith("VmHWM:"):
                            peaks[pid] = max(peaks.get(pid, 0.0), int(line.split()[1]) / 1024)
            except OSError:
                pass
        samples.append(rss)
        time.sleep(0.25)
    peak = sum(peaks.values())
    p.communicate()
    k = max(1, len(samples) // 5)
    return {"flight_minutes": minutes, "peak_rss_mb": round(peak, 1) if peak else None,
            "rss_first_fifth_mb": round(max(samples[:k]), 1) if samples else None,
            "rss_last_fifth_mb": round(max(samples[-k:]), 1) if samples else None}
