"""Rerun recordings: the only module that imports rerun.

Per step the recorder appends plain floats to column buffers; every 250 steps
(and at close) it sends them with `send_columns`, one call per entity, so the
loop pays a few microseconds a step. The file is flushed each block (a killed
process loses at most the last block, about 0.6 s of flight at 400 Hz) and
closed on exit. Timeline `sim_time` (s) plus `wall_time`.
World: NED (view coordinates RIGHT_HAND_Z_DOWN, x north, y east, z down).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from . import __version__
from .frames import euler_from_quat

BLOCK = 250
SERIES = {   # entity path -> number of values per row
    "plots/pos_ned_m": 3, "plots/vel_ned_m_s": 3, "plots/attitude_deg": 3, "plots/altitude_m": 1,
    "plots/rates_frd_rad_s": 3, "plots/rotor_cmd_rad_s": 4, "plots/rotor_speed_rad_s": 4,
    "plots/sticks": 4, "plots/accel_frd_m_s2": 3, "plots/gyro_frd_rad_s": 3, "plots/mag_frd_ga": 3,
    "plots/baro_alt_m": 1, "plots/link/exchanges": 1, "plots/link/bad_frames": 1,
    "plots/link/rx_msgs": 1, "plots/timing/period_err_us": 1, "plots/timing/overruns": 1,
    "plots/controller/rate_sp_dps": 3, "plots/controller/p_term": 3, "plots/controller/i_term": 3,
    "plots/controller/angle_est_deg": 2,
}
NAN3 = [math.nan] * 3
NAMES = {"plots/pos_ned_m": ["north", "east", "down"], "plots/vel_ned_m_s": ["north", "east", "down"],
         "plots/attitude_deg": ["roll", "pitch", "yaw"], "plots/rates_frd_rad_s": ["p", "q", "r"],
         "plots/sticks": ["roll", "pitch", "throttle", "yaw"],
         "plots/controller/rate_sp_dps": ["roll", "pitch", "yaw"],
         "plots/controller/p_term": ["roll", "pitch", "yaw"], "plots/controller/i_term": ["roll", "pitch", "yaw"],
         "plots/controller/angle_est_deg": ["roll", "pitch"]}


def static_scene(r, af, meta: dict) -> None:
    """Frames, ground, airframe drawing, run metadata, series names."""
    r.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    r.log("world/ground", rr.Boxes3D(centers=[[0, 0, 0.005]], half_sizes=[[20, 20, 0.005]],
                                     colors=[[90, 120, 90]]), static=True)
    arms, pos, colors = [], [], []
    for rot in af.rotors:
        p = list(rot.position_frd_m)
        arms.append([[0, 0, 0], p])
        pos.append(p)
        colors.append([220, 60, 60] if rot.spin_dir > 0 else [60, 120, 220])   # CW red, CCW blue
    r.log("world/vehicle", rr.ViewCoordinates.FRD, static=True)
    r.log("world/vehicle/arms", rr.LineStrips3D(arms, colors=[[200, 200, 200]]), static=True)
    r.log("world/vehicle/rotors", rr.Points3D(pos, colors=colors, radii=0.127,
                                              labels=[f"M{rot.index} {'CW' if rot.spin_dir > 0 else 'CCW'}"
                                                      for rot in af.rotors]), static=True)
    r.log("world/vehicle/nose", rr.Arrows3D(vectors=[[0.25, 0, 0]], colors=[[255, 200, 0]]), static=True)
    text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items())
    r.log("meta", rr.TextDocument(f"# xquad-hil {__version__}\n{text}", media_type="text/markdown"),
          static=True)
    for k, names in NAMES.items():
        r.log(k, rr.SeriesLines(names=names), static=True)


class Recorder:
    """Buffers one flight and writes it to an .rrd file (and a live viewer with spawn)."""

    def __init__(self, path: Path, airframe, *, meta: dict, spawn: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("xquad-hil", recording_id=self.path.stem)
        if spawn:        # live viewer and the file at once
            self.rec.spawn(connect=False)
            self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self.path)))
        else:
            self.rec.save(self.path)
        self.af = airframe
        self.buf = {k: [] for k in SERIES}
        self.t: list[float] = []
        self.wall: list[float] = []
        self.quat: list[list[float]] = []
        self.closed = False
        self.events_sent = 0
        static_scene(self.rec, airframe, meta)
        self.rec.send_blueprint(blueprint(len(airframe.rotors)))

    def step(self, node) -> None:
        """Append one step of the HIL node (plain floats only)."""
        sim = node.sim
        x, b = sim.x, self.buf
        self.t.append(sim.t)
        self.wall.append(time.time())
        b["plots/pos_ned_m"].append(x[0:3])
        b["plots/vel_ned_m_s"].append(x[3:6])
        self.quat.append([x[7], x[8], x[9], x[6]])          # rerun wants x, y, z, w
        b["plots/altitude_m"].append(-x[2])
        b["plots/rates_frd_rad_s"].append(x[10:13])
        b["plots/rotor_cmd_rad_s"].append(list(node.cmd))
        b["plots/rotor_speed_rad_s"].append(list(sim.w))
        s = node.sticks
        b["plots/sticks"].append([s.roll, s.pitch, s.throttle, s.yaw] if s is not None else [math.nan] * 4)
        imu = sim.imu
        b["plots/accel_frd_m_s2"].append(imu.accel_frd_m_s2)
        b["plots/gyro_frd_rad_s"].append(imu.gyro_frd_rad_s)
        b["plots/mag_frd_ga"].append(imu.mag_frd_ga)
        b["plots/baro_alt_m"].append(imu.pressure_alt_m)
        d = node.controller_debug
        if d is not None:
            b["plots/controller/rate_sp_dps"].append(d[0:3])
            b["plots/controller/p_term"].append(d[3:6])
            b["plots/controller/i_term"].append(d[6:9])
            b["plots/controller/angle_est_deg"].append(d[9:11])
        else:
            for k in ("rate_sp_dps", "p_term", "i_term"):
                b["plots/controller/" + k].append(NAN3)
            b["plots/controller/angle_est_deg"].append(NAN3[:2])
        c = node.c
        b["plots/link/exchanges"].append(c.exchanges)
        b["plots/link/bad_frames"].append(c.nonfinite_controls + c.foreign_msgs)
        b["plots/link/rx_msgs"].append(c.actuator_msgs)
        pe = c.period_err_s
        b["plots/timing/period_err_us"].append(pe[-1] * 1e6 if pe else 0.0)
        b["plots/timing/overruns"].append(c.overruns)
        ev = node.events
        if len(ev) > self.events_sent:
            for t, kind, text in ev[self.events_sent:]:
                self.rec.set_time("sim_time", duration=t)
                level = "WARN" if kind in ("crash", "failsafe", "lockstep") else "INFO"
                self.rec.log("events", rr.TextLog(f"{kind}: {text}", level=level))
            self.events_sent = len(ev)
        if len(self.t) >= BLOCK:
            self.flush()

    def flush(self) -> None:
        if not self.t:
            return
        r = self.rec
        idx = [rr.TimeColumn("sim_time", duration=np.asarray(self.t)),
               rr.TimeColumn("wall_time", timestamp=np.asarray(self.wall))]
        q = np.asarray(self.quat)
        pos = np.asarray(self.buf["plots/pos_ned_m"])
        att = np.degrees([euler_from_quat((w, x, y, z)) for x, y, z, w in q])
        self.buf["plots/attitude_deg"] = att
        r.send_columns("world/vehicle", indexes=idx,
                       columns=rr.Transform3D.columns(translation=pos, quaternion=q))
        r.send_columns("world/path", indexes=idx, columns=rr.Points3D.columns(positions=pos))
        # thrust arrows per rotor: length ~ K_T w^2 / (m g) m, along -z body
        w = np.asarray(self.buf["plots/rotor_speed_rad_s"])
        kt = np.array([ro.k_thrust for ro in self.af.rotors])
        th = w * w * kt / (self.af.mass_kg * 9.80665)
        n = len(self.af.rotors)
        origins = np.tile(np.array([ro.position_frd_m for ro in self.af.rotors]), (len(th), 1))
        vecs = np.zeros((len(th) * n, 3))
        vecs[:, 2] = -th.reshape(-1)
        r.send_columns("world/vehicle/thrust", indexes=idx,
                       columns=rr.Arrows3D.columns(origins=origins, vectors=vecs).partition([n] * len(th)))
        for k, rows in self.buf.items():
            a = np.asarray(rows, dtype=float)
            r.send_columns(k, indexes=idx, columns=rr.Scalars.columns(scalars=a))
        self.t, self.wall, self.quat = [], [], []
        self.buf = {k: [] for k in SERIES}
        r.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.flush()
        finally:
            self.rec.flush()
            self.rec.disconnect()


def blueprint(n_rotors: int = 4) -> rrb.Blueprint:
    """3D view beside the paper's plots (Figs 8-18), motors and link health."""
    all_time = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                    end=rrb.TimeRangeBoundary.cursor_relative())
    ts = rrb.TimeSeriesView
    paper = rrb.Tabs(
        ts(origin="/plots/altitude_m", name="Altitude (Fig 8)"),
        ts(origin="/plots/pos_ned_m", name="x, y, z (Fig 9)"),
        ts(origin="/plots/attitude_deg", name="Angles (Figs 10, 11, 13, 15, 17)"),
        rrb.Vertical(ts(origin="/plots/attitude_deg", name="Roll (Fig 11)"),
                     ts(origin="/plots/pos_ned_m", name="y drift (Fig 12)"), name="Roll and y"),
        rrb.Vertical(ts(origin="/plots/attitude_deg", name="Pitch (Fig 13)"),
                     ts(origin="/plots/pos_ned_m", name="x drift (Fig 14)"), name="Pitch and x"),
        name="Paper figures")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="Vehicle (NED)"),
                rrb.Spatial3DView(origin="/world", contents=["/world/path", "/world/ground"],
                                  name="3D path (Figs 16, 18)", time_ranges=[all_time]),
            ),
            rrb.Vertical(
                paper,
                rrb.Tabs(ts(origin="/plots/rotor_speed_rad_s", name="Rotor speeds"),
                         ts(origin="/plots/rotor_cmd_rad_s", name="Rotor commands"),
                         ts(origin="/plots/sticks", name="Sticks"),
                         ts(origin="/plots/rates_frd_rad_s", name="Body rates"),
                         ts(origin="/plots/controller", name="Controller"),
                         name="Motors"),
                rrb.Tabs(ts(origin="/plots/link", name="Link"), ts(origin="/plots/timing", name="Timing"),
                         rrb.TextLogView(origin="/events", name="Events"),
                         rrb.TextDocumentView(origin="/meta", name="Run"),
                         name="Link health"),
            ),
        ),
        collapse_panels=True,
    )


def recorder_factory(scenario: str = "", spawn: bool = False, extra: dict | None = None):
    def make(path: Path, sess) -> Recorder:
        meta = {"airframe": sess.sim.airframe.name, "profile": sess.node.profile.name,
                "scenario": scenario, "seed": getattr(sess, "seed", ""), "rerun": rr.__version__,
                **(extra or {})}
        return Recorder(path, sess.sim.airframe, meta=meta, spawn=spawn)
    return make


def read_series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time s, values (N, k)) of one scalar series in a recording, sorted by time."""
    from rerun.chunk import RrdReader
    ent = "/" + entity.lstrip("/")
    ts, vs = [], []
    for ch in RrdReader(str(path)).store().stream():
        if ch.entity_path != ent:
            continue
        rb = ch.to_record_batch()
        names = rb.schema.names
        if "sim_time" not in names or "Scalars:scalars" not in names:
            continue
        ts.append(rb.column(names.index("sim_time")).cast("int64").to_numpy() * 1e-9)
        vs.append(np.array(rb.column(names.index("Scalars:scalars")).to_pylist(), dtype=float))
    if not ts:
        raise KeyError(f"{path}: no scalar series {entity}")
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def read_events(path: Path) -> list[str]:
    from rerun.chunk import RrdReader
    out = []
    for ch in RrdReader(str(path)).store().stream():
        if ch.entity_path == "/events":
            rb = ch.to_record_batch()
            for v in rb.column(rb.schema.names.index("TextLog:text")).to_pylist():
                out += v if isinstance(v, list) else [v]
    return out


def write_series(path: Path, af, series: dict, meta: dict) -> None:
    """A recording from whole series {entity: (t_s, rows)} (replay), same layout as live runs."""
    rec = rr.RecordingStream("xquad-hil", recording_id=Path(path).stem)
    rec.save(path)
    static_scene(rec, af, meta)
    rec.send_blueprint(blueprint(len(af.rotors)))
    for ent, (t, rows) in series.items():
        if not t:
            continue
        idx = [rr.TimeColumn("sim_time", duration=np.asarray(t, dtype=float))]
        if ent == "_events":
            for ti, (text,) in zip(t, rows):
                rec.set_time("sim_time", duration=ti)
                rec.log("events", rr.TextLog(text))
        elif ent == "world/vehicle":
            a = np.asarray(rows, dtype=float)
            rec.send_columns(ent, indexes=idx, columns=rr.Transform3D.columns(translation=a[:, :3],
                                                                             quaternion=a[:, 3:]))
            rec.send_columns("world/path", indexes=idx, columns=rr.Points3D.columns(positions=a[:, :3]))
        else:
            rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(rows, dtype=float)))
    rec.flush()
    rec.disconnect()
