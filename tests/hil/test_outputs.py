"""Output mapping: pure functions from a controller's outputs to rotor speed commands."""
import math

from xquad_hil.hil.outputs import OutputMap, armed_by_outputs, check_controls, rotor_commands

M = OutputMap(pairs=((0, 3), (1, 1), (2, 2), (3, 0)), output_min=0.0, output_max=1.0, n_rotors=4,
              armed_by_flag=True)


def speed(u):
    return 1000.0 * u                     # a linear stand-in for the airframe's throttle curve


def test_each_output_drives_its_rotor_slot():
    ctl = check_controls([0.1, 0.2, 0.3, 0.4] + [9.0] * 12, M)     # unmapped outputs are ignored
    assert ctl.values == {0: 0.1, 1: 0.2, 2: 0.3, 3: 0.4} and ctl.clamped == 0
    assert rotor_commands(ctl.values, M, speed) == [400.0, 200.0, 300.0, 100.0]


def test_out_of_range_is_clamped_and_counted_non_finite_is_counted_and_left_out():
    ctl = check_controls([-1.0, 2.0, math.nan, math.inf], M)
    assert ctl.values == {0: 0.0, 1: 1.0} and ctl.clamped == 2 and ctl.nonfinite == 2


def test_zero_output_stops_the_rotor_and_arming_by_outputs():
    assert rotor_commands({0: 0.0, 1: 0.0, 2: 0.0, 3: 0.0}, M, speed) == [0.0] * 4
    assert not armed_by_outputs({0: 0.0, 1: 0.0}, M) and armed_by_outputs({0: 0.0, 1: 0.01}, M)


def test_a_signed_output_range_maps_its_minimum_to_zero():
    m = OutputMap(((0, 0),), -1.0, 1.0, 1, False)
    assert rotor_commands({0: 0.0}, m, speed) == [500.0]
    assert rotor_commands({0: -1.0}, m, speed) == [0.0]
