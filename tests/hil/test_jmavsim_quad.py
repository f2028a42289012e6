"""jMAVSim's own vehicle flown by PX4 SITL in xquad-hil (`jmavsim-quad`, its derived PX4
parameters) beside jMAVSim itself, on the same PX4 build and script (issue 34; docs/px4.md).

Runs when PX4_ROOT points at a built PX4 tree and jMAVSim's jar is there; skips otherwise.
Each flight holds the machine's peer lock (tests/peers.py); the module runs on one xdist
worker. One flight each: ready, 10 s on the ground, take-off to 2.5 m, 10 s hover, landing,
then the three-waypoint mission and RTL.
"""
import tempfile
from pathlib import Path

import pytest

import px4_flight as pf

from peers import PEERS

ROOT = pf.px4_root()
pytestmark = [PEERS, pytest.mark.skipif(ROOT is None or not pf.JMAVSIM_JAR.exists(),
                                        reason="PX4_ROOT not set to a built PX4 tree, or no jMAVSim jar")]


def _fly(sim, **kw):
    work = Path(tempfile.mkdtemp(prefix=f"px4-test-{sim}-"))
    res = pf.run(sim, ROOT, work, **kw)
    print(f"\n{sim}: " + ", ".join(f"{k} {res[k]:.4f}" for k in pf.SUMMARY if isinstance(res.get(k), float)))
    return res


@pytest.fixture(scope="module")
def xq():
    return _fly("xquad", px4_params="derive", extra=("--airframe", "jmavsim-quad"))


@pytest.fixture(scope="module")
def jm():
    return _fly("jmavsim")


def test_px4_hovers_both_at_the_same_thrust(xq, jm):
    # the same vehicle: 0.8 kg on four rotors of 4 N linear in the command, so PX4's collective
    # in hover is m g / 16 N = 0.490 with either (paper-x's was 0.329)
    assert xq["MPC_THR_HOVER"] == pytest.approx(0.4903, abs=1e-3)        # --px4-params reached PX4
    assert xq["hover_thrust_mean"] == pytest.approx(0.8 * 9.80665 / 16, abs=0.003)
    assert xq["hover_thrust_mean"] == pytest.approx(jm["hover_thrust_mean"], abs=0.003)


def test_both_take_off_hover_and_land(xq, jm):
    # the height is PX4's estimate from its EKF origin; jMAVSim's home has been 3 cm below it
    # (2.46 m from the origin, 2.49 above home: docs/px4.md), so only ours is held to 0.03 m
    for r in (xq, jm):
        assert r["armed"] and r["landed_disarmed"]
    assert abs(xq["hover_height_mean_m"] - 2.5) <= 0.03


def test_both_fly_the_mission_home(xq, jm):
    for r in (xq, jm):
        assert r["mission_landed_disarmed"] and r["waypoints_reached"]
        assert r["rtl_land_from_home_m"] <= 0.5
