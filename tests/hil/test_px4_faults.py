"""A real PX4 SITL meets xquad-hil's battery and faults, and fails safe on its own (issue 35).

Runs when PX4_ROOT points at a PX4 tree with build/px4_sitl_default; skips otherwise.
- battery: paper-x-3s on a 100 mAh pack, its BATTERY_STATUS over PX4's API port with
  SIM_BAT_ENABLE 0 and COM_LOW_BAT_ACT 3 (tests/px4_faults.py): PX4's own report follows ours,
  and its low-battery failsafe returns and lands it;
- gps: `gps loss` injected by xquad-hil in an AUTO.LOITER hover: PX4 fails safe to AUTO.LAND
  about 5 s later and lands without a crash.
"""
import re
import tempfile
from pathlib import Path

import pytest

import px4_faults as pxf
import px4_flight as pf

ROOT = pf.px4_root()
try:
    from peers import PEERS                       # branch newcomer: the peer tests on one worker
    _marks = [PEERS]
except ImportError:
    _marks = []
pytestmark = [pytest.mark.skipif(ROOT is None, reason="PX4_ROOT not set to a built PX4 tree"), *_marks]
ON_GROUND = 1                                     # MAV_LANDED_STATE_ON_GROUND


def _crashes(out: str) -> list[str]:
    return re.findall(r"event [\d.]+ crash: .*", out)


def _touchdowns_m_s(out: str) -> list[float]:
    return [float(v) for v in re.findall(r"touchdown: touch-down at t=[\d.]+ s, ([\d.]+) m/s", out)]


@pytest.fixture(scope="module")
def battery():
    return pxf.battery_flight(ROOT, Path(tempfile.mkdtemp(prefix="px4-test-battery-")))


@pytest.fixture(scope="module")
def gps():
    return pxf.gps_flight(ROOT, Path(tempfile.mkdtemp(prefix="px4-test-gps-")))


@pytest.fixture(scope="module")
def px4_gps():
    return pxf.px4_gps_injection_flight(ROOT, Path(tempfile.mkdtemp(prefix="px4-test-owngps-")))


def _land_after_fault_s(flight) -> float:
    t_fault, = flight["fault_t"]
    return next(t for t, m in flight["modes"] if t > t_fault and m == "AUTO.LAND") - t_fault


def test_px4s_battery_report_follows_ours_within_1_percent(battery):
    assert battery["params"]["SIM_BAT_ENABLE"] == 0.0          # no battery simulator of PX4's own
    c = pxf.compare_battery(battery["px4_battery"], battery["ours"], battery["t_takeoff"])
    print(f"\nPX4's BATTERY_STATUS against ours: {c}")
    assert c["samples"] >= 40
    assert c["max_rel_voltage_err"] <= 0.01 and c["max_remaining_err_pct"] <= 1.0
    volts = [v for _, v, _ in battery["ours"]]
    assert max(volts) - min(volts) > 1.0                        # the pack really sagged and drained


def test_a_drained_pack_makes_px4_return_and_land_on_its_own(battery):
    t0 = battery["t_takeoff"]
    modes = [(round(t - t0, 1), m) for t, m in battery["modes"] if t > t0]
    print(f"\nPX4's modes after take-off: {modes}")
    names = [m for _, m in modes]
    assert "AUTO.RTL" in names or "AUTO.LAND" in names
    t_fs = next(t for t, m in battery["modes"] if t > t0 and m in ("AUTO.RTL", "AUTO.LAND"))
    left = [pct for t, _, pct in battery["ours"] if t <= t_fs]
    crit = 100 * float(pxf.BATTERY_ENV["PX4_PARAM_BAT_CRIT_THR"])
    assert left and left[-1] <= crit + 1                        # at its critical level, not before
    assert battery["disarmed"] and battery["landed_state"] == ON_GROUND
    assert not _crashes(battery["xquad_out"])
    assert _touchdowns_m_s(battery["xquad_out"])[-1] <= 1.0      # PX4's landing speed, not a fall


def test_px4_lands_after_xquad_hils_gps_loss(gps):
    t0 = gps["t_takeoff"]
    modes = [(round(t - t0, 1), m) for t, m in gps["modes"] if t > t0]
    print(f"\nPX4's modes after take-off, gps loss at {pxf.GPS_LOSS_AT_S} s simulated: {modes}")
    names = [m for _, m in modes]
    assert "AUTO.LOITER" in names and "AUTO.LAND" in names[names.index("AUTO.LOITER"):]
    delay = _land_after_fault_s(gps)
    print(f"PX4 went to AUTO.LAND {delay:.1f} s after the GPS was lost")
    assert 3.0 < delay < 10.0


def test_px4_fails_safe_alike_for_its_own_gps_injection_and_ours(gps, px4_gps):
    """The same hover, PX4's `failure gps off` (MAV_CMD_INJECT_FAILURE, SYS_FAILURE_EN 1) against
    xquad-hil's `gps loss`. The delays are read from PX4's 1 Hz heartbeat: each is known to 1 s."""
    assert px4_gps["inject_ack"] == 0                           # MAV_RESULT_ACCEPTED
    ours, theirs = _land_after_fault_s(gps), _land_after_fault_s(px4_gps)
    print(f"\nAUTO.LAND after the GPS went: {ours:.1f} s (xquad-hil's loss), {theirs:.1f} s (PX4's own "
          f"injection); touch-downs {_touchdowns_m_s(gps['xquad_out'])[-1]:.2f} and "
          f"{_touchdowns_m_s(px4_gps['xquad_out'])[-1]:.2f} m/s")
    assert abs(ours - theirs) <= 2.0
    assert px4_gps["disarmed"] and not _crashes(px4_gps["xquad_out"])
    assert gps["disarmed"] and gps["landed_state"] == ON_GROUND
    assert not _crashes(gps["xquad_out"])
    assert "fault: gps loss at t=40.00 s" in gps["xquad_out"]


@pytest.fixture(scope="module")
def motor70():
    return pxf.motor_flight(ROOT, Path(tempfile.mkdtemp(prefix="px4-test-motor70-")), "motor rotor=1 efficiency=0.7")


@pytest.fixture(scope="module")
def motor_out():
    return pxf.motor_flight(ROOT, Path(tempfile.mkdtemp(prefix="px4-test-motorout-")), "motor rotor=1 stop")


def test_px4_holds_a_hover_with_a_motor_at_70_percent(motor70):
    h = pxf.hover_after_fault(motor70)
    print(f"\nPX4 hovering on a motor at 70 % (2-10 s after): {h}")
    assert h["max_tilt_deg"] < 10.0 and abs(h["yaw_drift_deg"]) < 30.0
    assert 2.0 < h["height_min_m"] and h["height_max_m"] < 3.0      # take-off height 2.5 m held
    assert motor70["disarmed"] and not _crashes(motor70["xquad_out"])


def test_a_motor_out_brings_px4s_quad_down_and_the_summary_says_why(motor_out):
    out = motor_out["xquad_out"]
    print("\n" + "\n".join(ln for ln in out.splitlines() if " event " in ln))
    crash = _crashes(out)
    assert "fault: motor rotor=1 stop at t=40.00 s" in out and len(crash) == 1
    t_crash = float(crash[0].split("crash at t=")[1].split()[0])
    assert 40.0 < t_crash < 45.0                                    # it fell, from 2.5 m
