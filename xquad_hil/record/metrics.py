"""Figures of merit for one flight: an observer of the HIL node's steps.

Every metric is "lower is better", so a sweep ranks by any of them:
- crashed: the simulator's crash flag at the end (1/0).
- max_tilt_deg: the largest angle between body z and down (as `fly` reports it).
- rms_att_err_deg: RMS over airborne steps of the roll and pitch error against the
  KK-2's self-level set-point, stick * 45 deg * STK/30 (the stick as the receiver
  pulse carries it, 2 us steps); sqrt(mean(e_roll^2 + e_pitch^2)). Empty without self-level.
- rms_alt_err_m: RMS of down - target_down over steps where the pilot holds altitude.
- settling_s, overshoot_pct: the first stick step of the scenario (roll, pitch or yaw to a
  new non-zero value). The response is the angle (self-level roll/pitch, deg) or the body
  rate (yaw, or no self-level, deg/s), normalised y = (x - sp0) / (sp1 - sp0).
  overshoot_pct = 100 * max(0, max(y) - 1); settling_s = time from the step to the last
  sample outside 1 +- SETTLE_BAND in the window (until that axis moves again or the
  flight ends); empty when it never settles or the flight ends before the step.
- rms_pos_err_m, max_pos_err_m, pos_settling_s, pos_overshoot_pct: position against the
  scenario's reference, its first position step (control/tracking.py).
- energy_j: rotor shaft energy, sum over rotors and steps of K_Q w^3 dt (J): the
  aerodynamic drag torque K_Q w^2 times the speed w. Motor and ESC losses are not in it.

Beside the metrics, two figures that are not ranked: max_altitude_m (the highest -down, m)
and landed (on the ground at the end, 1/0). FIGURES, all of them, are what `fly` reports,
results.csv holds and expectations (ci/expect.py) may limit.
"""
from __future__ import annotations

import math

from ..control.tracking import shaft_energy_j
from ..kk2.control import ANGLE, RATE_PITCH, RATE_ROLL, RATE_YAW

SETTLE_BAND = 0.05          # settling band, fraction of the step size
# against the position reference (control/tracking.py): sweep column -> tracking figure
TRACKING = {"rms_pos_err_m": "rms_pos_err_m", "max_pos_err_m": "max_pos_err_m",
            "pos_settling_s": "settling_s", "pos_overshoot_pct": "overshoot_pct"}
METRICS = ("crashed", "max_tilt_deg", "rms_att_err_deg", "rms_alt_err_m", "settling_s",
           "overshoot_pct", "energy_j", *TRACKING)
FIGURES = (*METRICS, "max_altitude_m", "landed")
# decimals each figure is given to (fly's summary, --json, results.csv): a step's time at
# 400 Hz is 2.5 ms (ms); a position to a millimetre; angles to a hundredth of a degree
# (the RMS, an average, to a thousandth); percentages to a hundredth; energy to 0.1 J
PRECISION = {"max_tilt_deg": 2, "rms_att_err_deg": 3, "rms_alt_err_m": 4, "settling_s": 3,
             "overshoot_pct": 2, "energy_j": 1, "rms_pos_err_m": 4, "max_pos_err_m": 3,
             "pos_settling_s": 3, "pos_overshoot_pct": 2, "max_altitude_m": 3}
DEG = 180.0 / math.pi


def _stick(v: float) -> float:
    """A stick value as the KK-2 sees it: the pulse is rounded to 1 us of +-500."""
    return round(500.0 * v) * 0.002


def set_point(axis: str, stick: float, self_level: bool, stk: dict[str, float]) -> tuple[float, str]:
    """(reference, kind) the KK-2 makes of one stick: angle (deg) or rate (deg/s)."""
    if self_level and axis in ("roll", "pitch"):
        return _stick(stick) * ANGLE * stk[axis], "angle"
    per = {"roll": RATE_ROLL, "pitch": RATE_PITCH, "yaw": RATE_YAW}[axis]
    return _stick(stick) * per * stk[axis], "rate"


def first_step(scenario) -> tuple[str, float, float, float, float] | None:
    """(axis, t_step s, stick before, stick after, t_end s) of the scenario's first stick step."""
    cur = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0}
    found = None
    for st in scenario.steps:
        for ax in ("roll", "pitch", "yaw"):
            v = getattr(st, ax)
            if v is None or v == cur[ax]:
                continue
            if found is None and v != 0.0:
                found = (ax, st.t_s, cur[ax], v)
            elif found is not None and ax == found[0]:
                return (*found, st.t_s)
            cur[ax] = v
    return None if found is None else (*found, math.inf)


def _roll_pitch_deg(q) -> tuple[float, float]:
    w, x, y, z = q
    s = 2 * (w * y - z * x)
    s = 1.0 if not s <= 1.0 else -1.0 if s < -1.0 else s     # as max(-1, min(1, s)), NaN too
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)) * DEG, math.asin(s) * DEG


class FlightMetrics:
    """Observer: `.step(StepSample)` each step (or `.step_block` for many), `.result()` the
    metrics at the end.

    scenario: pilot.Scenario; airframe: the one flown (for K_Q); stk: the KK-2's stick
    scaling in effect ({"roll": STK_ROLL, "pitch": STK_PITCH, "yaw": STK_YAW}).
    """

    def __init__(self, scenario, airframe, stk: dict[str, float]):
        self.self_level = scenario.self_level
        self.stk = stk
        self.k_q = [r.k_torque for r in airframe.rotors]
        self.step_in = first_step(scenario)
        if self.step_in is not None:
            ax, t0, s0, s1, t1 = self.step_in
            sp0, self.step_kind = set_point(ax, s0, self.self_level, stk)
            sp1, _ = set_point(ax, s1, self.self_level, stk)
            self.sp0, self.span = sp0, sp1 - sp0
        self._hold = [(s.t_s, s.throttle, s.target_down_m) for s in scenario.steps
                      if s.throttle is not None or s.target_down_m is not None]
        self._hold_i, self._holding, self._target = 0, False, -2.0   # the pilot's starting target
        self._hold_next_t = self._hold[0][0] if self._hold else math.inf
        self._cos_min = 1.0
        self.att_sq, self.att_n = 0.0, 0
        self.alt_sq, self.alt_n = 0.0, 0
        self.energy_j = 0.0
        self.last = None              # the last step's truth (its time, crash and landed flags)
        self.y_max = -math.inf
        self.t_last_out = None        # last time the step response was outside the band
        self.step_seen = False
        self.t_win_last = None
        self.max_alt_m = 0.0
        self._sticks = self._sp = None   # the last sticks seen and their (roll, pitch) set-points (deg)

    def step(self, s) -> None:
        self.step_block((s.truth,), (s.sticks,))

    def step_block(self, truths, sticks) -> None:
        """A block of steps: each step's Truth and the pilot's sticks then (or None). The
        same figures as step by step, in the same order of operations (bit for bit)."""
        if truths:
            self.energy_j = shaft_energy_j(self.k_q, truths, self.last.t_s if self.last is not None else None,
                                           self.energy_j)[0]
        cos_min, max_alt = self._cos_min, self.max_alt_m
        att_sq, att_n, alt_sq, alt_n = self.att_sq, self.att_n, self.alt_sq, self.alt_n
        self_level, stk_roll, stk_pitch = self.self_level, self.stk["roll"], self.stk["pitch"]
        seen, sp = self._sticks, self._sp
        holding, target, hold_next_t = self._holding, self._target, self._hold_next_t
        step_in = self.step_in
        for tr, st in zip(truths, sticks):
            t = tr.t_s
            q = tr.q_ned_frd
            _, qx, qy, _ = q
            c = 1 - 2 * (qx * qx + qy * qy)
            if c < cos_min:
                cos_min = c
            pos = tr.pos_ned_m
            if -pos[2] > max_alt:
                max_alt = -pos[2]
            roll = pitch = None
            if self_level and st is not None and not tr.landed:
                if st is not seen:       # new sticks come at the receiver's rate, not each step
                    seen = st
                    sp = (_stick(st.roll) * ANGLE * stk_roll, _stick(st.pitch) * ANGLE * stk_pitch)
                roll, pitch = _roll_pitch_deg(q)
                er = roll - sp[0]
                ep = pitch - sp[1]
                att_sq += er * er + ep * ep
                att_n += 1
            if hold_next_t <= t + 1e-9:
                self._advance_hold(t)
                holding, target, hold_next_t = self._holding, self._target, self._hold_next_t
            if holding:
                e = pos[2] - target
                alt_sq += e * e
                alt_n += 1
            if step_in is not None:
                ax, t0, _, _, t1 = step_in
                if t0 <= t + 1e-9 and t < t1 - 1e-9:
                    self._respond(t, ax, q, roll, pitch, tr.omega_frd_rad_s)
        self._cos_min, self.max_alt_m = cos_min, max_alt
        self.last = truths[-1] if truths else self.last
        self.att_sq, self.att_n, self.alt_sq, self.alt_n = att_sq, att_n, alt_sq, alt_n
        self._sticks, self._sp = seen, sp

    def _respond(self, t: float, ax: str, q, roll, pitch, omega_frd_rad_s) -> None:
        """One step inside the first stick step's window: the normalised response."""
        self.step_seen = True
        self.t_win_last = t
        if self.step_kind == "angle":
            if roll is None:
                roll, pitch = _roll_pitch_deg(q)
            x = roll if ax == "roll" else pitch
        else:
            x = omega_frd_rad_s[("roll", "pitch", "yaw").index(ax)] * DEG
        y = (x - self.sp0) / self.span
        if y > self.y_max:
            self.y_max = y
        if abs(y - 1.0) > SETTLE_BAND or self.t_last_out is None:
            self.t_last_out = t

    def _advance_hold(self, t: float) -> None:
        """The pilot's throttle hold and target down from the scenario's steps up to t."""
        hs = self._hold
        while self._hold_i < len(hs) and hs[self._hold_i][0] <= t + 1e-9:
            _, thr, tgt = hs[self._hold_i]
            if thr is not None:
                self._holding = thr == "hold"
            if tgt is not None:
                self._target = tgt
            self._hold_i += 1
        self._hold_next_t = hs[self._hold_i][0] if self._hold_i < len(hs) else math.inf

    def result(self) -> dict:
        nan = math.nan
        settle = over = nan
        if self.step_seen:
            over = 100.0 * max(0.0, self.y_max - 1.0)
            # settled: the last sample outside the band is not the window's last sample
            if self.t_last_out < self.t_win_last:
                settle = self.t_last_out - self.step_in[1]
        return {
            "crashed": int(self.last is not None and self.last.crashed),
            "max_tilt_deg": math.degrees(math.acos(max(-1.0, min(1.0, self._cos_min)))),
            "rms_att_err_deg": math.sqrt(self.att_sq / self.att_n) if self.att_n else nan,
            "rms_alt_err_m": math.sqrt(self.alt_sq / self.alt_n) if self.alt_n else nan,
            "settling_s": settle, "overshoot_pct": over, "energy_j": self.energy_j,
            "max_altitude_m": self.max_alt_m, "landed": int(self.last is not None and self.last.landed),
        }


def stick_scaling(kk2: dict) -> dict[str, float]:
    """STK_ROLL, STK_PITCH, STK_YAW in effect: the profile's board with the overrides (other
    controllers' parameters are left out)."""
    from ..kk2.controller import make_board
    s = make_board("kk2").s
    for k, v in kk2.items():
        if k in s.names():
            setattr(s, k, float(v))
    return {"roll": s.STK_ROLL, "pitch": s.STK_PITCH, "yaw": s.STK_YAW}
