"""A geometric tracking controller on SE(3): Lee, Leok and McClamroch, "Geometric
tracking control of a quadrotor UAV on SE(3)", CDC 2010, eqs (15)-(19). Truth-fed.

Their frames are ours: e3 points down (NED), the thrust f acts along -R e3 (FRD):
  e_x = x - x_d, e_v = v - v_d
  f = -(-k_x e_x - k_v e_v - m g e3 + m a_d) . R e3
  b3_d = -(-k_x e_x - k_v e_v - m g e3 + m a_d) / |...|, b1_d from the heading,
  R_d = [b2_d x b3_d, b2_d, b3_d] with b2_d = b3_d x b1_d / |b3_d x b1_d|
  e_R = vee(R_d^T R - R^T R_d) / 2, e_W = W - R^T R_d W_d
  M = -k_R e_R - k_W e_W + W x J W        (W_d: the heading's rate about e3)
Gains as natural frequencies: k_x = m w_x^2, k_v = 2 zeta m w_x, k_R = J w_R^2, k_W = 2 zeta J w_R.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..api import Command, Controller, Inputs
from ..mixing import G, Allocation, cross, dcm
from ..params import param


@dataclass(frozen=True)
class Se3Params:
    w_pos: float = param(2.0, min=0.1, max=10.0, unit="rad/s")      # position loop natural frequency
    w_att: float = param(12.0, min=1.0, max=60.0, unit="rad/s")     # attitude loop natural frequency
    zeta: float = param(0.9, min=0.2, max=2.0)


class Se3(Controller):
    Params = Se3Params
    observes = "truth"

    def __init__(self, airframe, rate_hz, params):
        super().__init__(airframe, rate_hz, params)
        self.alloc = a = Allocation(airframe)
        self.m, self.J, self.idle = a.mass_kg, a.inertia_diag, a.idle

    def update(self, inp: Inputs) -> Command:
        ref, s = inp.ref, inp.truth
        if ref is None:
            return Command(self.idle, armed=False)
        p, m, J = self.params, self.m, self.J
        kx, kv = m * p.w_pos ** 2, 2 * p.zeta * m * p.w_pos
        R = dcm(s.q_ned_frd)
        ex = [a - b for a, b in zip(s.pos_ned_m, ref.pos_ned_m)]
        ev = [a - b for a, b in zip(s.vel_ned_m_s, ref.vel_ned_m_s)]
        # F = -k_x e_x - k_v e_v - m g e3 + m a_d: the force wanted (NED); thrust along -b3
        F = [-kx * ex[i] - kv * ev[i] + m * ref.acc_ned_m_s2[i] for i in range(3)]
        F[2] -= m * G
        nF = math.sqrt(sum(v * v for v in F))
        b3d = [-v / nF for v in F]
        f = -sum(F[i] * R[i][2] for i in range(3))          # -F . R e3
        c, sn = math.cos(ref.yaw_rad), math.sin(ref.yaw_rad)
        b1d = (c, sn, 0.0)
        b2d = _unit(cross(b3d, b1d))
        b1c = cross(b2d, b3d)
        Rd = [[b1c[i], b2d[i], b3d[i]] for i in range(3)]
        # e_R = vee(Rd^T R - R^T Rd) / 2
        A = [[sum(Rd[k][i] * R[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        eR = (0.5 * (A[2][1] - A[1][2]), 0.5 * (A[0][2] - A[2][0]), 0.5 * (A[1][0] - A[0][1]))
        W = s.omega_frd_rad_s
        Wd_ned = (0.0, 0.0, ref.yaw_rate_rad_s)
        Wd = [sum(R[k][i] * Wd_ned[k] for k in range(3)) for i in range(3)]   # R^T (in body)
        M = []
        for i in range(3):
            kR, kW = J[i] * p.w_att ** 2, 2 * p.zeta * J[i] * p.w_att
            M.append(-kR * eR[i] - kW * (W[i] - Wd[i]))
        JW = (J[0] * W[0], J[1] * W[1], J[2] * W[2])
        gyro = cross(W, JW)
        return Command(self.alloc.commands(max(f, 0.0), M[0] + gyro[0], M[1] + gyro[1], M[2] + gyro[2]),
                       telemetry={"thrust_n": f, "e_r_x": eR[0], "e_r_y": eR[1], "e_r_z": eR[2]})


def _unit(v):
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n)
