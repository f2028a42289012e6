"""The emulated KK-2 meets a sagging pack and a motor out: its low-voltage alarm sounds at its
threshold, and a quad that loses a motor comes down, as on the real board. A CI flight
(tests/flights/kk2-low-battery-motor-out.toml) over the in-memory MAVLink link, its tlog read back."""
from pathlib import Path

import pytest
from pymavlink import mavutil

from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.kk2.control import LVA_HYSTERESIS_V, Kk2
from xquad_hil.record.recording import read_events, read_series

FLIGHT = Path(__file__).resolve().parents[1] / "flights" / "kk2-low-battery-motor-out.toml"


def test_the_alarm_sounds_below_its_setting_and_stops_above_it_plus_hysteresis():
    b = Kk2()
    b.s.ALARM_V10 = 105
    said = []
    v = 11.0
    for k in range(400):                   # a pack falling 2 mV a loop, then recovering
        v += -0.002 if k < 300 else 0.01
        b.loop(k / 400, (0.0, 0.0, 0.0), (0.0, 0.0, -9.8), v)
        if b.messages:
            said.append((k, b.battery_v, b.messages.pop()))
    (k_on, lp_on, on), (k_off, lp_off, off) = said
    assert on == f"low voltage alarm: {lp_on:.2f} V (alarm 10.5 V)" and 10.5 - 0.002 <= lp_on < 10.5
    assert off.startswith("low voltage alarm off") and lp_off > 10.5 + LVA_HYSTERESIS_V
    quiet = Kk2()                          # 0: the alarm off, as the board's default
    quiet.loop(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.8), 3.0)
    assert not quiet.messages and not quiet.alarm


def test_low_battery_and_a_motor_out_on_the_kk2_quad_a_ci_flight(tmp_path):
    s = fly(FlightSpec.of(str(FLIGHT), link="direct", airframe="paper-x-3s", log_dir=tmp_path, recorder=False))
    assert s["met"], [v["line"] for v in s["expectations"]]             # crashed = true, tilt >= 45
    ev = {e.split(": ", 1)[1].split(" at t=")[0]: float(e.split()[0]) for e in s["events"]}
    t_cap, t_motor = ev["battery capacity_lost=0.991"], ev["motor rotor=1 stop"]
    alarm = [e for e in s["events"] if "low voltage alarm:" in e]
    assert len(alarm) == 1
    t_alarm, v_alarm = float(alarm[0].split()[0]), float(alarm[0].split("alarm: ")[1].split()[0])
    assert (t_cap, t_motor) == (3.0, 8.0) and t_cap < t_alarm < t_motor
    assert 10.45 <= v_alarm <= 10.5
    t_crash = [float(e.split()[0]) for e in s["events"] if " crash: " in e]
    assert len(t_crash) == 1 and t_motor < t_crash[0] < t_motor + 1.5
    assert s["battery"]["min_v"] < 10.5 < s["battery"]["start_v"]
    assert [f["kind"] for f in s["faults"]] == ["battery", "motor"]



def test_over_mavlink_a_fault_is_a_statustext_from_the_simulator_and_the_pack_battery_status(tmp_path):
    """The same flight's first 3.2 s over the in-memory link: the fault a STATUSTEXT from the
    simulator's component (51) in the tlog, the pack's BATTERY_STATUS at 10 Hz (the board's reading);
    in the recording, the fault on the timeline and the pack's plots."""
    s = fly(FlightSpec.of(str(FLIGHT), link="mem", airframe="paper-x-3s", log_dir=tmp_path, duration_s=3.2))
    assert "fault: battery capacity_lost=0.991 at t=3.00 s" in read_events(s["rrd"])
    t, v = read_series(s["rrd"], "plots/battery/voltage_v")
    assert len(t) == 33 and v[0].tolist() == [3 * 4.173] * 2 and v[-1, 0] < v[-1, 1] < v[0, 1]   # sag below rest
    m = mavutil.mavlink_connection(s["tlog"])
    texts, volts = [], []
    while (msg := m.recv_match(type=["STATUSTEXT", "BATTERY_STATUS"])) is not None:
        if msg.get_type() == "STATUSTEXT":
            texts.append((msg.get_srcComponent(), msg.text))
        else:
            volts.append(sum(c for c in msg.voltages if c != 65535) / 1000)
    assert (51, "fault: battery capacity_lost=0.991 at t=3.00 s") in texts
    assert (1, "armed") in texts                                        # the board's own words
    assert len(volts) == pytest.approx(10 * s["sim_duration_s"], abs=1)
    assert volts[0] == pytest.approx(3 * 4.173, abs=0.002)             # a full pack at rest
    assert min(volts) == pytest.approx(s["battery"]["min_v"], abs=0.05)
