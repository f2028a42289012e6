"""The pack on the wire: BATTERY_STATUS and SYS_STATUS in MAVLink's units (mV, cA, mAh, %), framed
and parsed by pymavlink, read back to the SI values a controller gets; a ground station's copy."""
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.control import wire
from xquad_hil.hil import codec
from xquad_hil.hil.gcs import GcsFace
from xquad_hil.sim.battery import BatteryState


def _round_trip(msg):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    return mav.parse_char(msg.pack(mav))


def test_battery_status_units_and_cells_round_trip():
    b = BatteryState(voltage_v=11.1, rest_voltage_v=11.4, current_a=9.87, consumed_mah=1240.4,
                     remaining_pct=43.6, cells=3, motor_scale=0.89)
    m = _round_trip(codec.battery_status(codec.battery_wire(b)))
    assert m.get_srcComponent() == 51 and m.get_type() == "BATTERY_STATUS"
    assert list(m.voltages) == [3700, 3700, 3700] + [65535] * 7
    assert (m.current_battery, m.current_consumed, m.battery_remaining) == (987, 1240, 44)
    assert m.type == mavlink.MAV_BATTERY_TYPE_LIPO and m.temperature == 32767     # unknown
    r = wire.battery_from_wire(codec.battery_status_wire(m))
    assert (r.voltage_v, r.current_a, r.consumed_mah, r.remaining_pct) == pytest.approx((11.1, 9.87, 1240, 44))
    failed = b._replace(cells=2, failed_cells=1, voltage_v=7.4)             # a failed cell reads 0 V, the others carry it
    assert list(codec.battery_wire(failed)[0][:3]) == [3700, 3700, 0]
    s = _round_trip(codec.sys_status(1, 1, 1, codec.battery_wire(b)))
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (11100, 987, 44)
    s = _round_trip(codec.sys_status(1, 1, 1))
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (65535, -1, -1)


def test_a_ground_station_gets_the_pack_once_a_second_with_sys_status():
    face = GcsFace()
    b = BatteryState(12.0, 12.2, 5.0, 10.0, 99.0, 3, 0.96)
    face.battery = lambda: b
    truth = SimpleNamespace(t_s=0.0, q_ned_frd=(1.0, 0.0, 0.0, 0.0), omega_frd_rad_s=(0.0,) * 3,
                            pos_ned_m=(0.0,) * 3, vel_ned_m_s=(0.0,) * 3, wind_ned_m_s=(0.0,) * 3, lat_deg=47.0, lon_deg=8.0, alt_m=500.0)
    face.step(SimpleNamespace(truth=truth, sticks=None))
    kinds = [m.get_type() for _, m in face.queue]
    assert kinds.count("BATTERY_STATUS") == 1 and kinds.count("SYS_STATUS") == 1
    sys_status = next(m for _, m in face.queue if m.get_type() == "SYS_STATUS")
    assert sys_status.voltage_battery == 12000


def test_battery_out_frames_the_pack_as_the_simulators_component_at_its_rate():
    """PX4 SITL's second link: 10 Hz of simulated time, system 1, component 51 (PX4's receiver
    takes an external battery from its own system id and another component)."""
    from xquad_hil.hil.battery_out import BatteryOut
    frames = []
    link = SimpleNamespace(send_raw=frames.append)
    b = BatteryState(11.7, 11.9, 8.0, 100.0, 95.0, 3, 0.93)
    out = BatteryOut(link, SimpleNamespace(battery=b), 10.0)
    for k in range(250):                                  # 1 s at 250 Hz
        out.step(SimpleNamespace(truth=SimpleNamespace(t_s=k * 0.004)))
    mav = mavlink.MAVLink(None)
    msgs = [mav.parse_char(f) for f in frames]
    assert len(msgs) == 10 and {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(1, 51)}
    assert [m.get_seq() for m in msgs] == list(range(10))
    assert msgs[0].voltages[:3] == [3900, 3900, 3900] and msgs[0].current_battery == 800
