"""An LQR about hover, truth-fed. The model is the simulator's own (the paper's
equations, sim/dynamics.py) linearised numerically at hover by central differences,
with the motor lag as four more states:

  x = [pos_ned_m (3), vel_ned_m_s (3), att_rad (3: small rotation, body), omega_frd_rad_s (3),
       rotor_speed_rad_s - hover (n)],  u = rotor speed commands - hover (rad/s)
  x' = A x + B u,  gains K from scipy.linalg.solve_continuous_are(A, B, Q, R), u = -K (x - x_ref)

Q = diag(q_pos [1/m^2] x3, q_vel [s^2/m^2] x3, q_att [1/rad^2] x2, q_yaw, q_rate [s^2/rad^2] x3,
q_rotor [s^2/rad^2] x n), R = r_rotor [s^2/rad^2] * I(n). The rotor speeds are the
controller's own model of its motors (the exact first-order lag of its commands).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..api import Command, Controller, Inputs
from ..params import param


@dataclass(frozen=True)
class LqrParams:
    q_pos: float = param(4.0, min=0.0, unit="1/m^2")
    q_vel: float = param(1.0, min=0.0, unit="s^2/m^2")
    q_att: float = param(1.0, min=0.0, unit="1/rad^2")
    q_yaw: float = param(1.0, min=0.0, unit="1/rad^2")
    q_rate: float = param(0.05, min=0.0, unit="s^2/rad^2")
    q_rotor: float = param(1e-6, min=0.0, unit="s^2/rad^2")
    r_rotor: float = param(2e-5, min=1e-12, unit="s^2/rad^2")


def linearise(airframe, g: float = None):
    """(A, B, hover speeds) of the simulator's model at hover, by central differences."""
    from ..mixing import G
    from ...sim.dynamics import RigidBodyModel
    g = G if g is None else g
    model = RigidBodyModel(airframe, g, drag=True)
    n = model.n
    w_h = airframe.hover_speed_rad_s(g)
    tau = [r.time_constant_s for r in airframe.rotors]

    def f(x, u):
        pos, vel, th, om, dw = x[0:3], x[3:6], x[6:9], x[9:12], x[12:12 + n]
        h = 0.5 * np.asarray(th)
        q = [math.sqrt(max(0.0, 1.0 - h @ h)), *h]
        w = [w_h + d for d in dw]
        wd = [(w_h + uk - wk) / t for uk, wk, t in zip(u, w, tau)]
        d = model.deriv([*pos, *vel, *q, *om], model.wrench(w, wd), 0.0, 0.0, 0.0)
        qd = d[6:10]
        # the small rotation's rate: 2 (q* qd)'s vector part, at q near identity
        qw, qx, qy, qz = q
        thd = [2 * (qw * qd[1] - qx * qd[0] - qy * qd[3] + qz * qd[2]),
               2 * (qw * qd[2] + qx * qd[3] - qy * qd[0] - qz * qd[1]),
               2 * (qw * qd[3] - qx * qd[2] + qy * qd[1] - qz * qd[0])]
        return np.array([*d[0:6], *thd, *d[10:13], *wd])

    nx = 12 + n
    x0, u0 = np.zeros(nx), np.zeros(n)
    A, B = np.zeros((nx, nx)), np.zeros((nx, n))
    for i in range(nx):
        e = np.zeros(nx)
        e[i] = 1e-4 if i < 12 else 1e-2
        A[:, i] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * e[i])
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1e-2
        B[:, i] = (f(x0, u0 + e) - f(x0, u0 - e)) / 2e-2
    return A, B, w_h


class Lqr(Controller):
    Params = LqrParams
    observes = "truth"

    def __init__(self, airframe, rate_hz, params):
        super().__init__(airframe, rate_hz, params)
        self.A, self.B, self.w_h = linearise(airframe)
        self.n = len(airframe.rotors)
        self._gains()
        self.dt = 1.0 / rate_hz
        self.lag = [1.0 - math.exp(-self.dt / r.time_constant_s) for r in airframe.rotors]
        self.wmin = [r.min_speed_rad_s for r in airframe.rotors]
        self.wmax = [r.max_speed_rad_s for r in airframe.rotors]
        self.w = [0.0] * self.n                     # the motors' speeds as this controller models them
        self.to_throttle = airframe.speed_to_throttle
        self.idle = [0.0] * self.n

    def _gains(self) -> None:
        from scipy.linalg import solve_continuous_are
        p, n = self.params, self.n
        self.Q = np.diag([p.q_pos] * 3 + [p.q_vel] * 3 + [p.q_att] * 2 + [p.q_yaw] + [p.q_rate] * 3
                         + [p.q_rotor] * n)
        self.R = p.r_rotor * np.eye(n)
        P = solve_continuous_are(self.A, self.B, self.Q, self.R)
        self.K = np.linalg.solve(self.R, self.B.T @ P).tolist()

    def tune(self, params) -> None:
        self.params = params
        self._gains()

    def update(self, inp: Inputs) -> Command:
        ref, s = inp.ref, inp.truth
        if ref is None:
            self.w = [0.0] * self.n
            return Command(self.idle, armed=False)
        qw, qx, qy, qz = s.q_ned_frd
        cy, sy = math.cos(ref.yaw_rad / 2), math.sin(ref.yaw_rad / 2)
        # attitude error: the body's rotation from the reference heading, 2 vec(q_ref* q)
        ew, ex, ey, ez = cy * qw + sy * qz, cy * qx + sy * qy, cy * qy - sy * qx, cy * qz - sy * qw
        sgn = 2.0 if ew >= 0 else -2.0
        x = [*(a - b for a, b in zip(s.pos_ned_m, ref.pos_ned_m)),
             *(a - b for a, b in zip(s.vel_ned_m_s, ref.vel_ned_m_s)),
             sgn * ex, sgn * ey, sgn * ez, *s.omega_frd_rad_s,
             *(w - self.w_h for w in self.w)]
        out = []
        for k, row in enumerate(self.K):
            c = self.w_h - sum(a * b for a, b in zip(row, x))
            c = min(max(c, self.wmin[k]), self.wmax[k])
            self.w[k] += (c - self.w[k]) * self.lag[k]
            out.append(self.to_throttle(c))
        return Command(out, telemetry={"err_n_m": x[0], "err_e_m": x[1], "err_d_m": x[2]})
