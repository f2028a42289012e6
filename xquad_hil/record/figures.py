"""`xquad-hil figures RUN.rrd|RUN.tlog --out DIR`: the paper's section-5 plots as files.

One PNG per figure, grouped as the paper groups them (Fig 8 altitude, Fig 9
x/y/z, Figs 10-15 the angles and the drifts they cause, Figs 16/18 the 3D
path), and beside each PNG a CSV of exactly the series it plots (time in s,
values in the recording's units, full precision). Series come from a
recording (`read_series`) or a tlog (`read_tlog`, as `replay` reads it).
Every file is written to a temporary name and renamed, so a folder never
holds half a figure. matplotlib is the optional extra `figures`.
"""
from __future__ import annotations

import csv
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError


@dataclass(frozen=True)
class Figure:
    stem: str                  # file name without suffix
    title: str
    entity: str                # recorder entity the series come from
    columns: tuple[int, ...]   # which of its components
    names: tuple[str, ...]     # CSV column names (with unit)
    ylabel: str


FIGURES = (
    Figure("fig08_altitude", "Fig 8: altitude", "plots/altitude_m", (0,), ("altitude_m",), "altitude (m)"),
    Figure("fig09_position", "Fig 9: position x, y, z (NED)", "plots/pos_ned_m", (0, 1, 2),
           ("north_m", "east_m", "down_m"), "position (m)"),
    Figure("fig10_angles", "Fig 10: roll, pitch, yaw", "plots/attitude_deg", (0, 1, 2),
           ("roll_deg", "pitch_deg", "yaw_deg"), "angle (deg)"),
    Figure("fig11_roll", "Fig 11: roll angle", "plots/attitude_deg", (0,), ("roll_deg",), "roll (deg)"),
    Figure("fig12_y_drift", "Fig 12: y (east) drift from roll", "plots/pos_ned_m", (1,), ("east_m",), "east (m)"),
    Figure("fig13_pitch", "Fig 13: pitch angle", "plots/attitude_deg", (1,), ("pitch_deg",), "pitch (deg)"),
    Figure("fig14_x_drift", "Fig 14: x (north) drift from pitch", "plots/pos_ned_m", (0,), ("north_m",),
           "north (m)"),
    Figure("fig15_yaw", "Fig 15: yaw angle", "plots/attitude_deg", (2,), ("yaw_deg",), "yaw (deg)"),
)
TRACK_REF, TRACK_POS = "plots/tracking/ref_pos_ned_m", "plots/tracking/pos_ned_m"   # a controller's run
TRACK_NAMES = ("ref_north_m", "ref_east_m", "ref_down_m", "north_m", "east_m", "down_m")
PATH_FIGURE = Figure("fig16_path_3d", "Figs 16, 18: 3D path (NED, altitude up)", "plots/pos_ned_m",
                     (0, 1, 2), ("north_m", "east_m", "down_m"), "")


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise UserError("figures need matplotlib: pip install 'xquad-hil[figures]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def load_series(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Entity -> (t s (N,), values (N, k)) for the entities the figures plot."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: file not found")
    wanted = {f.entity for f in FIGURES} | {TRACK_REF, TRACK_POS}
    out = {}
    if path.suffix == ".rrd":
        from .recording import read_series
        for ent in wanted:
            try:
                t, v = read_series(path, ent)
            except KeyError:
                continue
            out[ent] = (t, v.reshape(len(t), -1))
    elif path.suffix == ".tlog":
        from .replay import read_tlog
        for ent, (t, rows) in read_tlog(path).items():
            if ent in wanted and t:
                ta, va = np.asarray(t, dtype=float), np.asarray(rows, dtype=float)
                order = np.argsort(ta, kind="stable")
                out[ent] = (ta[order], va[order].reshape(len(ta), -1))
    else:
        raise UserError(f"{path}: expected a recording (.rrd) or a MAVLink log (.tlog)")
    if not out:
        raise UserError(f"{path}: no altitude, position or attitude series to plot")
    return out


def _atomic(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_csv(path: Path, t: np.ndarray, v: np.ndarray, names: tuple[str, ...]) -> None:
    def w(tmp):
        with open(tmp, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(("sim_time_s",) + names)
            for ti, row in zip(t, v):
                wr.writerow([repr(float(ti))] + [repr(float(x)) for x in row])
    _atomic(path, w)


def figures(src: Path, out_dir: Path, dpi: int = 110) -> list[Path]:
    """Write the PNGs and CSVs; returns the files written."""
    series = load_series(src)
    plt = _pyplot()
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out_dir}: cannot create the output folder: {e.strerror}") from None
    written: list[Path] = []
    for fig in FIGURES + (PATH_FIGURE,):
        if fig.entity not in series:
            continue
        t, v = series[fig.entity]
        vals = v[:, list(fig.columns)]
        f = plt.figure(figsize=(8, 4.5) if fig is not PATH_FIGURE else (7, 6), dpi=dpi)
        if fig is PATH_FIGURE:
            ax = f.add_subplot(projection="3d")
            ax.plot(vals[:, 0], vals[:, 1], -vals[:, 2], lw=1.5, color="tab:orange")
            ax.scatter([vals[0, 0]], [vals[0, 1]], [-vals[0, 2]], color="tab:green", label="start")
            ax.scatter([vals[-1, 0]], [vals[-1, 1]], [-vals[-1, 2]], color="tab:red", label="end")
            ax.set_xlabel("north (m)")
            ax.set_ylabel("east (m)")
            ax.set_zlabel("altitude (m)")
            ax.legend(loc="upper left")
        else:
            ax = f.add_subplot()
            for k, name in enumerate(fig.names):
                ax.plot(t, vals[:, k], lw=1.3, label=name)
            ax.set_xlabel("simulated time (s)")
            ax.set_ylabel(fig.ylabel)
            ax.grid(True, alpha=0.4)
            if len(fig.names) > 1:
                ax.legend()
        ax.set_title(f"{fig.title} - {Path(src).name}", fontsize=10)
        f.tight_layout()
        png, csv_path = out_dir / f"{fig.stem}.png", out_dir / f"{fig.stem}.csv"
        _atomic(png, lambda tmp: f.savefig(tmp, format="png"))
        plt.close(f)
        _write_csv(csv_path, t, vals, fig.names)
        written += [png, csv_path]
    if TRACK_REF in series and TRACK_POS in series:
        written += _tracking(plt, series, src, out_dir, dpi)
    return written


def _tracking(plt, series, src: Path, out_dir: Path, dpi: int) -> list[Path]:
    """The position reference (dashed) against the flown position, per NED axis."""
    (t, ref), (_, pos) = series[TRACK_REF], series[TRACK_POS]
    n = min(len(ref), len(pos))
    f = plt.figure(figsize=(8, 4.5), dpi=dpi)
    ax = f.add_subplot()
    for k, (name, color) in enumerate(zip(("north", "east", "down"), ("tab:blue", "tab:orange", "tab:green"))):
        ax.plot(t[:n], ref[:n, k], "--", lw=1.0, color=color, label=f"{name} reference")
        ax.plot(t[:n], pos[:n, k], lw=1.3, color=color, label=name)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("position (m, NED)")
    ax.grid(True, alpha=0.4)
    ax.legend(ncol=2, fontsize=8)
    ax.set_title(f"Tracking: reference and position - {Path(src).name}", fontsize=10)
    f.tight_layout()
    png, csv_path = out_dir / "tracking_position.png", out_dir / "tracking_position.csv"
    _atomic(png, lambda tmp: f.savefig(tmp, format="png"))
    plt.close(f)
    _write_csv(csv_path, t[:n], np.hstack([ref[:n], pos[:n]]), TRACK_NAMES)
    return [png, csv_path]
