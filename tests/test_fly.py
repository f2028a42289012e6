"""The whole loop without hardware: bridge + emulated KK-2, in process (mem://, the same
flight bit for bit) or in its own process over real links."""
import math

import numpy as np
import pytest
from pymavlink import mavutil

from xquad_hil.config import data_path
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.record.recording import read_events, read_series


def _fly(logdir, scenario="hover", link="mem", **kw):
    """A flight; in process over mem:// unless the test is about a link (it flies the same)."""
    s = fly(FlightSpec.of(scenario, log_dir=logdir, link=link, **kw))
    assert s["sim_duration_s"] > 0
    return s


def _window(t, v, a, b):
    m = (t >= a) & (t <= b)
    return v[m]


def _tlog_types(path):
    mlog = mavutil.mavlink_connection(str(path))
    out = {}
    while (m := mlog.recv_match()) is not None:
        out.setdefault(m.get_type(), []).append(m)
    return out


@pytest.mark.parametrize("link", ["udp", "mem"])
def test_default_hover_flight_and_logs(logdir, link):
    s = _fly(logdir, link=link)
    assert s["sim_duration_s"] == pytest.approx(20.0)
    assert 1.7 < s["max_altitude_m"] < 2.3
    assert s["landed"] and not s["crashed"] and not s["armed_at_end"]
    assert s["max_tilt_deg"] < 10
    assert s["link_stats"]["bad_frames"] == 0 and s["link_stats"]["lockstep_timeouts"] == 0
    types = _tlog_types(s["tlog"])
    assert len(types["HIL_SENSOR"]) == 8000 and len(types["HIL_ACTUATOR_CONTROLS"]) >= 7999
    assert "HIL_RC_INPUTS_RAW" in types and "HIL_GPS" in types
    t, pos = read_series(s["rrd"], "plots/pos_ned_m")                 # every step
    assert len(t) == 8000 and -pos[:, 2].min() == pytest.approx(s["max_altitude_m"], abs=1e-3)
    t, alt = read_series(s["rrd"], "plots/altitude_m")                # every 8th step
    assert 990 <= len(t) <= 1010 and alt.max() == pytest.approx(s["max_altitude_m"], abs=0.01)
    ev = read_events(s["rrd"])
    assert any("armed" in e for e in ev) and any("disarm" in e for e in ev)


def test_serial_link_carries_the_loop(logdir):
    s = _fly(logdir, link="serial", duration_s=1.0, recorder=False)     # a pty pair: only the link
    assert s["exchanges"] >= 400 and s["link_stats"]["bad_frames"] == 0
    assert s["link_stats"]["lockstep_timeouts"] == 0


def _messages(path):
    """Decoded messages per type, time stamps relative to the run's first sensor step
    (the epoch is the wall clock); heartbeats left out (the bridge's are wall-clock timed)."""
    out, t0 = {}, None
    for typ, msgs in _tlog_types(path).items():
        if typ == "HEARTBEAT":
            continue
        for m in msgs:
            d = m.to_dict()
            for k in ("time_usec", "time_unix_usec"):
                if k in d:
                    if t0 is None and typ == "HIL_SENSOR":
                        t0 = d["time_usec"]
            out.setdefault(typ, []).append(d)
    for msgs in out.values():
        for d in msgs:
            for k in ("time_usec", "time_unix_usec"):
                if k in d:
                    d[k] -= t0
    return out


def test_mem_link_flies_exactly_as_udp(logdir):
    a = _fly(logdir, "roll-step", seed=3, link="mem", duration_s=3.0, recorder=False)
    b = _fly(logdir, "roll-step", seed=3, link="udp", duration_s=3.0, recorder=False)
    assert a["final_truth"] == b["final_truth"]                       # bit for bit
    ma, mb = _messages(a["tlog"]), _messages(b["tlog"])
    assert set(ma) == set(mb) and len(ma["HIL_SENSOR"]) == 1200
    for typ in ma:
        assert ma[typ] == mb[typ], typ


def test_open_loop_ideal_only_climbs_and_disturbed_diverges(logdir, tmp_path):
    text = data_path("scenarios", "open-loop").read_text()
    ideal = tmp_path / "ideal.toml"
    ideal.write_text(text.replace("[disturbance]\nthrust_mismatch = [1.0, 1.005, 1.0, 1.0]", ""))
    s = _fly(logdir, ideal)
    t, pos = read_series(s["rrd"], "plots/pos_ned_m")
    assert np.abs(pos[:, :2]).max() < 1e-9          # no x/y motion at all
    assert pos[-1, 2] < -5                          # climbed
    assert s["max_tilt_deg"] < 1e-6
    s = _fly(logdir, "open-loop")
    t, att = read_series(s["rrd"], "plots/attitude_deg")
    tilt = np.degrees(np.arccos(np.cos(np.radians(att[:, 0])) * np.cos(np.radians(att[:, 1]))))
    over = t[tilt > 60]
    assert len(over) and over[0] < 1.5 + 4.0       # tipped past 60 deg within 4 s of throttle-up


@pytest.mark.parametrize("scenario, axis, drift_axis, drift_sign", [
    ("roll-step", 0, 1, +1),       # roll right -> east (+y)
    ("pitch-step", 1, 0, -1),      # nose up -> south (-x)
])
def test_angle_steps_settle_and_drift(logdir, scenario, axis, drift_axis, drift_sign):
    s = _fly(logdir, scenario)
    t, att = read_series(s["rrd"], "plots/attitude_deg")
    _, pos = read_series(s["rrd"], "plots/pos_ned_m")
    cmd = 0.2222 * 45.0
    settled = _window(t, att[:, axis], 5.0 + 1.5, 8.0)
    assert np.all(np.abs(settled - cmd) < 0.1 * cmd), (settled.min(), settled.max())
    before = _window(t, att[:, axis], 4.0, 5.0)
    assert np.all(np.abs(before) < 1.0)
    d = pos[:, drift_axis]
    assert drift_sign * (_window(t, d, 8.0, 8.0 + 0.01)[0] - _window(t, d, 5.0, 5.01)[0]) > 1.0
    assert not s["crashed"]


def test_yaw_step_follows_rate(logdir):
    s = _fly(logdir, "yaw-step")
    t, rates = read_series(s["rrd"], "plots/rates_frd_rad_s")
    r = np.degrees(_window(t, rates[:, 2], 6.0, 8.0))
    assert np.all(np.abs(r - 50.0) < 5.0), (r.min(), r.max())
    t, att = read_series(s["rrd"], "plots/attitude_deg")
    yaw = np.unwrap(np.radians(att[:, 2]))
    assert math.degrees(_window(t, yaw, 7.99, 8.0)[0] - _window(t, yaw, 5.0, 5.01)[0]) > 120


def test_sticks_3d_path(logdir):
    s = _fly(logdir, "sticks-3d")
    _, pos = read_series(s["rrd"], "plots/pos_ned_m")
    extent = pos.max(axis=0) - pos.min(axis=0)
    assert np.all(extent > 1.0), extent
    assert not s["crashed"]


def _scenario(tmp_path, body, duration=6.0):
    p = tmp_path / "s.toml"
    p.write_text(f'name = "t"\nduration_s = {duration}\ncontroller = "kk2"\nself_level = true\n'
                 '[altitude_hold]\nkp_1_s = 1.0\nmax_rate_m_s = 1.0\nkv = 0.15\nki = 0.05\n' + body)
    return p


def test_arming_refused_off_idle_and_receiver_loss(logdir, tmp_path):
    p = _scenario(tmp_path, "[[step]]\nt_s = 0.0\nthrottle = 0.3\nyaw = 1.0\n"
                  "[[step]]\nt_s = 2.0\nthrottle = 0.0\nyaw = 0.0\n", 3.0)
    s = _fly(logdir, p)
    assert any("arming refused: throttle not at idle" in e for e in s["events"])
    assert not any(": armed" in e for e in s["events"])
    types = _tlog_types(s["tlog"])
    assert any(m.text.startswith("arming refused") for m in types["STATUSTEXT"])
    p = _scenario(tmp_path, "[[step]]\nt_s = 0.0\ngesture = \"arm\"\n"
                  "[[step]]\nt_s = 1.5\nthrottle = \"hold\"\ntarget_down_m = -3.0\n"
                  "[[step]]\nt_s = 5.0\nrc_lost = true\n", 7.0)
    s = _fly(logdir, p)
    t, cmd = read_series(s["rrd"], "plots/rotor_cmd_rad_s")
    assert cmd[(t > 4.0) & (t < 5.0)].min() > 0                    # flying
    assert np.all(cmd[t > 5.0 + 0.6 + 0.05] == 0)                   # lost 0.6 s later: stopped
    assert any("receiver signal lost" in e for e in s["events"])
    assert s["landed"]


def test_param_set_roll_p_zero_loses_roll_stabilisation(logdir, tmp_path):
    body = ("[[step]]\nt_s = 0.0\ngesture = \"arm\"\n[[step]]\nt_s = 1.5\nthrottle = \"hold\"\n"
            "target_down_m = -3.0\n")
    base = _fly(logdir, _scenario(tmp_path, body, 8.0), controller="kk2")
    p = _scenario(tmp_path, body + "[[param]]\nt_s = 3.0\nname = \"ROLL_P\"\nvalue = 0.0\n"
                  "[[param]]\nt_s = 3.0\nname = \"SL_ON\"\nvalue = 0.0\n", 8.0)
    s = _fly(logdir, p)
    echoes = [m for m in _tlog_types(s["tlog"])["PARAM_VALUE"] if m.param_id == "ROLL_P"]
    assert echoes and echoes[0].param_value == 0.0
    t0, a0 = read_series(base["rrd"], "plots/attitude_deg")
    t1, a1 = read_series(s["rrd"], "plots/attitude_deg")
    assert np.abs(_window(t0, a0[:, 0], 3, 8)).max() < 2.0
    assert np.abs(_window(t1, a1[:, 0], 3, 8)).max() > 3 * np.abs(_window(t0, a0[:, 0], 3, 8)).max()


def test_same_seed_same_log(logdir):
    a = _fly(logdir, "roll-step", seed=5, link="tcp", duration_s=2.0)
    b = _fly(logdir, "roll-step", seed=5, link="tcp", duration_s=2.0)
    for ent in ("plots/pos_ned_m", "plots/attitude_deg", "plots/rotor_cmd_rad_s"):
        ta, va = read_series(a["rrd"], ent)
        tb, vb = read_series(b["rrd"], ent)
        assert np.array_equal(ta, tb) and np.array_equal(va, vb)


def test_joystick_without_pygame_says_how_to_get_it(logdir, capsys):
    try:                                       # pygame is an optional extra, absent in CI
        import pygame  # noqa: F401
        pytest.skip("pygame installed: a real joystick would be needed")
    except ImportError:
        pass
    from xquad_hil.cli import main
    assert main(["fly", "--joystick", "--log-dir", str(logdir)]) == 2
    err = capsys.readouterr().err
    assert "pip install '.[joystick]'" in err and err.count("\n") == 1
    assert main(["fly", "--joystick", "a,b", "--log-dir", str(logdir)]) == 2
    assert "expected axis numbers" in capsys.readouterr().err
    assert not list(logdir.iterdir())          # nothing written


@pytest.mark.parametrize("edit, key", [
    (lambda s: s.replace('controller = "kk2"', 'controller = "apm"'), "controller"),
    (lambda s: s.replace("duration_s = 20.0\n", ""), "duration_s"),
    (lambda s: "wind = 3\n" + s, "wind"),
    (lambda s: s.replace("t_s = 11.0", "t_s = 0.5"), "step"),
    (lambda s: s.replace('throttle = "hold"', "throttle = 2.0"), "step[1].throttle"),
])
def test_bad_scenario_files(tmp_path, edit, key):
    from xquad_hil.config import ConfigError
    from xquad_hil.pilot import load_scenario
    p = tmp_path / "bad.toml"
    p.write_text(edit(data_path("scenarios", "hover").read_text()))
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert f"bad.toml: {key}: " in str(e.value) and "\n" not in str(e.value)


def test_bad_kk2_settings(tmp_path):
    from xquad_hil.config import ConfigError
    from xquad_hil.kk2.node import settings_from_profile
    with pytest.raises(ConfigError, match=r"k.toml: controller.ROLL_Q: unknown key"):
        settings_from_profile({"ROLL_Q": 1}, "k.toml")
    with pytest.raises(ConfigError, match=r"k.toml: controller.ROLL_P: expected a number"):
        settings_from_profile({"ROLL_P": "high"}, "k.toml")
    with pytest.raises(ConfigError, match=r"k.toml: controller.mixer\[0\].rudder: missing key"):
        settings_from_profile({"mixer": [{"throttle": 100, "aileron": 0, "elevator": 0}]}, "k.toml")
