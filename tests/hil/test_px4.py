"""A real PX4 SITL flown by xquad-hil, beside jMAVSim on the same build (issue 16).

Runs when PX4_ROOT points at a PX4 tree with build/px4_sitl_default; skips
otherwise (CI has no PX4). One flight per simulator, shared by the tests:
ready, 10 s on the ground, arm, take off to 2.5 m, hover 10 s, land (three
times: the hover's height sd is compared by its median); then a three-waypoint
mission ending in return to launch. Figures are printed (pytest -s) for the
closing note.
"""
import tempfile
from pathlib import Path

import pytest

import px4_flight as pf
from peers import PEERS
from xquad_hil.hil.profiles import load_profile

ROOT = pf.px4_root()
HOVERS = 3          # one hover's height sd: 0.006-0.013 m ours, 0.012-0.017 jMAVSim; medians
                    # of three: 0.008-0.012 ours, 0.015-0.017 jMAVSim
pytestmark = [pytest.mark.skipif(ROOT is None, reason="PX4_ROOT not set to a built PX4 tree"), PEERS]


def _fly(sim, **kw):
    work = Path(tempfile.mkdtemp(prefix=f"px4-test-{sim}-"))
    res = pf.run(sim, ROOT, work, **kw)
    print(f"\n{sim} {kw}: " + ", ".join(f"{k} {res[k]:.4f}" for k in pf.SUMMARY
                                         if isinstance(res.get(k), float)))
    print(f"{sim} hover height sd per hover: {res.get('hover_height_sd_runs_m')}, waypoint passes: "
          f"{res.get('waypoint_pass_error_m')}")
    return res


@pytest.fixture(scope="module")
def xq():
    return _fly("xquad", px4_params="derive", hovers=HOVERS)


@pytest.fixture(scope="module")
def xq_stock():
    return _fly("xquad", mission=False)            # PX4's none_iris parameters


@pytest.fixture(scope="module")
def jm():
    if not pf.JMAVSIM_JAR.exists():
        pytest.skip(f"no jMAVSim at {pf.JMAVSIM_JAR}")
    return _fly("jmavsim", hovers=HOVERS)


def test_arm_take_off_hover_land(xq):
    assert xq["armed"] and xq["takeoff_ack"] == 0 and xq["land_ack"] == 0 and xq["landed_disarmed"]
    assert xq["MPC_THR_HOVER"] == pytest.approx(0.3288, abs=1e-3)        # --px4-params reached PX4
    assert abs(xq["hover_height_mean_m"] - 2.5) <= 0.03


WATCH = "beyond the targets, decided by run-to-run noise, kept to watch (docs/px4.md): "


def test_hover_tilt_within_half_a_degree(xq):
    assert xq["hover_max_tilt_deg"] <= 0.5


def test_hover_as_quiet_as_jmavsim(xq, jm):
    assert len(xq["hover_height_sd_runs_m"]) == len(jm["hover_height_sd_runs_m"]) == HOVERS
    assert xq["hover_height_sd_median_m"] <= jm["hover_height_sd_median_m"]


def test_gps_delay_is_the_one_px4_assumes(xq):
    # PX4 SITL sets EKF2_GPS_DELAY 10 ms; a fix delivered 0.11 s old put PX4's estimate
    # 0.68 m behind the truth at 5 m/s in the mission (issue 16)
    assert xq["EKF2_GPS_DELAY"] == pytest.approx(1000 * load_profile("px4-sitl").gps_delay_s)


def test_ground_estimate_still_before_and_after(xq):
    assert xq["ground_height_move_m"] <= 0.05
    assert abs(xq["after_landing_height_m"]) <= 0.1


def test_estimate_agrees_with_truth_in_hover(xq):
    assert xq["hover_est_truth_matched"] > 300                   # 10 s at 50 Hz, matched by time
    assert abs(xq["hover_est_minus_truth_alt_mean_m"]) <= 0.1
    assert xq["hover_est_minus_truth_alt_max_abs_m"] <= 0.1
    assert xq["hover_est_truth_horizontal_max_m"] <= 0.1


def test_estimate_agrees_with_truth_in_the_mission(xq):
    # at 5 m/s, with the GPS delay PX4 assumes: 0.06-0.07 m (0.68 m with 0.11 s against its 10 ms)
    assert xq["mission_est_truth_matched"] > 1500
    assert xq["mission_est_truth_horizontal_max_m"] <= 0.15
    assert xq["mission_est_minus_truth_alt_max_abs_m"] <= 0.1


def test_mission_and_return_to_launch(xq, jm):
    assert xq["mission_uploaded"] and xq["mission_armed"] and xq["mission_landed_disarmed"]
    # PX4 reports take-off (0), the first waypoints and RTL (4); with either simulator it
    # does not report the waypoint just before RTL, so its pass error is what shows it
    assert {0, 1, 2, 4} <= set(xq["waypoints_reached"])
    assert xq["waypoint_pass_error_max_m"] <= 2 * pf.ACCEPT_RADIUS_M
    assert xq["rtl_land_from_home_truth_m"] <= 0.5


@pytest.mark.xfail(reason=WATCH + "RTL lands 0.05-0.08 m from home, jMAVSim 0.09-0.13 (held in "
                   "the 3 pairings since the GPS delay is PX4's; before, 0.10-0.16 vs 0.11-0.16)",
                   strict=False)
def test_return_to_launch_lands_as_close_as_jmavsim(xq, jm):
    assert xq["rtl_land_from_home_m"] <= jm["rtl_land_from_home_m"]


@pytest.mark.xfail(reason=WATCH + "worst pass 0.71-0.73 m (0.92-0.98 with a 110 ms GPS delay), "
                   "jMAVSim 0.69-0.73: run-to-run noise decides", strict=False)
def test_waypoint_passes_as_close_as_jmavsim(xq, jm):
    assert xq["waypoint_pass_error_max_m"] <= jm["waypoint_pass_error_max_m"]


def test_no_preflight_failure_jmavsim_does_not_cause(xq, jm):
    assert set(xq["px4_warnings"]) <= set(jm["px4_warnings"])


def test_parameters_improve_the_hover(xq, xq_stock):
    """What the derived parameters change beyond run-to-run noise (9 flights derived, 4 stock).

    PX4 hovers at the thrust it needs whatever its guess (its integrator and hover-thrust
    estimator find it): derived, it hovers at exactly MPC_THR_HOVER (error 0.0000 in every
    flight); with none_iris's 0.5 it hovers at 0.5734 (THR_MDL_FAC 0, PX4's default, on our
    rotors whose thrust goes with the command squared), 0.073 off. So the stock take-off
    starts short of thrust and lags PX4's own climb profile: peak climb 0.889-0.898 m/s
    against 1.015-1.031 derived (jMAVSim, whose quad fits the 0.5 guess: 1.020-1.032).
    """
    assert xq_stock["MPC_THR_HOVER"] == pytest.approx(0.5, abs=0.01)      # none_iris's guess
    assert xq["hover_thrust_guess_error"] <= 0.01 < 0.05 <= xq_stock["hover_thrust_guess_error"]
    assert xq["takeoff_climb_rate_max_m_s"] >= xq_stock["takeoff_climb_rate_max_m_s"] + 0.05


@pytest.mark.xfail(reason=WATCH + "the hover's tilt and height sd are the same with and without "
                   "the parameters within run-to-run noise (tilt 0.25-0.33 vs 0.27-0.32 deg, sd "
                   "0.0075-0.0122 vs 0.0096-0.014 m)", strict=False)
def test_parameters_steady_the_hover(xq, xq_stock):
    assert xq["hover_max_tilt_deg"] < xq_stock["hover_max_tilt_deg"]
    assert xq["hover_height_sd_m"] <= xq_stock["hover_height_sd_m"]
