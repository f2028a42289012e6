"""PX4's HITL path over a serial line, flown without a board (issue 37).

PX4 SITL without lockstep started as a board in HITL starts (tests/px4_hitl.rcS: SYS_HITL 1,
`sensors start -h`, `commander start -h`, `pwm_out_sim start -m hil`, airframe 1001), its
MAVLink on one end of tests/pty_wire.py's cable at 921,600 baud, `xquad-hil hil --profile px4
--link serial://...:921600` on the other; tests/px4_flight.py's script from udp 14550.
Runs when PX4_ROOT holds build/px4_sitl_nolockstep; skips otherwise (CI has no PX4).
Two flights: a clean line (the script with its mission) and one whose bytes are damaged at
1 % (the hover). Figures are printed (pytest -s) for docs/px4.md.
"""
import tempfile
from pathlib import Path

import pytest

import px4_flight as pf
import px4_hitl as hitl
from peers import PEERS

ROOT = pf.px4_root(pf.NOLOCKSTEP_BUILD)
pytestmark = [pytest.mark.skipif(ROOT is None, reason=f"PX4_ROOT has no build/{pf.NOLOCKSTEP_BUILD}"),
              PEERS]                                 # one PX4 at a time: they share ports
FAULT = 0.01
SENSOR_HZ, GPS_HZ, ACTUATOR_HZ = 250.0, 10.0, 200.0   # the px4 profile's; PX4's HIL stream


def _fly(**kw):
    work = Path(tempfile.mkdtemp(prefix="px4-hitl-test-"))
    res = hitl.run(ROOT, work, **kw)
    print(f"\nhitl {kw}:\n" + hitl.table({"hitl": res}))
    return res


@pytest.fixture(scope="module")
def clean():
    return _fly()


@pytest.fixture(scope="module")
def noisy():
    return _fly(fault=FAULT, mission=False)


def _strict_hover(r):
    ground = r["ground_height_last_m"]
    assert abs(r["hover_height_mean_m"] - ground - pf.TAKEOFF_ALT_M) <= hitl.HOVER_MEAN_TOL_M
    assert r["hover_height_sd_m"] <= hitl.HOVER_SD_MAX_M
    assert r["hover_max_tilt_deg"] <= hitl.HOVER_TILT_MAX_DEG
    assert r["ground_height_move_m"] <= 0.05
    assert abs(r["after_landing_height_m"] - ground) <= 0.1


def test_arm_take_off_hover_land_over_serial(clean):
    assert clean["armed"] and clean["takeoff_ack"] == 0 and clean["land_ack"] == 0
    assert clean["landed_disarmed"]
    _strict_hover(clean)


def test_mission_and_return_to_launch_over_serial(clean):
    assert clean["mission_uploaded"] and clean["mission_armed"] and clean["mission_landed_disarmed"]
    assert {0, 1, 2, 4} <= set(clean["waypoints_reached"])
    assert clean["waypoint_pass_error_max_m"] <= 2 * pf.ACCEPT_RADIUS_M
    assert clean["rtl_land_from_home_m"] <= 0.5        # PX4's own estimate: HITL has no truth


def test_the_link_holds_its_rates_at_921600_baud(clean):
    assert clean["hil_sensor_hz"] >= 0.98 * SENSOR_HZ
    assert abs(clean["hil_gps_hz"] - GPS_HZ) <= 0.5
    assert clean["actuator_hz"] >= 0.95 * ACTUATOR_HZ
    for way in ("bridge_to_px4", "px4_to_bridge"):
        assert clean[f"wire_{way}_peak_B_s"] < hitl.WIRE_BYTES_S        # never more than the wire
        assert clean[f"wire_{way}_overflowed"] == 0 and clean[f"wire_{way}_damaged"] == 0
    assert clean["sensor_samples_airborne"] > 1000


def test_a_line_that_damages_one_byte_in_a_hundred_is_counted(clean, noisy):
    for way in ("bridge_to_px4", "px4_to_bridge"):        # the fault was there, both ways
        assert noisy[f"wire_{way}_damaged"] >= 0.5 * FAULT * noisy[f"wire_{way}_bytes"]
    # the bridge counted what the line broke, far beyond the clean line's bad frames (PX4
    # messages outside pymavlink's common dialect, docs/hil-contract.md), and kept its rate
    assert noisy["bridge_bad_frames"] >= clean["bridge_bad_frames"] + 0.3 * noisy["wire_px4_to_bridge_damaged"]
    assert noisy["hil_sensor_hz"] >= 0.98 * SENSOR_HZ
    assert noisy["actuator_hz"] < 0.7 * ACTUATOR_HZ                 # 0.99^93: 39 % arrive whole


@pytest.mark.xfail(reason="PX4's side: with 1 % of the bytes damaged (54 % of HIL_SENSOR frames "
                   "lost) PX4 never became ready to arm in 90 s (High Accelerometer Bias, vertical "
                   "velocity unstable); with 1 % of the writes damaged it lost its gyro for 1.04 s "
                   "in flight and terminated it (docs/px4.md)", strict=False)
def test_a_line_that_damages_one_byte_in_a_hundred_keeps_flying(noisy):
    assert "flight_error" not in noisy, noisy.get("flight_error")
    assert noisy["armed"] and noisy["landed_disarmed"]
    _strict_hover(noisy)
