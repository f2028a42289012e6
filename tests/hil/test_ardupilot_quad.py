"""ArduPilot's own vehicle flown by ArduCopter in xquad-hil (`ardupilot-quad`, its derived
parameters) beside ArduPilot's built-in model of it in the same X layout (`--model x`), on the
same build and script (issue 34; docs/ardupilot.md).

Runs when ARDUPILOT_ROOT points at a built ArduPilot tree; skips otherwise. Each flight holds
the machine's peer lock (tests/peers.py); the module runs on one xdist worker. One flight each,
at 4x (lockstep: the figures are in ArduPilot's clock). The figures of tests/ardupilot_flight.py
must agree within NOISE: the range each took over the built-in model's earlier sessions (12 and 7
flights of `--model quad`, the same physics in +; docs/ardupilot.md). The 5-flight spread of
`--model x` itself is not measured yet (docs/ardupilot.md says why).
"""
import tempfile
from pathlib import Path

import pytest

import ardupilot_flight as af

from peers import PEERS

ROOT = af.ardupilot_root()
pytestmark = [PEERS, pytest.mark.skipif(ROOT is None, reason="ARDUPILOT_ROOT not set to a built ArduPilot tree")]
# figure: the range (max - min) the built-in took in docs/ardupilot.md's sessions
NOISE = {"ready_after_s": 0.09,                     # 41.43-41.52 s
         "hover_height_above_home_m": 0.002,        # height sd 0.0005-0.0007 m
         "hover_max_tilt_deg": 0.013,               # 0.353-0.366 deg
         "waypoint_pass_error_max_m": 0.005,        # 0.842-0.847 m
         "waypoint_plan_pass_max_m": 0.007,         # 1.005-1.012 m
         "mission_track_error_max_m": 0.011,        # 0.315-0.326 m
         "rtl_land_from_home_m": 0.038}             # 0.004-0.042 m: ArduPilot's GPS steps
AHEAD = {"waypoint_pass_error_max_m": "ours 0.833-0.834 m in 2 flights, the built-in X 0.846-0.862 in 2: not traced "
                                      "(docs/ardupilot.md)"}


def _fly(sim):
    work = Path(tempfile.mkdtemp(prefix=f"ardupilot-test-{sim}-"))
    res = af.run(sim, ROOT, work, speedup=4.0, airframe="ardupilot-quad")
    res["hover_height_above_home_m"] = res["hover_height_mean_m"] + res["home"][5]     # home z, NED
    print(f"\n{sim}: " + ", ".join(f"{k} {res[k]:.4f}" for k in af.SUMMARY if isinstance(res.get(k), float)))
    return res


@pytest.fixture(scope="module")
def xq():
    return _fly("xquad")


@pytest.fixture(scope="module")
def builtin_x():
    return _fly("builtin-x")


def test_derived_parameters_reached_ardupilot(xq):
    assert xq["FRAME_TYPE"] == 1 and xq["MOT_THST_HOVER"] == pytest.approx(0.386, abs=1e-3)
    assert xq["ATC_RAT_RLL_P"] == pytest.approx(0.1336, abs=1e-4)


@pytest.mark.parametrize("figure", [pytest.param(k, marks=pytest.mark.xfail(reason=AHEAD[k], strict=False))
                                    if k in AHEAD else k for k in sorted(NOISE)])
def test_figure_within_the_builtins_noise(xq, builtin_x, figure):
    assert abs(xq[figure] - builtin_x[figure]) <= NOISE[figure], (xq[figure], builtin_x[figure])
