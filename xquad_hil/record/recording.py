"""Rerun recordings: the only module that imports rerun.

Per step the recorder appends one tuple of plain floats; every block
(see Recorder) it sends them with `send_columns`, one call per entity, so the
loop pays a few microseconds a step. The file is flushed each block (a killed
process loses at most the last 0.5 s) and closed on exit. Timeline `sim_time` (s) plus `wall_time`.
World: NED (view coordinates RIGHT_HAND_Z_DOWN, x north, y east, z down).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .. import __version__

# Plot resolution (binary fractions, so the stored doubles compress): finer than
# any sensor's noise or PX4's own quantisation (accel g/2048, gyro 2000 deg/s/32768).
QUANTUM = {"plots/pos_ned_m": 2.0 ** -9, "plots/vel_ned_m_s": 2.0 ** -9, "plots/altitude_m": 2.0 ** -10,
           "plots/attitude_deg": 2.0 ** -10, "plots/rates_frd_rad_s": 2.0 ** -10,
           "plots/rotor_speed_rad_s": 2.0 ** -6, "plots/rotor_cmd_rad_s": 2.0 ** -6,
           "plots/sticks": 2.0 ** -12, "plots/accel_frd_m_s2": 2.0 ** -8, "plots/gyro_frd_rad_s": 2.0 ** -10,
           "plots/mag_frd_ga": 2.0 ** -12, "plots/baro_alt_m": 2.0 ** -8}
NAMES = {"plots/pos_ned_m": ["north", "east", "down"], "plots/vel_ned_m_s": ["north", "east", "down"],
         "plots/attitude_deg": ["roll", "pitch", "yaw"], "plots/rates_frd_rad_s": ["p", "q", "r"],
         "plots/sticks": ["roll", "pitch", "throttle", "yaw"],
         "plots/controller/rate_sp_dps": ["roll", "pitch", "yaw"],
         "plots/controller/p_term": ["roll", "pitch", "yaw"], "plots/controller/i_term": ["roll", "pitch", "yaw"],
         "plots/controller/angle_est_deg": ["roll", "pitch"],
         "plots/link": ["exchanges", "bad or foreign messages", "actuator messages"],
         "plots/timing": ["period error (us)", "overruns"]}


PROP_RADIUS_M = 0.127          # drawn propeller disc: the paper's 10-inch propellers
CHASE_EYE_FRD_M = (-1.1, -0.75, -0.8)   # chase camera in the body frame: behind, left, above


def static_scene(r, af, meta: dict) -> None:
    """Frames, ground, airframe drawing, run metadata, series names.

    The airframe is drawn to scale in FRD: arms, a propeller disc per rotor
    (CW red, CCW blue) and a nose arrow. Motor labels sit on points outboard of
    each disc, so they never cover the rotor nor each other; `world/vehicle/marker`
    is a sphere big enough to find the vehicle in the whole-path view.
    """
    r.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    r.log("world/ground", rr.Boxes3D(centers=[[0, 0, 0.005]], half_sizes=[[20, 20, 0.005]],
                                     colors=[[90, 120, 90]]), static=True)
    n = len(af.rotors)
    arm = max(math.hypot(*rot.position_frd_m[:2]) for rot in af.rotors)
    rp = min(PROP_RADIUS_M, 0.9 * arm * math.sin(math.pi / n))     # discs never overlap
    ring = [(rp * math.cos(a), rp * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 33)]
    arms, discs, colors, label_pos, labels = [], [], [], [], []
    for rot in af.rotors:
        x, y, z = rot.position_frd_m
        arms.append([[0, 0, 0], [x, y, z]])
        discs.append([[x + cx, y + cy, z] for cx, cy in ring])
        colors.append([220, 60, 60] if rot.spin_dir > 0 else [60, 120, 220])   # CW red, CCW blue
        d = math.hypot(x, y) or 1.0
        out = (d + rp * 1.25) / d
        label_pos.append([x * out, y * out, z])
        labels.append(f"M{rot.index} {'CW' if rot.spin_dir > 0 else 'CCW'}")
    r.log("world/vehicle", rr.ViewCoordinates.FRD, static=True)
    r.log("world/vehicle/arms", rr.LineStrips3D(arms, colors=[[60, 60, 60]], radii=0.008), static=True)
    r.log("world/vehicle/rotors", rr.LineStrips3D(discs, colors=colors, radii=0.006), static=True)
    r.log("world/vehicle/labels", rr.Points3D(label_pos, colors=colors, radii=0.012, labels=labels,
                                              show_labels=True), static=True)
    r.log("world/vehicle/nose", rr.Arrows3D(vectors=[[0.8 * arm, 0, 0]], colors=[[255, 200, 0]],
                                            radii=0.01), static=True)
    r.log("world/vehicle/marker", rr.Points3D([[0, 0, 0]], colors=[[255, 140, 0]], radii=0.25), static=True)
    text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items())
    r.log("meta", rr.TextDocument(f"# xquad-hil {__version__}\n{text}", media_type="text/markdown"),
          static=True)
    for k, names in NAMES.items():
        r.log(k, rr.SeriesLines(names=names), static=True)


def _spawn_viewer(rec) -> bool:
    """Start a viewer (the one pip installed, even from an unactivated venv); False if none can run."""
    import os
    import sys
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("xquad-hil: warning: no display for the Rerun viewer (DISPLAY unset); recording to the file "
              "only: open it with `xquad-hil view FILE --web`", file=sys.stderr)
        return False
    try:
        import rerun_cli
        d = os.path.dirname(rerun_cli.__file__)
        if d not in os.environ.get("PATH", "").split(os.pathsep):
            os.environ["PATH"] = d + os.pathsep + os.environ.get("PATH", "")
    except ImportError:
        pass
    try:
        rec.spawn(connect=False)
        return True
    except Exception as e:       # no viewer binary, no display: keep recording to the file
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"xquad-hil: warning: cannot start the Rerun viewer ({first}); recording to the file only",
              file=sys.stderr)
        return False


class Recorder:
    """Buffers one flight and writes it to an .rrd file (and a live viewer with spawn).

    Each step appends one flat tuple of floats; a block is sent when it holds
    `max_block` steps or is `max_wall_s` old (so a killed process loses at most
    that much), one `send_columns` call per entity.
    """

    def __init__(self, path: Path, airframe, *, meta: dict, spawn: bool = False,
                 max_block: int = 2000, max_wall_s: float = 0.5, decimate: int = 8,
                 quantize: bool = True, medium: int = 4):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("xquad-hil", recording_id=self.path.stem)
        self.live = self.spawned = spawn and _spawn_viewer(self.rec)
        if self.live:                                # live viewer and the file at once
            self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self.path)))
        else:
            self.rec.save(self.path)
        self.af = airframe
        self.n = len(airframe.rotors)
        self.rows: list[tuple] = []
        self.max_block, self.max_wall_s, self.decimate = max_block, max_wall_s, decimate
        self.quantize, self.medium = quantize, medium
        self.last_flush = time.monotonic()
        self.closed = False
        self.events_sent = 0
        self.steps_sent = 0
        self.nan_sticks = (math.nan,) * 4
        self.nan_dbg = (math.nan,) * 11
        static_scene(self.rec, airframe, meta)
        self.rec.send_blueprint(blueprint(self.n))

    def step(self, node) -> None:
        """Append one step of the HIL node: one tuple of plain floats."""
        sim = node.sim
        imu = sim.imu
        c = node.c
        s = node.sticks
        d = node.controller_debug
        pe = c.period_err_s
        self.rows.append((sim.t, time.time(), *sim.x, *sim.w, *node.cmd,
                          *((s.roll, s.pitch, s.throttle, s.yaw) if s is not None else self.nan_sticks),
                          *imu.accel_frd_m_s2, *imu.gyro_frd_rad_s, *imu.mag_frd_ga, imu.pressure_alt_m,
                          c.exchanges, c.nonfinite_controls + c.foreign_msgs, c.actuator_msgs,
                          pe[-1] * 1e6 if pe else 0.0, c.overruns,
                          *(d[0:11] if d is not None else self.nan_dbg)))
        ev = node.events
        if len(ev) > self.events_sent:
            self._events(ev)
        if len(self.rows) >= self.max_block or (
                len(self.rows) % 50 == 0 and time.monotonic() - self.last_flush > self.max_wall_s):
            self.flush()

    def _events(self, ev) -> None:
        for t, kind, text in ev[self.events_sent:]:
            self.rec.set_time("sim_time", duration=t)
            level = "WARN" if kind in ("crash", "failsafe", "lockstep") else "INFO"
            self.rec.log("events", rr.TextLog(f"{kind}: {text}", level=level))
        self.events_sent = len(ev)

    def flush(self) -> None:
        self.last_flush = time.monotonic()
        if not self.rows:
            return
        a = np.array(self.rows, dtype=float)
        first = self.steps_sent                # decimate on the global step index, not per block
        self.steps_sent += len(self.rows)
        self.rows = []
        r, n = self.rec, self.n
        idx = [rr.TimeColumn("sim_time", duration=a[:, 0])]
        dec = self.decimate                    # slow channels: every 8th step (50 Hz at 400 Hz)
        sl = slice((-first) % dec, None, dec)
        idx_slow = [rr.TimeColumn("sim_time", duration=a[sl, 0]), rr.TimeColumn("wall_time", timestamp=a[sl, 1])]
        x = a[:, 2:15]
        pos, q = x[:, 0:3], x[:, 6:10]
        qw, qx, qy, qz = q.T
        att = np.degrees(np.column_stack([
            np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy)),
            np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1, 1)),
            np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))]))
        k = 15
        w, cmd = a[:, k:k + n], a[:, k + n:k + 2 * n]
        k += 2 * n
        # every step: position, attitude and the IMU (accel, gyro); every 4th (100 Hz at 400 Hz):
        # smooth true states (velocity, body rates), channels whose real sources are that slow
        # (mag, baro, receiver), motors and the 3D pose; every 8th: altitude, path, link, controller
        cols = {"plots/pos_ned_m": pos, "plots/attitude_deg": att, "plots/accel_frd_m_s2": a[:, k + 4:k + 7],
                "plots/gyro_frd_rad_s": a[:, k + 7:k + 10]}
        ml = slice((-first) % self.medium, None, self.medium)
        idx_med = [rr.TimeColumn("sim_time", duration=a[ml, 0])]
        medium = {"plots/vel_ned_m_s": x[ml, 3:6], "plots/rates_frd_rad_s": x[ml, 10:13], "plots/rotor_speed_rad_s": w[ml], "plots/rotor_cmd_rad_s": cmd[ml],
                  "plots/sticks": a[ml, k:k + 4], "plots/mag_frd_ga": a[ml, k + 10:k + 13],
                  "plots/baro_alt_m": a[ml, k + 13]}
        slow = {"plots/altitude_m": -x[sl, 2], "plots/link": a[sl, k + 14:k + 17],
                "plots/timing": a[sl, k + 17:k + 19], "plots/controller/rate_sp_dps": a[sl, k + 19:k + 22],
                "plots/controller/p_term": a[sl, k + 22:k + 25], "plots/controller/i_term": a[sl, k + 25:k + 28],
                "plots/controller/angle_est_deg": a[sl, k + 28:k + 30]}
        r.send_columns("world/vehicle", indexes=idx_med, columns=rr.Transform3D.columns(
            translation=pos[ml], quaternion=q[ml][:, [1, 2, 3, 0]]))   # rerun wants x, y, z, w
        r.send_columns("world/path", indexes=idx_slow, columns=rr.Points3D.columns(positions=pos[sl]))
        # thrust arrows per rotor: length K_T w^2 / (m g) m (1 m = the weight), along -z body
        kt = np.array([ro.k_thrust for ro in self.af.rotors])
        th = w[sl] ** 2 * kt / (self.af.mass_kg * 9.80665)
        origins = np.tile(np.array([ro.position_frd_m for ro in self.af.rotors]), (len(th), 1))
        vecs = np.zeros((len(th) * n, 3))
        vecs[:, 2] = -th.reshape(-1)
        r.send_columns("world/vehicle/thrust", indexes=idx_slow,
                       columns=rr.Arrows3D.columns(origins=origins, vectors=vecs).partition([n] * len(th)))
        for group, ix in ((cols, idx), (medium, idx_med)):
            for ent, v in group.items():
                q = QUANTUM.get(ent)
                if q is not None and self.quantize:
                    v = np.round(v / q) * q
                r.send_columns(ent, indexes=ix, columns=rr.Scalars.columns(scalars=v))
        for ent, v in slow.items():
            r.send_columns(ent, indexes=idx_slow, columns=rr.Scalars.columns(scalars=v))
        self._flush()

    def _flush(self) -> None:
        """Flush to disk; a live viewer that went away must not stop (or stall) the recording."""
        if not self.spawned:
            self.rec.flush()
            return
        try:                 # with a viewer sink a flush waits on the network: never for long
            self.rec.flush(timeout_sec=2.0 if self.live else 0.05)
        except Exception as e:
            if self.live:
                import sys
                print(f"xquad-hil: warning: live viewer unreachable ({str(e).splitlines()[0]}); "
                      f"the file keeps recording", file=sys.stderr)
            self.live = False

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.flush()
        finally:
            try:
                self._flush()
            finally:
                self.rec.disconnect()


def blueprint(n_rotors: int = 4) -> rrb.Blueprint:
    """A chase view that follows the vehicle beside the whole-path view, the
    paper's plots (Figs 8-18), motors and link health."""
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
    # The chase view lives in the body frame (origin /world/vehicle): the camera rides with
    # the vehicle, so the airframe fills the view wherever it flies and the ground tilts
    # with the attitude. (Rerun's tracking_entity eye keeps the whole scene's framing,
    # which leaves the vehicle a few pixels on the 40 m ground.)
    chase = rrb.Spatial3DView(
        origin="/world/vehicle", contents=["+ /world/**", "- /world/vehicle/marker", "- /world/path"],
        name="Vehicle (follows it)",
        eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=list(CHASE_EYE_FRD_M),
                                       look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, -1.0]))
    path = rrb.Spatial3DView(
        origin="/world", contents=["/world/path", "/world/vehicle/marker"],   # framed on the path
        name="3D path (Figs 16, 18)", time_ranges=[all_time])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Horizontal(chase, path), paper, row_shares=[3, 2]),
            rrb.Vertical(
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
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def recorder_factory(scenario: str = "", spawn: bool = False, extra: dict | None = None):
    def make(path: Path, sess) -> Recorder:
        meta = {"airframe": sess.sim.airframe.name, "profile": sess.node.profile.name,
                "scenario": scenario, "seed": sess.seed, "rerun": rr.__version__,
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
