"""N vehicles stepped together: `Simulator`'s model (sim/dynamics.py, sim/simulator.py) on
numpy arrays, one column per vehicle, airframes free to differ within a batch.

One source for the constants: each vehicle's come from its own `RigidBodyModel` (mass,
inertia, rotor positions, spins, K_T, K_D, J_r, the exact motor lag's factors, drag), the
landing gear's from `simulator.py`, the sensors' from `SensorConfig`. The equations are the
scalar model's, written on arrays in the same order of operations (the same bits where numpy
rounds as Python does; tests/sim/test_batch.py flies both side by side).

Arrays: state (13, N) in dynamics' slices (POS_NED_M, VEL_NED_M_S, Q_NED_FRD [w, x, y, z]
body-to-NED, OMEGA_FRD_RAD_S); rotors (n_rotors, N) in airframe order (rad/s); per-vehicle
flags and times (N,). Each vehicle has its own clock `t_s`, so a vector env can reset some.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .airframe import Aero, Airframe
from .dynamics import GROUND_EFFECT_MAX_E, N_STATE, RigidBodyModel
from .environment import G0_M_S2, GeoFrame, Home, WindConfig, isa_pressure_pa
from .sensors import GPS_EPS_S, SensorConfig
from .simulator import GEAR_OMEGA_RAD_S, GEAR_REST_SPEED_M_S

PX, PY, PD, VX, VY, VZ, QW, QX, QY, QZ, WP, WQ, WR = range(N_STATE)   # rows of the state


ROTOR_KEYS = ("rx", "ry", "s", "kt", "kd", "jr", "wmin", "wmax")   # RigidBodyModel's per-rotor lists
AERO_KEYS = ("rz", "k_d", "k_z", "k_flap", "k_h", "c_d", "r4_sq", "ge")


def _aero_table(airframes: Sequence[Airframe], ground: bool) -> dict:
    """Per airframe, the constants of dynamics' `_air_term`, read from its `Aero` (zeros without one):
    hub z (n_rotors, M), k_d, k_z, k_flap, k_h (M,), parasitic c_D (3, M), (R / 4)^2, ground effect on."""
    z = Aero()
    aero = [af.aero or z for af in airframes]
    return {"rz": np.array([[r.position_frd_m[2] for r in af.rotors] for af in airframes], float).T.copy(),
            "k_d": np.array([a.h_force_inplane_n_s2_rad_m for a in aero]),
            "k_z": np.array([a.h_force_axial_n_s2_rad_m for a in aero]),
            "k_flap": np.array([a.flapping_n_m_s2_rad_m for a in aero]),
            "k_h": np.array([a.translational_lift_n_s2_m2 for a in aero]),
            "c_d": np.array([a.parasitic_drag_frd_n_s2_m2 for a in aero], float).T.copy(),
            "r4_sq": np.array([(0.25 * a.rotor_radius_m) ** 2 for a in aero]),
            "ge": np.array([a.ground_effect and ground for a in aero]),
            "has_aero": np.array([af.aero is not None for af in airframes])}


def _stack(models: Sequence[RigidBodyModel], name: str) -> np.ndarray:
    """(n_rotors, M): a per-rotor list attribute of each model, stacked."""
    return np.array([getattr(m, name) for m in models], float).T.copy()


class BatchModel:
    """The constants of N vehicles and the derivative / RK4 step on (13, N) states, as
    `RigidBodyModel.rk4`. The constants come from one `RigidBodyModel` per distinct airframe
    (a variant); `assign` gives vehicles another variant (domain randomisation at a reset)."""

    def __init__(self, airframes: Sequence[Airframe], g_m_s2: float = G0_M_S2, drag: bool = True,
                 ground: bool = True):
        if not airframes:
            raise ValueError("a batch needs at least one vehicle")
        ids: dict[int, int] = {}
        self.variants = []
        for af in airframes:
            if id(af) not in ids:
                ids[id(af)] = len(self.variants)
                self.variants.append(af)
        self.ground_on = ground
        self.models = models = [RigidBodyModel(af, g_m_s2, drag, ground) for af in self.variants]
        n = {m.n for m in models}
        if len(n) != 1:
            raise ValueError(f"the airframes of a batch must have the same rotor count, got {sorted(n)}")
        self.n, self.N, self.g, self.drag_on = n.pop(), len(airframes), g_m_s2, drag
        self._table = {                      # per variant: (M,) or (n_rotors, M) or (M, 3, 3)
            "m": np.array([m.m for m in models]), "c_t": np.array([m.c_t for m in models]),
            "c_r": np.array([m.c_r for m in models]),
            "I": np.array([m.I for m in models]), "Iinv": np.array([m.Iinv for m in models]),
            "diag": np.array([m.diag for m in models]),
            "crash": np.array([af.crash_speed_m_s for af in self.variants]),
            **{k: _stack(models, k) for k in ROTOR_KEYS}, **_aero_table(self.variants, ground)}
        self.variant = np.array([ids[id(af)] for af in airframes])
        self._lag_dt = None
        self._work = None                  # rk4's stages, (5, 13, N)
        self._gather()

    def add_variants(self, airframes: Sequence[Airframe]) -> np.ndarray:
        """More variants (same rotor count) for `assign`; returns their indices."""
        new = [RigidBodyModel(af, self.g, self.drag_on, self.ground_on) for af in airframes]
        if any(m.n != self.n for m in new):
            raise ValueError(f"every variant needs {self.n} rotors")
        first = len(self.models)
        self.models += new
        self.variants += list(airframes)
        t = self._table
        for k in ("m", "c_t", "c_r", "I", "Iinv", "diag"):
            t[k] = np.concatenate((t[k], np.array([getattr(m, k) for m in new])))
        t["crash"] = np.concatenate((t["crash"], [af.crash_speed_m_s for af in airframes]))
        for k in ROTOR_KEYS:
            t[k] = np.concatenate((t[k], _stack(new, k)), axis=1)
        for k, v in _aero_table(airframes, self.ground_on).items():
            t[k] = np.concatenate((t[k], v), axis=-1)
        self._lag_dt = None
        return np.arange(first, len(self.models))

    def assign(self, sel: np.ndarray, variant: np.ndarray) -> None:
        """Vehicles `sel` (mask) take the constants of `variant` (indices, one per selected)."""
        self.variant[sel] = variant
        self._gather()

    def _gather(self) -> None:
        """Each vehicle's constants from its variant's."""
        t, v = self._table, self.variant
        self.m, self.c_t, self.c_r = t["m"][v], t["c_t"][v], t["c_r"][v]
        self.drag = bool(self.c_t.any())
        self.I, self.Iinv, self.diag = t["I"][v], t["Iinv"][v], t["diag"][v]
        self.all_diag = bool(self.diag.all())
        self.ix, self.iy, self.iz = ix, iy, iz = [self.I[:, k, k].copy() for k in range(3)]
        self.izy, self.ixz, self.iyx = iz - iy, ix - iz, iy - ix
        self.crash_speed = t["crash"][v]
        for k in ROTOR_KEYS:
            setattr(self, k, t[k][:, v])
        self.sj = self.s * self.jr
        self.nry, self.ns = -self.ry, -self.s
        self.weight_n = self.m * self.g
        for k in AERO_KEYS:
            setattr(self, k, t[k][..., v])
        self.air = self._air if t["has_aero"][v].any() else None
        self.any_ge = bool(self.ge.any())
        self._lag_v = None

    def lag_factors(self, dt: float):
        """(exp(-dt/2/tau), exp(-dt/tau), 1/tau), each (n_rotors, N): the models' own."""
        if dt != self._lag_dt:
            f = np.array([m.lag_factors(dt) for m in self.models], float)   # (M, n, 3)
            self._lag_table = tuple(f[:, :, k].T.copy() for k in range(3))
            self._lag_dt, self._lag_v = dt, None
        if self._lag_v is None:
            self._lag = tuple(a[:, self.variant] for a in self._lag_table)
            self._lag_v = True
        return self._lag

    def clamp_command(self, u: np.ndarray) -> np.ndarray:
        """Rotor speed commands (n_rotors, N, rad/s) limited to [min, max]; 0, below or NaN stops."""
        u = np.asarray(u, float)
        ok = (u > 0.0) & (self.wmin <= u) & (u <= self.wmax)
        if ok.all():
            return u
        return np.where(ok, u, np.where(~(u > 0.0), 0.0, np.where(u < self.wmin, self.wmin, self.wmax)))

    def wrench(self, w: np.ndarray, a: np.ndarray, idx=None):
        """(T, tau_x, tau_y, tau_z, h_z), each (N,), and the speeds w (n_rotors, N):
        `RigidBodyModel.wrench` on arrays, summed rotor by rotor from 0.0 in the same order
        (of the vehicles `idx` only, with w and a theirs, when given)."""
        kt, kd, rx, nry, ns, jr, sj = self.kt, self.kd, self.rx, self.nry, self.ns, self.jr, self.sj
        if idx is not None:
            kt, kd, rx, nry, ns, jr, sj = (c[:, idx] for c in (kt, kd, rx, nry, ns, jr, sj))
        f = kt * w * w
        q = kd * w * w
        q += jr * a
        q *= ns                    # t - s x is t + (-s) x: the scalar's differences, as sums of rows
        return sum_rows(f), sum_rows(nry * f), sum_rows(rx * f), sum_rows(q), sum_rows(sj * w), w

    def stages(self, w0: np.ndarray, u: np.ndarray, dt: float):
        """The wrench at t, t + dt/2 and t + dt of a step and the speeds at its end (exact lag)."""
        e_half, e_full, inv_tau = self.lag_factors(dt)
        d = w0 - u
        a = -d * inv_tau
        w_end = u + d * e_full
        return (self.wrench(w0, a), self.wrench(u + d * e_half, a * e_half),
                self.wrench(w_end, a * e_full), w_end)

    def end_of_step(self, w0: np.ndarray, u: np.ndarray, dt: float):
        """The wrench at the end of a step and the speeds then."""
        _, e_full, inv_tau = self.lag_factors(dt)
        d = w0 - u
        w_end = u + d * e_full
        return self.wrench(w_end, -d * inv_tau * e_full), w_end

    def forces(self, st, wr, wind):
        """`RigidBodyModel.forces` on arrays: the terms' sum at one stage's state st (pd, vx, vy,
        vz, qw, qx, qy, qz, p, q, r: dynamics' slices from the down position on), force per unit
        mass (NED, m/s^2) and moment (FRD, N m), term by term in its order: rotors (thrust,
        their moments, gyroscopic), gravity, body drag, rotational drag, rotor aerodynamics."""
        pd, vx, vy, vz, qw, qx, qy, qz, p, q, r = st
        T, tx, ty, tz, h, w = wr
        ntm = -(T / self.m)
        ntm2 = ntm * 2.0                     # the scalar's -tm * 2.0 * (...), left to right
        an = ntm2 * (qx * qz + qw * qy)
        ae = ntm2 * (qy * qz - qw * qx)
        ad = ntm * (1.0 - 2.0 * (qx * qx + qy * qy))
        mx, my, mz = tx - q * h, ty + p * h, tz
        ad = ad + self.g
        wn, we, wd = wind
        ux, uy, uz = vx - wn, vy - we, vz - wd
        if self.drag:
            nsp = -(np.sqrt(ux * ux + uy * uy + uz * uz) * self.c_t / self.m)
            an = an + nsp * ux
            ae = ae + nsp * uy
            ad = ad + nsp * uz
        cr = self.c_r
        mx = mx - cr * p
        my = my - cr * q
        mz = mz - cr * r
        if self.air is not None:
            fn, fe, fd, ax, ay, az = self.air(pd, (ux, uy, uz), (qw, qx, qy, qz), (p, q, r), w)
            an, ae, ad, mx, my, mz = an + fn, ae + fe, ad + fd, mx + ax, my + ay, mz + az
        return an, ae, ad, mx, my, mz

    def deriv(self, st, wr, wind, out: np.ndarray) -> np.ndarray:
        """d(vel, q, omega)/dt into out's ten (N,) rows: dynamics' `d` on arrays (st as `forces`')."""
        _, vx, vy, vz, qw, qx, qy, qz, p, q, r = st
        out[0], out[1], out[2], mx, my, mz = self.forces(st, wr, wind)
        ix, iy, iz = self.ix, self.iy, self.iz
        np.multiply(0.5, -qx * p - qy * q - qz * r, out=out[3])
        np.multiply(0.5, qw * p + qy * r - qz * q, out=out[4])
        np.multiply(0.5, qw * q + qz * p - qx * r, out=out[5])
        np.multiply(0.5, qw * r + qx * q - qy * p, out=out[6])
        dp = np.divide(mx - q * r * self.izy, ix, out=out[7])
        dq = np.divide(my - r * p * self.ixz, iy, out=out[8])
        dr = np.divide(mz - p * q * self.iyx, iz, out=out[9])
        if not self.all_diag:
            I, J = self.I, self.Iinv
            lx = I[:, 0, 0] * p + I[:, 0, 1] * q + I[:, 0, 2] * r
            ly = I[:, 1, 0] * p + I[:, 1, 1] * q + I[:, 1, 2] * r
            lz = I[:, 2, 0] * p + I[:, 2, 1] * q + I[:, 2, 2] * r
            gx, gy, gz = mx - (q * lz - r * ly), my - (r * lx - p * lz), mz - (p * ly - q * lx)
            full = ~self.diag
            np.copyto(dp, J[:, 0, 0] * gx + J[:, 0, 1] * gy + J[:, 0, 2] * gz, where=full)
            np.copyto(dq, J[:, 1, 0] * gx + J[:, 1, 1] * gy + J[:, 1, 2] * gz, where=full)
            np.copyto(dr, J[:, 2, 0] * gx + J[:, 2, 1] * gy + J[:, 2, 2] * gz, where=full)
        return out

    def _air(self, pd, u, quat, rates, w):
        """dynamics' `_air_term` on arrays: each hub's airspeed, its H-force, flapping moment,
        translational lift and ground effect, then the parasitic drag; force per unit mass
        (NED, m/s^2) and moment (FRD, N m). A vehicle without [aero] adds zeros. pd: down (m);
        u: airspeed (NED, m/s); quat: [w, x, y, z]; rates: FRD rad/s; w: rotor speeds."""
        (ux, uy, uz), (qw, qx, qy, qz), (p, q, r) = u, quat, rates
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = dcm_rows(qw, qx, qy, qz)
        vx = r00 * ux + r10 * uy + r20 * uz
        vy = r01 * ux + r11 * uy + r21 * uz
        vz = r02 * ux + r12 * uy + r22 * uz
        kd, kz, kf, kh, r4 = self.k_d, self.k_z, self.k_flap, self.k_h, self.r4_sq
        upright = self.ge & (r22 > 0.0) if self.any_ge else None
        fx = fy = fz = mx = my = mz = 0.0
        for k in range(self.n):
            x, y, z, kt, wk = self.rx[k], self.ry[k], self.rz[k], self.kt[k], w[k]
            hx = vx + q * z - r * y
            hy = vy + r * x - p * z
            hz = vz + p * y - q * x
            lift = kh * (hx * hx + hy * hy)
            if upright is not None:
                hh = -(pd + r20 * x + r21 * y + r22 * z)
                # (R / 4 h)^2 capped: `_ground_e` (h = 0 too: the floor keeps r4 / h^2 finite)
                e = np.minimum(r4 / np.maximum(hh * hh, 1e-300), GROUND_EFFECT_MAX_E)
                lift = np.where(upright, lift + (kt * wk * wk + lift) * e / (1.0 - e), lift)
            kw = kd * wk
            f_x, f_y, f_z = -kw * hx, -kw * hy, -kz * wk * hz - lift
            fx = fx + f_x
            fy = fy + f_y
            fz = fz + f_z
            fw = kf * wk
            mx = mx + (y * f_z - z * f_y + fw * hy)
            my = my + (z * f_x - x * f_z - fw * hx)
            mz = mz + (x * f_y - y * f_x)
        sp = np.sqrt(vx * vx + vy * vy + vz * vz)
        cdx, cdy, cdz = self.c_d
        fx = fx - sp * cdx * vx
        fy = fy - sp * cdy * vy
        fz = fz - sp * cdz * vz
        m = self.m
        return ((r00 * fx + r01 * fy + r02 * fz) / m, (r10 * fx + r11 * fy + r12 * fz) / m,
                (r20 * fx + r21 * fy + r22 * fz) / m, mx, my, mz)

    def slope(self, x: np.ndarray, wr, wind, out: np.ndarray) -> np.ndarray:
        """d(state)/dt (13, N) of the stage state x into out: its velocity, then `deriv`."""
        out[0:3] = x[3:6]
        self.deriv(tuple(x[2:]), wr, wind, out[3:])
        return out

    def rk4(self, x: np.ndarray, w0: np.ndarray, u: np.ndarray, dt: float, wind):
        """One RK4 step of every vehicle: (new state (13, N), rotor speeds at the end, wrench then).
        The stages on whole (13, N) arrays, each as `RigidBodyModel.rk4` adds them, element by element."""
        r0, rm, re, wc = self.stages(w0, u, dt)
        if self._work is None or self._work.shape[2] != x.shape[1]:
            self._work = np.empty((5,) + x.shape)
        k1, k2, k3, k4, xs = self._work
        slope = self.slope
        slope(x, r0, wind, k1)
        for k, kn, f, wr in ((k1, k2, 0.5 * dt, rm), (k2, k3, 0.5 * dt, rm), (k3, k4, dt, re)):
            np.multiply(k, f, out=xs)            # x + f k: the next stage's state
            xs += x
            slope(xs, wr, wind, kn)
        k2 += k3                                 # x + dt/6 (k1 + 2 (k2 + k3) + k4)
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= dt / 6.0
        xn = k2 + x
        q = xn[QW:WP]
        q *= 1.0 / np.sqrt(sum_rows(q * q))
        return xn, wc, re

    def specific_force_frd(self, x: np.ndarray, wr, wind, r, at_rest, ground_acc_d):
        """What a perfect accelerometer reads (3, N), FRD m/s^2: dynamics' `specific_force_frd`
        on arrays (`forces` at state x and wrench wr; r: `dcm_rows`; at rest dv/dt = 0; plus the
        gear's push, NED down)."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        an, ae, ad, _, _, _ = self.forces(tuple(x[2:]), wr, wind)
        an, ae, ad = np.where(at_rest, 0.0, an), np.where(at_rest, 0.0, ae), np.where(at_rest, 0.0, ad)
        ad = ad + (ground_acc_d - self.g)
        return np.array((an * r00 + ae * r10 + ad * r20, an * r01 + ae * r11 + ad * r21,
                         an * r02 + ae * r12 + ad * r22))


def sum_rows(a: np.ndarray) -> np.ndarray:
    """a[0] + a[1] + ... in that order, (N,): the scalar model's sums (numpy's reduce may pair them)."""
    out = a[0].copy()
    for row in a[1:]:
        out += row
    return out


def dcm_rows(w, a, b, c):
    """`frames.dcm_frd_to_ned_rows` of quaternions [w, x, y, z] ((N,) arrays): nine (N,) arrays, row by row."""
    xx, yy, zz = a * a, b * b, c * c
    xy, wz, xz, wy, yz, wx = a * b, w * c, a * c, w * b, b * c, w * a
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))


class BatchImu(NamedTuple):
    """The IMU, magnetometer and barometer of every vehicle after a step, as `ImuSample`'s
    fields: (3, N) FRD arrays and (N,) arrays."""
    accel_frd_m_s2: np.ndarray
    gyro_frd_rad_s: np.ndarray
    mag_frd_ga: np.ndarray
    abs_pressure_hpa: np.ndarray
    pressure_alt_m: np.ndarray


class BatchGps(NamedTuple):
    """The newest GPS fix of each vehicle released by its delay (`GpsSample`'s fields; the
    position as measured, NED m from home, not through geodetic degrees). `new`: a fix was
    released this step; `t_s`: its measurement time (NaN: none yet)."""
    new: np.ndarray
    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray


@dataclass(frozen=True)
class BatchConfig:
    """What `Simulator`'s keywords say, for every vehicle of a batch."""
    drag: bool = True
    ground: bool = True
    noise: bool = True
    crash_ends_flight: bool = True
    home: Home = Home()
    sensors: SensorConfig = SensorConfig()
    g_m_s2: float = G0_M_S2


class BatchSimulator:
    """N vehicles of `Simulator`: rigid body, motor lag, ground contact (rest, landing gear,
    crash), wind (a mean per vehicle plus Gauss-Markov gusts) and sensors, stepped together.

        b = BatchSimulator([af] * 1024, seed=0)
        b.reset(pos_ned_m=np.zeros((3, 1024)))
        b.step(0.0025, w_cmd)            # (n_rotors, N) rad/s, airframe order
        b.x, b.w, b.imu, b.gps, b.landed, b.crashed

    Noise: its own numpy generator (the same model and statistics as `Sensors`, not its
    stream). `reset(mask=...)` places some vehicles and leaves the others flying.
    """

    def __init__(self, airframes: Sequence[Airframe], seed: int = 0, config: BatchConfig = BatchConfig(),
                 wind: WindConfig | Sequence[WindConfig] = WindConfig()):
        self.airframes = list(airframes)
        self.cfg = config
        self.model = m = BatchModel(self.airframes, config.g_m_s2, config.drag, config.ground)
        self.N, self.n = N, n = m.N, m.n
        self.geo = GeoFrame(config.home)
        self.rng = np.random.default_rng(seed)
        self.x = np.zeros((N_STATE, N))
        self.x[QW] = 1.0
        self.w = np.zeros((n, N))
        self.t_s = np.zeros(N)
        self.landed = np.zeros(N, bool)
        self.crashed = np.zeros(N, bool)
        self.contact = np.zeros(N, bool)
        self.ground_acc_d = np.zeros(N)
        self.wind_ned_m_s = np.zeros((3, N))
        self.gust = np.zeros((3, N))
        self.set_wind(wind)
        s = config.sensors
        self._gps_k = max(2, math.ceil(s.gps_delay_s * s.gps_rate_hz) + 2)   # fixes in flight, at most
        self.ba, self.bg = np.zeros((3, N)), np.zeros((3, N))
        self.gps_err = np.zeros((3, N))
        self.wrench = tuple(np.array(a) for a in m.wrench(self.w, np.zeros((n, N))))
        self.reset()

    def set_wind(self, wind: WindConfig | Sequence[WindConfig]) -> None:
        """One WindConfig for every vehicle, or one each."""
        ws = [wind] * self.N if isinstance(wind, WindConfig) else list(wind)
        if len(ws) != self.N:
            raise ValueError(f"expected {self.N} wind configurations, got {len(ws)}")
        turb = {w.turbulence for w in ws} - {"none"}
        if turb:                           # not modelled here yet: refused, never silently calm
            raise ValueError(f"wind turbulence {sorted(turb)[0]!r}: the batch physics has no Dryden "
                             f"turbulence (the scalar Simulator has); mean wind and gusts only")
        self.wind_mean = np.array([w.mean_ned_m_s for w in ws], float).T.copy()
        self.gust_sigma = np.array([w.gust_sigma_m_s for w in ws], float)
        self.gust_tau = np.array([w.gust_tau_s for w in ws], float)
        self.wind_on = bool(self.wind_mean.any() or self.gust_sigma.any())
        self._gust_dt = None

    # -- state -------------------------------------------------------------------
    def reset(self, pos_ned_m=None, vel_ned_m_s=None, q_ned_frd=None, omega_frd_rad_s=None,
              rotor_speed_rad_s=None, mask=None) -> None:
        """Place the vehicles of `mask` (all by default): each part (3|4, N), or one column per
        selected vehicle, or None for zeros (level, at rest, rotors stopped). On or below the
        ground they rest there, level."""
        N, n = self.N, self.n
        idx = np.arange(N) if mask is None else np.flatnonzero(np.asarray(mask, bool))
        m = len(idx)

        def theirs(v, k):                  # (k, m): the selected vehicles' columns of v
            v = np.asarray(v, float)
            return v if v.ndim == 2 and v.shape[1] == m else np.broadcast_to(v, (k, N))[:, idx]
        x = np.zeros((N_STATE, m))
        x[QW] = 1.0
        for rows, v in ((slice(0, 3), pos_ned_m), (slice(3, 6), vel_ned_m_s),
                        (slice(6, 10), q_ned_frd), (slice(10, 13), omega_frd_rad_s)):
            if v is not None:
                x[rows] = theirs(v, rows.stop - rows.start)
        nq = np.sqrt((x[6:10] ** 2).sum(axis=0))
        if not (nq > 0).all():
            raise ValueError("q_ned_frd must be non-zero quaternions")
        x[6:10] /= nq
        self.x[:, idx] = x
        self.w[:, idx] = 0.0 if rotor_speed_rad_s is None else theirs(rotor_speed_rad_s, n)
        for a in (self.landed, self.crashed, self.contact, self.t_s, self.ground_acc_d):
            a[idx] = 0
        for a in (self.gust, self.wind_ned_m_s, self.ba, self.bg, self.gps_err):
            a[:, idx] = 0.0
        if self.cfg.ground:
            down = np.zeros(N, bool)
            down[idx[x[PD] >= 0.0]] = True
            self._settle(down)
        w = self.w[:, idx]
        for a, b in zip(self.wrench, self.model.wrench(w, np.zeros_like(w), idx)):
            a[..., idx] = b
        s = self.cfg.sensors
        if mask is None:
            k = self._gps_k
            self.next_gps_t = np.full(N, s.gps_start_s)
            self._q_rel = np.full((k, N), np.inf)          # release time of each fix in flight
            self._q_val = np.zeros((k, 7, N))              # t, pos NED, vel NED
            self._q_i = np.zeros(N, int)                   # each vehicle's next slot
            self.gps = BatchGps(np.zeros(N, bool), np.full(N, np.nan), np.zeros((3, N)), np.zeros((3, N)))
        else:
            self.next_gps_t[idx] = s.gps_start_s
            self._q_rel[:, idx] = np.inf
            self.gps.new[idx] = False
            self.gps.t_s[idx] = np.nan
            self.gps.pos_ned_m[:, idx] = 0.0
            self.gps.vel_ned_m_s[:, idx] = 0.0
        self._imu = None                    # sampled when first read

    def _settle(self, sel: np.ndarray) -> None:
        """Rest on the ground: down 0, level with the same heading, no motion (`Simulator._settle`)."""
        if not sel.any():
            return
        x = self.x
        qw, qx, qy, qz = x[QW, sel], x[QX, sel], x[QY, sel], x[QZ, sel]
        yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        x[PD:QW, sel] = 0.0
        x[QW, sel] = np.cos(yaw / 2)
        x[QX, sel] = 0.0
        x[QY, sel] = 0.0
        x[QZ, sel] = np.sin(yaw / 2)
        x[WP:, sel] = 0.0
        self.landed |= sel
        self.contact &= ~sel

    # -- stepping ----------------------------------------------------------------
    def step(self, dt_s: float, rotor_speed_cmd_rad_s: np.ndarray) -> None:
        """Advance every vehicle dt_s with rotor speed commands ((n_rotors, N) rad/s), then
        sample the sensors: `Simulator.step` on arrays."""
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        m, cfg = self.model, self.cfg
        u = m.clamp_command(rotor_speed_cmd_rad_s)
        if self.wind_on:
            self._step_wind(dt_s)
        wreck = self.crashed & cfg.crash_ends_flight
        on_ground = self.landed & ~wreck
        if on_ground.any():
            wr, w_end = m.end_of_step(self.w, u, dt_s)
            lift = on_ground & (wr[0] > m.weight_n)
            stay = on_ground & ~lift
            self.landed &= ~lift
            self.w = np.where(stay, w_end, self.w)
            self.wrench = tuple(np.where(stay, a, b) for a, b in zip(wr, self.wrench))
        self.ground_acc_d[:] = 0.0
        fly = ~self.landed
        if fly.any():
            x, w, wr = m.rk4(self.x, self.w, u, dt_s, self.wind_ned_m_s)
            rest = np.flatnonzero(~fly)           # the few on the ground keep theirs
            if len(rest):
                x[:, rest], w[:, rest] = self.x[:, rest], self.w[:, rest]
                for a, b in zip(wr, self.wrench):
                    a[..., rest] = b[..., rest]
            self.x, self.w, self.wrench = x, w, wr
            if cfg.ground:
                self._ground(fly, dt_s)
        self.t_s += dt_s
        if cfg.noise:                       # the biases' random walks, every step (the rest when read)
            z = self.rng.standard_normal((6, self.N), np.float32)
            rd = math.sqrt(dt_s)
            s = cfg.sensors
            self.ba += (s.accel_bias_walk_m_s2_sqrt_s * rd) * z[0:3]
            self.bg += (s.gyro_bias_walk_rad_s_sqrt_s * rd) * z[3:6]
        self._imu = None
        self._step_gps()

    def _step_wind(self, dt: float) -> None:
        if dt != self._gust_dt:
            self._gust_a = np.exp(-dt / self.gust_tau)
            self._gust_b = self.gust_sigma * np.sqrt(1.0 - self._gust_a * self._gust_a)
            self._gust_dt = dt
        if self.gust_sigma.any():
            self.gust = self._gust_a * self.gust + self._gust_b * self.rng.standard_normal((3, self.N))
        self.wind_ned_m_s = self.wind_mean + self.gust

    def _ground(self, fly: np.ndarray, dt: float) -> None:
        """Touch-down, crash, landing gear and lift-off of the vehicles that flew this step."""
        x = self.x
        below = fly & (x[PD] > 0.0)
        if not below.any():
            self.contact &= ~fly
            return
        self.contact &= ~(fly & ~below)           # lifted off again before coming to rest
        first = below & ~self.contact
        if first.any():
            crash = first & (x[VZ] > self.model.crash_speed)
            if crash.any():
                self._settle(crash)
                self.crashed |= crash
                if self.cfg.crash_ends_flight:
                    self.w[:, crash] = 0.0
                    wr = self.model.wrench(self.w, np.zeros_like(self.w))
                    self.wrench = tuple(np.where(crash, a, b) for a, b in zip(wr, self.wrench))
            self.contact |= first & ~crash
        gear = below & self.contact
        if gear.any():
            self._gear(gear, dt)

    def _gear(self, sel: np.ndarray, dt: float) -> None:
        """`Simulator._gear` (backward Euler on the critically damped spring) for `sel`."""
        x = self.x
        wg = GEAR_OMEGA_RAD_S
        k, c = wg * wg, 2.0 * wg
        dv = -dt * (k * x[PD] + c * x[VZ]) / (1.0 + c * dt + k * dt * dt)
        push = sel & (dv < 0.0)
        x[VZ] = np.where(push, x[VZ] + dv, x[VZ])
        x[PD] = np.where(push, x[PD] + dt * dv, x[PD])
        self.ground_acc_d = np.where(push, dv / dt, self.ground_acc_d)
        rest = sel & (np.abs(x[VZ]) < GEAR_REST_SPEED_M_S) & (self.wrench[0] < self.model.weight_n)
        if rest.any():
            self.ground_acc_d = np.where(rest, self.ground_acc_d - x[VZ] / dt, self.ground_acc_d)
            self._settle(rest)

    # -- sensors -----------------------------------------------------------------
    @property
    def imu(self) -> BatchImu:
        """Every vehicle's IMU, magnetometer and barometer after the last step or reset (built
        when first read: its white noise drawn then; the bias walks advance every step)."""
        if self._imu is None:
            self._sample()
        return self._imu

    @property
    def specific_force_frd_m_s2(self) -> np.ndarray:
        """(3, N) FRD m/s^2: what a perfect accelerometer reads (Truth.specific_force_frd_m_s2)."""
        if self._imu is None:
            self._sample()
        return self._f

    @property
    def alt_m(self) -> np.ndarray:
        """(N,) m above the ellipsoid (GeoFrame.altitude_m: within 1 mm of Truth.alt_m within 10 km)."""
        if self._imu is None:
            self._sample()
        return self._alt

    def _sample(self) -> None:
        """The sensors from the true state: `Sensors.imu_of` on arrays (noise after `draw`'s
        layout: accelerometer, gyroscope, magnetometer, barometer)."""
        x, cfg, s = self.x, self.cfg, self.cfg.sensors
        r = dcm_rows(*x[QW:WP])
        at_rest = self.landed & (self.ground_acc_d == 0.0)
        self._f = f = self.model.specific_force_frd(x, self.wrench, self.wind_ned_m_s, r, at_rest, self.ground_acc_d)
        self._alt = alt = self.geo.altitude_m(x[PX], x[PY], x[PD])   # its cheap form: ~1 mm within 10 km
        bn, be, bd = cfg.home.mag_ned_ga
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        mag = np.array((r00 * bn + r10 * be + r20 * bd, r01 * bn + r11 * be + r21 * bd,
                        r02 * bn + r12 * be + r22 * bd))
        gyro = x[WP:]
        if cfg.noise:
            z = self.rng.standard_normal((10, self.N), np.float32)   # float32: twice as fast
            f = f + self.ba + s.accel_noise_m_s2 * z[0:3]
            gyro = gyro + self.bg + s.gyro_noise_rad_s * z[3:6]
            mag = mag + s.mag_noise_ga * z[6:9]
            alt = alt + s.baro_noise_m * z[9]
        else:
            gyro = gyro.copy()
        self._imu = BatchImu(f, gyro, mag, isa_pressure_pa(alt) * 0.01, alt)

    def _step_gps(self) -> None:
        """Measure a fix where one is due (a Gauss-Markov position error); release each whose
        delay has passed (`Sensors.gps` on arrays)."""
        s, t = self.cfg.sensors, self.t_s
        j = np.flatnonzero(t + GPS_EPS_S >= self.next_gps_t)     # the vehicles with a fix due: theirs only
        if len(j):
            period = 1.0 / s.gps_rate_hz
            tj, x = t[j], self.x[:, j]
            self.next_gps_t[j] += period * np.maximum(1, np.floor((tj - self.next_gps_t[j]) / period) + 1)
            vel = x[VX:QW]
            if self.cfg.noise:
                a = math.exp(-period / s.gps_pos_tau_s)
                z = self.rng.standard_normal((6, len(j)))
                sig = np.array([[s.gps_pos_sigma_h_m], [s.gps_pos_sigma_h_m], [s.gps_pos_sigma_v_m]])
                self.gps_err[:, j] = a * self.gps_err[:, j] + math.sqrt(1 - a * a) * sig * z[:3]
                vel = vel + s.gps_vel_noise_m_s * z[3:]
            i = self._q_i[j]
            self._q_i[j] = (i + 1) % self._gps_k
            self._q_rel[i, j] = tj + s.gps_delay_s
            self._q_val[i, :, j] = np.concatenate((tj[None], x[PX:VX] + self.gps_err[:, j], vel)).T
        g = self.gps
        got = (self._q_rel <= t + GPS_EPS_S).any(axis=0)
        g.new[:] = got
        j = np.flatnonzero(got)                                   # the vehicles with a fix released
        if len(j):
            rel = self._q_rel[:, j]
            ready = rel <= t[j] + GPS_EPS_S                        # (k, len(j))
            v = self._q_val[np.where(ready, rel, -np.inf).argmax(axis=0), :, j].T   # the newest, (7, len(j))
            g.t_s[j] = v[0]
            g.pos_ned_m[:, j] = v[1:4]
            g.vel_ned_m_s[:, j] = v[4:7]
            self._q_rel[:, j] = np.where(ready, np.inf, rel)
