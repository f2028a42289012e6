"""A cascaded PID flying on the board's sensors only: a complementary attitude filter
(gyro, with the accelerometer's gravity and the magnetometer's heading pulling it),
altitude from the barometer and position from GPS (each blended with the
accelerometer), then position -> velocity -> acceleration -> attitude -> body rate
-> torque, each loop a P (the velocity and rate loops PI, the rate loop with D).

Angles and rates FRD, positions NED. Armed while the scenario gives a reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..api import Command, Controller, Inputs
from ..mixing import G, Allocation, clamp, cross, dcm, wrap_pi
from ..params import param
from ...sim.frames import euler_from_quat


@dataclass(frozen=True)
class PidParams:
    kp_pos: float = param(0.8, min=0.0, max=10.0, unit="1/s")          # velocity per metre
    kp_vel: float = param(2.0, min=0.0, max=20.0, unit="1/s")          # acceleration per m/s
    ki_vel: float = param(0.1, min=0.0, max=10.0, unit="1/s^2")
    max_vel: float = param(2.0, min=0.1, max=10.0, unit="m/s")
    max_tilt_deg: float = param(30.0, min=1.0, max=60.0, unit="deg")
    kp_att: float = param(6.0, min=0.0, max=30.0, unit="1/s")          # rate per radian
    kp_yaw: float = param(3.0, min=0.0, max=30.0, unit="1/s")
    kp_rate: float = param(18.0, min=0.0, max=100.0, unit="1/s")       # angular acceleration per rad/s
    ki_rate: float = param(10.0, min=0.0, max=100.0, unit="1/s^2")
    kd_rate: float = param(0.0, min=0.0, max=1.0, unit="s")         # roll and pitch only (gyro noise)
    att_gain: float = param(0.05, min=0.0, max=10.0, unit="1/s")        # accelerometer/mag pull on attitude
    baro_gain: float = param(2.0, min=0.01, max=20.0, unit="1/s")      # baro pull on altitude
    gps_gain: float = param(5.0, min=0.01, max=20.0, unit="1/s")       # GPS pull on position


class Pid(Controller):
    Params = PidParams
    observes = "sensors"

    def __init__(self, airframe, rate_hz, params):
        super().__init__(airframe, rate_hz, params)
        self.alloc = a = Allocation(airframe)
        self.m, self.J, self.idle = a.mass_kg, a.inertia_diag, a.idle
        self.dt = 1.0 / rate_hz
        self.q = [1.0, 0.0, 0.0, 0.0]            # attitude estimate, body to NED
        self.mag0 = None                         # the field on the ground, in NED (heading 0)
        self.baro0 = None                        # take-off point's pressure altitude (m)
        self.n_baro = 0
        self.pos = [0.0, 0.0, 0.0]               # NED estimate (m, m/s)
        self.vel = [0.0, 0.0, 0.0]
        self.i_vel = [0.0, 0.0, 0.0]
        self.i_rate = [0.0, 0.0, 0.0]
        self.prev_gyro = (0.0, 0.0, 0.0)

    # -- estimation -----------------------------------------------------------------
    def _attitude(self, imu) -> None:
        p = self.params
        q, dt = self.q, self.dt
        R = dcm(q)
        a = imu.accel_frd_m_s2
        # gravity's direction seen from the body (R^T [0, 0, -1]) against the accelerometer's
        up = (-R[2][0], -R[2][1], -R[2][2])
        na = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2) or 1.0
        meas = (-a[0] / na, -a[1] / na, -a[2] / na)
        ex, ey, ez = cross(up, meas)
        if self.mag0 is not None:                 # heading from the horizontal field
            mb = imu.mag_frd_ga
            mn = [sum(R[i][j] * mb[j] for j in range(3)) for i in range(3)]
            err = math.atan2(mn[1], mn[0]) - math.atan2(self.mag0[1], self.mag0[0])
            ez_n = -wrap_pi(err)                  # about NED down, into the body
            ex, ey, ez = ex + R[2][0] * ez_n, ey + R[2][1] * ez_n, ez + R[2][2] * ez_n
        k = p.att_gain if 0.5 * G < na < 1.5 * G else 0.0
        w = [imu.gyro_frd_rad_s[i] + k * e for i, e in enumerate((ex, ey, ez))]
        qw, qx, qy, qz = q
        h = 0.5 * dt
        q = [qw - h * (qx * w[0] + qy * w[1] + qz * w[2]), qx + h * (qw * w[0] + qy * w[2] - qz * w[1]),
             qy + h * (qw * w[1] + qz * w[0] - qx * w[2]), qz + h * (qw * w[2] + qx * w[1] - qy * w[0])]
        n = math.sqrt(sum(v * v for v in q))
        self.q = [v / n for v in q]

    def _position(self, inp: Inputs) -> None:
        p, dt = self.params, self.dt
        R = dcm(self.q)
        f = inp.imu.accel_frd_m_s2
        acc = [sum(R[i][j] * f[j] for j in range(3)) for i in range(3)]
        acc[2] += G
        for i in range(3):
            self.pos[i] += self.vel[i] * dt + 0.5 * acc[i] * dt * dt
            self.vel[i] += acc[i] * dt
        # altitude from the barometer (relative to the take-off point), every loop
        e = (self.baro0 - inp.imu.baro_alt_m) - self.pos[2]
        self.pos[2] += p.baro_gain * e * dt
        self.vel[2] += 0.25 * p.baro_gain ** 2 * e * dt
        g = inp.gps
        if g is not None:                         # a fix: position and velocity, 10 Hz
            k = min(1.0, p.gps_gain * 0.1)
            for i in range(2):
                self.pos[i] += k * (g.pos_ned_m[i] - self.pos[i])
                self.vel[i] += k * (g.vel_ned_m_s[i] - self.vel[i])

    # -- control ----------------------------------------------------------------------
    def update(self, inp: Inputs) -> Command:
        imu = inp.imu
        if inp.ref is None or self.baro0 is None:    # on the ground: the mean of the baro readings
            self.n_baro += 1
            self.baro0 = imu.baro_alt_m if self.baro0 is None else \
                self.baro0 + (imu.baro_alt_m - self.baro0) / min(self.n_baro, 2000)
        if self.mag0 is None:
            self.mag0 = imu.mag_frd_ga                 # level on the ground: body = NED at heading 0
        self._attitude(imu)
        self._position(inp)
        ref = inp.ref
        if ref is None:
            self.i_vel = [0.0, 0.0, 0.0]
            self.i_rate = [0.0, 0.0, 0.0]
            return Command(self.idle, armed=False)
        p, dt, m, J = self.params, self.dt, self.m, self.J
        # position -> velocity -> acceleration (NED)
        v_sp = [ref.vel_ned_m_s[i] + clamp(p.kp_pos * (ref.pos_ned_m[i] - self.pos[i]), p.max_vel)
                for i in range(3)]
        a_sp = []
        for i in range(3):
            e = v_sp[i] - self.vel[i]
            self.i_vel[i] = clamp(self.i_vel[i] + p.ki_vel * e * dt, 3.0)
            a_sp.append(ref.acc_ned_m_s2[i] + p.kp_vel * e + self.i_vel[i])
        # acceleration -> tilt and thrust, in the heading's frame
        roll, pitch, yaw = euler_from_quat(self.q)
        cy, sy = math.cos(yaw), math.sin(yaw)
        fwd, right = cy * a_sp[0] + sy * a_sp[1], -sy * a_sp[0] + cy * a_sp[1]
        up = max(G - a_sp[2], 0.2 * G)
        lim = math.radians(p.max_tilt_deg)
        pitch_sp = clamp(math.atan2(-fwd, up), lim)
        roll_sp = clamp(math.atan2(right * math.cos(pitch_sp), up), lim)
        thrust = m * up / max(math.cos(roll) * math.cos(pitch), 0.5)
        # attitude -> body rates -> torques
        rate_sp = (p.kp_att * (roll_sp - roll), p.kp_att * (pitch_sp - pitch),
                   p.kp_yaw * wrap_pi(ref.yaw_rad - yaw) + ref.yaw_rate_rad_s)
        gyro = imu.gyro_frd_rad_s
        tau = []
        for i in range(3):
            e = rate_sp[i] - gyro[i]
            self.i_rate[i] = clamp(self.i_rate[i] + p.ki_rate * e * dt, 5.0)
            d = (gyro[i] - self.prev_gyro[i]) / dt if i < 2 else 0.0
            tau.append(J[i] * (p.kp_rate * e + self.i_rate[i] - p.kd_rate * p.kp_rate * d))
        self.prev_gyro = gyro
        return Command(self.alloc.commands(thrust, *tau),
                       telemetry={"roll_sp": roll_sp, "pitch_sp": pitch_sp, "est_d_m": self.pos[2]})
