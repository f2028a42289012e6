"""Run names are unique and their files exclusive: two runs never share or
overwrite a log."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from xquad_hil.config import data_path
from xquad_hil.errors import UserError
from xquad_hil.record.recording import read_series
from xquad_hil.runs import fresh_output, reserve_run


def test_same_millisecond_takes_the_next_name(tmp_path):
    now = 1_797_000_000.1234
    a, pa = reserve_run(tmp_path, "hover", now=now)
    b, pb = reserve_run(tmp_path, "hover", now=now)
    c, _ = reserve_run(tmp_path, "hover", (".tlog",), now=now)
    assert a.endswith(".123-hover") and b == a + "-2" and c == a + "-3"
    assert all(p.exists() and p.stat().st_size == 0 for p in (*pa.values(), *pb.values()))
    (tmp_path / f"{a}-4.rrd").write_text("someone else's")         # a clash on any one file
    d, _ = reserve_run(tmp_path, "hover", now=now)
    assert d == a + "-5" and (tmp_path / f"{a}-4.rrd").read_text() == "someone else's"
    assert not (tmp_path / f"{a}-4.tlog").exists()                 # the half-taken name was given back


def test_bad_log_dir_and_outputs(tmp_path):
    with pytest.raises(UserError, match="--log-dir /proc/nope"):
        reserve_run(Path("/proc/nope"), "x")
    (tmp_path / "f").write_text("x")
    with pytest.raises(UserError, match="exists"):
        fresh_output(tmp_path / "f")
    assert fresh_output(tmp_path / "f", force=True) == tmp_path / "f"
    with pytest.raises(UserError, match="does not exist"):
        fresh_output(tmp_path / "a" / "b.rrd")
    assert not (tmp_path / "a").exists()


def _hil_sensor_times(path):
    m = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := m.recv_match(type="HIL_SENSOR")) is not None:
        out.append(msg.time_usec)
    return np.array(out)


def test_two_flights_started_together_keep_their_own_logs(tmp_path):
    sc = tmp_path / "short.toml"
    text = data_path("scenarios", "hover").read_text().split("[expect]")[0]     # 1.5 s: not the whole hover
    sc.write_text(text.replace("duration_s = 20.0", "duration_s = 1.5"))
    logs = tmp_path / "logs"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    cmd = [sys.executable, "-m", "xquad_hil", "fly", "--scenario", str(sc), "--log-dir", str(logs), "--json"]
    ps = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
          for _ in range(2)]
    res = []
    for p in ps:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
        res.append(json.loads(out))
    assert res[0]["tlog"] != res[1]["tlog"] and res[0]["rrd"] != res[1]["rrd"]
    assert len(list(logs.iterdir())) == 4
    for s in res:
        t_us = _hil_sensor_times(s["tlog"])
        steps = s["exchanges"]
        assert steps == 600
        assert len(t_us) == steps                                  # this run's messages, all of them
        assert np.all(np.diff(t_us) == 2500)                       # one clock: nothing of the other run
        t, _ = read_series(s["rrd"], "plots/pos_ned_m")
        assert len(t) == steps and np.all(np.diff(t) > 0)
