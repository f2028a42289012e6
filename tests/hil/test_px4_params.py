"""PX4 parameters derived from an airframe, the .params file, and the parameter protocol."""
import struct
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.cli import main
from xquad_hil.errors import UserError
from xquad_hil.hil import px4_params as pp
from xquad_hil.sim.airframe import load_airframe

AF = load_airframe("paper-x")


def _by_name(params):
    return {p.name: p for p in params}


def test_paper_x_values_by_hand():
    p = _by_name(pp.for_airframe("paper-x"))
    # K_T 1.42e-5 N/(rad/s)^2 at 760 rad/s full throttle: 8.20192 N per rotor.
    full = 1.42e-5 * 760.0 ** 2
    assert p["CA_ROTOR0_CT"].value == pytest.approx(full, abs=1e-3)
    # 1.1 kg x 9.80665 / (4 x 8.20192 N) = 0.32880
    assert p["MPC_THR_HOVER"].value == pytest.approx(1.1 * 9.80665 / (4 * full), abs=1e-4)
    assert p["MPC_THR_HOVER"].value == pytest.approx(0.3288, abs=1e-4)
    # speed linear in throttle through zero: thrust = u^2 exactly, PX4's f = 1
    assert p["THR_MDL_FAC"].value == pytest.approx(1.0, abs=1e-4)
    assert p["CA_ROTOR_COUNT"].value == 4 and p["CA_ROTOR_COUNT"].type == pp.INT32
    # PX4 output order 0 FR (ccw), 1 RL (ccw), 2 FL (cw), 3 RR (cw); offsets 0.16 m
    km = 2.35e-7 / 1.42e-5
    want = {0: (0.16, 0.16, km), 1: (-0.16, -0.16, km), 2: (0.16, -0.16, -km), 3: (-0.16, 0.16, -km)}
    for o, (x, y, k) in want.items():
        assert p[f"CA_ROTOR{o}_PX"].value == pytest.approx(x)
        assert p[f"CA_ROTOR{o}_PY"].value == pytest.approx(y)
        assert p[f"CA_ROTOR{o}_KM"].value == pytest.approx(k, abs=1e-5)
    # T/W = 3.04: both limits stay at PX4's defaults for this airframe
    assert p["MPC_TILTMAX_AIR"].value == 45.0 and p["MPC_ACC_UP_MAX"].value == 4.0


def test_hover_throttle_is_where_the_physics_hovers():
    p = _by_name(pp.for_airframe("paper-x"))
    f, t = p["THR_MDL_FAC"].value, p["MPC_THR_HOVER"].value
    u = (-(1 - f) + np.sqrt((1 - f) ** 2 + 4 * f * t)) / (2 * f)      # PX4's inverse thrust model
    assert AF.throttle_to_speed(u) == pytest.approx(AF.hover_speed_rad_s(), rel=1e-3)
    assert u == pytest.approx(0.573, abs=0.001)       # "hover at throttle 0.57"


def test_thrust_factor_for_an_offset_curve_matches_least_squares():
    af = replace(AF, throttle_curve=((0.0, 100.0), (1.0, 760.0)))
    u = np.linspace(0, 1, 101)
    t = ((100 + 660 * u) / 760) ** 2
    a = (u * u - u)[:, None]
    f = np.linalg.lstsq(a, t - u, rcond=None)[0][0]
    assert 0.5 < f < 0.9
    assert pp.thrust_model_factor(af) == pytest.approx(f, abs=1e-9)


def test_heavier_airframe_lowers_the_mass_limits_and_too_heavy_fails():
    heavy = replace(AF, mass_kg=2.6)            # hover 0.777 of full thrust
    p = _by_name(pp.derive(heavy, [(0, 3), (1, 1), (2, 2), (3, 0)]))
    hover = 2.6 * 9.80665 / (4 * 1.42e-5 * 760 ** 2)
    assert p["MPC_THR_HOVER"].value == pytest.approx(hover, abs=1e-4)
    assert p["MPC_TILTMAX_AIR"].value == pytest.approx(np.degrees(np.arccos(1.2 * hover)), abs=0.1)
    assert p["MPC_ACC_UP_MAX"].value == pytest.approx(9.80665 * (1 / (1.2 * hover) - 1), abs=0.01)
    with pytest.raises(UserError, match="cannot lift"):
        pp.derive(replace(AF, mass_kg=4.0), [(0, 3), (1, 1), (2, 2), (3, 0)])


def test_params_file_round_trip_atomic_and_cli(tmp_path, capsys):
    out = tmp_path / "paper-x.params"
    assert main(["px4-params", "paper-x", "--out", str(out)]) == 0
    text = out.read_text()
    assert "\tMPC_THR_HOVER\t0.3288\t9" in text and "\tCA_ROTOR_COUNT\t4\t6" in text
    assert list(tmp_path.iterdir()) == [out]              # no temporary left behind
    back = _by_name(pp.read_qgc(out))
    assert back["CA_ROTOR2_KM"].value == pytest.approx(-0.01655) and back["CA_ROTOR_COUNT"].type == pp.INT32
    assert main(["px4-params", "no-such-airframe"]) == 2
    assert main(["px4-params", "paper-x", "--out", str(tmp_path / "no" / "dir.params")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("xquad-hil: error:") == 2
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tMPC_THR_HOVER\n")
    with pytest.raises(UserError, match="bad.params:1"):
        pp.read_qgc(bad)


def _value(name, wire, typ):
    return mavlink.MAVLink_param_value_message(name.encode(), wire, typ, 10, 0)


def test_setter_confirms_each_echo_retries_and_reports():
    params = [pp.Param("MPC_THR_HOVER", 0.3288, pp.REAL32), pp.Param("CA_ROTOR_COUNT", 4, pp.INT32),
              pp.Param("NO_SUCH", 1.0, pp.REAL32)]
    s = pp.ParamSetter(params, retry_s=0.5, tries=2)
    first = s.messages(0.0)
    assert [m.param_id for m in first] == ["MPC_THR_HOVER", "CA_ROTOR_COUNT", "NO_SUCH"]
    ints = [m for m in first if m.param_type == pp.INT32][0]
    assert struct.unpack("<i", struct.pack("<f", ints.param_value))[0] == 4      # bytewise
    assert s.messages(0.1) == []                      # not yet due again
    s.take(_value("MPC_THR_HOVER", 0.3288, pp.REAL32))
    s.take(_value("CA_ROTOR_COUNT", struct.unpack("<f", struct.pack("<i", 6))[0], pp.INT32))
    assert [m.param_id for m in s.messages(0.6)] == ["NO_SUCH"]     # resent once
    assert s.messages(1.2) == [] and s.done
    assert s.failed == ["NO_SUCH"] and s.rejected == ["CA_ROTOR_COUNT=" + format(
        struct.unpack("<f", struct.pack("<i", 6))[0], "g")]
    assert "1 of 3 set" in s.summary()


def test_param_node_sets_after_the_autopilot_heartbeat():
    got = []
    node = pp.ParamNode([pp.Param("MPC_THR_HOVER", 0.33, pp.REAL32)], report=got.append)
    assert node.tick(0.0) == []                       # nothing before the board's heartbeat
    board = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    rx = mavlink.MAVLink(None)
    hb = rx.decode(bytearray(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(board)))
    node.handle(hb)
    out = node.tick(1.0)
    assert len(out) == 1 and out[0].get_type() == "PARAM_SET"
    assert (out[0].target_system, out[0].target_component) == (7, 1)
    assert node.tick(1.1) == []                       # not resent before retry_s
    node.handle(rx.decode(bytearray(_value("MPC_THR_HOVER", 0.33, pp.REAL32).pack(board))))
    node.tick(1.2)
    assert got == ["PX4 parameters: 1 of 1 set"]
