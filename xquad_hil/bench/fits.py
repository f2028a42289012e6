"""Parameter fits with 95 % intervals: thrust stand, pendulum, motor step."""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from scipy import optimize, stats

from ..config import Table, load_toml
from ..sim.environment import G0_M_S2
from .tables import BenchError, read_table

G = G0_M_S2


def _through_origin(x: np.ndarray, y: np.ndarray) -> dict:
    """y = k x least squares, with a t-based 95 % interval and residuals."""
    n = len(x)
    sxx = float(x @ x)
    k = float(x @ y) / sxx
    r = y - k * x
    s2 = float(r @ r) / (n - 1)
    se = math.sqrt(s2 / sxx)
    h = stats.t.ppf(0.975, n - 1) * se
    return {"value": k, "ci95": [k - h, k + h], "stderr": se,
            "residual_rms": math.sqrt(float(r @ r) / n), "n": n}


def _provenance(d, out: dict) -> dict:
    """Which header fed each quantity, what was ignored (listed once), notes and warnings."""
    out["columns_used"] = dict(d.columns)
    if d.ignored:
        out["ignored_columns"] = list(d.ignored)
    if d.notes:
        out["notes"] = list(d.notes)
    out["warnings"] = list(d.warnings) + out.get("warnings", [])
    return out


def thrust_stand(path: Path, motor_poles: int | None = None) -> dict:
    """K_T (N/(rad/s)^2), K_D (N m/(rad/s)^2), throttle curve and max speed from a stand log.

    motor_poles: the speed column is electrical RPM without the pole count applied."""
    d = read_table(path, ("speed", "thrust"), ("torque", "throttle", "pwm"), motor_poles=motor_poles)
    w = np.abs(np.array(d["speed"]))
    T = np.array(d["thrust"])
    if np.count_nonzero(w > 0) < 3:
        raise BenchError(f"{path}: fewer than 3 rows with the rotor turning")
    out = {"k_thrust_n_s2_rad2": _through_origin(w * w, T), "max_speed_rad_s": float(w.max()),
           "warnings": []}
    if "torque" in d:
        out["k_torque_n_m_s2_rad2"] = _through_origin(w * w, np.abs(np.array(d["torque"])))
    else:
        out["warnings"].append("no torque column: K_D not measured")
    u = None
    if "throttle" in d:
        u = np.array(d["throttle"])
    elif "pwm" in d:
        u = (np.array(d["pwm"]) - 1000.0) / 1000.0       # 1000-2000 us ESC range
    if u is not None:
        if u.min() < -1e-9 or u.max() > 1 + 1e-9:
            raise BenchError(f"{path}: throttle outside 0..1 (or PWM outside 1000-2000 us)")
        levels = np.unique(np.round(u, 4))
        curve = [[0.0, 0.0]]
        for lv in levels:
            if lv <= 0:
                continue
            curve.append([float(lv), float(np.mean(w[np.abs(np.round(u, 4) - lv) < 1e-9]))])
        for i in range(1, len(curve)):                 # monotone: a stand log can dip
            curve[i][1] = max(curve[i][1], curve[i - 1][1])
        if curve[-1][0] < 1.0:
            (u0, w0), (u1, w1) = curve[-2], curve[-1]
            slope = (w1 - w0) / (u1 - u0) if u1 > u0 else 0.0
            curve.append([1.0, w1 + slope * (1.0 - u1)])
            out["warnings"].append(f"throttle curve extrapolated from {u1:.2f} to 1.0")
        out["throttle_curve"] = curve
        out["max_speed_rad_s"] = max(out["max_speed_rad_s"], curve[-1][1])
    return _provenance(d, out)


def _period_from_series(t: np.ndarray, a: np.ndarray, path: Path) -> tuple[float, float]:
    a = a - a.mean()
    s = np.sign(a)
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    if len(idx) < 3:
        raise BenchError(f"{path}: fewer than 3 upward zero crossings: cannot take a period")
    tc = t[idx] - a[idx] * (t[idx + 1] - t[idx]) / (a[idx + 1] - a[idx])   # interpolated crossings
    p = np.diff(tc)
    return float(p.mean()), float(p.std(ddof=1) / math.sqrt(len(p))) if len(p) > 1 else 0.0


def pendulum(path: Path) -> dict:
    """Bifilar or trifilar pendulum TOML -> moment of inertia about the swing axis with interval.

    bifilar:  I = m g T^2 d^2 / (16 pi^2 L)  (d wire separation)
    trifilar: I = m g T^2 R^2 / (4 pi^2 L)   (R wire radius from the axis)
    """
    path = Path(path)
    t = Table(load_toml(path), path)
    kind = t.str("kind", choices=("bifilar", "trifilar"))
    axis = t.str("axis", choices=("x", "y", "z"))
    m = t.num("mass_kg", positive=True)
    L = t.num("wire_length_m", positive=True)
    geo_key = "wire_separation_m" if kind == "bifilar" else "wire_radius_m"
    d = t.num(geo_key, positive=True)
    sig = {k: t.num(k, 0.0, min=0.0) for k in ("mass_sigma_kg", "length_sigma_m", "geometry_sigma_m")}
    if t.has("periods_s"):
        per = np.array(t.vec("periods_s"))
        if len(per) < 2 or np.any(per <= 0):
            raise t.fail("periods_s", "need at least 2 positive periods")
        T, sT = float(per.mean()), float(per.std(ddof=1) / math.sqrt(len(per)))
        n = len(per)
    else:
        series = t.str("series_csv")
        t.check()
        sp = (path.parent / series)
        data = read_table(sp, ("time", "angle"), min_rows=10)
        T, sT = _period_from_series(np.array(data["time"]), np.array(data["angle"]), sp)
        n = 3
    t.done()
    c = G / (16 * math.pi ** 2) if kind == "bifilar" else G / (4 * math.pi ** 2)
    inertia = m * c * T * T * d * d / L
    rel = math.sqrt((2 * sT / T) ** 2 + (sig["mass_sigma_kg"] / m) ** 2 +
                    (sig["length_sigma_m"] / L) ** 2 + (2 * sig["geometry_sigma_m"] / d) ** 2)
    k = stats.t.ppf(0.975, max(n - 1, 1)) if sT > 0 else 1.96
    h = k * rel * inertia
    return {"axis": axis, "kind": kind, "period_s": T, "period_stderr_s": sT,
            "inertia_kg_m2": {"value": inertia, "ci95": [inertia - h, inertia + h]}, "warnings": []}


def motor_step(path: Path, motor_poles: int | None = None) -> dict:
    """First-order fit w(t) = w1 + (w0 - w1) exp(-(t - t0)/tau) to a speed step."""
    d = read_table(path, ("time", "speed"), ("throttle", "pwm"), min_rows=8, motor_poles=motor_poles)
    t = np.array(d["time"])
    w = np.array(d["speed"])
    cmd = np.array(d.get("throttle", d.get("pwm", [])))
    if len(cmd):
        jumps = np.nonzero(np.abs(np.diff(cmd)) > 1e-9)[0]
        t0 = float(t[jumps[0] + 1]) if len(jumps) else float(t[0])
    else:
        t0 = float(t[0])
    sel = t >= t0
    ts, ws = t[sel] - t0, w[sel]
    if len(ts) < 5:
        raise BenchError(f"{path}: fewer than 5 samples after the step")
    w0, w1 = float(ws[:2].mean()), float(ws[-max(3, len(ws) // 10):].mean())
    guess_tau = max(float(ts[np.argmax(np.abs(ws - w0) > 0.632 * abs(w1 - w0))]), 1e-3)
    f = lambda x, a, b, tau: b + (a - b) * np.exp(-x / tau)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optimize.OptimizeWarning)
            p, cov = optimize.curve_fit(f, ts, ws, p0=[w0, w1, guess_tau], maxfev=5000)
    except (RuntimeError, optimize.OptimizeWarning) as e:
        raise BenchError(f"{path}: first-order fit did not converge ({e})") from None
    if not np.all(np.isfinite(cov)) or p[2] <= 0:
        raise BenchError(f"{path}: first-order fit did not converge (no finite covariance)")
    se = math.sqrt(cov[2, 2])
    h = stats.t.ppf(0.975, len(ts) - 3) * se
    r = ws - f(ts, *p)
    return _provenance(d, {
        "time_constant_s": {"value": float(p[2]), "ci95": [float(p[2] - h), float(p[2] + h)]},
        "speed_from_rad_s": float(p[0]), "speed_to_rad_s": float(p[1]),
        "residual_rms_rad_s": float(np.sqrt(np.mean(r * r))), "step_time_s": t0})
