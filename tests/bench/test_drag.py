"""`bench drag`: a flight with known drag, fitted back from its log in each format; the
airframe written flies the same legs at the same tilt; bad logs get one line."""
import json
import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil import load_airframe
from xquad_hil.bench.drag import fit_drag, steady_legs
from xquad_hil.bench.flightlog import FlightSamples, read_flight
from xquad_hil.cli import main
from xquad_hil.errors import UserError
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.hil import codec
from xquad_hil.sim.frames import euler_from_quat, quat_from_euler

TRUTH = "paper-x-aero"       # k_d 1.88e-4 N/((rad/s)(m/s)), c 0.0245 N/(m/s)^2
RATE_HZ = 50.0               # the cheapest rate se3 flies these legs at; the fit is exact at any
# drag-legs, shortened for the test budget: 4 legs (2, 4, 6, 8 m/s) about 4.5 s at speed each
LEGS = """
name = "legs"
duration_s = 37.0
controller = "se3"
self_level = true
[[step]]
t_s = 0.0
gesture = "arm"
[[reference]]
t_s = 0.3
kind = "hold"
pos_ned_m = [0.0, 0.0, -3.0]
speed_m_s = 3.0
""" + "".join(f"""[[reference]]
t_s = {t}
kind = "line"
to_ned_m = [{n}, 0.0, -3.0]
speed_m_s = {v}
""" for t, n, v in ((2.5, 13.0, 2.0), (11.0, -13.0, 4.0), (20.0, 26.0, 6.0), (29.0, -26.0, 8.0)))


class Truths:
    """A step observer keeping every 2nd step's truth (25 Hz, a log's rate)."""

    def __init__(self):
        self.rows, self.k = [], 0

    def step(self, sample):
        self.k += 1
        if self.k % 2 == 0:
            self.rows.append(sample.truth)

    def samples(self) -> FlightSamples:
        t = np.array([r.t_s for r in self.rows])
        v = np.array([r.vel_ned_m_s for r in self.rows])
        e = np.array([euler_from_quat(r.q_ned_frd) for r in self.rows])
        return FlightSamples(t, v, e, "truth")


def _fly_legs(folder, airframe) -> FlightSamples:
    (folder / "legs.toml").write_text(LEGS)
    obs = Truths()
    s = fly(FlightSpec.of(str(folder / "legs.toml"), airframe=str(airframe), link="direct", log_dir="",
                          rate_hz=RATE_HZ), observers=[obs])
    assert not s["crashed"]
    return obs.samples()


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    return _fly_legs(tmp_path_factory.mktemp("legs"), TRUTH)


def _tlog(path, s: FlightSamples):
    """HIL_STATE_QUATERNION as the bridge sends it (velocity in cm/s), stamped as a tlog."""
    mav = mavlink.MAVLink(None)
    with open(path, "wb") as f:
        for t, v, e in zip(s.time_s, s.vel_ned_m_s, s.euler_rad):
            truth = type("T", (), dict(vel_ned_m_s=tuple(v), q_ned_frd=quat_from_euler(*e),
                                        omega_frd_rad_s=(0, 0, 0), specific_force_frd_m_s2=(0, 0, -9.8),
                                        lat_deg=47.0, lon_deg=8.0, alt_m=500.0))
            f.write(struct.pack(">Q", int(1.7e15 + t * 1e6)) +
                    codec.hil_state_quaternion(int(t * 1e6), truth).pack(mav))


def _dataflash(path, s: FlightSamples, vel="XKF1"):
    """An ArduPilot dataflash log by its format: FMT records, then ATT (deg) and XKF1 (m/s)."""
    def fmt(typ, name, form, cols):
        length = 3 + struct.calcsize("<" + form.replace("n", "4s").replace("N", "16s").replace("Z", "64s"))
        return (b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", typ, length, name.encode(), form.encode(),
                                               cols.encode()))
    with open(path, "wb") as f:
        f.write(fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"))
        f.write(fmt(130, "ATT", "Qfff", "TimeUS,Roll,Pitch,Yaw"))
        f.write(fmt(131, vel, "QBfff", "TimeUS,C,VN,VE,VD"))
        for t, v, e in zip(s.time_s, s.vel_ned_m_s, np.degrees(s.euler_rad)):
            us = int(t * 1e6)
            f.write(b"\xa3\x95\x82" + struct.pack("<Qfff", us, *e))
            f.write(b"\xa3\x95\x83" + struct.pack("<QBfff", us, 0, *v))


def _ulog(path, s: FlightSamples):
    """A PX4 ULog by its format (version 1): F and A definitions, then D records of
    vehicle_attitude (q) and vehicle_local_position (vx, vy, vz), timestamps in us."""
    def msg(typ, body):
        return struct.pack("<HB", len(body), ord(typ)) + body
    with open(path, "wb") as f:
        f.write(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
        f.write(msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
        f.write(msg("F", b"vehicle_attitude:uint64_t timestamp;float[4] q;"))
        f.write(msg("F", b"vehicle_local_position:uint64_t timestamp;float vx;float vy;float vz;"))
        f.write(msg("A", struct.pack("<BH", 0, 0) + b"vehicle_attitude"))
        f.write(msg("A", struct.pack("<BH", 0, 1) + b"vehicle_local_position"))
        for t, v, e in zip(s.time_s, s.vel_ned_m_s, s.euler_rad):
            us = int(round(t * 1e6))
            f.write(msg("D", struct.pack("<HQ4f", 0, us, *quat_from_euler(*e))))
            f.write(msg("D", struct.pack("<HQ3f", 1, us, *v)))


def _inside(r, key, truth):
    lo, hi = r[key]["ci95"]
    return lo <= truth <= hi


def test_round_trip(flown, tmp_path, capsys):
    """Fly known drag, fit it from the tlog through the CLI, fly the airframe written."""
    af = load_airframe(TRUTH)
    log = tmp_path / "legs.tlog"
    _tlog(log, flown)
    out = tmp_path / "measured.toml"
    assert main(["bench", "drag", str(log), "--airframe", TRUTH, "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert len(r["legs"]) == 4
    assert [round(lg[0]) for lg in r["legs"]] == [2, 4, 6, 8]
    assert _inside(r, "rotor_drag_n_s2_rad_m", af.aero.h_force_inplane_n_s2_rad_m)
    assert _inside(r, "body_drag_n_s2_m2", af.drag_n_s2_m2)
    # the intervals say something: a 10 % wrong coefficient lies outside
    assert not _inside(r, "rotor_drag_n_s2_rad_m", 1.1 * af.aero.h_force_inplane_n_s2_rad_m)
    assert not _inside(r, "body_drag_n_s2_m2", 1.1 * af.drag_n_s2_m2)
    written = load_airframe(out)
    assert written.aero.h_force_inplane_n_s2_rad_m == pytest.approx(r["rotor_drag_n_s2_rad_m"]["value"], rel=1e-5)
    assert written.drag_n_s2_m2 == pytest.approx(r["body_drag_n_s2_m2"]["value"], rel=1e-5)
    assert written.aero.parasitic_drag_frd_n_s2_m2 == (0.0, 0.0, 0.0)
    assert written.aero.ground_effect and written.mass_kg == af.mass_kg
    again = steady_legs(_fly_legs(tmp_path, out))
    src = [lg[1] for lg in r["legs"]]
    assert [lg.tilt_deg for lg in again] == pytest.approx(src, rel=0.05)
    # 5 % tells: without its rotor drag the vehicle would tilt (m g tan = c v^2) far less
    for (v, tilt, _) in r["legs"]:
        assert math.degrees(math.atan(af.drag_n_s2_m2 * v * v / (af.mass_kg * 9.80665))) < 0.8 * tilt


def test_every_format_reads_the_same(flown, tmp_path):
    """The same flight as .rrd (our recording), ArduPilot .bin and PX4 .ulg (the .tlog: the
    round trip above): the same samples, the same fit."""
    from xquad_hil.record.recording import write_series
    af = load_airframe(TRUTH)
    t = list(flown.time_s)
    rrd = tmp_path / "legs.rrd"
    write_series(rrd, af, {"plots/vel_ned_m_s": (t, flown.vel_ned_m_s.tolist()),
                           "plots/attitude_deg": (t, np.degrees(flown.euler_rad).tolist())}, {})
    _dataflash(tmp_path / "legs.bin", flown)
    _ulog(tmp_path / "legs.ulg", flown)
    ref = fit_drag(flown, af)
    for name in ("legs.rrd", "legs.bin", "legs.ulg"):
        s = read_flight(tmp_path / name)
        assert len(s.time_s) == len(flown.time_s), name
        assert np.abs(s.vel_ned_m_s - flown.vel_ned_m_s).max() < 1e-5, name      # float32
        assert np.abs(np.sin(s.euler_rad - flown.euler_rad)).max() < 1e-5, name
        r = fit_drag(s, af)
        for k in ("rotor_drag_n_s2_rad_m", "body_drag_n_s2_m2"):          # in the truth's fit's interval
            assert _inside(ref, k, r[k]["value"]), (name, k)


def test_heading_does_not_matter(flown):
    """The same legs flown 60 deg east of north (velocity and yaw turned): the same fit."""
    a = math.radians(60.0)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    turned = FlightSamples(flown.time_s, flown.vel_ned_m_s @ Rz.T, flown.euler_rad + [0, 0, a], "turned")
    af = load_airframe(TRUTH)
    r0, r1 = fit_drag(flown, af), fit_drag(turned, af)
    for k in ("rotor_drag_n_s2_rad_m", "body_drag_n_s2_m2"):
        assert r1[k]["value"] == pytest.approx(r0[k]["value"], rel=1e-9)
    assert [lg[1] for lg in r1["legs"]] == pytest.approx([lg[1] for lg in r0["legs"]], rel=1e-9)


def test_guide_drag_step(flown, tmp_path):
    """`bench guide`'s drag step: the flight to fly, the log's fit, the airframe with it."""
    from xquad_hil.bench.guide import guide
    _tlog(tmp_path / "drag-legs.tlog", flown)
    said, errs = [], []
    answers = iter(["s", "s", "s", "s", ""])
    out = tmp_path / "g.toml"
    assert guide(out, tmp_path, inp=lambda _: next(answers), out=said.append, err=errs.append) == 0
    text = "\n".join(said)
    assert "5. Rotor and body drag" in text and "--scenario drag-legs" in text and "rotor drag k_d" in text
    af = load_airframe(out)
    assert af.aero.h_force_inplane_n_s2_rad_m == pytest.approx(1.88e-4, rel=0.01)
    assert af.drag_n_s2_m2 == pytest.approx(0.0245, rel=0.01) and not errs
    assert "--drag " + str(tmp_path / "drag-legs.tlog") in said[-1]


def _cut(s: FlightSamples, i0, i1) -> FlightSamples:
    return FlightSamples(s.time_s[i0:i1], s.vel_ned_m_s[i0:i1], s.euler_rad[i0:i1], s.source)


def test_bad_logs(flown, tmp_path, capsys):
    af = load_airframe(TRUTH)
    with pytest.raises(UserError, match="too short: 1.0 s"):
        fit_drag(_cut(flown, 0, 26), af, "x.tlog")
    with pytest.raises(UserError, match="no steady leg"):
        fit_drag(_cut(flown, 0, 120), af, "x.tlog")       # take-off, hover and the first ramp
    legs = steady_legs(flown)
    with pytest.raises(UserError, match="1 steady leg"):
        fit_drag(_cut(flown, 0, legs[0].i1 + 10), af, "x.tlog")
    # missing fields, by format
    mav = mavlink.MAVLink(None)
    p = tmp_path / "att.tlog"
    p.write_bytes(struct.pack(">Q", 1) + mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0).pack(mav))
    _dataflash(tmp_path / "gpsless.bin", _cut(flown, 0, 5), vel="BARO")
    (tmp_path / "x.csv").write_text("a,b\n")
    (tmp_path / "empty.rrd").write_bytes(b"")
    for name, msg in (("att.tlog", "no HIL_STATE_QUATERNION, and no LOCAL_POSITION_NED"),
                      ("gpsless.bin", "no XKF1, NKF1 or GPS velocity"),
                      ("x.csv", "unknown log type .csv"), ("empty.rrd", "not a readable Rerun recording"),
                      ("nothere.ulg", "file not found")):
        assert main(["bench", "drag", str(tmp_path / name), "--airframe", TRUTH]) == 2, name
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, (name, err)
