"""Flight logs -> the same named samples (time, NED velocity, attitude), whatever wrote them:
xquad-hil's `.rrd` and `.tlog`, a PX4 ULog (`.ulg`, pyulog: the `bench` extra) and an
ArduPilot dataflash log (`.bin`, pymavlink's DFReader). One small reader per format; the
attitude is interpolated onto the velocity's times. Missing fields are a one-line UserError.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..sim.frames import euler_from_quat


@dataclass(frozen=True)
class FlightSamples:
    """A flight's samples on one time base (N rows)."""
    time_s: np.ndarray          # (N,) s, increasing
    vel_ned_m_s: np.ndarray     # (N, 3) ground velocity, NED, m/s
    euler_rad: np.ndarray       # (N, 3) roll, pitch, yaw (ZYX, body FRD to NED), rad
    source: str                 # which messages or series fed them


def _on_time(path: Path, source: str, tv, vel, ta, euler) -> FlightSamples:
    """Velocity rows as they are, the attitude interpolated onto their times (yaw unwrapped)."""
    tv, vel, ta, euler = (np.asarray(a, float) for a in (tv, vel, ta, euler))
    for name, t, n in (("velocity", tv, len(vel)), ("attitude", ta, len(euler))):
        if n < 2:
            raise UserError(f"{path}: no {name} samples ({source})")
    fv = np.isfinite(tv) & np.all(np.isfinite(vel), axis=1)       # a ULog's invalid velocity is NaN
    fa = np.isfinite(ta) & np.all(np.isfinite(euler), axis=1)
    tv, vel, ta, euler = tv[fv], vel[fv], ta[fa], euler[fa]
    tv, iv = np.unique(tv, return_index=True)                       # sorted; a repeated stamp once
    ta, ia = np.unique(ta, return_index=True)
    vel, euler = vel[iv], euler[ia]
    if len(tv) < 2 or len(ta) < 2:
        raise UserError(f"{path}: fewer than 2 finite velocity and attitude samples ({source})")
    keep = (tv >= ta[0]) & (tv <= ta[-1])
    if np.count_nonzero(keep) < 2:
        raise UserError(f"{path}: the velocity and attitude samples do not overlap in time ({source})")
    tv, vel = tv[keep], vel[keep]
    ang = np.column_stack([euler[:, 0], euler[:, 1], np.unwrap(euler[:, 2])])
    att = np.column_stack([np.interp(tv, ta, ang[:, k]) for k in range(3)])
    return FlightSamples(tv, vel, att, source)


def read_rrd(path: Path) -> FlightSamples:
    """xquad-hil's recording: plots/vel_ned_m_s and plots/attitude_deg (the true state)."""
    from ..record.recording import read_series
    try:
        tv, vel = read_series(path, "plots/vel_ned_m_s")
        ta, att = read_series(path, "plots/attitude_deg")
    except KeyError as e:
        raise UserError(f"{e.args[0]}: missing field") from None
    except Exception as e:                               # rerun: not a recording, truncated
        raise UserError(f"{path}: not a readable Rerun recording ({type(e).__name__})") from None
    return _on_time(path, "rrd plots/vel_ned_m_s, plots/attitude_deg", tv, vel, ta, np.radians(att))


def read_tlog(path: Path) -> FlightSamples:
    """A MAVLink log: HIL_STATE_QUATERNION (the simulator's truth) when there, else ATTITUDE
    with LOCAL_POSITION_NED (the autopilot's estimate), each by its own boot time."""
    from pymavlink import mavutil

    from ..hil import codec
    hil: list = []
    att: list = []
    pos: list = []
    m = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        while (msg := m.recv_match(type=["HIL_STATE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED"])) is not None:
            typ = msg.get_type()
            if typ == "HIL_STATE_QUATERNION":
                hil.append((msg.time_usec * 1e-6, *codec.velocity_ned_m_s(msg),
                            *euler_from_quat(msg.attitude_quaternion)))
            elif typ == "ATTITUDE":
                att.append((msg.time_boot_ms * 1e-3, msg.roll, msg.pitch, msg.yaw))
            else:
                pos.append((msg.time_boot_ms * 1e-3, msg.vx, msg.vy, msg.vz))
    finally:
        m.close()
    if len(hil) >= 2:
        h = np.array(hil)
        return _on_time(path, "tlog HIL_STATE_QUATERNION", h[:, 0], h[:, 1:4], h[:, 0], h[:, 4:7])
    if not att or not pos:
        raise UserError(f"{path}: missing fields: no HIL_STATE_QUATERNION, and no "
                        + ("ATTITUDE" if not att else "LOCAL_POSITION_NED") + " to use instead")
    a, p = np.array(att), np.array(pos)
    return _on_time(path, "tlog ATTITUDE, LOCAL_POSITION_NED", p[:, 0], p[:, 1:4], a[:, 0], a[:, 1:4])


def read_ulog(path: Path) -> FlightSamples:
    """A PX4 ULog: vehicle_attitude (q, body FRD to NED) and vehicle_local_position (vx, vy, vz)."""
    try:
        from pyulog import ULog
    except ImportError:
        raise UserError("reading a PX4 ULog needs pyulog: pip install 'xquad-hil[bench]'") from None
    try:
        ulog = ULog(str(path), ["vehicle_attitude", "vehicle_local_position"])
    except Exception as e:                               # pyulog raises bare exceptions on bad files
        raise UserError(f"{path}: not a readable ULog ({type(e).__name__}: {e})") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    for name in ("vehicle_attitude", "vehicle_local_position"):
        if name not in topics:
            raise UserError(f"{path}: missing field: no {name} topic")
    a, p = topics["vehicle_attitude"], topics["vehicle_local_position"]
    q = np.column_stack([a[f"q[{k}]"] for k in range(4)])
    euler = np.array([euler_from_quat(row) for row in q])
    return _on_time(path, "ulog vehicle_attitude, vehicle_local_position", p["timestamp"] * 1e-6,
                    np.column_stack([p["vx"], p["vy"], p["vz"]]), a["timestamp"] * 1e-6, euler)


@contextlib.contextmanager
def _quiet():
    """Standard output and error (the file descriptors) to /dev/null: pymavlink's dataflash
    indexer prints each bad header it skips from C."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def read_dataflash(path: Path) -> FlightSamples:
    """An ArduPilot dataflash log: ATT (deg) and the EKF's velocity (XKF1 core 0, else NKF1),
    else GPS (Spd, GCrs, VZ)."""
    from pymavlink import DFReader
    with _quiet():
        try:
            log = DFReader.DFReader_binary(str(path), zero_time_base=True)
            msgs = list(iter(lambda: log.recv_match(type=["ATT", "XKF1", "NKF1", "GPS"]), None))
        except Exception as e:                           # DFReader raises bare exceptions on bad files
            raise UserError(f"{path}: not a readable dataflash log ({type(e).__name__})") from None
    att, vel = [], {"XKF1": [], "NKF1": [], "GPS": []}
    for m in msgs:
        typ, t = m.get_type(), m.TimeUS * 1e-6
        if typ == "ATT":
            att.append((t, *(math.radians(x) for x in (m.Roll, m.Pitch, m.Yaw))))
        elif typ == "GPS":
            c = math.radians(m.GCrs)
            vel["GPS"].append((t, m.Spd * math.cos(c), m.Spd * math.sin(c), m.VZ))
        elif getattr(m, "C", 0) == 0:                    # the primary EKF core
            vel[typ].append((t, m.VN, m.VE, m.VD))
    src = next((k for k in ("XKF1", "NKF1", "GPS") if len(vel[k]) >= 2), None)
    if not att or src is None:
        raise UserError(f"{path}: missing fields: " + ("no ATT" if not att else "no XKF1, NKF1 or GPS velocity"))
    a, v = np.array(att), np.array(vel[src])
    return _on_time(path, f"dataflash ATT, {src}", v[:, 0], v[:, 1:4], a[:, 0], a[:, 1:4])


READERS = {".rrd": read_rrd, ".tlog": read_tlog, ".ulg": read_ulog, ".bin": read_dataflash}


def read_flight(path: Path) -> FlightSamples:
    """The reader for the file's suffix (.rrd, .tlog, .ulg, .bin)."""
    from ..record.replay import check_input
    if Path(path).is_dir():
        raise UserError(f"{path}: is a directory, not a flight log")
    path = check_input(Path(path))
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise UserError(f"{path}: unknown log type {path.suffix or '(no suffix)'}: expected "
                        + ", ".join(READERS))
    return reader(path)
