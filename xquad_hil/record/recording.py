"""Rerun recordings: the only module that imports rerun.

Per step the recorder appends one tuple of plain floats; every block
(see Recorder) it sends them with `send_columns`, one call per entity, so the
loop pays a few microseconds a step. The file is flushed each block (a killed
process loses at most the last 0.5 s) and closed on exit. Timeline `sim_time` (s) plus `wall_time`.
World: NED (view coordinates RIGHT_HAND_Z_DOWN, x north, y east, z down).
"""
from __future__ import annotations

import math
from pathlib import Path
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .. import __version__
from ..errors import UserError
from ..sim.environment import G0_M_S2
from .schema import run_meta, schema_row, schema_slices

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
         "plots/link_rates": ["sensor msgs/s", "actuator msgs/s", "drops/s"],
         "plots/timing": ["period error (us)", "overruns", "skipped sensor steps"]}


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


def check_room(path: Path, rec) -> None:
    """Stop before the disk (or the file size limit) is full: once rerun's file writer fails,
    every later flush waits forever. The next block is taken as at most twice the largest yet."""
    import os
    import resource
    size = os.path.getsize(path) if os.path.exists(path) else 0
    grown = size - rec.file_bytes
    rec.file_bytes = size
    rec.max_block_bytes = max(rec.max_block_bytes, grown)
    need = 2 * rec.max_block_bytes + (1 << 20)
    st = os.statvfs(path.parent)
    room = st.f_bavail * st.f_frsize
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if soft != resource.RLIM_INFINITY:
        room = min(room, soft - size)
    if room < need:
        rec.stopped = "full"                   # what rerun holds still fits: closed cleanly
        raise UserError(f"{path}: disk full (less than {need / 1e6:.1f} MB left): recording stopped; "
                        f"the recording up to here is kept")


class Recorder:
    """Buffers one flight and writes it to an .rrd file (and a live viewer with spawn).

    Each step appends one flat tuple (SCHEMA); a block is sent when it holds
    `max_block` steps or `max_wall_s` of wall time passed (checked every 50 steps, so a
    killed process loses at most 0.5 s), one `send_columns` call per entity.
    """

    def __init__(self, path: Path, airframe, *, meta: dict, spawn: bool = False,
                 max_block: int = 2000, max_wall_s: float = 0.35, decimate: int = 8,
                 quantize: bool = True, medium: int = 4):
        self.path = Path(path)
        self.flush_timeout_s = 20.0    # a block takes milliseconds; far longer is a stuck disk
        self.file_bytes = self.max_block_bytes = 0
        self.stopped = None            # "full" (no room for another block) or "stuck" (writer failed)
        self.rec = rr.RecordingStream("xquad-hil", recording_id=self.path.stem)
        self.live = self.spawned = spawn and _spawn_viewer(self.rec)
        if self.live:                                # live viewer and the file at once
            self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self.path)))
        else:
            self.rec.save(self.path)
        self.af = airframe
        self.n = len(airframe.rotors)
        self.cols = schema_slices(self.n)
        self.rows: list[tuple] = []
        self.max_block, self.max_wall_s, self.decimate = max_block, max_wall_s, decimate
        self.quantize, self.medium = quantize, medium
        self.last_flush_wall = None
        self.closed = False
        self.events_sent = 0
        self.steps_sent = 0
        self.prev_counts = None                   # (t, sensor, actuator, dropped) before this block
        self.extra: dict[str, tuple[list, list]] = {}   # entity -> (t_s, rows): other sources
        static_scene(self.rec, airframe, meta)
        self.rec.send_blueprint(blueprint(self.n))

    def step(self, sample) -> None:
        """Append one step (a StepSample): one tuple of plain floats."""
        self.rows.append(schema_row(sample))
        ev = sample.events
        if len(ev) > self.events_sent:
            for e in ev[self.events_sent:]:
                self.event(*e)
            self.events_sent = len(ev)
        if self.last_flush_wall is None:
            self.last_flush_wall = sample.wall_unix_s
        if len(self.rows) >= self.max_block or (
                len(self.rows) % 50 == 0 and sample.wall_unix_s - self.last_flush_wall > self.max_wall_s):
            self.flush()

    def add_rows(self, rows: list[tuple]) -> None:
        """Rows already in SCHEMA order (from another process); a block is sent when due."""
        if not rows:
            return
        self.rows += rows
        w = self.cols["wall_unix_s"].start
        wall = rows[-1][w]
        if self.last_flush_wall is None:
            self.last_flush_wall = rows[0][w]
        if len(self.rows) >= self.max_block or wall - self.last_flush_wall > self.max_wall_s:
            self.flush()

    def series(self, entity: str, t_s: float, values) -> None:
        """Rows from another source (a controller's own estimate), sent with the next block."""
        ts, rows = self.extra.setdefault(entity, ([], []))
        ts.append(t_s)
        rows.append(values)

    def event(self, t_s: float, kind: str, text: str) -> None:
        self.rec.set_time("sim_time", duration=t_s)
        level = "WARN" if kind in ("crash", "failsafe", "lockstep") else "INFO"
        self.rec.log("events", rr.TextLog(f"{kind}: {text}", level=level))

    def flush(self) -> None:
        if not self.rows and not any(ts for ts, _ in self.extra.values()):
            return
        if not self.spawned:                   # rerun writes as it is sent: check before sending
            if self.stopped:
                self.rows = []
                return
            check_room(self.path, self)
        self._send_extra()
        if not self.rows:
            self._flush()
            return
        a = np.array(self.rows, dtype=float)
        self.last_flush_wall = a[-1, self.cols["wall_unix_s"]][0]
        first = self.steps_sent                # decimate on the global step index, not per block
        self.steps_sent += len(self.rows)
        self.rows = []
        col = {name: a[:, sl] for name, sl in self.cols.items()}
        r, n = self.rec, self.n
        t = col["t_s"][:, 0]
        idx = [rr.TimeColumn("sim_time", duration=t)]
        dec = self.decimate                    # slow channels: every 8th step (50 Hz at 400 Hz)
        sl = slice((-first) % dec, None, dec)
        idx_slow = [rr.TimeColumn("sim_time", duration=t[sl]),
                    rr.TimeColumn("wall_time", timestamp=col["wall_unix_s"][sl, 0])]
        pos, q = col["pos_ned_m"], col["q_ned_frd"]
        qw, qx, qy, qz = q.T
        att = np.degrees(np.column_stack([
            np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy)),
            np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1, 1)),
            np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))]))
        w = col["rotor_speed_rad_s"]
        # every step: position, attitude and the IMU (accel, gyro); every 4th (100 Hz at 400 Hz):
        # smooth true states (velocity, body rates), channels whose real sources are that slow
        # (mag, baro, receiver), motors and the 3D pose; every 8th: altitude, path, link, controller
        cols = {"plots/pos_ned_m": pos, "plots/attitude_deg": att, "plots/accel_frd_m_s2": col["accel_frd_m_s2"],
                "plots/gyro_frd_rad_s": col["gyro_frd_rad_s"]}
        ml = slice((-first) % self.medium, None, self.medium)
        idx_med = [rr.TimeColumn("sim_time", duration=t[ml])]
        medium = {"plots/vel_ned_m_s": col["vel_ned_m_s"][ml], "plots/rates_frd_rad_s": col["omega_frd_rad_s"][ml],
                  "plots/rotor_speed_rad_s": w[ml], "plots/rotor_cmd_rad_s": col["rotor_cmd_rad_s"][ml],
                  "plots/sticks": col["sticks"][ml], "plots/mag_frd_ga": col["mag_frd_ga"][ml],
                  "plots/baro_alt_m": col["baro_alt_m"][ml, 0]}
        slow = {"plots/altitude_m": -pos[sl, 2], "plots/link_rates": self._rates(col, sl),
                "plots/timing": np.column_stack([col["period_err_us"][sl, 0], col["overruns"][sl, 0],
                                                 col["skipped_steps"][sl, 0]]),
                "plots/controller/rate_sp_dps": col["rate_sp_dps"][sl], "plots/controller/p_term": col["p_term"][sl],
                "plots/controller/i_term": col["i_term"][sl], "plots/controller/angle_est_deg": col["angle_est_deg"][sl]}
        r.send_columns("world/vehicle", indexes=idx_med, columns=rr.Transform3D.columns(
            translation=pos[ml], quaternion=q[ml][:, [1, 2, 3, 0]]))   # rerun wants x, y, z, w
        r.send_columns("world/path", indexes=idx_slow, columns=rr.Points3D.columns(positions=pos[sl]))
        # thrust arrows per rotor: length K_T w^2 / (m g) m (1 m = the weight), along -z body
        kt = np.array([ro.k_thrust for ro in self.af.rotors])
        th = w[sl] ** 2 * kt / (self.af.mass_kg * G0_M_S2)
        origins = np.tile(np.array([ro.position_frd_m for ro in self.af.rotors]), (len(th), 1))
        vecs = np.zeros((len(th) * n, 3))
        vecs[:, 2] = -th.reshape(-1)
        r.send_columns("world/vehicle/thrust", indexes=idx_slow,
                       columns=rr.Arrows3D.columns(origins=origins, vectors=vecs).partition([n] * len(th)))
        for group, ix in ((cols, idx), (medium, idx_med)):
            for ent, v in group.items():
                qn = QUANTUM.get(ent)
                if qn is not None and self.quantize:
                    v = np.round(v / qn) * qn
                r.send_columns(ent, indexes=ix, columns=rr.Scalars.columns(scalars=v))
        for ent, v in slow.items():
            r.send_columns(ent, indexes=idx_slow, columns=rr.Scalars.columns(scalars=v))
        self._flush()

    def _send_extra(self) -> None:
        for ent, (ts, rows) in self.extra.items():
            if ts:
                self.rec.send_columns(ent, indexes=[rr.TimeColumn("sim_time", duration=np.asarray(ts))],
                                      columns=rr.Scalars.columns(scalars=np.asarray(rows, dtype=float)))
                ts.clear()
                rows.clear()

    def _rates(self, col, sl) -> np.ndarray:
        """Sensor, actuator and dropped messages per simulated second, at the slow rows."""
        t = col["t_s"][:, 0]
        counts = np.column_stack([t, col["sensor_msgs"][:, 0], col["actuator_msgs"][:, 0],
                                  col["dropped_msgs"][:, 0]])[sl]
        prev = self.prev_counts if self.prev_counts is not None else counts[:1]
        self.prev_counts = counts[-1:]
        d = np.diff(np.vstack([prev, counts]), axis=0)
        dt = np.where(d[:, :1] > 0, d[:, :1], np.inf)
        return d[:, 1:] / dt

    def _flush(self) -> None:
        """Flush to disk; a live viewer that went away must not stop (or stall) the recording."""
        if not self.spawned:
            if self.stopped:
                return
            try:
                self.rec.flush(timeout_sec=self.flush_timeout_s)
            except RuntimeError as e:          # rerun's file writer failed (e.g. a disk quota)
                self.stopped = "stuck"         # its every later flush would hang: no more
                raise UserError(f"{self.path}: cannot write the recording ({e}); "
                                f"the recording up to here is kept") from None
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
                if self.stopped != "stuck":
                    self.rec.disconnect()


def blueprint(n_rotors: int = 4) -> rrb.Blueprint:
    """A chase view that follows the vehicle beside the whole-path view, the
    paper's plots (Figs 8-16, 18), motors and link health."""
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
                         ts(origin="/plots/tracking", name="Reference vs position"),
                         ts(origin="/plots/ctrl", name="Controller telemetry"),
                         name="Motors"),
                rrb.Tabs(ts(origin="/plots/link_rates", name="Link (msgs/s)"), ts(origin="/plots/timing", name="Timing"),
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
        return Recorder(path, sess.sim.airframe, meta=run_meta(sess, scenario, extra), spawn=spawn)
    return make


def read_chunks(path: Path):
    """The chunks of a recording; a file cut short (kill -9) has no footer, so it is read by
    a whole-file scan up to its last complete chunk."""
    import warnings
    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # "no footer": expected for a file cut short
        reader = RrdReader(str(path))
        try:
            return reader.store().stream()
        except RuntimeError:
            return reader.stream()


def read_series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time s, values (N, k)) of one scalar series in a recording, sorted by time."""
    ent = "/" + entity.lstrip("/")
    ts, vs = [], []
    for ch in read_chunks(path):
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
    ts = [a for a, b in zip(ts, vs) if len(b)]
    vs = [b for b in vs if len(b)]
    if not vs:
        raise KeyError(f"{path}: no scalar series {entity}")
    if len({a.ndim for a in vs}) > 1:            # a one-row block of a scalar series reads back flat
        vs = [a.reshape(len(a), -1) for a in vs]
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def read_events(path: Path) -> list[str]:
    out = []
    for ch in read_chunks(path):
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


def _axis_column(axis: str, values: list[str]):
    """A sweep axis as a timeline: its number (a duration), or for names (the controller) the
    name's place in the order first seen (a sequence)."""
    try:
        return rr.TimeColumn(axis, duration=[float(v) for v in values])
    except ValueError:
        order = list(dict.fromkeys(values))
        return rr.TimeColumn(axis, sequence=[order.index(v) for v in values])


def write_sweep(path: Path, name: str, axes: list[str], metrics: list[str], rows: list[dict]) -> None:
    """A sweep's .rrd: each metric against each grid axis. Every flight is one point on
    entity `sweep/<metric>`; every axis (and the seed, and the flight number) is a timeline
    whose value is the axis value (a duration timeline: read 1.1s as 1.1), so choosing the
    timeline in the viewer plots each metric against that axis. Failed flights are left out."""
    rec = rr.RecordingStream("xquad-hil-sweep", recording_id=Path(path).stem)
    rec.save(path)
    rec.log("meta", rr.TextDocument(f"# sweep {name}\nOne point per flight; pick a timeline "
                                    f"({', '.join(axes) or 'flight'}) to plot against it.",
                                    media_type="text/markdown"), static=True)
    ok = [r for r in rows if r["status"] == "ok"]
    for m in metrics:
        rec.log(f"sweep/{m}", rr.SeriesPoints(names=[m], marker_sizes=[3.0]), static=True)
        have = [r for r in ok if r.get(m, "") != ""]
        if not have:
            continue
        idx = [rr.TimeColumn("flight", sequence=[int(r["flight"]) for r in have]),
               rr.TimeColumn("seed", sequence=[int(r["seed"]) for r in have])]
        idx += [_axis_column(a, [r[a] for r in have]) for a in axes]
        rec.send_columns(f"sweep/{m}", indexes=idx,
                         columns=rr.Scalars.columns(scalars=np.array([float(r[m]) for r in have])))
    rec.send_blueprint(rrb.Blueprint(rrb.Grid(*[rrb.TimeSeriesView(origin=f"/sweep/{m}", name=m)
                                                for m in metrics]), collapse_panels=True))
    rec.flush()
    rec.disconnect()
