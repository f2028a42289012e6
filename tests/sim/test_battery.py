"""The flight pack: its current from the rotors' shaft power, its sag, its drain, and the motors
it limits; checked against the hover power worked out here from the airframe's constants and
an independent integration of the charge drawn over the flight."""
import dataclasses
import math

import numpy as np
import pytest

from xquad_hil.config import ConfigError
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.battery import LIPO_CELL_CURVE, load_current_a
from xquad_hil.sim.simulator import Simulator

DT_S = 0.004


def _hover_power_w(af) -> float:
    """Shaft power of a hover: four rotors at w_h = sqrt(m g / 4 K_T), each K_D w_h^3."""
    w = af.hover_speed_rad_s()
    return sum(r.k_torque * w ** 3 for r in af.rotors)


def _current_a(rest_v, r_ohm, p_w) -> float:
    """P = (V - I R) I for I, the smaller root (written out here, not the module's)."""
    return (rest_v - math.sqrt(rest_v ** 2 - 4 * r_ohm * p_w)) / (2 * r_ohm)


def _rest_v(cells, soc_pct) -> float:
    s, v = np.array(LIPO_CELL_CURVE).T
    return cells * float(np.interp(soc_pct, s, v))


def _hover(af, until):
    """Hold a hover at 10 m with exact rotor commands (w_h over the pack's V / V_full) until
    until(sim, command) says stop; returns the simulator."""
    sim = Simulator(af, noise=False, drag=False)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0, 0, -10), rotor_speed_rad_s=[w] * 4)
    while True:
        scale = sim.battery.motor_scale
        cmd = w / scale if scale else math.inf
        if until(sim, cmd):
            return sim
        sim.step(DT_S, [cmd] * 4)


def test_paper_x_hover_current_on_its_3s_2200_pack_and_the_flight_it_gives():
    af = load_airframe("paper-x-3s")
    b = af.battery
    assert (b.cells, b.capacity_mah) == (3, 2200.0)
    p_elec = _hover_power_w(af) / (b.esc_efficiency * b.motor_efficiency)
    i_full = _current_a(3 * 4.173, b.resistance_ohm, p_elec)
    assert 8.0 < i_full < 9.5                        # about 8.8 A: a 1.1 kg quad on 10-inch props
    sim = _hover(af, lambda s, c: s.t >= 1.0)
    st = sim.battery
    i_now = _current_a(_rest_v(3, st.remaining_pct), b.resistance_ohm, p_elec)
    assert st.current_a == pytest.approx(i_now, rel=1e-3)
    assert st.voltage_v == pytest.approx(st.rest_voltage_v - i_now * b.resistance_ohm, rel=1e-6)
    assert st.consumed_mah == pytest.approx(i_full / 3.6, rel=2e-3)     # 1 s of it
    assert sim.truth.pos_ned_m[2] == pytest.approx(-10.0, abs=1e-3)
    # A full pack's hover lasts, by its current: about 13-16 min (the summary's figure of merit)
    assert 13 * 60 < 2200 * 3.6 / i_full < 16 * 60


def test_a_hover_lasts_what_its_capacity_gives_then_the_motors_cannot_hold_it():
    """A 20 mAh pack: the hover lasts until the sagging pack cannot turn w_h at full command. The
    time is the charge integrated against the current here: dt = dQ / I(Q), I from P = V I."""
    af = load_airframe("paper-x-3s")
    b = dataclasses.replace(af.battery, capacity_mah=20.0)
    af = dataclasses.replace(af, battery=b)
    w_h, w_max = af.hover_speed_rad_s(), af.rotors[0].max_speed_rad_s
    p = _hover_power_w(af) / (b.esc_efficiency * b.motor_efficiency)
    full_v = 3 * 4.173
    q = np.linspace(0.0, 20.0, 200001)                  # mAh drawn
    rest = np.array([_rest_v(3, 100 * (1 - x / 20.0)) for x in q[::100]])
    rest = np.interp(q, q[::100], rest)
    i = (rest - np.sqrt(np.maximum(rest ** 2 - 4 * b.resistance_ohm * p, 0))) / (2 * b.resistance_ohm)
    v = rest - i * b.resistance_ohm
    end = np.argmax(v * w_max / full_v < w_h)           # the pack can no longer turn w_h
    dt_h = np.diff(q[:end + 1]) * 3.6 / (0.5 * (i[:end] + i[1:end + 1]))
    expected_s = float(dt_h.sum())
    sim = _hover(af, lambda s, c: c > w_max)
    assert 7.0 < expected_s < 9.0
    assert sim.t == pytest.approx(expected_s, rel=0.01)
    # the flight length follows the capacity: twice the pack, twice the hover (within the tail's share)
    af2 = dataclasses.replace(af, battery=dataclasses.replace(b, capacity_mah=40.0))
    assert _hover(af2, lambda s, c: c > w_max).t == pytest.approx(2 * sim.t, rel=0.01)


def test_a_dead_pack_turns_no_rotor_and_a_full_one_sags_under_load():
    af = load_airframe("paper-x-3s")
    af = dataclasses.replace(af, battery=dataclasses.replace(af.battery, capacity_mah=2.0))
    sim = Simulator(af, noise=False)
    sim.reset(pos_ned_m=(0, 0, -50))
    v0 = sim.battery.voltage_v
    assert v0 == pytest.approx(3 * 4.173)               # at rest: the full cell voltage, no sag
    sim.step(DT_S, [760.0] * 4)
    sim.step(DT_S, [760.0] * 4)
    assert sim.battery.voltage_v < sim.battery.rest_voltage_v < v0
    for _ in range(2000):                               # full command until the pack is empty
        sim.step(DT_S, [760.0] * 4)
    assert sim.battery.motor_scale == 0.0 and sim.battery.remaining_pct == 0.0
    assert max(sim.truth.rotor_speed_rad_s) < 1.0       # spun down through the motor lag


def test_no_battery_section_no_injection():
    assert load_airframe("paper-x").battery is None
    sim = Simulator(load_airframe("paper-x"))
    assert sim.injection is None and sim.battery is None


def test_current_solves_the_power_balance():
    for v, r, p in ((12.5, 0.025, 100.0), (11.1, 0.1, 300.0), (4.2, 0.0, 10.0)):
        i = load_current_a(v, r, p)
        assert (v - i * r) * i == pytest.approx(p, rel=1e-12)
    assert load_current_a(10.0, 1.0, 1000.0) == 5.0     # beyond V^2/4R: the most it gives


@pytest.mark.parametrize("line, key", [
    ("cells = 0", "battery.cells"), ("esc_efficiency = 1.2", "battery.esc_efficiency"),
    ("cell_curve = [[0.0, 3.0], [100.0, 4.2]]", "battery.cell_curve"),
    ("cell_curve = [[5.0, 4.0], [100.0, 3.0]]", "battery.cell_curve"), ("volts = 3", "battery.volts")])
def test_a_bad_battery_table_is_one_line_naming_its_key(tmp_path, line, key):
    from xquad_hil.config import data_path
    text = data_path("airframes", "paper-x-3s").read_text()
    key_name = line.split(" =")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(key_name + " =")]
    p = tmp_path / "a.toml"
    p.write_text("\n".join(lines + [line]) + "\n")          # [battery] is the file's last table
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as e:
        load_airframe(p)
    assert "\n" not in str(e.value)
