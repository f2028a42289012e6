"""Rigid-body 6-DOF dynamics of a multirotor: NED Earth frame, FRD body frame, SI.

State: one flat list of 13 floats, slices named below. Rotor speeds are not
integrator states: within a step they follow the exact solution of the
first-order motor lag, w(t) = u + (w0 - u) exp(-t / tau), so the RK4 stages
see the right rotor speed and acceleration at their own times.

Forces and moments (paper eqs 5-12, generalised to the rotor positions; docs/model.md):
  thrust_i = K_T w_i^2 along -z body, at r_i = (x_i, y_i, z_i):
      tau_x = -y_i thrust_i, tau_y = x_i thrust_i
  yaw drag: tau_z = -s_i K_D w_i^2 (s_i = +1 clockwise seen from above)
  rotor acceleration reaction: tau_z = -s_i J_r dw_i/dt
  gyroscopic: tau = J_r Omega [-q, p, 0], Omega = sum s_i w_i   (eq 4, sign fixed)
  rigid body: I dw/dt = tau - w x (I w)
  drag: F = -c_t |v - wind| (v - wind) (NED), tau = -c_r w (FRD)
  air ([aero], optional): RotorPy's rotor H-force, flapping, translational lift and parasitic
  drag from each hub's airspeed, and the ground effect by each hub's height (`_air_term`)
Each is a term: a small function of one RK4 stage's state, summed in one place (`d`'s first
lines); the accelerometer's specific force takes the same functions.
Hot path: plain floats, no numpy (measured faster for 13 states).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from .airframe import Airframe
from .frames import dcm_frd_to_ned_rows

# State slices: name, frame and unit once.
POS_NED_M = slice(0, 3)
VEL_NED_M_S = slice(3, 6)
Q_NED_FRD = slice(6, 10)      # [w, x, y, z], body-to-NED, unit norm
OMEGA_FRD_RAD_S = slice(10, 13)
N_STATE = 13


def state_vector(pos_ned_m, vel_ned_m_s, q_ned_frd, omega_frd_rad_s) -> list[float]:
    """The integrator's flat state from named parts (the only place that knows the order)."""
    return [*map(float, pos_ned_m), *map(float, vel_ned_m_s), *map(float, q_ned_frd),
            *map(float, omega_frd_rad_s)]


class RigidBodyModel:
    """Precomputed airframe constants and the derivative / RK4 step (plain floats)."""

    def __init__(self, af: Airframe, g_m_s2: float, drag: bool = True, ground: bool = True):
        self.af = af
        self.ground = ground          # the ground effect's ground (NED down = 0), with the airframe's
        self.air = af.aero is not None   # rotor aerodynamics: the wrench carries the rotor speeds
        self.g = g_m_s2
        self.m = af.mass_kg
        i = af.inertia_kg_m2
        self.I = [list(r) for r in i]
        self.Iinv = _inv3(self.I)
        self.diag = all(i[a][b] == 0.0 for a in range(3) for b in range(3) if a != b)
        self.rx = [r.position_frd_m[0] for r in af.rotors]
        self.ry = [r.position_frd_m[1] for r in af.rotors]
        self.s = [float(r.spin_dir) for r in af.rotors]
        self.kt = [r.k_thrust for r in af.rotors]
        self.kd = [r.k_torque for r in af.rotors]
        self.jr = [r.inertia_kg_m2 for r in af.rotors]
        self.tau = [r.time_constant_s for r in af.rotors]
        self.wmin = [r.min_speed_rad_s for r in af.rotors]
        self.wmax = [r.max_speed_rad_s for r in af.rotors]
        self._limits = tuple(zip(self.wmin, self.wmax))
        # the quad's in-range test, one chain: c > 0 and lo <= c is lo' <= c with lo' the
        # smallest positive float when lo is 0 (False for 0, -0.0 and NaN, as the loop's)
        self._inside4 = tuple(v for lo, hi in self._limits for v in (max(lo, math.ulp(0.0)), hi)) \
            if len(self._limits) == 4 else None
        self.n = len(af.rotors)
        self.c_t = af.drag_n_s2_m2 if drag else 0.0
        self.c_r = af.rot_drag_n_m_s if drag else 0.0
        self._lag_dt = None
        self._lag = None
        self._d, self.specific_force_frd = self._make_deriv()
        self._rotor_consts = tuple(zip(self.rx, self.ry, self.s, self.kt, self.kd, self.jr))
        self._stages, self.end_of_step = _quad_stages(self._rotor_consts, self.lag_factors, self.air) \
            if self.n == 4 \
            else (self._stages_any, self._end_any)     # end_of_step(w, u, dt) -> (wrench, speeds) at dt

    def clamp_command(self, u: Sequence[float]) -> Sequence[float]:
        """Rotor speed commands (rad/s) limited to [min, max]; 0 (or below) stops a rotor.
        All four of a quadrotor's in range (the usual case): `u` itself, not copied."""
        if self._inside4 and type(u) in (list, tuple) and len(u) == 4:
            c0, c1, c2, c3 = u
            l0, h0, l1, h1, l2, h2, l3, h3 = self._inside4
            if l0 <= c0 <= h0 and l1 <= c1 <= h1 and l2 <= c2 <= h2 and l3 <= c3 <= h3:
                return u
        out = list(u)
        if len(out) != self.n:
            if len(out) < self.n:
                raise ValueError(f"expected {self.n} rotor speed commands, got {len(out)}")
            del out[self.n:]
        for k, (lo, hi) in enumerate(self._limits):
            c = out[k]
            if not (c > 0.0 and lo <= c <= hi):       # the rare case: limit it, or stop (also NaN, -0.0)
                out[k] = 0.0 if not c > 0.0 else lo if c < lo else hi
        return out

    def lag_factors(self, dt: float) -> list[tuple[float, float]]:
        """(exp(-dt/2/tau), exp(-dt/tau), 1/tau) per rotor (cached for a fixed dt)."""
        if dt != self._lag_dt:
            self._lag = [(math.exp(-0.5 * dt / t), math.exp(-dt / t), 1.0 / t) for t in self.tau]
            self._lag_dt = dt
        return self._lag

    def wrench(self, w: list[float], wd: list[float]):
        """Rotor forces and moments for speeds w (rad/s) and accelerations wd (rad/s^2).

        Returns (thrust N along -z body, tau_x, tau_y, tau_z N m, h_z N m s rotor momentum), and
        with rotor aerodynamics the speeds w (a tuple) after them.
        """
        T = tx = ty = tz = h = 0.0
        for (rx, ry, s, kt, kd, jr), wk, ak in zip(self._rotor_consts, w, wd):
            f = kt * wk * wk
            T += f
            tx -= ry * f
            ty += rx * f
            tz -= s * (kd * wk * wk + jr * ak)
            h += s * jr * wk
        return (T, tx, ty, tz, h, tuple(w)) if self.air else (T, tx, ty, tz, h)

    def deriv(self, x: list[float], wr, wind_n: float, wind_e: float, wind_d: float) -> list[float]:
        """d(state)/dt for state x and rotor wrench wr = wrench(...) (13 floats)."""
        d = self._d(x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], wr,
                    wind_n, wind_e, wind_d)
        return [x[3], x[4], x[5], *d]

    def _make_deriv(self):
        """The derivative of (vel, q, omega), whose first lines sum the terms of force and
        moment, and the specific force from the same terms, as closures over the constants."""
        m, g, c, cr = self.m, self.g, self.c_t, self.c_r
        I, J = self.I, self.Iinv
        ix, iy, iz = I[0][0], I[1][1], I[2][2]
        diag = self.diag
        rotors, body_drag = _rotor_term(m, self.air), _body_drag_term(m, c)
        air = _air_term(self.af, self.ground) if self.af.aero is not None else None

        def d(pd, vx, vy, vz, qw, qx, qy, qz, p, q, r, wr, wn, we, wd):
            """d(vel, q, omega)/dt at one stage's state: position down pd (m), velocity (NED,
            m/s), attitude q, body rates (FRD, rad/s), rotor wrench wr (`wrench`), wind (NED,
            m/s). Its first lines are the one place a term of force (per unit mass, NED, m/s^2)
            and moment (FRD, N m) is added, each term a function of that state."""
            an, ae, ad, mx, my, mz = rotors(qw, qx, qy, qz, p, q, wr)
            ad += g                                                   # gravity
            ux, uy, uz = vx - wn, vy - we, vz - wd                    # airspeed (NED, m/s)
            if c:
                dn, de, dd = body_drag(ux, uy, uz)
                an += dn
                ae += de
                ad += dd
            mx -= cr * p                                              # rotational body drag
            my -= cr * q
            mz -= cr * r
            if air is not None:
                fn, fe, fd, tx, ty, tz = air(pd, ux, uy, uz, qw, qx, qy, qz, p, q, r, wr)
                an += fn
                ae += fe
                ad += fd
                mx += tx
                my += ty
                mz += tz
            # Euler's equation: I dw/dt = M - w x (I w).
            if diag:
                dp = (mx - q * r * (iz - iy)) / ix
                dq = (my - r * p * (ix - iz)) / iy
                dr = (mz - p * q * (iy - ix)) / iz
            else:
                lx = I[0][0] * p + I[0][1] * q + I[0][2] * r
                ly = I[1][0] * p + I[1][1] * q + I[1][2] * r
                lz = I[2][0] * p + I[2][1] * q + I[2][2] * r
                mx -= q * lz - r * ly
                my -= r * lx - p * lz
                mz -= p * ly - q * lx
                dp = J[0][0] * mx + J[0][1] * my + J[0][2] * mz
                dq = J[1][0] * mx + J[1][1] * my + J[1][2] * mz
                dr = J[2][0] * mx + J[2][1] * my + J[2][2] * mz
            return (an, ae, ad,
                    0.5 * (-qx * p - qy * q - qz * r),
                    0.5 * (qw * p + qy * r - qz * q),
                    0.5 * (qw * q + qz * p - qx * r),
                    0.5 * (qw * r + qx * q - qy * p),
                    dp, dq, dr)

        def specific_force_frd(x, wr, wind, r_frd_to_ned, at_rest, ground_acc_d_m_s2):
            """Non-gravitational force per unit mass in FRD (m/s^2): R^T (dv/dt - g_ned).

            The one formula for what an accelerometer reads: the force terms of `d` at state x
            (13 floats) and rotor wrench wr, wind (NED, m/s), R of the attitude
            (`frames.dcm_frd_to_ned_rows`); plus the ground's push (NED down, m/s^2) while the
            landing gear works; at rest on the ground dv/dt = 0 (the ground carries the weight).
            The terms are d's functions; their sum is repeated here, not d called, since d's
            moments and Euler's equation would cost a tenth of a step (tests/sim/test_dynamics.py
            and test_aero.py hold the two together).
            """
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = r_frd_to_ned
            if at_rest:
                an = ae = ad = 0.0
            else:                       # d's force terms at x, in d's order (the same bits)
                _, _, pd, vx, vy, vz, qw, qx, qy, qz, p, q, r = x
                wn, we, wd = wind
                an, ae, ad, _, _, _ = rotors(qw, qx, qy, qz, p, q, wr)
                ad += g
                ux, uy, uz = vx - wn, vy - we, vz - wd
                if c:
                    dn, de, dd = body_drag(ux, uy, uz)
                    an += dn
                    ae += de
                    ad += dd
                if air is not None:
                    fn, fe, fd, _, _, _ = air(pd, ux, uy, uz, qw, qx, qy, qz, p, q, r, wr)
                    an += fn
                    ae += fe
                    ad += fd
            ad += ground_acc_d_m_s2 - g
            return (an * r00 + ae * r10 + ad * r20,
                    an * r01 + ae * r11 + ad * r21,
                    an * r02 + ae * r12 + ad * r22)
        return d, specific_force_frd

    def rotor_profile(self, w0: list[float], u: list[float], dt: float):
        """Rotor speeds and accelerations at t = 0, dt/2, dt of a step (exact lag)."""
        lag = self.lag_factors(dt)
        w_mid, w_end, a0, a_mid, a_end = [], [], [], [], []
        for (e_half, e_full, inv_tau), wk, uk in zip(lag, w0, u):
            d = wk - uk
            w_mid.append(uk + d * e_half)
            w_end.append(uk + d * e_full)
            a = -d * inv_tau
            a0.append(a)
            a_mid.append(a * e_half)
            a_end.append(a * e_full)
        return (w0, a0), (w_mid, a_mid), (w_end, a_end)

    def _stages_any(self, w0: list[float], u: list[float], dt: float):
        """The wrench at t, t + dt/2 and t + dt of a step, and the speeds at its end."""
        (wa, aa), (wb, ab), (wc, ac) = self.rotor_profile(w0, u, dt)
        wrench = self.wrench
        return wrench(wa, aa), wrench(wb, ab), wrench(wc, ac), tuple(wc)

    def _end_any(self, w0: list[float], u: list[float], dt: float):
        """The wrench at the end of a step and the speeds then (`_stages_any`'s last two)."""
        (_, _), (_, _), (wc, ac) = self.rotor_profile(w0, u, dt)
        return self.wrench(wc, ac), tuple(wc)

    def rk4(self, x: list[float], w0: list[float], u: list[float], dt: float,
            wind: tuple[float, float, float]):
        """One RK4 step. Returns (new state, new rotor speeds (a tuple), wrench at the end)."""
        r0, rm, re, wc = self._stages(w0, u, dt)
        d = self._d
        wn, we, wd = wind
        x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12 = x
        h = 0.5 * dt
        # k1
        a3, a4, a5, a6, a7, a8, a9, a10, a11, a12 = d(x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12, r0, wn, we, wd)
        v3, v4, v5 = x3 + h * a3, x4 + h * a4, x5 + h * a5
        # k2 at x + h k1
        b3, b4, b5, b6, b7, b8, b9, b10, b11, b12 = d(
            x2 + h * x5, v3, v4, v5, x6 + h * a6, x7 + h * a7, x8 + h * a8, x9 + h * a9,
            x10 + h * a10, x11 + h * a11, x12 + h * a12, rm, wn, we, wd)
        w3, w4, w5 = x3 + h * b3, x4 + h * b4, x5 + h * b5
        # k3 at x + h k2
        c3, c4, c5, c6, c7, c8, c9, c10, c11, c12 = d(
            x2 + h * v5, w3, w4, w5, x6 + h * b6, x7 + h * b7, x8 + h * b8, x9 + h * b9,
            x10 + h * b10, x11 + h * b11, x12 + h * b12, rm, wn, we, wd)
        y3, y4, y5 = x3 + dt * c3, x4 + dt * c4, x5 + dt * c5
        # k4 at x + dt k3
        e3, e4, e5, e6, e7, e8, e9, e10, e11, e12 = d(
            x2 + dt * w5, y3, y4, y5, x6 + dt * c6, x7 + dt * c7, x8 + dt * c8, x9 + dt * c9,
            x10 + dt * c10, x11 + dt * c11, x12 + dt * c12, re, wn, we, wd)
        s = dt / 6.0
        qw = x6 + s * (a6 + 2.0 * (b6 + c6) + e6)
        qx = x7 + s * (a7 + 2.0 * (b7 + c7) + e7)
        qy = x8 + s * (a8 + 2.0 * (b8 + c8) + e8)
        qz = x9 + s * (a9 + 2.0 * (b9 + c9) + e9)
        nq = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        xn = [x0 + s * (x3 + 2.0 * (v3 + w3) + y3),
              x1 + s * (x4 + 2.0 * (v4 + w4) + y4),
              x2 + s * (x5 + 2.0 * (v5 + w5) + y5),
              x3 + s * (a3 + 2.0 * (b3 + c3) + e3),
              x4 + s * (a4 + 2.0 * (b4 + c4) + e4),
              x5 + s * (a5 + 2.0 * (b5 + c5) + e5),
              qw * nq, qx * nq, qy * nq, qz * nq,
              x10 + s * (a10 + 2.0 * (b10 + c10) + e10),
              x11 + s * (a11 + 2.0 * (b11 + c11) + e11),
              x12 + s * (a12 + 2.0 * (b12 + c12) + e12)]
        return xn, wc, re


def _rotor_term(m: float, speeds: bool):
    """The rotors' term: their thrust T (N, along -z body) as NED force per unit mass, and their
    moments (FRD, N m): K_T w^2 at r_i, drag torques and spin-up reactions (in `wrench`), and the
    gyroscopic J_r Omega [-q, p, 0]. A function of the stage's attitude, rates and wrench (whose
    rotor speeds, with `speeds`, are the air term's)."""
    def rotors(qw, qx, qy, qz, p, q, wr):
        T, tx, ty, tz, h = wr
        # Thrust along -z body rotated to NED: -T * third column of R(q).
        tm = T / m
        return (-tm * 2.0 * (qx * qz + qw * qy), -tm * 2.0 * (qy * qz - qw * qx),
                -tm * (1.0 - 2.0 * (qx * qx + qy * qy)), tx - q * h, ty + p * h, tz)

    def rotors_of(qw, qx, qy, qz, p, q, wr):
        return rotors(qw, qx, qy, qz, p, q, wr[:5])
    return rotors_of if speeds else rotors


def _body_drag_term(m: float, c: float):
    """Quadratic body drag -c |u| u / m (NED, m/s^2) of the airspeed u (NED, m/s); c in N s^2/m^2."""
    sqrt = math.sqrt

    def body_drag(ux, uy, uz):
        sp = sqrt(ux * ux + uy * uy + uz * uz) * c / m
        return -sp * ux, -sp * uy, -sp * uz
    return body_drag


# Ground effect's bound: gym-pybullet-drones clips the hub height where its ground effect adds
# 4/15 of the rotor's thrust (GND_EFF_H_CLIP); here the same gain, T / (1 - e) <= 19/15 T, so
# e = (R / 4 h)^2 <= 4/19, reached at h = R sqrt(19) / 8 (0.545 R) and held below it.
GROUND_EFFECT_MAX_E = 4.0 / 19.0


def ground_effect_factor(height_m: float, radius_m: float) -> float:
    """Cheeseman-Bennett T_in / T_out = 1 / (1 - (R / 4 h)^2) of a rotor of radius R (m) whose
    hub is h (m) above the ground, bounded near the ground (GROUND_EFFECT_MAX_E)."""
    e = _ground_e(height_m, (0.25 * radius_m) ** 2)
    return 1.0 / (1.0 - e)


def _ground_e(height_m: float, r4_sq: float) -> float:
    """(R / 4 h)^2 with r4_sq = (R / 4)^2, at most GROUND_EFFECT_MAX_E (also at and below h = 0)."""
    return r4_sq / (height_m * height_m) if height_m * height_m * GROUND_EFFECT_MAX_E > r4_sq \
        else GROUND_EFFECT_MAX_E


def _air_term(af: Airframe, ground: bool):
    """RotorPy's aerodynamics (rotorpy/vehicles/multirotor.py, compute_body_wrench) in FRD,
    and the ground effect, from the airframe's `Aero` (docs/model.md). Each rotor i sees its
    hub's airspeed v_i = R^T (v - wind) + omega x r_i (FRD, m/s) at its speed w_i (rad/s):
      H-force -w_i diag(k_d, k_d, k_z) v_i at the hub;
      flapping moment k_flap w_i (v_iy, -v_ix, 0) (RotorPy's -k_flap w_i (v_i x e_z) with its z up);
      translational lift k_h (v_ix^2 + v_iy^2) along -z at the hub;
      ground effect: the rotor's thrust (K_T w_i^2 + lift) / (1 - e_i), e_i = (R / 4 h_i)^2,
      h_i the hub's height, while the vehicle is upright (R_22 > 0) and the ground is on;
    and the parasitic drag -|v_b| diag(c_Dx, c_Dy, c_Dz) v_b at the centre of mass, v_b = R^T (v - wind).
    Returns a function of the stage's state giving force per unit mass (NED, m/s^2) and moment
    (FRD, N m); its wrench's last element is the rotor speeds (`wrench`)."""
    a = af.aero
    m = af.mass_kg
    kd, kz, kf, kh = (a.h_force_inplane_n_s2_rad_m, a.h_force_axial_n_s2_rad_m, a.flapping_n_m_s2_rad_m,
                      a.translational_lift_n_s2_m2)
    cdx, cdy, cdz = a.parasitic_drag_frd_n_s2_m2
    hubs = tuple((*r.position_frd_m, r.k_thrust) for r in af.rotors)
    ge = a.ground_effect and ground
    r4_sq = (0.25 * a.rotor_radius_m) ** 2
    sqrt = math.sqrt

    def air(pd, ux, uy, uz, qw, qx, qy, qz, p, q, r, wr):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = dcm_frd_to_ned_rows(qw, qx, qy, qz)
        vx = r00 * ux + r10 * uy + r20 * uz         # body airspeed R^T u (FRD, m/s)
        vy = r01 * ux + r11 * uy + r21 * uz
        vz = r02 * ux + r12 * uy + r22 * uz
        upright = ge and r22 > 0.0
        fx = fy = fz = mx = my = mz = 0.0
        for (x, y, z, kt), w in zip(hubs, wr[5]):
            hx = vx + q * z - r * y                 # hub airspeed v_i = v_b + omega x r_i
            hy = vy + r * x - p * z
            hz = vz + p * y - q * x
            lift = kh * (hx * hx + hy * hy)
            if upright:
                e = _ground_e(-(pd + r20 * x + r21 * y + r22 * z), r4_sq)
                lift += (kt * w * w + lift) * e / (1.0 - e)
            kw = kd * w
            f_x, f_y, f_z = -kw * hx, -kw * hy, -kz * w * hz - lift
            fx += f_x
            fy += f_y
            fz += f_z
            fw = kf * w
            mx += y * f_z - z * f_y + fw * hy
            my += z * f_x - x * f_z - fw * hx
            mz += x * f_y - y * f_x
        sp = sqrt(vx * vx + vy * vy + vz * vz)
        fx -= sp * cdx * vx
        fy -= sp * cdy * vy
        fz -= sp * cdz * vz
        return ((r00 * fx + r01 * fy + r02 * fz) / m, (r10 * fx + r11 * fy + r12 * fz) / m,
                (r20 * fx + r21 * fy + r22 * fz) / m, mx, my, mz)
    return air


def _quad_stages(consts, lag_factors, speeds: bool = False):
    """`_stages_any` and `_end_any` for four rotors, unrolled: the same operations in the same order (the
    sums start from 0.0 as `wrench`'s do: 0.0 + a is not a when a is -0.0), without the
    lists and loops. consts: (x, y, spin, K_T, K_D, J_r) per rotor; lag_factors: the model's;
    speeds: each wrench ends with its rotor speeds (rotor aerodynamics needs them)."""
    (rx0, ry0, s0, kt0, kd0, jr0), (rx1, ry1, s1, kt1, kd1, jr1), \
        (rx2, ry2, s2, kt2, kd2, jr2), (rx3, ry3, s3, kt3, kd3, jr3) = consts
    sj0, sj1, sj2, sj3 = s0 * jr0, s1 * jr1, s2 * jr2, s3 * jr3
    lag_dt = lag = None

    def wrench(w0, w1, w2, w3, a0, a1, a2, a3):
        f0, f1, f2, f3 = kt0 * w0 * w0, kt1 * w1 * w1, kt2 * w2 * w2, kt3 * w3 * w3
        return (0.0 + f0 + f1 + f2 + f3,
                0.0 - ry0 * f0 - ry1 * f1 - ry2 * f2 - ry3 * f3,
                0.0 + rx0 * f0 + rx1 * f1 + rx2 * f2 + rx3 * f3,
                0.0 - s0 * (kd0 * w0 * w0 + jr0 * a0) - s1 * (kd1 * w1 * w1 + jr1 * a1)
                - s2 * (kd2 * w2 * w2 + jr2 * a2) - s3 * (kd3 * w3 * w3 + jr3 * a3),
                0.0 + sj0 * w0 + sj1 * w1 + sj2 * w2 + sj3 * w3)

    if speeds:
        rotor_wrench = wrench

        def wrench(w0, w1, w2, w3, a0, a1, a2, a3):
            return (*rotor_wrench(w0, w1, w2, w3, a0, a1, a2, a3), (w0, w1, w2, w3))

    def lags(dt):
        nonlocal lag_dt, lag
        if dt != lag_dt:
            lag, lag_dt = lag_factors(dt), dt
        return lag

    def stages(w, u, dt):
        (h0, e0, i0), (h1, e1, i1), (h2, e2, i2), (h3, e3, i3) = lags(dt)
        w0, w1, w2, w3 = w
        u0, u1, u2, u3 = u
        d0, d1, d2, d3 = w0 - u0, w1 - u1, w2 - u2, w3 - u3
        a0, a1, a2, a3 = -d0 * i0, -d1 * i1, -d2 * i2, -d3 * i3
        wc = (u0 + d0 * e0, u1 + d1 * e1, u2 + d2 * e2, u3 + d3 * e3)
        return (wrench(w0, w1, w2, w3, a0, a1, a2, a3),
                wrench(u0 + d0 * h0, u1 + d1 * h1, u2 + d2 * h2, u3 + d3 * h3,
                       a0 * h0, a1 * h1, a2 * h2, a3 * h3),
                wrench(*wc, a0 * e0, a1 * e1, a2 * e2, a3 * e3), wc)

    def end(w, u, dt):
        """stages' last two alone: the wrench at the step's end and the speeds then."""
        (_, e0, i0), (_, e1, i1), (_, e2, i2), (_, e3, i3) = lags(dt)
        d = (w[0] - u[0], w[1] - u[1], w[2] - u[2], w[3] - u[3])
        wc = (u[0] + d[0] * e0, u[1] + d[1] * e1, u[2] + d[2] * e2, u[3] + d[3] * e3)
        return wrench(*wc, -d[0] * i0 * e0, -d[1] * i1 * e1, -d[2] * i2 * e2, -d[3] * i3 * e3), wc
    return stages, end


def _inv3(a):
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
           + a02 * (a10 * a21 - a11 * a20))
    return [[(a11 * a22 - a12 * a21) / det, (a02 * a21 - a01 * a22) / det, (a01 * a12 - a02 * a11) / det],
            [(a12 * a20 - a10 * a22) / det, (a00 * a22 - a02 * a20) / det, (a02 * a10 - a00 * a12) / det],
            [(a10 * a21 - a11 * a20) / det, (a01 * a20 - a00 * a21) / det, (a00 * a11 - a01 * a10) / det]]
