"""Firmware profiles: the GPS delay the controller's estimator assumes (issue 16)."""
import pytest

from xquad_hil.config import ConfigError, data_path
from xquad_hil.hil.profiles import load_profile


def test_gps_delay_per_profile():
    # PX4 SITL sets EKF2_GPS_DELAY 10 ms (px4-rc.mavlinksim); a real board keeps its 110 ms
    # default; the others keep the delay they always had
    assert load_profile("px4-sitl").gps_delay_s == pytest.approx(0.010)
    assert load_profile("px4").gps_delay_s == pytest.approx(0.110)
    assert load_profile("kk2").gps_delay_s == pytest.approx(0.110)
    assert load_profile("paper").gps_delay_s == pytest.approx(0.110)


@pytest.mark.parametrize("value, why", [
    ("-0.01", "must be >= 0.0, got -0.01"),
    ("2.0", "must be <= 1.0, got 2.0"),
    ('"10 ms"', "expected a number, got str '10 ms'"),
    ("nan", "must be finite, got nan"),
    ("true", "expected a number, got bool True"),
    (None, "missing key"),
])
def test_bad_gps_delay_is_one_line_naming_the_key(tmp_path, value, why):
    text = data_path("firmware_profiles", "px4-sitl").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("gps_delay_s"))
    p = tmp_path / "p.toml"
    p.write_text(text.replace(line, "" if value is None else f"gps_delay_s = {value}"))
    with pytest.raises(ConfigError) as e:
        load_profile(p)
    msg = str(e.value)
    assert msg == f"{p}: gps_delay_s: {why}" and "\n" not in msg


def test_gps_delay_reaches_the_simulator(logdir):
    from fake_px4 import fly, free_port
    port = free_port()
    sess, fc = fly(f"tcpin://127.0.0.1:{port}", f"tcpout://127.0.0.1:{port}", logdir, duration=2.0)
    assert sess.sim.sensors.cfg.gps_delay_s == pytest.approx(0.010)
    # first fix taken at 1 s of simulated time, delivered with the first sensor step at least
    # 10 ms later (steps of 4 ms from 0: 1.012 s; 1.112 s with the former 0.11 s)
    first = (fc.gps[0].time_usec - fc.sensors[0].time_usec) * 1e-6
    assert 1.01 <= first < 1.01 + 0.004
