"""`xquad-hil replay FILE.tlog`: a MAVLink log (ours, PX4's or QGroundControl's)
as a Rerun recording with the same entities and layout as a live run.

Time: HIL_* messages by their time_usec from the first HIL_SENSOR (the
simulator's sim_time); ATTITUDE / *_POSITION_* by time_boot_ms; anything else
by the tlog's own timestamps.
"""
from __future__ import annotations

import math
from pathlib import Path

from pymavlink import mavutil

from ..errors import UserError
from ..hil import codec
from ..sim.environment import GeoFrame, Home
from ..sim.frames import euler_from_quat


def check_input(path: Path) -> Path:
    """A readable regular file, or a one-line UserError naming it (pymavlink would take a
    missing name for a serial port)."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: file not found")
    if path.is_dir():
        raise UserError(f"{path}: is a directory, not a tlog")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror}") from None
    return path


class _Series:
    """Entity -> (times s, rows), filled message by message; the first position is home."""

    def __init__(self):
        self.out: dict[str, tuple[list, list]] = {}
        self.events: list[tuple[float, str]] = []
        self.geo = None

    def add(self, ent: str, t: float, row: list) -> None:
        ts, rows = self.out.setdefault(ent, ([], []))
        ts.append(t)
        rows.append(row)

    def _ned(self, m) -> tuple[float, float, float]:
        lla = codec.geodetic(m)
        if self.geo is None:
            self.geo = GeoFrame(Home(*lla))
        return self.geo.geodetic_to_ned(*lla)

    def message(self, typ: str, m, t: float) -> None:
        add = self.add
        if typ == "HIL_STATE_QUATERNION":
            q = m.attitude_quaternion
            add("plots/attitude_deg", t, [math.degrees(a) for a in euler_from_quat(q)])
            add("plots/rates_frd_rad_s", t, [m.rollspeed, m.pitchspeed, m.yawspeed])
            n, e, d = self._ned(m)
            add("plots/pos_ned_m", t, [n, e, d])
            add("plots/altitude_m", t, [-d])
            add("plots/vel_ned_m_s", t, list(codec.velocity_ned_m_s(m)))
            add("world/vehicle", t, [n, e, d, q[1], q[2], q[3], q[0]])
        elif typ == "ATTITUDE":
            add("plots/attitude_deg", t, [math.degrees(m.roll), math.degrees(m.pitch), math.degrees(m.yaw)])
            add("plots/rates_frd_rad_s", t, [m.rollspeed, m.pitchspeed, m.yawspeed])
        elif typ == "LOCAL_POSITION_NED":
            add("plots/pos_ned_m", t, [m.x, m.y, m.z])
            add("plots/altitude_m", t, [-m.z])
            add("plots/vel_ned_m_s", t, [m.vx, m.vy, m.vz])
        elif typ == "GLOBAL_POSITION_INT" and "plots/pos_ned_m" not in self.out:
            add("plots/gps_pos_ned_m", t, list(self._ned(m)))
        elif typ == "HIL_SENSOR":
            add("plots/accel_frd_m_s2", t, [m.xacc, m.yacc, m.zacc])
            add("plots/gyro_frd_rad_s", t, [m.xgyro, m.ygyro, m.zgyro])
            add("plots/mag_frd_ga", t, [m.xmag, m.ymag, m.zmag])
            add("plots/baro_alt_m", t, [m.pressure_alt])
        elif typ == "HIL_ACTUATOR_CONTROLS":
            add("plots/controls", t, list(m.controls[:4]))
        elif typ == "HIL_RC_INPUTS_RAW":
            add("plots/sticks", t, list(codec.sticks_from_rc(m)))
        elif typ == "STATUSTEXT":
            self.events.append((t, m.text))


def read_tlog(path: Path, progress=None) -> dict[str, tuple[list[float], list[list[float]]]]:
    """Entity -> (times s, rows) from a tlog; `progress(fraction)` now and then."""
    path = check_input(path)
    # mavlink_connection guesses from the name (a missing file is a serial port, a name with ':'
    # a UDP address, one under /bin/ is executed): open the tlog reader itself.
    mavutil.set_dialect("common")
    mlog = mavutil.mavlogfile(str(path), robust_parsing=True)
    series = _Series()
    base_us = None
    t0 = None
    n_msgs = 0
    size = max(1, path.stat().st_size) if progress else 1
    while True:
        m = mlog.recv_match()
        if progress is not None and n_msgs % 4096 == 0:
            progress(mlog.f.tell() / size)
        if m is None:
            break
        typ = m.get_type()
        if typ in ("BAD_DATA", "UNKNOWN"):
            continue
        n_msgs += 1
        stamp = getattr(m, "_timestamp", 0.0)
        if t0 is None:
            t0 = stamp
        if typ == "HIL_SENSOR" and base_us is None:
            base_us = m.time_usec
        if hasattr(m, "time_usec") and typ.startswith("HIL_") and base_us is not None:
            t = (m.time_usec - base_us) * 1e-6
        elif hasattr(m, "time_boot_ms"):
            t = m.time_boot_ms * 1e-3
        else:
            t = stamp - t0
        series.message(typ, m, t)
    if n_msgs == 0:
        raise UserError(f"{path}: not a MAVLink tlog (no MAVLink frame found)")
    out, events = series.out, series.events
    out["_events"] = ([t for t, _ in events], [[s] for _, s in events])
    return out


def replay(tlog: Path, rrd: Path, airframe: str = "paper-x", force: bool = False, progress=None) -> Path:
    """tlog -> rrd; never overwrites an existing rrd (a flight's own recording) unless forced."""
    from ..runs import fresh_output
    from ..sim.airframe import load_airframe
    from .recording import write_series
    check_input(tlog)
    fresh_output(rrd, force)
    af = load_airframe(airframe)
    series = read_tlog(tlog, progress)
    if not any(k.startswith("plots/") for k in series):
        raise UserError(f"{tlog}: no messages this replay understands (ATTITUDE, LOCAL_POSITION_NED, "
                        f"GLOBAL_POSITION_INT, HIL_*)")
    write_series(rrd, af, series, meta={"replay of": str(tlog)})
    return rrd
