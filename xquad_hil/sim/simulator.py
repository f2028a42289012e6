"""Simulator = airframe dynamics + ground contact + environment + sensors.

Public API (fixed names, see README):
    sim = Simulator(load_airframe("paper-x"), seed=0, drag=True, ground=True, noise=True)
    sim.reset(pos_ned_m=(0, 0, -10))
    sim.step(0.004, [w1, w2, w3, w4])     # rotor speed commands, rad/s, airframe order
    sim.state.pos_ned_m, sim.imu, sim.gps    # frozen samples: Truth, ImuSample, GpsSample
Ground: NED down = 0 at home. Resting on it the vehicle is held exactly (no
sinking, drift or jitter) until the rotors' thrust exceeds its weight; a
touch-down comes to rest level, keeping its heading; one faster than the
airframe's crash speed is reported as a crash.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from .airframe import Airframe
from .dynamics import RigidBodyModel, state_vector
from .environment import G0_M_S2, GeoFrame, Home, Wind, WindConfig
from .sensors import GpsSample, ImuSample, Noise, SensorConfig, Sensors


class Truth(NamedTuple):
    """Ground truth after a step: NED Earth frame, FRD body frame, SI units."""
    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]     # [w, x, y, z], body-to-NED
    omega_frd_rad_s: tuple[float, float, float]
    specific_force_frd_m_s2: tuple[float, float, float]   # what a perfect accelerometer reads
    lat_deg: float
    lon_deg: float
    alt_m: float                                      # above the WGS-84 ellipsoid (~MSL here)
    rotor_speed_rad_s: tuple[float, ...]              # airframe order
    wind_ned_m_s: tuple[float, float, float]
    landed: bool
    crashed: bool


State = Truth       # the public name of the README's `sim.state`


@dataclass(frozen=True)
class Event:
    t_s: float
    kind: str          # "touchdown", "liftoff", "crash"
    text: str


class Simulator:
    """After each `step`: `truth` (Truth), `imu` (ImuSample), `gps` (GpsSample or None)."""

    def __init__(self, airframe: Airframe, seed: int = 0, drag: bool = True, ground: bool = True,
                 noise: bool = True, *, home: Home = Home(), wind: WindConfig = WindConfig(),
                 sensors: SensorConfig = SensorConfig(), g_m_s2: float = G0_M_S2):
        self.airframe = airframe
        self.g = g_m_s2
        self.model = RigidBodyModel(airframe, g_m_s2, drag)
        self.ground = ground
        self.geo = GeoFrame(home)
        self.noise = Noise(seed)
        self.wind = Wind(wind, Noise(seed + 7919))   # own stream: wind on/off keeps sensor noise equal
        self.sensors = Sensors(sensors, self.geo, self.noise, noise)
        self.events: list[Event] = []
        self.reset()

    # -- state ---------------------------------------------------------------
    def reset(self, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
              q_ned_frd=(1.0, 0.0, 0.0, 0.0), omega_frd_rad_s=(0.0, 0.0, 0.0),
              rotor_speed_rad_s=None) -> None:
        """Place the vehicle. On or below the ground (down >= 0) it rests there, level."""
        q = [float(v) for v in q_ned_frd]
        nq = math.sqrt(sum(v * v for v in q))
        if not nq > 0:
            raise ValueError("q_ned_frd must be a non-zero quaternion")
        if len(pos_ned_m) != 3 or len(vel_ned_m_s) != 3 or len(q) != 4 or len(omega_frd_rad_s) != 3:
            raise ValueError("expected 3/3/4/3 state components")
        self._x = state_vector(pos_ned_m, vel_ned_m_s, [v / nq for v in q], omega_frd_rad_s)
        n = self.model.n
        self._w = [0.0] * n if rotor_speed_rad_s is None else [float(v) for v in rotor_speed_rad_s]
        if len(self._w) != n:
            raise ValueError(f"expected {n} rotor speeds")
        self.t = 0.0
        self._wind = (0.0, 0.0, 0.0)
        self.landed = False
        self.crashed = False
        if self.ground and self._x[2] >= 0.0:
            self._settle()
        self._wrench = self.model.wrench(self._w, [0.0] * n)
        self.truth = self._truth()
        self.imu: ImuSample = self.sensors.imu(self.truth, 0.0)
        self.gps: GpsSample | None = None

    @property
    def state(self) -> Truth:
        return self.truth

    def _truth(self) -> Truth:
        x = self._x
        f = self.model.specific_force_frd(x, self._wrench, self._wind, self.landed)
        lat, lon, alt = self.geo.ned_to_geodetic(x[0], x[1], x[2])
        return Truth(self.t, (x[0], x[1], x[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8], x[9]),
                     (x[10], x[11], x[12]), f, lat, lon, alt, tuple(self._w), self._wind,
                     self.landed, self.crashed)

    # -- stepping ------------------------------------------------------------
    def step(self, dt_s: float, rotor_speed_cmd_rad_s) -> Truth:
        """Advance dt_s with rotor speed commands (rad/s, airframe order), then sample sensors.

        Commands are limited to each rotor's [min, max] speed; 0, negative or NaN stops it.
        """
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        m = self.model
        u = m.clamp_command(rotor_speed_cmd_rad_s)
        self._wind = self.wind.step(dt_s) if self.wind.cfg.enabled else (0.0, 0.0, 0.0)
        if self.landed:
            (_, _), (_, _), (w_end, a_end) = m.rotor_profile(self._w, u, dt_s)
            wr = m.wrench(w_end, a_end)
            if wr[0] > m.m * self.g:
                self.landed = False
                self.events.append(Event(self.t, "liftoff", f"lift-off at t={self.t:.3f} s"))
            else:
                self._w, self._wrench = w_end, wr
        if not self.landed:
            self._x, self._w, self._wrench = m.rk4(self._x, self._w, u, dt_s, self._wind)
            if self.ground and self._x[2] > 0.0:
                self._touchdown()
        self.t += dt_s
        self.truth = truth = self._truth()
        self.imu = self.sensors.imu(truth, dt_s)
        self.gps = self.sensors.gps(truth)
        return truth

    # -- ground ------------------------------------------------------------------
    def _settle(self) -> None:
        """Rest on the ground: down = 0, level with the same heading, no motion."""
        x = self._x
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        x[2] = 0.0
        x[3:6] = [0.0, 0.0, 0.0]
        x[6:10] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        x[10:13] = [0.0, 0.0, 0.0]
        self.landed = True

    def _touchdown(self) -> None:
        v = self._x[5]
        self._settle()
        t = self.t
        if v > self.airframe.crash_speed_m_s:
            self.crashed = True
            self.events.append(Event(t, "crash", f"crash at t={t:.3f} s: hit the ground at "
                                     f"{v:.2f} m/s (limit {self.airframe.crash_speed_m_s:.2f})"))
        else:
            self.events.append(Event(t, "touchdown", f"touch-down at t={t:.3f} s, {v:.2f} m/s"))


def with_thrust_mismatch(af: Airframe, scale: tuple[float, ...]) -> Airframe:
    """A copy of the airframe with each rotor's K_T scaled (a disturbance for experiments)."""
    if len(scale) != len(af.rotors):
        raise ValueError(f"need {len(af.rotors)} thrust scales, got {len(scale)}")
    return replace(af, rotors=tuple(replace(r, k_thrust=r.k_thrust * s) for r, s in zip(af.rotors, scale)))
