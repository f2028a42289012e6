"""The controller slot through its front doors: `fly --controller ... --link direct|mem|udp`,
`xquad-hil controller`, the typed parameters, the shipped controllers' tracking figures
and bad controllers. Direct flights are fast (tens of times real time), so these are cheap."""
import math
import re
import textwrap

import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.cli import main
from xquad_hil.config import ConfigError
from xquad_hil.control import params as P
from xquad_hil.controllers import load
from xquad_hil.control.node import ControllerNode
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.hil import codec
from xquad_hil.hil.profiles import load_profile
from xquad_hil.record.recording import read_events, read_series
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.sensors import GpsSample, ImuSample
from xquad_hil.sim.simulator import Truth


def _rot_err(q1, q2) -> float:
    """Angle (rad) between two attitudes."""
    d = abs(sum(a * b for a, b in zip(q1, q2)))
    return 2 * math.acos(min(1.0, d))


# -- one rounding, two placements -------------------------------------------------------
def _roundtrip(msg):
    """A message packed to bytes and parsed back, as the other end of a link gets it."""
    m = mavlink.MAVLink(None, 1, 1)
    m.robust_parsing = True
    return m.parse_char(msg.pack(mavlink.MAVLink(None, 1, 1)))


def test_wire_values_are_what_the_bytes_carry():
    imu = ImuSample(0.1, (0.123456789, -9.81234567, 0.3), (0.0101, -0.2, 1e-5), (0.2, 0.01, 0.43),
                    1013.2512345, 19.87654, 488.123456)
    got = _roundtrip(codec.hil_sensor(123, imu))
    assert codec.hil_sensor_wire(got) == codec.imu_wire(imu)           # bit for bit
    assert codec.imu_wire(imu)[0] != imu.accel_frd_m_s2[0]              # and it is float32, not the float
    gps = GpsSample(0.0, 47.3977421234, 8.5455941234, 490.1234, (1.234, -0.567, 0.0891), 0.3, 0.5, 3, 10)
    assert codec.hil_gps_wire(_roundtrip(codec.hil_gps(1, gps))) == codec.gps_wire(gps)
    tr = Truth(0.0, (1.23456789, -2.3456789, -3.456789), (0.1, 0.2, -0.3), (0.9, 0.1, -0.3, 0.3),
               (0.01, -0.02, 0.03), (0, 0, -9.8), 0, 0, 0, (0,) * 4, (0, 0, 0), False, False)
    assert codec.odometry_wire(_roundtrip(codec.odometry(1, codec.state_wire(tr)))) == codec.state_wire(tr)
    from xquad_hil.control.api import Reference
    ref = Reference((1.1111111, 2.2, -3.3), (0.1, 0.2, 0.3), (0.01, 0.02, 0.03), 0.5, 0.05)
    back = _roundtrip(codec.position_target(1, 1, codec.reference_wire(ref)))
    assert codec.position_target_wire(back) == codec.reference_wire(ref)
    assert codec.position_target_wire(_roundtrip(codec.position_target(1, 1, None))) is None


def test_direct_and_mem_fly_the_same_flight(logdir):
    """A 10 s step scenario, the same controller direct and behind MAVLink in process."""
    for ctrl, scenario in (("pid", "step"), ("kk2", "roll-step")):
        a = fly(FlightSpec.of(scenario, ctrl, link="direct", log_dir=None, duration_s=10.0, seed=2))
        b = fly(FlightSpec.of(scenario, ctrl, link="mem", log_dir=logdir, recorder=False, duration_s=10.0, seed=2))
        ta, tb = a["final_truth"], b["final_truth"]
        assert ta.t_s == tb.t_s == pytest.approx(10.0)
        assert math.dist(ta.pos_ned_m, tb.pos_ned_m) < 1e-3, (ctrl, ta.pos_ned_m, tb.pos_ned_m)
        assert _rot_err(ta.q_ned_frd, tb.q_ned_frd) < 1e-3
        assert a["events"] == [e for e in b["events"] if " handshake: " not in e]   # the link's own
        assert a["tlog"] is None and b["tlog"]                          # nothing crossed a wire
        assert math.dist(ta.pos_ned_m, (0, 0, 0)) > 1.0                 # it flew (not both on the ground)


# -- shipped controllers: figures a broken controller misses -------------------------------
def test_pid_holds_a_hover_on_its_sensors():
    s = fly(FlightSpec.of("hover", "pid", link="direct", log_dir=None))
    assert s["observes"] == "sensors" and not s["crashed"] and s["landed"]
    assert s["max_altitude_m"] == pytest.approx(2.0, abs=0.08)
    assert s["tracking"]["rms_pos_err_m"] < 0.05, s["tracking"]


@pytest.mark.parametrize("ctrl", ["pid", "lqr", "se3"])
def test_a_1_m_step_settles_within_3_s_under_20_percent(ctrl):
    t = fly(FlightSpec.of("step", ctrl, link="direct", log_dir=None))["tracking"]
    assert t["settling_s"] is not None and t["settling_s"] < 3.0, t
    assert t["overshoot_pct"] < 20.0, t


def test_se3_tracks_the_circle_truth_fed(logdir, tmp_path, capsys):
    # the shipped circle cut to 22 s: past half a lap (north -4 m) and a quarter (east 2 m)
    from xquad_hil.config import data_path
    circle = tmp_path / "circle.toml"
    circle.write_text(data_path("scenarios", "circle").read_text().replace("duration_s = 40.0", "duration_s = 22.0"))
    assert main(["fly", "--scenario", str(circle), "--link", "direct", "--log-dir", str(logdir), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "(se3, truth-fed, direct" in out                              # said in the summary
    rrd = next(logdir.glob("*circle.rrd"))
    t, ref = read_series(rrd, "plots/tracking/ref_pos_ned_m")
    _, pos = read_series(rrd, "plots/tracking/pos_ned_m")
    on = t > 8.0
    assert ref[on, 1].max() > 1.9 and ref[on, 0].min() < -3.9           # the reference is the circle
    err = ((pos[on] - ref[on]) ** 2).sum(axis=1) ** 0.5
    assert err.mean() < 0.15 and math.sqrt((err ** 2).mean()) < 0.15
    from xquad_hil.record.recording import read_chunks
    meta = [c for c in read_chunks(rrd) if c.entity_path == "/meta"][0].to_record_batch().to_pylist()
    assert "**observes**: truth" in str(meta)                            # stored in the recording
    _, thrust = read_series(rrd, "plots/ctrl/thrust_n")                 # its telemetry, by name
    assert thrust.mean() == pytest.approx(1.1 * 9.80665, rel=0.05)
    from xquad_hil.record.figures import figures
    files = figures(rrd, logdir / "figs")
    assert logdir / "figs" / "tracking_position.png" in files
    csv_rows = (logdir / "figs" / "tracking_position.csv").read_text().splitlines()
    assert csv_rows[0] == "sim_time_s,ref_north_m,ref_east_m,ref_down_m,north_m,east_m,down_m"


# -- parameters: one dataclass, TOML, --param, MAVLink ------------------------------------
def test_parameters_strict_from_file_and_options(tmp_path, capsys):
    f = tmp_path / "pid.toml"
    f.write_text("kp_pos = 1.2\nkp_vel = 3\n")
    p = load("pid", f, [("kp_vel", 2.5)]).params
    assert (p.kp_pos, p.kp_vel) == (1.2, 2.5)
    for text, key in (("kp_pos = 1.2\nkp_poss = 1\n", "kp_poss: unknown"), ('kp_pos = "x"', "kp_pos: expected"),
                      ("kp_pos = 99.0", "kp_pos: must be in [0, 10]")):
        f.write_text(text)
        with pytest.raises(ConfigError, match=re.escape(key)) as e:
            load("pid", f)
        assert str(f) in str(e.value)
    for arg, what in (("kp_rol=1", "kp_rol: unknown"), ("kp_pos=-1", "must be in"), ("kp_pos", "NAME=VALUE"),
                      ("kp_pos=fast", "must be a number")):
        assert main(["fly", "--link", "direct", "--controller", "pid", "--param", arg, "--log-dir",
                     str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err


def test_parameters_are_mavlink_parameters():
    af = load_airframe("paper-x")
    node = ControllerNode(load("pid").new(af, 400.0), af, load_profile("controller"))
    names = [m.param_id for m in node.handle(mavlink.MAVLink_param_request_list_message(1, 1))]
    assert names == [s.name for s in P.specs(type(node.controller.params))] and "kp_pos" in names
    r = node.handle(mavlink.MAVLink_param_set_message(1, 1, b"kp_pos", 1.5, mavlink.MAV_PARAM_TYPE_REAL32))
    assert r[0].get_type() == "PARAM_VALUE" and r[0].param_value == 1.5
    assert node.controller.params.kp_pos == 1.5
    r = node.handle(mavlink.MAVLink_param_set_message(1, 1, b"kp_pos", 50.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert r[0].get_type() == "STATUSTEXT" and node.controller.params.kp_pos == 1.5   # out of range


# -- a user's controller: a file, over a link, and when it goes wrong ------------------------
MINE = '''
from dataclasses import dataclass
from xquad_hil.control.api import Command, Controller
from xquad_hil.control.mixing import Allocation
from xquad_hil.control.params import param


@dataclass(frozen=True)
class Params:
    kp: float = param(2.0, min=0.0, max=20.0, unit="1/s^2")
    fail_at_s: float = param(-1.0)


class Climb(Controller):
    """Holds the reference's height with thrust alone (truth-fed)."""
    Params = Params
    observes = "truth"

    def __init__(self, airframe, rate_hz, params):
        super().__init__(airframe, rate_hz, params)
        self.alloc, self.m = Allocation(airframe), airframe.mass_kg

    def update(self, inp):
        if inp.ref is None:
            return Command([0.0] * 4, armed=False)
        if 0 <= self.params.fail_at_s <= inp.t_s:
            BROKEN
        s, r, p = inp.truth, inp.ref, self.params
        a = p.kp * (s.pos_ned_m[2] - r.pos_ned_m[2]) + 2.0 * p.kp ** 0.5 * s.vel_ned_m_s[2]
        return Command(self.alloc.commands(self.m * (9.81 + a), 0.0, 0.0, 0.0), telemetry={"a": a})
'''


def _mine(tmp_path, body=MINE) -> str:
    f = tmp_path / "mine.py"
    f.write_text(textwrap.dedent(body))
    return f"{f}:Climb"


def test_a_controller_in_a_file_flies_over_udp(tmp_path, logdir):
    """`fly --link udp` serves it with `xquad-hil controller` in its own process."""
    s = fly(FlightSpec.of("hover", _mine(tmp_path), link="udp", log_dir=logdir, duration_s=8.0, params={"kp": 4.0}))
    assert s["observes"] == "truth" and not s["crashed"]
    t, a = read_series(s["rrd"], "plots/ctrl/a")                      # its telemetry, over the link
    assert len(t) > 1000 and abs(a[t > 7.0]).max() < 0.5
    assert s["max_altitude_m"] == pytest.approx(2.0, abs=0.1)
    d = fly(FlightSpec.of("hover", _mine(tmp_path), link="direct", log_dir=None, duration_s=8.0, params={"kp": 4.0}))
    assert math.dist(s["final_truth"].pos_ned_m, d["final_truth"].pos_ned_m) < 1e-3


@pytest.mark.parametrize("edit, what", [
    ("fail_at_s: float = param(-1.0)", "mine.py:27: NameError: name 'BROKEN' is not defined"),
    ("return Command(self.alloc.commands(self.m * (9.81 + a), 0.0, 0.0, 0.0), telemetry={\"a\": a})",
     "returned nan for rotor 1"),
    ("return Command(self.alloc.commands(self.m * (9.81 + a), 0.0, 0.0, 0.0), telemetry={\"a\": a})",
     "returned 3 rotor commands, the airframe has 4"),
], ids=["raises", "nan", "rotor-count"])
def test_a_bad_controller_ends_in_a_failsafe_with_its_file_and_line(tmp_path, logdir, capsys, edit, what):
    body = MINE
    if "BROKEN" in what:
        body = body.replace(edit, "fail_at_s: float = param(3.0)")
    elif "nan" in what:
        body = body.replace(edit, "return Command([float('nan')] * 4) if inp.t_s > 3 else " + edit.split("return ")[1])
    else:
        body = body.replace(edit, "return Command([0.5] * 3) if inp.t_s > 3 else " + edit.split("return ")[1])
    spec = _mine(tmp_path, body)
    code = main(["fly", "--scenario", "hover", "--controller", spec, "--link", "direct", "--log-dir",
                 str(logdir), "--quiet"])
    out, err = capsys.readouterr()
    assert code == 1
    first = err.splitlines()[0]
    assert first.startswith("xquad-hil: error: controller ") and what in first and "mine.py:" in first, err
    if "BROKEN" in what:
        assert 'File "' in err and "mine.py\", line 27, in update" in err       # the user's traceback
        assert "xquad_hil/control/slot.py" not in err                          # not our frames
    assert f"controller: controller fault: {first.split('error: ', 1)[1]}" in out   # whole, as over a link
    assert "disarm: controller disarmed" in out
    ev = read_events(next(logdir.glob("*.rrd")))                               # closed and complete
    assert any("controller fault" in e for e in ev)
    if "BROKEN" not in what:
        return
    s = fly(FlightSpec.of("hover", spec, link="mem", log_dir=logdir, recorder=False, duration_s=5.0))   # over MAVLink too
    assert s["controller_fault"] and what in s["controller_fault"]
    assert any("disarm" in e for e in s["events"]) and not s["armed_at_end"]   # motors stopped


def test_a_controller_that_cannot_be_imported(tmp_path, capsys):
    f = tmp_path / "bad.py"
    f.write_text("import math\n\ndef helper(:\n    pass\n")
    assert main(["fly", "--controller", f"{f}:X", "--link", "direct", "--log-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"xquad-hil: error: controller {f}:X: import failed: {f}:3: SyntaxError")
    f.write_text("import math\nraise RuntimeError('no license')\n")
    assert main(["controller", f"{f}:X", "--link", "udpout://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert f"{f}:2: RuntimeError: no license" in err.splitlines()[0] and "Traceback" in err
    for spec, what in ((f"{tmp_path}/nope.py:X", "file not found"), ("no_such_mod:X", "no module named"),
                       ("pid2", "expected kk2, none, pid")):
        assert main(["fly", "--controller", spec, "--link", "direct", "--log-dir", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err


def test_the_documented_controller_flies(tmp_path):
    """docs/controllers.md's complete controller, as printed there."""
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[2] / "docs" / "controllers.md").read_text()
    code = doc.split("```python\n", 1)[1].split("```", 1)[0]
    assert 25 <= len([ln for ln in code.splitlines() if ln.strip()]) <= 40
    (tmp_path / "my_pd.py").write_text(code)
    s = fly(FlightSpec.of("circle", f"{tmp_path / 'my_pd.py'}:Pd", link="direct", log_dir=None, duration_s=20.0, params={"kp": 2.0}))
    assert s["observes"] == "truth" and s["tracking"]["rms_pos_err_m"] < 0.05, s["tracking"]


def test_the_documented_sensor_fed_controller_climbs_to_hover_s_height(tmp_path):
    """docs/controllers.md's sensor-fed controller, as printed there: up to hover's 2 m (reached
    at about 5.3 s) on its barometer and GPS, level."""
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[2] / "docs" / "controllers.md").read_text()
    code = doc.split("```python\n")[2].split("```", 1)[0]
    (tmp_path / "my_sensed.py").write_text(code)
    s = fly(FlightSpec.of("hover", f"{tmp_path / 'my_sensed.py'}:Sensed", link="direct", log_dir=None, duration_s=7.0))
    assert s["observes"] == "sensors" and not s["crashed"] and s["max_tilt_deg"] < 2.0
    assert abs(s["final_truth"].pos_ned_m[2] + 2.0) < 0.15 and s["max_altitude_m"] < 2.2


SLOW = '''
import time
from xquad_hil.control.api import Command, Controller


class Slow(Controller):
    """Hovers in place on the ground, but every 100th loop takes 10 ms (the period is 2.5)."""
    def __init__(self, airframe, rate_hz, params):
        super().__init__(airframe, rate_hz, params)
        self.n = 0

    def update(self, inp):
        self.n += 1
        if self.n % 100 == 0:
            time.sleep(0.01)
        return Command([0.1 if self.n % 100 == 0 else 0.0] * 4)
'''


def test_late_loops_are_counted_and_in_real_time_dropped(tmp_path):
    f = tmp_path / "slow.py"
    f.write_text(SLOW)
    lock = fly(FlightSpec.of("hover", f"{f}:Slow", link="direct", log_dir=None, duration_s=1.0))
    paced = fly(FlightSpec.of("hover", f"{f}:Slow", link="direct", log_dir=None, duration_s=1.0, realtime=True))
    # the four slow loops at least (on a loaded machine an ordinary loop may be late too)
    assert lock["controller_late_loops"] >= 4 and paced["controller_late_loops"] >= 4
    # lockstep waits for every answer; real time drops each late one, as a board would
    assert lock["dropped_answers"] == 0 and paced["dropped_answers"] == paced["controller_late_loops"]
    assert max(lock["final_truth"].rotor_speed_rad_s) > 0     # the late answers spun the rotors
    assert max(paced["final_truth"].rotor_speed_rad_s) == 0   # dropped: they never reached them
