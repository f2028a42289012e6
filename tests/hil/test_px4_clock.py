"""PX4 SITL without lockstep: the estimator's start-up wait from the host's uptime."""
import pytest

from xquad_hil.cli import _px4_sitl
from xquad_hil.hil import px4_clock as pc
from xquad_hil.hil.profiles import load_profile


def test_wait_is_a_twentieth_of_the_uptime_below_the_integrators_limit():
    # measured: host up 2537.4 s at the first sample, estimator 128.2 s later
    assert pc.ekf_wait_s(2537.392) == pytest.approx(126.9, abs=0.1)
    assert pc.ekf_wait_s(100.0) == pytest.approx(5.0)


def test_no_wait_once_the_first_interval_is_beyond_uint32_microseconds():
    assert pc.ekf_wait_s(4295.0) == 0.0          # VehicleIMU's integrator drops that dt
    assert pc.ekf_wait_s(86400.0) == 0.0
    assert pc.ekf_wait_s(0.0) == 0.0


def test_hint_names_the_wait_and_the_ekf2_restart():
    h = pc.nolockstep_hint(2537.0)
    assert "127 s" in h and "px4-ekf2 stop" in h and "px4-ekf2 start" in h and "--instance" in h


def test_no_hint_for_a_short_wait_or_a_long_uptime():
    assert pc.nolockstep_hint(60.0) is None      # 3 s
    assert pc.nolockstep_hint(5000.0) is None


def test_hint_only_for_px4_sitl_on_this_host():
    sitl, board, kk2 = load_profile("px4-sitl"), load_profile("px4"), load_profile("kk2")
    assert _px4_sitl(sitl, "tcpin://127.0.0.1:4565")
    assert not _px4_sitl(board, "serial:///dev/ttyACM0:921600")
    assert not _px4_sitl(sitl, "tcpin://10.0.0.5:4560")
    assert not _px4_sitl(kk2, "tcpin://127.0.0.1:4560")
