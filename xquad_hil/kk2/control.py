"""KK-2 control law in floating point: receiver -> arming -> attitude estimate ->
PI rate loops -> height dampening -> mixer -> outputs, once per loop (400 Hz).

Units. Sticks are pulse widths in us (1500 centre, +-500 full). Internally a
"span" of 1.0 is the full throttle range, so a P or I *limit* of 100 (board
units) is 1.0 span, as on the board. The board's integer gains are kept as
its user sees them; the float scale factors below (derived, not in any
source) map them onto this airframe so that stock gains fly it crisply:
  rate P:  P = clamp(err_dps / 2 * P_gain * KP, +-P_limit / 100)
  rate I:  I += err_dps / 16 * I_gain / 16 * KI * (loop dt * 400), clamp +-I_limit / 100
  self-level: rate_sp = clamp((angle_cmd - angle) * SL_gain * KSL, +-SL_limit * 5 deg/s)
Axes are FRD (roll right, nose up, nose right positive). The stock mixer
table's Aileron and Rudder columns are signed for the board's own axes (roll
left and yaw left positive), so the mixer is fed -roll and -yaw.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..sim.environment import G0_M_S2

KP = 1.0e-4        # span per (deg/s * gain): stock P 50 -> 0.0025 span per deg/s
KI = 1.0e-4        # span per loop per (deg/s / 256 * gain)
KSL = 0.05         # deg/s per (deg * gain): stock SL 100 -> 5 deg/s per deg
FULL_STICK_RATE_DPS = {"roll": 150.0, "pitch": 150.0, "yaw": 250.0}   # at stock scaling
FULL_STICK_ANGLE_DEG = 45.0        # self-level angle at full stick, stock scaling
RATE_ROLL = FULL_STICK_RATE_DPS["roll"] / 30.0     # per unit of stick scaling
RATE_PITCH = FULL_STICK_RATE_DPS["pitch"] / 30.0
RATE_YAW = FULL_STICK_RATE_DPS["yaw"] / 50.0
ANGLE = FULL_STICK_ANGLE_DEG / 30.0
DEG = 180.0 / math.pi
LOOP_HZ = 400.0


@dataclass
class Settings:
    """Every user setting of the board (its LCD menus); each is a MAVLink parameter."""
    ROLL_P: float = 50; ROLL_P_LIM: float = 100; ROLL_I: float = 25; ROLL_I_LIM: float = 20
    PITCH_P: float = 50; PITCH_P_LIM: float = 100; PITCH_I: float = 25; PITCH_I_LIM: float = 20
    YAW_P: float = 50; YAW_P_LIM: float = 20; YAW_I: float = 50; YAW_I_LIM: float = 10
    LINK_RP: float = 1                       # roll and pitch gains linked
    STK_ROLL: float = 30; STK_PITCH: float = 30; STK_YAW: float = 50; STK_THR: float = 90
    SL_ON: float = 1; SL_P: float = 100; SL_P_LIM: float = 20
    ACC_TRIM_R: float = 0; ACC_TRIM_P: float = 0
    MIN_THR: float = 10                      # % while armed above idle
    HD_GAIN: float = 0; HD_LIM: float = 30   # height dampening, off by default
    AUTO_DISARM: float = 1                   # after 20 s at idle
    FEEDBACK: float = 1                      # 0: sticks through the mixer only (no controller)
    ALARM_V10: float = 0                     # low-voltage alarm, 1/10 V of the pack (Misc.); 0: off
    ACC_BLEND: float = 0.00005               # up-vector correction per loop toward the accel
    ACC_LPF: float = 0.03                    # accelerometer low-pass factor per loop

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]


@dataclass
class MixerRow:
    """One Mixer Editor row (percent), as on the board."""
    throttle: float
    aileron: float
    elevator: float
    rudder: float
    offset: float = 0.0
    esc: bool = True
    high_rate: bool = True


STOCK_QUAD_X = [MixerRow(100, -71, 71, 100), MixerRow(100, 71, 71, -100),
                MixerRow(100, 71, -71, 100), MixerRow(100, -71, -71, -100)]

ARM_HOLD_S = 0.64        # rudder held for 256 loops at 400 Hz
AUTO_DISARM_S = 20.0
RX_LOSS_S = 0.6
IDLE_US = 1150
RUDDER_ARM_US = 200      # off centre
LVA_FILTER = 1.0 / 8.0   # the battery reading's low-pass, per loop
LVA_HYSTERESIS_V = 0.25  # (derived) 10 counts of 25 mV above the alarm before it stops


def _clamp(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v


class Kk2:
    """One KK-2 board. `loop(t, gyro, accel)` returns outputs 0..1 (ESC) per mixer row."""

    def __init__(self, settings: Settings | None = None, mixer: list[MixerRow] | None = None):
        self.s = settings or Settings()
        self.mixer = mixer or [MixerRow(**vars(r)) for r in STOCK_QUAD_X]
        self.rc = [1500, 1500, 1000, 1500, 0]        # aileron, elevator, throttle, rudder, aux (us)
        self.rc_t = None                             # time of last receiver frame
        self.rx_error = False
        self.armed = False
        self.i_term = [0.0, 0.0, 0.0]
        self.p_term = [0.0, 0.0, 0.0]
        self.rate_sp = [0.0, 0.0, 0.0]
        self.up = [0.0, 0.0, 1.0]                    # estimated gravity direction, FRD
        self.acc_lp = [0.0, 0.0, -G0_M_S2]
        self.gyro_bias = [0.0, 0.0, 0.0]
        self._gyro_sum = [0.0, 0.0, 0.0, 0]
        self.gesture_t = None
        self.gesture = None
        self.idle_since = None
        self.t = None
        self.messages: list[str] = []                # STATUSTEXT to send
        self.vz_f = 0.0
        self.outputs = [0.0] * len(self.mixer)
        self.battery_v = None                        # the low-passed battery reading (V)
        self.alarm = False                           # the low-voltage alarm sounding

    # -- receiver ---------------------------------------------------------------
    def receive(self, t: float, pulses: list[int]) -> None:
        self.rc = [int(p) for p in (list(pulses) + [0] * 5)[:5]]
        self.rc_t = t

    def _sticks(self, t: float):
        """Stick values: roll, pitch, yaw in -1..1, throttle 0..1 (or None below idle)."""
        if self.rc_t is None or t - self.rc_t > RX_LOSS_S:
            if not self.rx_error and self.rc_t is not None:
                self.messages.append("receiver signal lost: motors stopped, arming refused")
            self.rx_error = self.rx_error or self.rc_t is not None
            ail, ele, thr, rud = 1500, 1500, 1000, 1500
        else:
            ail, ele, thr, rud = self.rc[:4]
        return ail, ele, thr, rud

    # -- arming -----------------------------------------------------------------
    def _arming(self, t: float, thr: int, rud: int, gyro) -> None:
        g = "arm" if rud - 1500 >= RUDDER_ARM_US else "disarm" if 1500 - rud >= RUDDER_ARM_US else None
        if g != self.gesture:
            self.gesture, self.gesture_t = g, t
            self._gyro_sum = [0.0, 0.0, 0.0, 0]
            self._refused = False
        if g is None:
            return
        gs = self._gyro_sum
        gs[0] += gyro[0]; gs[1] += gyro[1]; gs[2] += gyro[2]; gs[3] += 1
        if t - self.gesture_t < ARM_HOLD_S:
            return
        if g == "arm" and not self.armed:
            why = "receiver error" if self.rx_error else "throttle not at idle" if thr >= IDLE_US else None
            if why:
                if not self._refused:
                    self.messages.append(f"arming refused: {why}")
                    self._refused = True
                return
            n = max(gs[3], 1)
            self.gyro_bias = [gs[0] / n, gs[1] / n, gs[2] / n]     # gyro calibration on arming
            a = self.acc_lp
            na = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2) or 1.0
            self.up = [-a[0] / na, -a[1] / na, -a[2] / na]           # attitude reset
            self.i_term = [0.0, 0.0, 0.0]
            self.armed = True
            self.idle_since = t
            self.messages.append("armed")
        elif g == "disarm" and self.armed and thr < IDLE_US:
            self.armed = False
            self.messages.append("disarmed")

    # -- attitude ---------------------------------------------------------------
    def _estimate(self, dt: float, gyro, accel) -> None:
        s = self.s
        f = s.ACC_LPF
        l0, l1, l2 = self.acc_lp
        a0, a1, a2 = accel
        l0, l1, l2 = l0 + f * (a0 - l0), l1 + f * (a1 - l1), l2 + f * (a2 - l2)
        self.acc_lp = [l0, l1, l2]
        u0, u1, u2 = self.up
        p, q, r = gyro
        # a vector fixed in NED, seen from the rotating body: du/dt = -w x u
        ux = u0 - dt * (q * u2 - r * u1)
        uy = u1 - dt * (r * u0 - p * u2)
        uz = u2 - dt * (p * u1 - q * u0)
        na = math.sqrt(l0 ** 2 + l1 ** 2 + l2 ** 2)
        if 0.5 * G0_M_S2 < na < 1.5 * G0_M_S2:        # skip the correction outside 0.5-1.5 g
            b = s.ACC_BLEND
            ux += b * (-l0 / na - ux)
            uy += b * (-l1 / na - uy)
            uz += b * (-l2 / na - uz)
        n = math.sqrt(ux * ux + uy * uy + uz * uz)
        self.up = [ux / n, uy / n, uz / n]

    def angles_deg(self) -> tuple[float, float]:
        """(roll, pitch) estimate in degrees."""
        u = self.up
        return (math.degrees(math.atan2(u[1], u[2])) - self.s.ACC_TRIM_R,
                math.degrees(math.atan2(-u[0], math.hypot(u[1], u[2]))) - self.s.ACC_TRIM_P)

    # -- battery ------------------------------------------------------------------
    def _lva(self, v: float) -> None:
        """The low-voltage alarm: the pack's reading low-passed each loop; below ALARM_V10 / 10 V the
        buzzer sounds, and stops LVA_HYSTERESIS_V above it."""
        lp = self.battery_v
        self.battery_v = lp = v if lp is None else lp + LVA_FILTER * (v - lp)
        limit = self.s.ALARM_V10 * 0.1
        if not self.alarm and lp < limit:
            self.alarm = True
            self.messages.append(f"low voltage alarm: {lp:.2f} V (alarm {limit:.1f} V)")
        elif self.alarm and lp > limit + LVA_HYSTERESIS_V:
            self.alarm = False
            self.messages.append(f"low voltage alarm off: {lp:.2f} V")

    # -- loop ---------------------------------------------------------------------
    def loop(self, t: float, gyro_rad_s, accel_m_s2, battery_v: float | None = None) -> list[float]:
        """One control loop at time t (s) with body rates (rad/s, FRD), specific force (m/s^2) and
        the pack's voltage (V; None: no reading)."""
        if battery_v is not None and self.s.ALARM_V10:
            self._lva(battery_v)
        if self.t is None:
            dt = 1.0 / LOOP_HZ
        else:                                           # min(max(t - t_last, 1e-4), 0.02)
            dt = t - self.t
            dt = 1e-4 if dt < 1e-4 else 0.02 if dt > 0.02 else dt
        self.t = t
        s = self.s
        ail, ele, thr_us, rud = self._sticks(t)
        self._arming(t, thr_us, rud, gyro_rad_s)
        gb = self.gyro_bias
        gyro = (gyro_rad_s[0] - gb[0], gyro_rad_s[1] - gb[1], gyro_rad_s[2] - gb[2])
        self._estimate(dt, gyro, accel_m_s2)
        out = self.outputs
        idle = thr_us < IDLE_US
        if self.armed and idle and s.AUTO_DISARM:
            if self.idle_since is None:
                self.idle_since = t
            elif t - self.idle_since > AUTO_DISARM_S:
                self.armed = False
                self.messages.append("auto-disarmed after 20 s at idle")
        elif not idle:
            self.idle_since = None
        if not self.armed or idle:
            self.i_term = [0.0, 0.0, 0.0]              # I cleared below idle
            for k in range(len(out)):
                out[k] = 0.0                            # motors stopped (1.0 ms)
            return out
        sr, sp_, sy = (ail - 1500) * 0.002, (ele - 1500) * 0.002, (rud - 1500) * 0.002
        thr = min(max((thr_us - 1000) * 0.001, 0.0), 1.0) * s.STK_THR / 90.0
        if s.FEEDBACK:
            r_sp = sr * RATE_ROLL * s.STK_ROLL
            p_sp = sp_ * RATE_PITCH * s.STK_PITCH
            y_sp = sy * RATE_YAW * s.STK_YAW
            if (s.SL_ON if self.rc[4] == 0 else self.rc[4] > 1500):
                roll, pitch = self.angles_deg()
                lim, k = s.SL_P_LIM * 5.0, s.SL_P * KSL
                r_sp = _clamp((sr * ANGLE * s.STK_ROLL - roll) * k, lim)
                p_sp = _clamp((sp_ * ANGLE * s.STK_PITCH - pitch) * k, lim)
            self.rate_sp = [r_sp, p_sp, y_sp]
            loops = dt * LOOP_HZ
            i_term, p_term = self.i_term, self.p_term
            e = r_sp - gyro[0] * DEG
            p_term[0] = pr = _clamp(e * 0.5 * s.ROLL_P * KP, s.ROLL_P_LIM * 0.01)
            i_term[0] = ir = _clamp(i_term[0] + e * s.ROLL_I * (KI / 256.0) * loops, s.ROLL_I_LIM * 0.01)
            e = p_sp - gyro[1] * DEG
            p_term[1] = pp = _clamp(e * 0.5 * s.PITCH_P * KP, s.PITCH_P_LIM * 0.01)
            i_term[1] = ip = _clamp(i_term[1] + e * s.PITCH_I * (KI / 256.0) * loops, s.PITCH_I_LIM * 0.01)
            e = y_sp - gyro[2] * DEG
            p_term[2] = py = _clamp(e * 0.5 * s.YAW_P * KP, s.YAW_P_LIM * 0.01)
            i_term[2] = iy = _clamp(i_term[2] + e * s.YAW_I * (KI / 256.0) * loops, s.YAW_I_LIM * 0.01)
            cmd = (pr + ir, pp + ip, py + iy)
        else:                                           # "joystick only, no controller"
            cmd = (sr * 0.25, sp_ * 0.25, sy * 0.25)
        if s.HD_GAIN:
            az = accel_m_s2[2] + G0_M_S2                  # vertical specific force deviation
            self.vz_f += 0.05 * (az - self.vz_f)
            thr -= _clamp(self.vz_f * s.HD_GAIN * 1e-3, s.HD_LIM / 100.0)
        roll_in, pitch_in, yaw_in = -cmd[0], cmd[1], -cmd[2]
        lo = s.MIN_THR / 100.0
        for k, m in enumerate(self.mixer):
            v = m.offset / 100.0 + (thr * m.throttle + roll_in * m.aileron + pitch_in * m.elevator
                                    + yaw_in * m.rudder) / 100.0
            out[k] = lo if v < lo else 1.0 if v > 1.0 else v   # each output on its own
        return out
