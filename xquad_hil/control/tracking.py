"""Tracking figures of one flight against the scenario's position reference (an
observer of the steps), and the reference beside the actual pose in the recording.

Over every EVERY-th step where a reference is given and the vehicle is not resting on the ground:
- rms_pos_err_m, max_pos_err_m: |pos_ned_m - ref.pos_ned_m|;
- rms_att_err_deg, max_att_err_deg: the angle between the body's thrust axis (-z FRD) and
  the direction the reference asks of it, that of ref.acc_ned_m_s2 - g (down): the tilt
  a perfect tracker would fly;
- settling_s, overshoot_pct: the reference's first `step` piece, the position projected on
  the step y = (p - p0).d / |d|^2: overshoot 100 max(0, max y - 1); settled at the last step
  outside |p - p1| <= SETTLE_BAND |d| before the next piece (empty if it never settles);
- energy_j: rotor shaft energy, sum K_Q w^3 dt (as the sweep's metric).
"""
from __future__ import annotations

import math

from ..sim.environment import G0_M_S2

SETTLE_BAND = 0.05
FIGURES = ("rms_pos_err_m", "max_pos_err_m", "rms_att_err_deg", "max_att_err_deg", "settling_s",
           "overshoot_pct", "energy_j")
EVERY = 4                              # figures and recorded series from every 4th step (100 Hz at 400 Hz)


def shaft_energy_j(k_q, truths, t_prev: float | None, e_j: float) -> tuple[float, float | None]:
    """e_j (J) plus the rotor shaft energy over a block of steps (Truth samples in time order),
    each step's sum over rotors of K_Q w^3 (W: the aerodynamic drag torque K_Q w^2 times the
    speed w, k_q in airframe order, w rad/s) times the time since the step before (t_prev for
    the first; None: the first step adds nothing); summed step by step, rotors in order.
    Returns (e_j, the last step's t_s)."""
    if len(k_q) == 4:                 # unrolled for a quadrotor: the same sums, in the same order
        k0, k1, k2, k3 = k_q
        for tr in truths:
            t = tr.t_s
            if t_prev is not None:
                w0, w1, w2, w3 = tr.rotor_speed_rad_s
                e_j += (k0 * w0 * w0 * w0 + k1 * w1 * w1 * w1 + k2 * w2 * w2 * w2 + k3 * w3 * w3 * w3) * (t - t_prev)
            t_prev = t
        return e_j, t_prev
    for tr in truths:
        t = tr.t_s
        if t_prev is not None:
            p = 0.0
            for k, x in zip(k_q, tr.rotor_speed_rad_s):
                p += k * x * x * x
            e_j += p * (t - t_prev)
        t_prev = t
    return e_j, t_prev


class Tracking:
    """Observer: `.step(StepSample)` (or `.step_block` for many), `.result()` -> the figures
    (NaN where undefined)."""

    def __init__(self, reference, pieces, airframe, recorder=None, energy=None):
        """energy: an observer of the same steps that sums the same shaft energy (the sweep's
        FlightMetrics), whose `energy_j` this reports instead of summing it a second time."""
        self.ref_at = reference                       # t -> Reference | None
        self.energy = energy
        self.k_q = [r.k_torque for r in airframe.rotors]
        self.recorder = recorder
        self.n = 0
        self.sq = self.max = self.att_sq = self.att_max = 0.0
        self.energy_j = 0.0
        self.t_prev = None
        self.step_in = None                           # (t0, t_end, p1)
        for i, pc in enumerate(pieces):
            if pc.kind == "step":
                t_end = pieces[i + 1].t_s if i + 1 < len(pieces) else math.inf
                self.step_in = (pc.t_s, t_end, pc.points[0])
                break
        self.p0 = None                                # where the vehicle was when the step came
        self.y_max = -math.inf
        self.t_out = None
        self.t_last = None
        self.steps = 0

    def step(self, s) -> None:
        self.step_block((s.truth,), None)

    def step_block(self, truths, sticks=None) -> None:
        """A block of steps (each step's Truth; the sticks are not used): as step by step."""
        if self.energy is None:
            self.energy_j, self.t_prev = shaft_energy_j(self.k_q, truths, self.t_prev, self.energy_j)
        n = self.steps
        for tr in truths[EVERY - 1 - n % EVERY::EVERY]:      # the steps counted 4, 8, 12, ...
            self._figures(tr)
        self.steps = n + len(truths)

    def _figures(self, tr) -> None:
        t = tr.t_s
        ref = self.ref_at(t)
        p = tr.pos_ned_m
        if ref is None:
            return
        rp = ref.pos_ned_m
        if self.recorder is not None:
            self.recorder.series("plots/tracking/ref_pos_ned_m", t, list(rp))
            self.recorder.series("plots/tracking/pos_ned_m", t, list(p))
        st = self.step_in
        if st is not None and st[0] <= t + 1e-9 < st[1]:
            self._step(t, p, st)
        elif st is not None and t < st[0]:
            self.p0 = p
        if tr.landed:
            return
        e = math.dist(p, rp)
        self.sq += e * e
        self.n += 1
        if e > self.max:
            self.max = e
        a = ref.acc_ned_m_s2
        fx, fy, fz = a[0], a[1], a[2] - G0_M_S2        # the specific force asked, NED
        nf = math.sqrt(fx * fx + fy * fy + fz * fz) or 1.0
        w, x, y, z = tr.q_ned_frd                      # body -z in NED: -(third column of R)
        bx, by, bz = -2 * (x * z + w * y), -2 * (y * z - w * x), -(1 - 2 * (x * x + y * y))
        c = (bx * fx + by * fy + bz * fz) / nf
        c = 1.0 if not c <= 1.0 else -1.0 if c < -1.0 else c   # as max(-1, min(1, c)), NaN too
        ang = math.degrees(math.acos(c))
        self.att_sq += ang * ang
        if ang > self.att_max:
            self.att_max = ang

    def _step(self, t, p, st) -> None:
        if self.p0 is None:
            self.p0 = p
        p0 = self.p0
        d = [b - a for a, b in zip(p0, st[2])]
        dd = sum(x * x for x in d)
        if dd <= 0:
            return
        y = sum((pi - ai) * di for pi, ai, di in zip(p, p0, d)) / dd
        if y > self.y_max:
            self.y_max = y
        if math.dist(p, st[2]) > SETTLE_BAND * math.sqrt(dd) or self.t_out is None:
            self.t_out = t
        self.t_last = t

    def result(self) -> dict:
        nan = math.nan
        settle = over = nan
        if self.t_last is not None:
            over = 100.0 * max(0.0, self.y_max - 1.0)
            if self.t_out < self.t_last:
                settle = self.t_out - self.step_in[0]
        n = self.n
        return {"rms_pos_err_m": math.sqrt(self.sq / n) if n else nan, "max_pos_err_m": self.max if n else nan,
                "rms_att_err_deg": math.sqrt(self.att_sq / n) if n else nan,
                "max_att_err_deg": self.att_max if n else nan,
                "settling_s": settle, "overshoot_pct": over,
                "energy_j": self.energy_j if self.energy is None else self.energy.energy_j}
