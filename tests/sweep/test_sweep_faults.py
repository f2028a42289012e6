"""A sweep over faults: the SPEC's [[faults]] (and `sweep --fault`) flown by every flight, its
`fault.at_s` and `fault.KIND.KEY` axes set on them, checked before any worker starts."""
import pytest

from xquad_hil.config import ConfigError
from xquad_hil.sim.faults import parse_fault
from xquad_hil.sweep.spec import load_spec, plan
from xquad_hil.sweep.worker import base_flight, with_values

SPEC = """scenario = "hover"
duration_s = 8.0
[grid]
"fault.motor.efficiency" = [1.0, 0.8, 0.6]
"fault.at_s" = [4.0, 6.0]
[[faults]]
kind = "motor"
at_s = 5.0
rotor = 2
efficiency = 1.0
"""


def _spec(tmp_path, text=SPEC, cli=()):
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return load_spec(p, cli)


def test_fault_axes_set_every_flights_faults(tmp_path):
    spec = _spec(tmp_path, cli=(parse_fault("gps loss at=7"),))
    flights = plan(spec)
    assert len(flights) == 6
    got = []
    for fl in flights:
        fs = with_values(base_flight(spec), fl.values).faults
        motor, gps = fs
        assert gps.label == "gps loss" and motor.get("rotor") == 2
        got.append((motor.get("efficiency"), motor.at_s, gps.at_s))
    assert got == [(e, t, t) for e in (1.0, 0.8, 0.6) for t in (4.0, 6.0)]   # at_s moves every fault


@pytest.mark.parametrize("line, says", [
    ('"fault.motor.stuck_rad_s" = [100.0, -5.0]', "stuck_rad_s: must be >= 0, got -5.0"),
    ('"fault.imu.noise" = [2.0]', "the SPEC has no imu fault to set it on"),
    ('"fault.motor.colour" = [1.0]', "no fault key motor.colour"),
    ('"fault.when" = [1.0]', "a fault axis is fault.at_s"),
])
def test_a_bad_fault_axis_is_one_line_naming_it(tmp_path, line, says):
    text = SPEC.replace('"fault.at_s" = [4.0, 6.0]', line)
    with pytest.raises(ConfigError) as e:
        _spec(tmp_path, text)
    assert says in str(e.value) and "\n" not in str(e.value) and "grid." in str(e.value)


def test_a_fault_on_a_rotor_the_airframe_lacks_fails_at_load(tmp_path):
    with pytest.raises(ConfigError, match="rotor: paper-x has no rotor 9"):
        _spec(tmp_path, SPEC.replace("rotor = 2", "rotor = 9"))
