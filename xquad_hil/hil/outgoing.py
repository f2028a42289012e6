"""The outgoing message schedule: what the simulator sends at each sensor step.

HIL_SENSOR every step; HIL_GPS when the GPS model releases a fix; BATTERY_STATUS of a
modelled pack at the profile's battery rate; STATUSTEXT for each fault's start and end
(from the simulator's component: a ground station and the tlog see it); ground truth
(HIL_STATE_QUATERNION) at the interval the controller asked for (SITL only);
pilot sticks at the profile's rate; SYSTEM_TIME when the profile wants it.
With the profile's `feed`, the scenario's reference (SET_POSITION_TARGET_LOCAL_NED)
and the true state (ODOMETRY) go first, every step. Times are simulated seconds.
"""
from __future__ import annotations

from . import codec

EPS_S = 1e-9


class Outgoing:
    def __init__(self, profile, counters):
        self.p = profile
        self.c = counters
        self.state_period_s = 1.0 / profile.state_rate_hz if profile.ground_truth else 0.0
        self.next_state_t = 0.0
        self.next_sticks_t = 0.0
        self.next_time_t = 0.0
        self.next_battery_t = 0.0
        self.texts: list = []             # STATUSTEXT to send with the next sensors
        self.sticks = None                # the last sticks sent (None: receiver silent)

    def set_state_interval(self, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION; False when this profile sends none."""
        if not self.p.ground_truth:
            return False
        if interval_us > 0:
            self.state_period_s = interval_us * 1e-6
        return True

    def messages(self, t: float, time_usec: int, sim, gps, pilot, target_system: int) -> list:
        """gps: the fix to send with this step (GpsSample), or None."""
        p, c = self.p, self.c
        out = []
        if p.feed_reference:                 # before HIL_SENSOR: the loop it triggers uses them
            ref_at = getattr(pilot, "reference", None)
            r = ref_at(t) if ref_at is not None else None
            out.append(codec.position_target(int(t * 1000) & 0xFFFFFFFF, target_system,
                                             codec.reference_wire(r) if r is not None else None))
        if p.feed_truth:
            out.append(codec.odometry(time_usec, codec.state_wire(sim.truth)))
        inj = sim.injection
        if inj is not None and inj.dropped:      # a link fault lost it (real time only: lockstep waits)
            c.fault_drops += 1
        else:
            out.append(codec.hil_sensor(time_usec, sim.imu))
            c.sensor_msgs += 1
        if gps is not None:
            out.append(codec.hil_gps(time_usec, gps))
            c.gps_msgs += 1
        if self.state_period_s and t + EPS_S >= self.next_state_t:
            out.append(codec.hil_state_quaternion(time_usec, sim.truth))
            c.state_msgs += 1
            self.next_state_t += self.state_period_s
        if pilot is not None and p.sticks != "none" and t + EPS_S >= self.next_sticks_t:
            self.next_sticks_t += 1.0 / p.sticks_rate_hz
            s = self.sticks = pilot.sticks(t, sim.truth)
            if s is not None:
                if p.sticks == "hil_rc_inputs_raw":
                    out.append(codec.rc_inputs_raw(time_usec, pilot.pulses(s)))
                else:
                    out.append(codec.manual_control(target_system, s.roll, s.pitch, s.throttle, s.yaw))
            out.extend(pilot.messages(t))
        if p.battery_rate_hz and p.battery_link is None and sim.battery is not None \
                and t + EPS_S >= self.next_battery_t:
            self.next_battery_t += 1.0 / p.battery_rate_hz
            out.append(codec.battery_status(codec.battery_wire(sim.battery)))
        if self.texts:
            out.extend(self.texts)
            self.texts.clear()
        if p.system_time_rate_hz and t + EPS_S >= self.next_time_t:
            self.next_time_t += 1.0 / p.system_time_rate_hz
            out.append(codec.SystemTime(time_usec, int(t * 1000) & 0xFFFFFFFF))
        return out
