"""A PX4 SITL built without lockstep (a board's free-running clock) flown in real time.

Runs when PX4_ROOT holds build/px4_sitl_nolockstep; skips otherwise (CI has no PX4).
PX4 stamps each HIL_SENSOR when it arrives, so the bridge's timing is what its
estimator sees: the stream's gaps are read from PX4's own ulog while airborne.
One strict hover (take off to 2.5 m, hover 10 s, land) with default logging.
"""
import tempfile
from pathlib import Path

import pytest

import px4_flight as pf
from peers import PEERS

ROOT = pf.px4_root(pf.NOLOCKSTEP_BUILD)
pytestmark = [pytest.mark.skipif(ROOT is None, reason=f"PX4_ROOT has no build/{pf.NOLOCKSTEP_BUILD}"), PEERS]
PERIOD_MS = 4.0          # the px4-sitl profile's 250 Hz


@pytest.fixture(scope="module")
def xq():
    work = Path(tempfile.mkdtemp(prefix="px4-nolockstep-"))
    res = pf.run("xquad", ROOT, work, px4_params="derive", mission=False, nolockstep=True)
    print("\nxquad no-lockstep: " + ", ".join(f"{k} {res[k]:.4f}" for k in pf.SUMMARY
                                              if isinstance(res.get(k), (int, float))))
    return res


def test_no_sensor_gap_over_15_ms_while_airborne(xq):
    assert xq["sensor_samples_airborne"] > 2000            # about 20 s airborne at 250 Hz
    assert xq["sensor_gap_max_airborne_ms"] <= 15.0


def test_no_burst_after_a_late_step(xq):
    # Measured at the bridge's send: stale samples sent back to back would leave 0.01-0.04 ms
    # apart; paced ones leave at least half a period apart. (PX4's log has its own close
    # pairs, jMAVSim's too: its receiving thread, reading late, stamps two samples at once.)
    assert xq["bridge_closest_sends_ms"] >= 0.5 * PERIOD_MS


def test_strict_hover(xq):
    ground = xq["ground_height_last_m"]
    assert abs(xq["hover_height_mean_m"] - ground - 2.5) <= 0.03
    assert xq["hover_height_sd_m"] <= 0.015
    assert xq["hover_max_tilt_deg"] <= 0.5
    assert xq["ground_height_move_m"] <= 0.05
    assert abs(xq["after_landing_height_m"] - ground) <= 0.1
