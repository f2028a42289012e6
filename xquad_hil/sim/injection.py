"""Faults and the battery applied to one simulator, at the step's boundaries: the rotor
commands going in (the pack's voltage, a motor's fault), the rotors' power drawn after it,
and the sensor samples coming out (docs/faults.md). Nothing here runs for an airframe
without a [battery] and a flight without faults: the simulator then has no Injection.

A fault starts at the first step at or after its at_s and ends likewise at its end_s; each
start and end is a simulator Event ("fault", "fault-end"). Randomness (a degraded GPS's, a
scaled IMU noise's) comes from a stream of its own, so a fault leaves every other stream as
it was.
"""
from __future__ import annotations

import math
import random
from collections import deque

from .battery import Battery, BatteryState, shaft_power_w
from .environment import isa_pressure_pa
from .faults import Fault
from .sensors import ImuSample, Noise

_new = tuple.__new__      # a NamedTuple from its fields without its Python-level __new__ (each step)

EPS_S = 1e-9
TWO_PI = 2.0 * math.pi
NO_FIX_EPH_M = 99.99       # jammed: what a receiver without a fix reports (HIL_GPS eph/epv, cm: 9999)


class Injection:
    """The active faults and the battery of a Simulator. `update(sim)` starts and ends faults
    due now; `command(u)` shapes the rotor speed commands (rad/s, airframe order); `after(dt, w)`
    draws the battery; `imu(s)` and `gps(g)` change the samples."""

    def __init__(self, faults: tuple[Fault, ...], airframe, seed: int, noise_sigma=(0.0, 0.0)):
        """noise_sigma: the IMU's white noise (accelerometer m/s^2, gyroscope rad/s) that a scaled
        noise fault adds more of."""
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.active: list[Fault] = []
        self.airframe = airframe
        self.slot = {r.index: k for k, r in enumerate(airframe.rotors)}
        self.kd = [r.k_torque for r in airframe.rotors]
        self.battery = Battery(airframe.battery) if airframe.battery is not None else None
        self.noise = Noise(seed + 104729)      # its own stream
        self.uniform = random.Random(seed + 1299709).random    # the link's drops: a stream of their own
        self.dropped = False                   # this step's sensor message lost (a link fault)
        self.delay_line: deque = deque()       # IMU samples waiting out a link's latency
        self.next_t = self.pending[0].at_s if self.pending else math.inf
        self.phase = [0.0] * len(airframe.rotors)   # each rotor's angle (rad), for once-per-revolution
        self.dt_s = 0.004                           # the last step's (s): the latency in steps
        self.min_v = self.battery.state.voltage_v if self.battery else None
        self.started_v = self.min_v
        self.noise_sigma = noise_sigma
        self._derive()

    # -- schedule ----------------------------------------------------------------
    def update(self, sim) -> list[tuple[str, str]]:
        """Start and end the faults due at sim.t (when sim.t + EPS_S reaches next_t); returns
        their events, (kind, text): "fault" or "fault-end"."""
        t = sim.t
        changed = False
        events: list[tuple[str, str]] = []
        for f in [f for f in self.active if f.end_s is not None and t + EPS_S >= f.end_s]:
            self.active.remove(f)
            events.append(self._edge(f, False, sim))
            changed = True
        while self.pending and t + EPS_S >= self.pending[0].at_s:
            f = self.pending.pop(0)
            if f.end_s is not None and t + EPS_S >= f.end_s:
                continue
            self.active.append(f)
            events.append(self._edge(f, True, sim))
            changed = True
        if changed:
            self._derive()
            scale = self.thrust_scale
            sim.set_thrust_scale(scale if any(s != 1.0 for s in scale) else None)
        ends = [f.end_s for f in self.active if f.end_s is not None]
        self.next_t = min([*ends, *(f.at_s for f in self.pending[:1])], default=math.inf)
        return events

    def _edge(self, f: Fault, start: bool, sim) -> tuple[str, str]:
        b = self.battery
        if f.kind == "battery" and b is not None:
            if f.get("cell_failed"):
                b.fail_cell() if start else b.restore_cell()
            else:
                b.lose_capacity(f.get("capacity_lost") if start else 0.0)
        if f.kind == "baro" and start:
            self._baro_t0 = sim.t
            self._baro_hold = None
        return "fault" if start else "fault-end", f"{f.label} at t={sim.t:.2f} s"

    def _derive(self) -> None:
        """What the active faults do, worked out once per change (not per step)."""
        n = len(self.airframe.rotors)
        self.cmd_scale = [1.0] * n           # speed command factors (motor efficiency: thrust e -> speed sqrt e)
        self.stuck: list[float | None] = [None] * n
        self.thrust_scale = [1.0] * n        # propeller thrust loss (K_T scaled)
        self.prop_vib = [0.0] * n            # m/s^2 at the IMU, once per revolution
        self.accel_bias = [0.0, 0.0, 0.0]
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.noise_factor = 1.0
        self.accel_clip = self.gyro_clip = math.inf
        self.imu_vib = 0.0
        self.mag = [0.0, 0.0, 0.0]
        self.baro_drift = 0.0
        self.baro_freeze = False
        self.gps_mode: Fault | None = None
        self.drop = 0.0
        self.latency_s = 0.0
        for f in self.active:
            k = f.kind
            if k in ("motor", "propeller"):
                i = self.slot[f.get("rotor")]
                if k == "motor":
                    if f.get("stop"):
                        self.cmd_scale[i] = 0.0
                    elif f.get("stuck_rad_s") is not None:
                        self.stuck[i] = f.get("stuck_rad_s")
                    else:
                        self.cmd_scale[i] *= math.sqrt(f.get("efficiency"))
                else:
                    self.thrust_scale[i] *= 1.0 - f.get("thrust_loss", 0.0)
                    self.prop_vib[i] += f.get("vibration_m_s2", 0.0)
            elif k == "imu":
                for acc, key in ((self.accel_bias, "accel_bias_m_s2"), (self.gyro_bias, "gyro_bias_rad_s")):
                    for j, v in enumerate(f.get(key, (0.0, 0.0, 0.0))):
                        acc[j] += v
                self.noise_factor *= f.get("noise", 1.0)
                self.accel_clip = min(self.accel_clip, f.get("accel_clip_m_s2", math.inf))
                self.gyro_clip = min(self.gyro_clip, f.get("gyro_clip_rad_s", math.inf))
                self.imu_vib += f.get("vibration_m_s2", 0.0)
            elif k == "mag":
                for j, v in enumerate(f.get("field_frd_ga")):
                    self.mag[j] += v
            elif k == "baro":
                self.baro_drift += f.get("drift_m_s", 0.0)
                self.baro_freeze = self.baro_freeze or bool(f.get("freeze"))
            elif k == "gps":
                self.gps_mode = f
            elif k == "link":
                self.drop = max(self.drop, f.get("drop", 0.0))
                self.latency_s = max(self.latency_s, f.get("latency_s", 0.0))
        self.shape_on = self.battery is not None or any(s != 1.0 for s in self.cmd_scale) or \
            any(s is not None for s in self.stuck)
        self.imu_on = any(self.prop_vib) or any(self.accel_bias) or any(self.gyro_bias) or \
            self.noise_factor != 1.0 or self.accel_clip < math.inf or self.gyro_clip < math.inf or \
            bool(self.imu_vib) or any(self.mag) or bool(self.baro_drift) or self.baro_freeze or \
            bool(self.latency_s)
        if not self.latency_s:
            self.delay_line.clear()
        self.gps_on = self.gps_mode is not None

    # -- the step ------------------------------------------------------------------
    def command(self, u):
        """Rotor speed commands (rad/s) as the motors can follow them: scaled by V / V_full of the
        pack (none when it is dead) and by a motor's fault, or held at a stuck motor's speed."""
        v = self.battery.state.motor_scale if self.battery is not None else 1.0
        out = []
        for c, s, st in zip(u, self.cmd_scale, self.stuck):
            if st is not None:
                out.append(st * v if v else 0.0)
            else:
                c = c * s * v
                out.append(c if c > 0.0 else 0.0)   # also NaN -> stop, as the clamp does
        return out

    def after(self, dt_s: float, w) -> None:
        """After a step with end speeds w (rad/s): the battery's draw, the rotors' angles."""
        b = self.battery
        if b is not None:
            s = b.step(dt_s, shaft_power_w(self.kd, w))
            if s.voltage_v < self.min_v:
                self.min_v = s.voltage_v
        if self.imu_on:
            self.phase = [(p + wk * dt_s) % TWO_PI for p, wk in zip(self.phase, w)]
        self.dropped = bool(self.drop) and self.uniform() < self.drop
        self.dt_s = dt_s

    @property
    def battery_state(self) -> BatteryState | None:
        return self.battery.state if self.battery is not None else None

    # -- samples -------------------------------------------------------------------
    def imu(self, s, t_s: float):
        """The IMU sample with the active IMU, propeller, magnetometer and baro faults."""
        ax, ay, az = s.accel_frd_m_s2
        gx, gy, gz = s.gyro_frd_rad_s
        ab, gb = self.accel_bias, self.gyro_bias
        ax, ay, az = ax + ab[0], ay + ab[1], az + ab[2]
        gx, gy, gz = gx + gb[0], gy + gb[1], gz + gb[2]
        if self.noise_factor != 1.0:
            k = self.noise_factor - 1.0         # more of the sensor's own white noise, drawn apart
            n = self.noise.take(6)
            sa, sg = k * self.noise_sigma[0], k * self.noise_sigma[1]
            ax, ay, az = ax + sa * n[0], ay + sa * n[1], az + sa * n[2]
            gx, gy, gz = gx + sg * n[3], gy + sg * n[4], gz + sg * n[5]
        ph = self.phase
        for k, a in enumerate(self.prop_vib):   # an unbalanced propeller: a force turning with it
            if a:
                ax += a * math.cos(ph[k])
                ay += a * math.sin(ph[k])
        if self.imu_vib:                        # frame vibration at the rotors' mean frequency
            p = sum(ph) / len(ph)
            a = self.imu_vib
            ax, ay, az = ax + a * math.sin(p), ay + a * math.cos(p), az + a * math.sin(2.0 * p)
        ca, cg = self.accel_clip, self.gyro_clip
        if ca < math.inf:
            ax, ay, az = (min(max(v, -ca), ca) for v in (ax, ay, az))
        if cg < math.inf:
            gx, gy, gz = (min(max(v, -cg), cg) for v in (gx, gy, gz))
        t, _, _, (mx, my, mz), p, temp, alt = s
        m = self.mag
        if self.baro_freeze:
            if self._baro_hold is None:
                self._baro_hold = (p, alt)
            p, alt = self._baro_hold
        elif self.baro_drift:
            alt = alt + self.baro_drift * (t_s - self._baro_t0)
            p = isa_pressure_pa(alt) * 0.01
        s = _new(ImuSample, (t, (ax, ay, az), (gx, gy, gz), (mx + m[0], my + m[1], mz + m[2]), p, temp, alt))
        if self.latency_s:                     # a link's latency: the sample of latency_s ago (whole steps)
            q = self.delay_line
            q.append(s)
            n = int(round(self.latency_s / self.dt_s))
            while len(q) > n + 1:
                q.popleft()
            s = q[0]
        return s

    def gps(self, g, geo):
        """The GPS fix of this step (or None) with the active GPS fault: loss (none), a glitch (a
        NED offset, m), jamming (no fix), degraded (eph/epv and the position noise grown)."""
        f = self.gps_mode
        if g is None or f.get("loss"):
            return None
        if f.get("jamming"):
            return g._replace(fix_type=0, satellites=0, eph_m=NO_FIX_EPH_M, epv_m=NO_FIX_EPH_M)
        off = f.get("glitch_ned_m")
        if off is None:
            k = f.get("degraded")
            n = self.noise.take(3)
            eh, ev = g.eph_m * (k - 1.0), g.epv_m * (k - 1.0)
            off = (eh * n[0], eh * n[1], ev * n[2])
            g = g._replace(eph_m=g.eph_m * k, epv_m=g.epv_m * k)
        pn, pe, pd = geo.geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m)
        lat, lon, alt = geo.ned_to_geodetic(pn + off[0], pe + off[1], pd + off[2])
        return g._replace(lat_deg=lat, lon_deg=lon, alt_m=alt)
