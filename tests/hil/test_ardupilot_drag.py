"""`bench drag` on a real ArduPilot's own dataflash log: ArduCopter SITL flies the drag legs as
an AUTO mission (a speed per leg, out and back) in xquad-hil with `paper-x-aero`; the fit of
its .bin (ATT and its EKF's XKF1 velocity) recovers that airframe's drag.

Runs when ARDUPILOT_ROOT points at an ArduPilot tree with build/sitl/bin/arducopter; skips
otherwise. About 2 minutes of simulated flight.
"""
import tempfile
import time
from pathlib import Path

import pytest

import ardupilot_flight as af_
import px4_flight as pf
from peers import PEERS, loaded, one_peer_at_a_time

ROOT = af_.ardupilot_root()
pytestmark = [pytest.mark.skipif(ROOT is None, reason="ARDUPILOT_ROOT not set to a built ArduPilot"), PEERS]
AIRFRAME = "paper-x-aero"


@pytest.fixture(scope="module")
def bin_log():
    work = Path(tempfile.mkdtemp(prefix="ardupilot-drag-"))
    with one_peer_at_a_time(), af_.Rig("xquad", ROOT, work, 1, airframe=AIRFRAME):
        gcs = af_.Gcs("tcp:127.0.0.1:5770")
        try:
            r = gcs.r
            assert gcs.pump(loaded(60), lambda: gcs.heartbeats > 0), "no heartbeat from ArduPilot"
            # as ardupilot_flight.fly: SYS_STATUS (prearm), EKF_STATUS_REPORT, GPS_RAW_INT, HOME_POSITION
            for mid, hz in ((32, 50), (30, 50), (33, 50), (1, 10), (193, 10), (24, 10), (242, 1), (108, 50)):
                gcs.interval(mid, hz)
            for name, v in (("WPNAV_SPEED", 800.0), ("WPNAV_RADIUS", 200.0), ("AUTO_OPTIONS", 3.0)):
                assert gcs.set_param(name, v), name
            assert gcs.pump(loaded(120), lambda: gcs.ready), "ArduPilot not ready to arm"
            assert gcs.upload_mission(pf.drag_legs_mission(r.home, gcs.target, home_item=True)), "mission refused"
            gcs.set_mode(af_.AUTO)
            assert gcs.command(400, 1) == 0, "arm refused"
            gcs.pump(loaded(5), lambda: r.armed)
            t0 = time.time()
            assert gcs.pump(loaded(400), lambda: not r.armed), "the mission did not end"
            print(f"\nArduPilot drag legs: {time.time() - t0:.0f} s wall")
        finally:
            gcs.m.close()
    return sorted((work / "ap" / "logs").glob("*.BIN"))[-1]


def test_ardupilot_log_recovers_the_drag(bin_log):
    pf.assert_drag_recovered(bin_log, AIRFRAME)
