"""A real, unmodified ArduCopter SITL flown by xquad-hil, beside ArduPilot's own built-in
multicopter physics on the same build and the same script (issue 23).

Runs when ARDUPILOT_ROOT points at an ArduPilot tree with build/sitl/bin/arducopter; skips
otherwise (CI has no ArduPilot). One flight per simulator, shared by the tests: ready, 10 s on
the ground, GUIDED, arm, take off to 2.5 m, hover 10 s, LAND; then an AUTO mission of three
waypoints ending in RTL. xquad-hil flies with the parameters `ardupilot-params` derives;
the built-in model (`--model quad`) with copter.parm as ArduPilot's autotest does. Instance 1
(udp 9012, tcp 5770/5772). Figures are printed (pytest -s) for the closing note.
"""
import tempfile
from pathlib import Path

import pytest

import ardupilot_flight as af
from peers import PEERS, one_peer_at_a_time

ROOT = af.ardupilot_root()
pytestmark = [pytest.mark.skipif(ROOT is None, reason="ARDUPILOT_ROOT not set to a built ArduPilot tree"), PEERS]


def _fly(sim, **kw):
    work = Path(tempfile.mkdtemp(prefix=f"ardupilot-test-{sim}-"))
    res = af.run(sim, ROOT, work, **kw)
    res["work"] = work
    print(f"\n{sim} {kw}: " + ", ".join(f"{k} {res[k]:.4f}" for k in af.SUMMARY
                                         if isinstance(res.get(k), float)))
    print(f"{sim} waypoint passes: {res.get('waypoint_pass_error_m')}")
    return res


@pytest.fixture(scope="module")
def xq():
    return _fly("xquad", record=True)


@pytest.fixture(scope="module")
def builtin():
    return _fly("builtin")


def test_builtin_without_rotor_drag_loads_a_frame_with_no_momentum_drag(tmp_path):
    # the diagnostic variant (docs/ardupilot.md): arducopter loads the frame file and its model's
    # momentum drag coefficient (what it suggests for EK3_DRAG_MCOEF) becomes 0; the quadratic
    # body drag takes the reference flight's drag (its EK3_DRAG_BCOEF falls from 17.2 kg/m^2)
    import re
    import selectors
    import subprocess
    import time
    model, extra = af.builtin_model("builtin-no-rotor-drag", tmp_path)
    assert extra == []
    p = subprocess.Popen([str(ROOT / "build/sitl/bin/arducopter"), "--model", model, "-w", "-I9"],
                         cwd=tmp_path / "ap", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out, deadline = b"", time.monotonic() + 30.0    # it prints its frame before waiting for a GCS
    try:
        with selectors.DefaultSelector() as sel:
            sel.register(p.stdout, selectors.EVENT_READ)
            while b"Waiting for connection" not in out and time.monotonic() < deadline:
                if sel.select(max(0.0, deadline - time.monotonic())):
                    chunk = p.stdout.read1(4096)
                    if not chunk:
                        break
                    out += chunk
    finally:
        p.terminate()
        p.wait(10)
    text = out.decode(errors="replace")
    assert "Loaded model params from no-rotor-drag.json" in text, text
    found = re.search(r"EK3_DRAG_BCOEF_\* = ([\d.]+), EK3_DRAG_MCOEF = ([\d.]+)", text)
    assert found, text
    b, m = map(float, found.groups())
    assert m == 0.0 and 0 < b < 17.0


def test_arm_take_off_hover_land(xq):
    assert xq["armed"] and xq["takeoff_ack"] == 0 and xq["landed_disarmed"]
    assert xq["FRAME_TYPE"] == 1 and xq["MOT_THST_HOVER"] == pytest.approx(0.332, abs=1e-3)
    assert xq["INS_GYROFFS_X"] not in (None, 0.0)          # calibrated at boot, as the built-in's are
    assert abs(xq["hover_height_mean_m"] - 2.5) <= 0.1


def test_mission_and_return_to_launch(xq):
    assert xq["mission_uploaded"] and xq["mission_armed"] and xq["mission_landed_disarmed"]
    assert {2, 3, 4} <= set(xq["waypoints_reached"])
    assert xq["rtl_land_from_home_truth_m"] <= 1.0


def test_lockstep_kept_and_the_wire_clean(xq):
    import re
    out = xq["xquad_out"]
    assert "0 repeated frames, 0 bad packets, 0 restarts" in out, out
    # at most the one at the end: ArduPilot is stopped first, then xquad-hil
    assert int(re.search(r"(\d+) lockstep timeouts", out).group(1)) <= 1, out
    assert 0.9 <= xq["hover_sim_per_wall"] <= 1.1          # --speedup 1 paces it, we follow


def test_estimate_recorded_beside_the_truth(xq):
    from xquad_hil.record.recording import read_series
    rrd = sorted((xq["work"] / "logs").glob("*.rrd"))[-1]
    _, err = read_series(rrd, "plots/ardupilot/error_m")
    assert len(err) > 1000
    assert max(e[0] for e in err[-200:]) <= 1.0             # on the ground after RTL


# -- as good as ArduPilot's own simulator ----------------------------------------------------
# 9 and 12 flights (docs/ardupilot.md): xquad-hil's figure first, the built-in's second.
@pytest.mark.parametrize("figure", ["hover_height_error_m", "hover_height_sd_m",
                                    "rtl_land_from_home_truth_m", "mission_track_error_max_m"])
def test_matches_or_beats_the_builtin_model(xq, builtin, figure):
    a, b = abs(xq[figure]), abs(builtin[figure])
    assert a <= b, f"{figure}: xquad-hil {a:.4f}, built-in {b:.4f}"


def test_ready_time_is_the_builtins(xq, builtin):
    # ArduPilot's own boot in both (gyro calibration, EKF alignment, GPS): 41.44-41.53 s with ours,
    # 41.43-41.52 with its own; the script sees readiness in status messages that come at 10 Hz
    assert abs(xq["ready_after_s"] - builtin["ready_after_s"]) <= 0.1


def test_ground_drift_is_the_builtins(xq, builtin):
    # the vehicle is held still in both: the drift is ArduPilot's own GPS and EKF, 0.0240-0.0243 m
    # with ours, 0.0237-0.0239 with its own (the same within a hundredth)
    assert xq["ground_drift_m"] <= builtin["ground_drift_m"] * 1.02


def test_height_after_landing_within_three_centimetres(xq):
    assert abs(xq["after_landing_height_m"]) <= 0.03


@pytest.mark.xfail(reason="run-to-run noise decides (docs/ardupilot.md): ArduPilot's height estimate "
                   "after landing, 0.005-0.030 m off with ours, 0.010-0.019 with its own", strict=False)
def test_height_after_landing_as_close_as_the_builtins(xq, builtin):
    assert abs(xq["after_landing_height_m"]) <= abs(builtin["after_landing_height_m"])


@pytest.mark.xfail(reason="the built-in's rotors brake it (docs/ardupilot.md): max tilt of ArduPilot's "
                   "estimate 0.368-0.387 deg against 0.353-0.365, 0.27 deg of it its EKF's error in both; "
                   "with the built-in's rotor momentum drag off (builtin-no-rotor-drag), which paper-x has "
                   "not, 0.362-0.383", strict=False)
def test_hover_tilt_as_small_as_the_builtins(xq, builtin):
    assert xq["hover_max_tilt_deg"] <= builtin["hover_max_tilt_deg"]


def test_both_fly_the_same_plan(xq, builtin):
    # ArduPilot's position target turns each corner about WPNAV_RADIUS (1 m) inside it, the same in
    # both; sampled at 10 Hz in its log, so the closest approach is good to a centimetre or two
    assert xq["waypoint_plan_pass_max_m"] == pytest.approx(1.0, abs=0.05)
    assert xq["waypoint_plan_pass_max_m"] == pytest.approx(builtin["waypoint_plan_pass_max_m"], abs=0.02)


@pytest.mark.xfail(reason="not a shortfall (docs/ardupilot.md): ArduPilot's plan passes each corner 1.01 m "
                   "off in both; the built-in comes closer (0.84 m) by straying 0.32 m from its plan, as its "
                   "rotor drag brakes it; without that drag 0.91 m and 0.16 m, ours 0.92 m and 0.13 m",
                   strict=False)
def test_waypoint_passes_as_close_as_the_builtins(xq, builtin):
    assert xq["waypoint_pass_error_max_m"] <= builtin["waypoint_pass_error_max_m"]


@pytest.mark.xfail(reason="ArduPilot's GPS resolution decides (docs/ardupilot.md): the RTL estimate lands "
                   "0.004-0.014 m or 0.025-0.042 m from home as the first landing rests on one 1.5 cm GPS "
                   "step or the next, with either simulator (medians 0.027 and 0.026 m)", strict=False)
def test_rtl_estimate_lands_as_close_as_the_builtins(xq, builtin):
    assert xq["rtl_land_from_home_m"] <= builtin["rtl_land_from_home_m"]
