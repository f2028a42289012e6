"""`bench drag` on a real PX4's own log: PX4 SITL flies the drag legs as a mission (a speed per
leg, out and back) in xquad-hil with `paper-x-aero`, and the fit of PX4's ULog (its estimator's
attitude and velocity) and of xquad-hil's tlog (the truth) recover that airframe's drag.

Runs when PX4_ROOT points at a PX4 tree with build/px4_sitl_default; skips otherwise.
About 2 minutes of simulated flight.
"""
import tempfile
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

import px4_flight as pf
from peers import PEERS, loaded, one_peer_at_a_time

ROOT = pf.px4_root()
pytestmark = [pytest.mark.skipif(ROOT is None, reason="PX4_ROOT not set to a built PX4 tree"), PEERS]
AIRFRAME = "paper-x-aero"


@pytest.fixture(scope="module")
def logs():
    work = Path(tempfile.mkdtemp(prefix="px4-drag-"))
    with one_peer_at_a_time():
        gcs = pf.Gcs()                     # bound before PX4 starts
        with pf.Rig("xquad", ROOT, work, px4_params=Path("derive"), extra=("--airframe", AIRFRAME)):
            r = gcs.r
            assert gcs.pump(loaded(60), lambda: bool(r.lpos)), "no LOCAL_POSITION_NED from PX4"
            gcs.set_param("COM_DISARM_LAND", 2.0)
            assert gcs.pump(loaded(90), lambda: r.prearm_ok and r.home is not None), "PX4 not ready"
            assert gcs.upload_mission(pf.drag_legs_mission(r.home, gcs.target)), "mission refused"
            gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, pf.PX4_AUTO, pf.PX4_AUTO_MISSION)
            assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0, "arm refused"
            gcs.pump(loaded(15), lambda: r.armed)
            t0 = time.time()
            assert gcs.pump(loaded(400), lambda: not r.armed), "the mission did not end"
            print(f"\nPX4 drag legs: {time.time() - t0:.0f} s wall")
            gcs.wait_sim(2.0)
        gcs.m.close()
    return {"ulog": sorted((work / "px4" / "log").rglob("*.ulg"))[-1],
            "tlog": sorted((work / "logs").glob("*.tlog"))[-1]}


@pytest.mark.parametrize("kind", ["ulog", "tlog"])
def test_px4_log_recovers_the_drag(logs, kind):
    pf.assert_drag_recovered(logs[kind], AIRFRAME)
