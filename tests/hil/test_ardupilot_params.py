"""ArduCopter parameters derived from an airframe (issue 23): each checked against what it means."""
import math
from dataclasses import replace

import numpy as np
import pytest

from xquad_hil.cli import main
from xquad_hil.hil import ardupilot_params as ap
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.environment import G0_M_S2


def values(af="paper-x"):
    return {p.name: p.value for p in ap.for_airframe(af)}


def thrust_n(af, throttle):
    """Our total thrust at a throttle (N), from the airframe alone."""
    return sum(r.k_thrust * min(max(af.throttle_to_speed(throttle), r.min_speed_rad_s), r.max_speed_rad_s) ** 2
               for r in af.rotors)


def test_layout_and_motor_range():
    v = values()
    assert (v["FRAME_CLASS"], v["FRAME_TYPE"], v["MOT_PWM_MIN"], v["MOT_PWM_MAX"]) == (1, 1, 1000, 2000)
    # paper-x: 100 rad/s minimum of 760 at full throttle -> 0.1316, rounded up
    assert (v["MOT_SPIN_ARM"], v["MOT_SPIN_MIN"], v["MOT_SPIN_MAX"]) == (0.14, 0.17, 1.0)


def test_thrust_expo_is_the_least_squares_fit():
    af, v = load_airframe("paper-x"), values()
    lo, hi = v["MOT_SPIN_MIN"], v["MOT_SPIN_MAX"]
    u = np.linspace(0, 1, 101)
    t = np.array([thrust_n(af, lo + (hi - lo) * x) for x in u]) / thrust_n(af, hi)
    e, *_ = np.linalg.lstsq((u * u - u)[:, None], t - u, rcond=None)
    assert v["MOT_THST_EXPO"] == pytest.approx(e[0], abs=1e-3)
    assert np.max(np.abs((1 - e[0]) * u + e[0] * u * u - t)) < 0.03      # the curve ArduPilot assumes


def test_hover_thrust_inverted_as_ardupilot_does_carries_the_weight():
    af, v = load_airframe("paper-x"), values()
    e, th = v["MOT_THST_EXPO"], v["MOT_THST_HOVER"]
    u = ((e - 1) + math.sqrt((1 - e) ** 2 + 4 * e * th)) / (2 * e)        # Thrust_Linearization
    throttle = v["MOT_SPIN_MIN"] + (v["MOT_SPIN_MAX"] - v["MOT_SPIN_MIN"]) * u
    assert thrust_n(af, throttle) == pytest.approx(af.mass_kg * G0_M_S2, rel=0.01)


def test_builtin_quads_authority_by_hand():
    # SIM_Frame's default model: 3 kg, hover at 0.39 of full thrust; inertia from a ring of half
    # diagonal_size (SIM_Frame.cpp:605), the motors a whole diagonal_size 0.35 m out
    # (SIM_Motor.cpp:188-189), X: each at (0.2475, 0.2475) with mixer factor 0.5
    ixx = 3.0 * 0.25 * 0.175 ** 2
    t_full = 3.0 * G0_M_S2 / (4 * 0.39)
    roll, pitch, _ = ap.BuiltinQuad().per_unit_rad_s2()
    assert roll == pitch == pytest.approx(4 * 0.5 * t_full * 0.35 * math.cos(math.pi / 4) / ixx)
    assert roll == pytest.approx(406.4, abs=0.1)


def test_ardupilots_own_quad_gets_ardupilots_own_parameters():
    # ardupilot-quad is SIM_Frame's default model as an airframe (its X): its derived parameters
    # are the ones ArduPilot flies that model with, SIM_Frame.h:108-124 and copter.parm
    v = values("ardupilot-quad")
    assert (v["MOT_SPIN_MIN"], v["MOT_SPIN_MAX"]) == (0.15, 0.95)        # spin_min, spin_max
    assert v["MOT_SPIN_ARM"] < v["MOT_SPIN_MIN"]
    assert v["MOT_THST_EXPO"] == pytest.approx(0.65, abs=0.005)          # propExpo
    # hoverThrOut 0.39 at its reference 593 m; at our 488 m the denser air needs 1 % less
    assert v["MOT_THST_HOVER"] == pytest.approx(0.39 * 1.1568 / 1.1686, abs=0.002)
    for name, theirs in ap.BuiltinQuad().gains + ap.BuiltinQuad().accz:
        if not name.endswith("_D"):       # D gets lead for our 1 ms lag (test below)
            assert v[name] == pytest.approx(theirs, rel=0.015), name


def test_rate_gains_give_the_builtin_quads_loop_gain():
    af = load_airframe("paper-x")
    v = values()
    ref = ap.BuiltinQuad()
    full = [r.k_thrust * 760.0 ** 2 for r in af.rotors]
    ours = ap.per_unit_rad_s2(af, full)
    theirs = ref.per_unit_rad_s2()
    tau = af.rotors[0].time_constant_s
    gains = dict(ref.gains)
    for name, default in ref.gains:
        k = {"RLL": 0, "PIT": 1, "YAW": 2}[name.split("_")[2]]
        if name.endswith("_D"):          # the motor's lag gets lead: D/P longer by tau
            default += gains[name[:-1] + "P"] * tau
            assert v[name] / v[name[:-1] + "P"] == pytest.approx(0.0036 / 0.135 + 0.05, rel=1e-3)
        assert v[name] * ours[k] == pytest.approx(default * theirs[k], rel=1e-3)
    # paper-x by hand: roll 4 x 0.5 x 8.2 N x 0.16 m / 0.009042
    assert ours[0] == pytest.approx(4 * 0.5 * 1.42e-5 * 760 ** 2 * 0.16 / 0.009042)
    heavy = replace(af, inertia_kg_m2=tuple(tuple(2 * x for x in row) for row in af.inertia_kg_m2))
    vh = {p.name: p.value for p in ap.derive(heavy)}
    assert vh["ATC_RAT_RLL_P"] == pytest.approx(2 * v["ATC_RAT_RLL_P"], rel=1e-3)


def test_parm_file_round_trip_and_cli(tmp_path, capsys):
    out = tmp_path / "x.parm"
    assert main(["ardupilot-params", "paper-x", "--out", str(out)]) == 0
    back = {p.name: p.value for p in ap.read_parm(out)}
    assert back == pytest.approx(values(), rel=1e-5)
    assert all(ln.startswith("#") or len(ln.split()) == 2 for ln in out.read_text().splitlines())
    capsys.readouterr()
    assert main(["ardupilot-params", "no-such-frame"]) == 2
    err = capsys.readouterr().err
    assert "no-such-frame" in err and err.count("\n") == 1


def test_bad_parm_file_is_one_line(tmp_path):
    p = tmp_path / "bad.parm"
    p.write_text("MOT_THST_HOVER\n")
    with pytest.raises(ap.UserError, match=r"bad.parm:1: expected 'NAME VALUE'"):
        ap.read_parm(p)
