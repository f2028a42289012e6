"""The recorder in its own process: the same recording as in process, and nothing lost
when the bridge is killed (the child writes what it got)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from procs import recorder_of, wait_recorder_exit
from xquad_hil import Simulator, load_airframe
from xquad_hil.hil.health import Counters
from xquad_hil.hil.node import StepSample
from xquad_hil.record.process import BATCH_S, RecorderProcess
from xquad_hil.record.recording import Recorder, read_chunks, read_events, read_series

ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))


def test_the_recorders_process_writes_what_the_in_process_recorder_writes(tmp_path):
    af = load_airframe()
    sim = Simulator(af, seed=3)
    here = Recorder(tmp_path / "here.rrd", af, meta={"t": 1})
    there = RecorderProcess(tmp_path / "there.rrd", af, meta={"t": 1})
    events = []
    for k in range(1500):
        u = 0.6 + 0.02 * np.sin(k / 40)
        cmd = [af.throttle_to_speed(v) for v in (u, u + 0.01, u, u - 0.01)]
        sim.step(0.004, cmd)
        if k in (10, 1400):
            events.append((sim.t, "arm", f"event at step {k}"))
        s = StepSample(sim.truth, sim.imu, tuple(cmd), None, None, Counters(), 0.0, 0, k * 0.004, events)
        here.step(s)
        there.step(s)
        if k % 100 == 0:
            there.series("plots/px4/error_m", sim.t, [0.1 * k, 0.0])
    here.close()
    there.close()
    for ent in ("plots/pos_ned_m", "plots/attitude_deg", "plots/rotor_speed_rad_s", "plots/altitude_m"):
        t1, v1 = read_series(tmp_path / "here.rrd", ent)
        t2, v2 = read_series(tmp_path / "there.rrd", ent)
        assert len(t1) >= 1500 // 8 and np.array_equal(t1, t2) and np.array_equal(v1, v2), ent
    assert read_events(tmp_path / "here.rrd") == read_events(tmp_path / "there.rrd")
    t, e = read_series(tmp_path / "there.rrd", "plots/px4/error_m")
    assert len(t) == 15 and e[-1, 0] == 140.0


def test_kill9_of_the_bridge_alone_loses_only_the_last_batch(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "xquad_hil", "fly", "--realtime", "--log-dir", str(tmp_path)],
                         env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        rec = None
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:          # flying, and the recorder has written a block
            rec = rec or recorder_of(p.pid)
            rrd = list(tmp_path.glob("*.rrd"))
            if rec and rrd and rrd[0].stat().st_size > 200_000:
                break
            time.sleep(0.05)
        assert rec is not None
        time.sleep(0.3)
        t_kill = time.time()
        os.kill(p.pid, signal.SIGKILL)             # the bridge only: its recorder sees the pipe close
        p.wait(10)
        wait_recorder_exit(rec)
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)       # the KK-2, if still there
        except ProcessLookupError:
            pass
    rrd, = tmp_path.glob("*.rrd")
    last_wall = 0.0
    for ch in read_chunks(rrd):
        rb = ch.to_record_batch()
        if "wall_time" in rb.schema.names:
            last_wall = max(last_wall, rb.column(rb.schema.names.index("wall_time")).cast("int64").to_numpy().max() * 1e-9)
    # rows reach the recorder every BATCH_S of wall time; the slow rows that carry wall time
    # are every 8th step (20 ms at 400 Hz)
    assert 0.0 <= t_kill - last_wall <= BATCH_S + 0.05, t_kill - last_wall
