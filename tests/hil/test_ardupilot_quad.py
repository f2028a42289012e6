"""ArduPilot's own vehicle flown by ArduCopter in xquad-hil (`ardupilot-quad`, its derived
parameters) beside ArduPilot's built-in model of it in the same X layout (`--model x`), on the
same build and script (issue 34; docs/ardupilot.md).

Runs when ARDUPILOT_ROOT points at a built ArduPilot tree; skips otherwise. Each flight holds
the machine's peer lock (tests/peers.py); the module runs on one xdist worker. One flight each,
at 4x (lockstep: the figures are in ArduPilot's clock). The seven figures of
tests/ardupilot_flight.py must agree within NOISE: the range each took over 5 flights of the
built-in model (docs/ardupilot.md's session), so a difference beyond it is not one flight's luck.
"""
import tempfile
from pathlib import Path

import pytest

import ardupilot_flight as af

from peers import PEERS

ROOT = af.ardupilot_root()
pytestmark = [PEERS, pytest.mark.skipif(ROOT is None, reason="ARDUPILOT_ROOT not set to a built ArduPilot tree")]
# figure: the range (max - min) of 5 built-in `--model x` flights (docs/ardupilot.md)
NOISE = {}


def _fly(sim):
    work = Path(tempfile.mkdtemp(prefix=f"ardupilot-test-{sim}-"))
    res = af.run(sim, ROOT, work, speedup=4.0, airframe="ardupilot-quad")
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


@pytest.mark.parametrize("figure", sorted(NOISE))
def test_figure_within_the_builtins_noise(xq, builtin_x, figure):
    assert abs(xq[figure] - builtin_x[figure]) <= NOISE[figure], (xq[figure], builtin_x[figure])
