"""The recording's row: one flat tuple of floats per step, its columns declared once.

Offsets are derived from SCHEMA, never written by hand. This module imports
nothing heavy: the loop builds rows without loading Rerun.
"""
from __future__ import annotations

import math
from typing import NamedTuple

NAN_STICKS = (math.nan,) * 4          # no receiver frame yet
NAN_DBG = (math.nan,) * 11            # no controller telemetry


class Column(NamedTuple):
    name: str
    width: int          # -1: one per rotor
    unit: str


# One recorder row per step, in this order (offsets are derived from it, never written by hand).
SCHEMA = (
    Column("t_s", 1, "s"), Column("wall_unix_s", 1, "s"),
    Column("pos_ned_m", 3, "m"), Column("vel_ned_m_s", 3, "m/s"), Column("q_ned_frd", 4, "1"),
    Column("omega_frd_rad_s", 3, "rad/s"), Column("rotor_speed_rad_s", -1, "rad/s"),
    Column("rotor_cmd_rad_s", -1, "rad/s"), Column("sticks", 4, "1"),
    Column("accel_frd_m_s2", 3, "m/s^2"), Column("gyro_frd_rad_s", 3, "rad/s"),
    Column("mag_frd_ga", 3, "G"), Column("baro_alt_m", 1, "m"),
    Column("sensor_msgs", 1, "count"), Column("actuator_msgs", 1, "count"), Column("dropped_msgs", 1, "count"),
    Column("period_err_us", 1, "us"), Column("overruns", 1, "count"), Column("skipped_steps", 1, "count"),
    Column("rate_sp_dps", 3, "deg/s"), Column("p_term", 3, "span"), Column("i_term", 3, "span"),
    Column("angle_est_deg", 2, "deg"),
)


def schema_slices(n_rotors: int) -> dict[str, slice]:
    """Column name -> slice of a row."""
    out, k = {}, 0
    for c in SCHEMA:
        w = n_rotors if c.width < 0 else c.width
        out[c.name] = slice(k, k + w)
        k += w
    return out


def schema_row(s) -> tuple:
    """One step as a flat tuple, in SCHEMA order."""
    tr, imu, c, st, d = s.truth, s.imu, s.counters, s.sticks, s.controller_debug
    return (tr.t_s, s.wall_unix_s, *tr.pos_ned_m, *tr.vel_ned_m_s, *tr.q_ned_frd, *tr.omega_frd_rad_s,
            *tr.rotor_speed_rad_s, *s.rotor_cmd_rad_s,
            *((st.roll, st.pitch, st.throttle, st.yaw) if st is not None else NAN_STICKS),
            *imu.accel_frd_m_s2, *imu.gyro_frd_rad_s, *imu.mag_frd_ga, imu.pressure_alt_m,
            c.sensor_msgs, c.actuator_msgs,
            c.nonfinite_controls + c.foreign_msgs + c.surplus_actuators + c.time_backwards,
            s.period_err_s * 1e6, s.overruns, c.skipped_steps, *(d[0:11] if d is not None else NAN_DBG))


def run_meta(sess, scenario: str = "", extra: dict | None = None) -> dict:
    """What a recording says about its run (shown in the viewer's meta panel)."""
    import importlib.metadata as md
    return {"airframe": sess.sim.airframe.name, "profile": sess.node.profile.name, "run": sess.run,
            "scenario": scenario, "seed": sess.seed, "rerun": md.version("rerun-sdk"), **(extra or {})}
