"""Crash safety, measured: kill -9 mid-flight keeps the logs up to at most 0.5 s
before the kill; a full disk stops the flight with one line and readable logs."""
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from procs import recorder_of, wait_recorder_exit
from xquad_hil.record.recording import read_chunks, read_series

ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
CMD = [sys.executable, "-m", "xquad_hil"]


def _tlog_last_sim(path) -> tuple[float, int]:
    """Simulated time (s) of the last record: tlog stamps are the run's start + simulated time,
    counted from the first sensor step."""
    m = mavutil.mavlink_connection(str(path))
    t0, last, n = None, 0.0, 0
    while (msg := m.recv_match()) is not None:
        if t0 is None and msg.get_type() == "HIL_SENSOR":
            t0 = msg._timestamp
        last = msg._timestamp
        n += 1
    return last - (t0 or last), n


def _rrd_last(path) -> tuple[float, float]:
    """(wall_time s since the epoch, sim_time s) of the newest row in the recording."""
    best = (0.0, 0.0)
    for ch in read_chunks(path):
        rb = ch.to_record_batch()
        names = rb.schema.names
        if "wall_time" in names and "sim_time" in names:
            wall = rb.column(names.index("wall_time")).cast("int64").to_numpy() * 1e-9
            sim = rb.column(names.index("sim_time")).cast("int64").to_numpy() * 1e-9
            if len(wall) and wall.max() > best[0]:
                k = wall.argmax()
                best = (wall[k], sim[k])
    return best


def _kill9_when_flying(p, tlog_dir, min_bytes=200_000, timeout=30) -> tuple[float, int | None]:
    """Kill -9 the bridge once it flies; (wall time of the kill, its recorder's pid)."""
    t0 = time.monotonic()
    rec = None
    while time.monotonic() - t0 < timeout:
        rec = rec or recorder_of(p.pid)
        tl = list(Path(tlog_dir).glob("*.tlog"))
        if tl and tl[0].stat().st_size > min_bytes:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    rec = rec or recorder_of(p.pid)
    t_kill = time.time()
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    return t_kill, rec


def _check_kept(logdir: Path, t_kill: float, rec: int | None) -> None:
    assert rec is not None                 # the recorder ran in its own process ...
    wait_recorder_exit(rec)                # ... and outlived the bridge: read once it has written all
    tlog, = logdir.glob("*.tlog")
    rrd, = logdir.glob("*.rrd")
    wall, sim = _rrd_last(rrd)
    assert t_kill - wall <= 0.5, t_kill - wall                    # the recording, by the wall clock
    sim_at_kill = sim + (t_kill - wall)                           # real time at 1x: 1 s per s
    last, n = _tlog_last_sim(tlog)
    assert n > 100 and sim_at_kill - last <= 0.5, sim_at_kill - last
    t, pos = read_series(rrd, "plots/pos_ned_m")
    assert len(t) > 100 and np.all(np.isfinite(pos))


def test_kill9_fly_keeps_logs_to_half_a_second(tmp_path):
    p = subprocess.Popen(CMD + ["fly", "--realtime", "--log-dir", str(tmp_path)], env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t_kill, rec = _kill9_when_flying(p, tmp_path, min_bytes=30_000)
    finally:
        os.killpg(p.pid, signal.SIGKILL)          # its KK-2 too (same session)
    _check_kept(tmp_path, t_kill, rec)


def test_kill9_hil_keeps_logs_to_half_a_second(tmp_path):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    hil = subprocess.Popen(CMD + ["hil", "--profile", "kk2", "--link", f"udpin://127.0.0.1:{port}",
                                  "--log-dir", str(tmp_path)], env=ENV,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    kk = subprocess.Popen(CMD + ["kk2", "--link", f"udpout://127.0.0.1:{port}"], env=ENV,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t_kill, rec = _kill9_when_flying(hil, tmp_path, min_bytes=30_000)
    finally:
        for q in (hil, kk):
            try:
                os.killpg(q.pid, signal.SIGKILL)
            except ProcessLookupError:            # the KK-2 leaves by itself once the bridge is gone
                pass
            q.wait(10)
    _check_kept(tmp_path, t_kill, rec)


def _fsize_limit(n):
    def f():
        resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))
    return f


def test_disk_full_stops_the_flight_with_one_line_and_readable_logs(tmp_path):
    for extra, full, limit in (([], ".rrd", 1_500_000), (["--no-rerun"], ".tlog", 100_000)):
        d = tmp_path / (full[1:])
        p = subprocess.run(CMD + ["fly", "--log-dir", str(d), *extra], env=ENV, capture_output=True, text=True,
                           preexec_fn=_fsize_limit(limit), timeout=60)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.splitlines()
        assert len(lines) == 1, p.stderr                         # one line, naming the full file
        line = lines[0]
        assert line.startswith("xquad-hil: error: ") and full in line and "Traceback" not in p.stderr
        _, n = _tlog_last_sim(next(d.glob("*.tlog")))
        assert n > 100
        if full == ".rrd":
            t, _ = read_series(next(d.glob("*.rrd")), "plots/pos_ned_m")
            assert 0.2 < t[-1] < 20.0                                # some of the flight, not all
