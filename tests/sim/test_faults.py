"""Faults: their specs (a bad one is one line naming the key) and what each does to the
simulator's rotors and samples, against the same flight without it."""
import dataclasses
import math

import pytest

from xquad_hil.config import ConfigError
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.faults import check_faults, parse_fault
from xquad_hil.sim.simulator import Simulator

DT_S = 0.004
AF = load_airframe("paper-x")


def _fly(faults, steps=500, cmd=None, af=AF, noise=False):
    """Hover commands from 10 m for `steps` steps; a list of (truth, imu, gps) per step."""
    sim = Simulator(af, seed=3, noise=noise)
    sim.schedule(parse_fault(f) for f in faults)
    w = af.hover_speed_rad_s()
    sim.reset(pos_ned_m=(0, 0, -10), rotor_speed_rad_s=[w] * 4)
    out = []
    for _ in range(steps):
        sim.step(DT_S, cmd or [w] * 4)
        out.append((sim.truth, sim.imu, sim.gps))
    return sim, out


def test_motor_efficiency_stop_and_stuck_on_one_rotor():
    w = AF.hover_speed_rad_s()
    sim, out = _fly(["motor rotor=2 efficiency=0.49 at=0.2 end=1.0"], steps=400)
    speeds = [tr.rotor_speed_rad_s for tr, _, _ in out]
    assert speeds[40][1] == pytest.approx(w)                        # before: as commanded
    assert speeds[240][1] == pytest.approx(0.7 * w, rel=1e-4)       # thrust 0.49: speed 0.7
    assert speeds[240][0] == pytest.approx(w)                       # the other rotors untouched
    assert speeds[-1][1] == pytest.approx(w, rel=1e-3)              # ended at 1 s, recovered
    assert [(e.kind, round(e.t_s, 3)) for e in sim.events] == [("fault", 0.2), ("fault-end", 1.0)]
    assert sim.events[0].text == "motor rotor=2 efficiency=0.49 at t=0.20 s"
    _, out = _fly(["motor rotor=3 stop at=0"], steps=200)
    assert out[-1][0].rotor_speed_rad_s[2] < 1.0
    _, out = _fly(["motor rotor=4 stuck_rad_s=300 at=0"], steps=200)
    assert out[-1][0].rotor_speed_rad_s[3] == pytest.approx(300.0, rel=1e-4)


def test_a_propeller_loses_thrust_at_the_same_speed_and_shakes_once_a_revolution():
    w = AF.hover_speed_rad_s()
    sim, out = _fly(["propeller rotor=1 thrust_loss=0.5 vibration_m_s2=2 at=0"], steps=300)
    tr, imu, _ = out[-1]
    assert tr.rotor_speed_rad_s[0] == pytest.approx(w)
    assert sim.model.kt[0] == pytest.approx(0.5 * AF.rotors[0].k_thrust)
    assert sim.model.kt[1] == AF.rotors[1].k_thrust
    _, plain = _fly(["propeller rotor=1 thrust_loss=0.5 at=0"], steps=300)      # the same, still
    assert [o[0] for o in plain] == [o[0] for o in out]                          # it flies the same
    dx = [o[1].accel_frd_m_s2[0] - p[1].accel_frd_m_s2[0] for o, p in zip(out[:250], plain[:250])]
    assert max(dx) == pytest.approx(2.0, abs=0.1) and min(dx) == pytest.approx(-2.0, abs=0.1)
    # once a revolution: w rad/s is w / 2 pi Hz; the sign changes twice per period
    crossings = sum(a * b < 0 for a, b in zip(dx, dx[1:]))
    assert crossings == pytest.approx(2 * 250 * DT_S * w / (2 * math.pi), abs=2)


def test_gps_loss_glitch_jamming_and_degraded():
    _, plain = _fly([], steps=1000, noise=True)
    fixes = [g for _, _, g in plain if g is not None]
    _, lost = _fly(["gps loss at=2 end=3"], steps=1000, noise=True)
    t_fix = [g.t_s for _, _, g in lost if g is not None]
    assert t_fix and not [t for t in t_fix if 2.0 - 0.11 <= t < 3.0 - 0.11 - 1e-6]   # none released 2..3 s
    _, glitch = _fly(["gps glitch_ned_m=5,0,0 at=2"], steps=1000, noise=True)
    geo = Simulator(AF).geo
    for (_, _, g), (_, _, p) in zip(glitch[600:], plain[600:]):
        if g is not None:
            assert geo.geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m)[0] - \
                geo.geodetic_to_ned(p.lat_deg, p.lon_deg, p.alt_m)[0] == pytest.approx(5.0, abs=1e-6)
    _, jam = _fly(["gps jamming at=2"], steps=1000, noise=True)
    late = [g for _, _, g in jam[600:] if g is not None]
    assert late and all(g.fix_type == 0 and g.satellites == 0 for g in late)
    _, deg = _fly(["gps degraded=10 at=0"], steps=1000, noise=True)
    d = [g for _, _, g in deg if g is not None]
    assert len(d) == len(fixes) and all(g.eph_m == pytest.approx(10 * f.eph_m) for g, f in zip(d, fixes))


def test_imu_baro_and_mag_faults_change_only_their_readings():
    _, plain = _fly([], steps=300, noise=True)
    _, f = _fly(["imu accel_bias_m_s2=0.5,0,0 gyro_bias_rad_s=0,0.1,0 at=0.4", "mag field_frd_ga=0.2,0,0 at=0",
                 "baro freeze at=0.4"], steps=300, noise=True)
    (tp, ip, _), (tf, i_f, _) = plain[200], f[200]
    assert tp == tf                                                  # the vehicle flies the same
    assert i_f.accel_frd_m_s2[0] - ip.accel_frd_m_s2[0] == pytest.approx(0.5)
    assert i_f.gyro_frd_rad_s[1] - ip.gyro_frd_rad_s[1] == pytest.approx(0.1)
    assert i_f.mag_frd_ga[0] - ip.mag_frd_ga[0] == pytest.approx(0.2)
    assert {o[1].pressure_alt_m for o in f[100:]} == {f[100][1].pressure_alt_m}   # frozen at 0.4 s
    assert f[50][1].pressure_alt_m == plain[50][1].pressure_alt_m
    _, clip = _fly(["imu accel_clip_m_s2=5 at=0"], steps=50)
    assert all(abs(v) <= 5.0 for _, i, _ in clip for v in i.accel_frd_m_s2)     # gravity 9.8 clipped
    _, drift = _fly(["baro drift_m_s=0.5 at=0"], steps=500)
    _, still = _fly([], steps=500)
    assert drift[-1][1].pressure_alt_m - still[-1][1].pressure_alt_m == pytest.approx(0.5 * 2.0, rel=1e-3)


def test_battery_faults_a_cell_and_capacity():
    af = load_airframe("paper-x-3s")
    sim, _ = _fly(["battery cell_failed at=0.5"], steps=200, af=af)
    assert sim.battery.cells == 2 and sim.battery.rest_voltage_v < 2 * 4.2
    sim, _ = _fly(["battery capacity_lost=0.5 at=0"], steps=10, af=af)
    assert sim.battery.remaining_pct < 50.0


@pytest.mark.parametrize("spec, key", [
    ("", "kind"), ("rocket at=1", "kind"), ("motor rotor=1 efficiency=1.5 at=1", "efficiency"),
    ("motor rotor=1 at=1", "kind"), ("motor efficiency=0.5 at=1", "rotor"),
    ("motor rotor=1 stop efficiency=0.5 at=1", "stop"), ("motor rotor=1 stop", "at_s"),
    ("gps loss at=5 end=4", "end_s"), ("gps loss=3 at=1", "loss"), ("imu noise=0.5 at=0", "noise"),
    ("gps glitch_ned_m=1,2 at=0", "glitch_ned_m"), ("baro drift_m_s=-1 at=0", "drift_m_s"),
    ("link drop=0.5 colour=red at=0", "colour"), ("motor rotor=1 stop at=1 at=2", "at_s"),
    ("imu at=0", "kind"), ("gps 'loss at=0", "No closing quotation")])
def test_a_bad_fault_spec_is_one_line_naming_the_key(spec, key):
    with pytest.raises(ConfigError) as e:
        parse_fault(spec)
    msg = str(e.value)
    assert "\n" not in msg and key in msg and msg.startswith("--fault")


def test_a_fault_on_a_missing_rotor_or_battery_is_refused_before_flight():
    with pytest.raises(ConfigError, match="paper-x has no rotor 7 .its rotors: 1, 2, 3, 4."):
        check_faults([parse_fault("motor rotor=7 stop at=1")], AF)
    with pytest.raises(ConfigError, match="no \\[battery\\]"):
        check_faults([parse_fault("battery cell_failed at=1")], AF)
    check_faults([parse_fault("motor rotor=4 stop at=1")], AF)


def test_faults_leave_the_other_streams_alone():
    """A fault of its own randomness (degraded GPS, scaled IMU noise) draws from its own stream:
    the IMU before the fault is the plain flight's, bit for bit."""
    _, plain = _fly([], steps=200, noise=True)
    _, f = _fly(["imu noise=3 at=0.4"], steps=200, noise=True)
    assert [o[1] for o in plain[:99]] == [o[1] for o in f[:99]]
    assert [o[1] for o in plain[100:]] != [o[1] for o in f[100:]]
    assert dataclasses.asdict(parse_fault("gps degraded=2 at=1 end=2")) == {
        "kind": "gps", "at_s": 1.0, "end_s": 2.0, "values": (("degraded", 2.0),)}


def test_a_link_fault_drops_its_share_of_sensor_messages_and_delays_the_rest():
    sim, out = _fly(["link drop=0.3 at=0 end=8"], steps=2500)
    drops = 0
    sim2 = Simulator(AF, seed=3, noise=False)
    sim2.schedule([parse_fault("link drop=0.3 at=0 end=8")])
    for _ in range(2000):
        sim2.step(DT_S, [AF.hover_speed_rad_s()] * 4)
        drops += sim2.injection.dropped
    assert drops / 2000 == pytest.approx(0.3, abs=3 * math.sqrt(0.3 * 0.7 / 2000))   # 3 sigma
    assert [e.kind for e in sim.events] == ["fault", "fault-end"] and not sim.injection.dropped
    _, plain = _fly([], steps=100, noise=True)
    _, late = _fly(["link latency_s=0.02 at=0.2"], steps=100, noise=True)
    assert [o[1] for o in late[:49]] == [o[1] for o in plain[:49]]
    assert [o[1] for o in late[60:]] == [o[1] for o in plain[55:95]]   # 5 steps of 4 ms behind
    with pytest.raises(ConfigError, match="drop: a lockstep link waits"):
        check_faults([parse_fault("link drop=0.1 at=1")], AF, lockstep_link=True)


def test_a_sweep_axis_sets_a_key_on_every_fault_of_its_kind_checked_as_a_spec_is():
    from xquad_hil.sim.faults import with_value
    fs = (parse_fault("motor rotor=1 efficiency=1.0 at=5"), parse_fault("gps loss at=3"))
    m, g = with_value(fs, "motor.efficiency", 0.6)
    assert m.get("efficiency") == 0.6 and m.get("rotor") == 1 and g == fs[1]
    assert [f.at_s for f in with_value(fs, "at_s", 7.5)] == [7.5, 7.5]
    assert with_value(fs, "motor.stop", True)[0].label == "motor rotor=1 stop"     # another mode replaces
    with pytest.raises(ConfigError, match=r"fault\.motor\.efficiency: efficiency: must be 0\.\.1"):
        with_value(fs, "motor.efficiency", 1.4)
    with pytest.raises(ConfigError, match=r"fault\.imu\.noise: imu: the flight has no imu fault"):
        with_value(fs, "imu.noise", 2.0)
    with pytest.raises(ConfigError, match=r"fault\.motor\.colour: colour: unknown key"):
        with_value(fs, "motor.colour", 1.0)


@pytest.mark.parametrize("cmd, spec, says", [
    ("fly", "motor rotor=5 stop at=3", "rotor: paper-x has no rotor 5"),
    ("fly", "motor rotor=1 efficiency=2 at=3", "efficiency: must be 0..1, got 2.0"),
    ("fly", "link drop=0.2 at=3", "drop: a lockstep link waits"),
    ("hil", "gps nonsense at=1", "nonsense: unknown key for a gps fault"),
    ("hil", "battery cell_failed at=1", "paper-x has no [battery]")])
def test_a_bad_fault_on_the_command_line_is_one_line_and_exit_2_before_anything_starts(
        tmp_path, capsys, cmd, spec, says):
    from xquad_hil.cli import main
    extra = ["--link", "mem"] if cmd == "fly" else ["--profile", "kk2"]
    assert main([cmd, *extra, "--log-dir", str(tmp_path / "logs"), "--fault", spec]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "\n" not in err
    assert not (tmp_path / "logs").exists()                  # nothing started: no run, no logs


def test_a_flight_spec_carries_its_faults_as_toml_and_back(tmp_path):
    from xquad_hil.flightspec import FlightSpec, load_spec, to_toml
    faults = (parse_fault("motor rotor=1 efficiency=0.7 at=5"), parse_fault("gps glitch_ned_m=5,0,0 at=8 end=12"))
    spec = FlightSpec.of("hover", link="direct", faults=faults)
    text = to_toml(spec)
    assert text.count("[[faults]]") == 2 and "glitch_ned_m = [5.0, 0.0, 0.0]" in text
    (tmp_path / "f.toml").write_text(text)
    assert load_spec(tmp_path / "f.toml") == spec
    (tmp_path / "bad.toml").write_text(text.replace("efficiency = 0.7", "efficiency = 7.0"))
    with pytest.raises(ConfigError, match=r"bad\.toml: faults\[0\]\.efficiency: must be 0\.\.1"):
        load_spec(tmp_path / "bad.toml")
