"""Simulator = airframe dynamics + ground contact + environment + sensors.

Public API (fixed names, see docs/api.md):
    sim = Simulator(load_airframe("paper-x"), seed=0, drag=True, ground=True, noise=True)
    sim.reset(pos_ned_m=(0, 0, -10))
    sim.step(0.004, [w1, w2, w3, w4])     # rotor speed commands, rad/s, airframe order
    sim.state.pos_ned_m, sim.imu, sim.gps    # frozen samples: Truth, ImuSample, GpsSample
Ground: NED down = 0 at home. Resting on it the vehicle is held exactly (no
sinking, drift or jitter) until the rotors' thrust exceeds its weight; it is then on
its landing gear, and lifts off (an event) when a step ends above the ground: the
rotors still spinning up through the step may first press it into the gear, which is
no touch-down. A
touch-down is stopped by the landing gear, a critically damped spring
(GEAR_OMEGA_RAD_S), so the deceleration reaches the accelerometer as it
would on a real vehicle (an estimator integrating it sees the vehicle stop);
once it has stopped it rests level, keeping its heading. A touch-down faster
than the airframe's crash speed is reported as a crash, and ends the flight: the
wreck stays where it fell and its rotors stop (the propellers struck the ground),
whatever is commanded, unless `crash_ends_flight=False` (it may then lift off again).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from .airframe import Airframe
from .battery import BatteryState
from .dynamics import RigidBodyModel, state_vector
from .environment import G0_M_S2, GeoFrame, Home, Wind, WindConfig
from .frames import dcm_frd_to_ned_rows
from .sensors import GPS_EPS_S, GpsSample, ImuSample, Noise, SensorConfig, Sensors

# Landing gear: natural frequency of the critically damped contact (1/s). 40 rad/s
# stops a 0.7 m/s touch-down (PX4's MPC_LAND_SPEED) within about 0.1 s, peak
# deceleration c v = 5.7 g, static deflection g / k = 6 mm.
GEAR_OMEGA_RAD_S = 40.0
GEAR_REST_SPEED_M_S = 0.02      # in contact and slower than this: at rest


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


State = Truth       # the public name of docs/api.md's `sim.state`
_new = tuple.__new__   # a Truth from its fields without the NamedTuple's Python-level __new__ (hot path)


@dataclass(frozen=True)
class Event:
    t_s: float
    kind: str          # "touchdown", "liftoff", "crash"
    text: str


class Simulator:
    """After each `step`: `truth` (Truth), `imu` (ImuSample, built when first read), `gps`
    (GpsSample or None)."""

    def __init__(self, airframe: Airframe, seed: int = 0, drag: bool = True, ground: bool = True,
                 noise: bool = True, *, home: Home = Home(), wind: WindConfig = WindConfig(),
                 sensors: SensorConfig = SensorConfig(), g_m_s2: float = G0_M_S2,
                 crash_ends_flight: bool = True):
        self.airframe = airframe
        self.faults: tuple = ()                # sim.faults.Fault, scheduled (`schedule`, sim/injection.py)
        self.seed = seed
        self.crash_ends_flight = crash_ends_flight
        self.g = g_m_s2
        self.model = RigidBodyModel(airframe, g_m_s2, drag, ground)
        self._drag = drag
        self.ground = ground
        self.geo = GeoFrame(home)
        self._specific_force, self._geodetic = self.model.specific_force_frd, self.geo.ned_to_geodetic
        self.noise = Noise(seed)
        # own streams: wind on/off keeps sensor noise equal, turbulence on/off keeps the gusts
        self.wind = Wind(wind, Noise(seed + 7919), Noise(seed + 104729) if wind.turbulence != "none" else None)
        self._wind_on = wind.enabled                 # WindConfig is frozen
        self.sensors = Sensors(sensors, self.geo, self.noise, noise)
        self._imu, self._draw, self._gps = self.sensors.imu_of, self.sensors.draw, self.sensors.gps
        self.events: list[Event] = []
        self._noise_sigma = (sensors.accel_noise_m_s2, sensors.gyro_noise_rad_s) if noise else (0.0, 0.0)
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
        self._w = (0.0,) * n if rotor_speed_rad_s is None else tuple(float(v) for v in rotor_speed_rad_s)
        if len(self._w) != n:
            raise ValueError(f"expected {n} rotor speeds")
        self.t = 0.0
        self._wind = (0.0, 0.0, 0.0)
        self.landed = False
        self.crashed = False
        self.contact = False            # landing gear touching, not yet at rest
        self._ground_acc_d = 0.0        # ground reaction per unit mass this step (m/s^2, NED down)
        self._rest = None               # (r, f, lat, lon, alt) of the pose at rest, while it rests
        if self.ground and self._x[2] >= 0.0:
            self._settle()
        self._inject()
        self._wrench = self.model.wrench(self._w, [0.0] * n)
        self.truth: Truth
        self._sample(0.0)
        self.gps: GpsSample | None = None

    @property
    def state(self) -> Truth:
        return self.truth

    def schedule(self, faults) -> None:
        """Fly these faults (sim.faults.Fault, their times simulated s from the flight's start)
        from now on, the battery full again; before the first step, as a flight's start."""
        self.faults = tuple(faults)
        self._inject()

    def _inject(self) -> None:
        """Faults and the battery (sim/injection.py): none for a plain airframe and flight."""
        self.injection = None
        if self.faults or self.airframe.battery is not None:
            from .injection import Injection
            self.set_thrust_scale(None)
            self.injection = Injection(self.faults, self.airframe, self.seed, self._noise_sigma)

    @property
    def battery(self) -> BatteryState | None:
        """The pack after the last step (None: the airframe has no [battery])."""
        return self.injection.battery_state if self.injection is not None else None

    def set_thrust_scale(self, scale) -> None:
        """Each rotor's K_T scaled (a propeller's fault), or None for the airframe's own."""
        af = self.airframe if scale is None else with_thrust_mismatch(self.airframe, tuple(scale))
        if af is not self.model.af:
            self.model = RigidBodyModel(af, self.g, self._drag, self.ground)
            self._specific_force = self.model.specific_force_frd

    def _sample(self, dt: float) -> Truth:
        """Sample the state after a step of dt (s): `truth` now; the IMU's randomness is drawn
        now too (the stream keeps its order), its sample is built from the same numbers when
        `imu` is first read."""
        x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12 = self._x
        a, landed, wind, t = self._ground_acc_d, self.landed, self._wind, self.t
        at_rest = landed and not a
        if at_rest and self._rest is not None:          # the pose of the last step at rest
            r, f, lat, lon, alt = self._rest
        else:
            r = dcm_frd_to_ned_rows(x6, x7, x8, x9)        # the accelerometer's and the magnetometer's
            f = self._specific_force(self._x, self._wrench, wind, r, at_rest, a)
            lat, lon, alt = self._geodetic(x0, x1, x2)
            self._rest = (r, f, lat, lon, alt) if at_rest else None   # a pose that moves: none kept
        self._r = r
        self.truth = truth = _new(Truth, (t, (x0, x1, x2), (x3, x4, x5), (x6, x7, x8, x9), (x10, x11, x12), f,
                                          lat, lon, alt, self._w, wind, landed, self.crashed))
        self._draw(dt)
        self._imu_sample = None
        return truth

    @property
    def imu(self) -> ImuSample:
        """The IMU, magnetometer and barometer after the last step (built when first read)."""
        s = self._imu_sample
        if s is None:
            tr = self.truth
            s = self._imu_sample = self._imu(tr.t_s, tr.specific_force_frd_m_s2, tr.omega_frd_rad_s, self._r,
                                             tr.alt_m)
            inj = self.injection
            if inj is not None and inj.imu_on:
                s = self._imu_sample = inj.imu(s, tr.t_s)
        return s

    # -- stepping ------------------------------------------------------------
    def step(self, dt_s: float, rotor_speed_cmd_rad_s) -> Truth:
        """Advance dt_s with rotor speed commands (rad/s, airframe order), then sample sensors.

        Commands are limited to each rotor's [min, max] speed; 0, negative or NaN stops it.
        """
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        inj = self.injection
        if inj is not None:                    # the battery's voltage and the faults, at the boundary
            if self.t + 1e-9 >= inj.next_t:
                self.events += [Event(self.t, kind, text) for kind, text in inj.update(self)]
            if inj.shape_on:
                rotor_speed_cmd_rad_s = inj.command(rotor_speed_cmd_rad_s)
        m = self.model
        u = m.clamp_command(rotor_speed_cmd_rad_s)
        if self._wind_on:
            x = self._x
            self._wind = self.wind.step(dt_s, -x[2], (x[3], x[4], x[5]))
        if self.landed and not (self.crashed and self.crash_ends_flight):   # a wreck stays down
            wr, w_end = m.end_of_step(self._w, u, dt_s)
            if wr[0] > m.m * self.g:
                self.landed = False     # off its rest; lifted off once the step ends above the ground
                self.contact = True
            else:
                self._w, self._wrench = w_end, wr
        self._ground_acc_d = 0.0
        if not self.landed:
            x, w, wr = m.rk4(self._x, self._w, u, dt_s, self._wind)
            self._x, self._w, self._wrench = x, w, wr
            if self.ground:
                if x[2] > 0.0:
                    if not self.contact:
                        self._touchdown()
                    if self.contact:
                        self._gear(dt_s)
                elif self.contact:
                    self.contact = False     # off the ground: from rest, or before coming to rest
                    self.events.append(Event(self.t, "liftoff", f"lift-off at t={self.t:.3f} s"))
        self.t += dt_s
        if inj is not None:
            inj.after(dt_s, self._w)
        truth = self._sample(dt_s)
        self.gps = self._gps(truth) if self.t + GPS_EPS_S >= self.sensors.due_t_s else None
        if inj is not None and inj.gps_on:
            self.gps = inj.gps(self.gps, self.geo)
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
        self.contact = False

    def _touchdown(self) -> None:
        """First contact: a crash stops dead; otherwise the landing gear takes over."""
        v = self._x[5]
        t = self.t
        if v > self.airframe.crash_speed_m_s:
            self._settle()
            self.crashed = True
            if self.crash_ends_flight:
                n = self.model.n
                self._w = (0.0,) * n
                self._wrench = self.model.wrench(self._w, [0.0] * n)
            self.events.append(Event(t, "crash", f"crash at t={t:.3f} s: hit the ground at "
                                     f"{v:.2f} m/s (limit {self.airframe.crash_speed_m_s:.2f})"))
        else:
            self.contact = True
            self.events.append(Event(t, "touchdown", f"touch-down at t={t:.3f} s, {v:.2f} m/s"))

    def _gear(self, dt: float) -> None:
        """Landing-gear reaction over the step just integrated (down d = x[2] > 0 is compression).

        Backward Euler on the spring-damper, stable at any dt:
        dv = -dt (k d' + c v'), d' = d + dt dv, v' = v + dv. The gear only pushes.
        """
        x = self._x
        w = GEAR_OMEGA_RAD_S
        k, c = w * w, 2.0 * w
        dv = -dt * (k * x[2] + c * x[5]) / (1.0 + c * dt + k * dt * dt)
        if dv < 0.0:
            x[5] += dv
            x[2] += dt * dv
            self._ground_acc_d = dv / dt
        if abs(x[5]) < GEAR_REST_SPEED_M_S and self._wrench[0] < self.model.m * self.g:
            # the gear also takes out the last bit of speed, and the accelerometer sees it
            self._ground_acc_d -= x[5] / dt
            self._settle()


def with_thrust_mismatch(af: Airframe, scale: tuple[float, ...]) -> Airframe:
    """A copy of the airframe with each rotor's K_T scaled (a disturbance for experiments)."""
    if len(scale) != len(af.rotors):
        raise ValueError(f"need {len(af.rotors)} thrust scales, got {len(scale)}")
    return replace(af, rotors=tuple(replace(r, k_thrust=r.k_thrust * s) for r, s in zip(af.rotors, scale)))
