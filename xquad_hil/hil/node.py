"""The HIL node and its schedulers.

HilNode owns the simulator side of one session: it turns incoming messages
into rotor commands (through the profile's output map) and the simulator's
samples into outgoing messages. It does no I/O of its own and reads no clock:
the scheduler (`run`) decides when it ticks, in real time or in lockstep, and
is the only place that knows wall-clock time.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from . import codec
from .profiles import Profile
from ..sim.simulator import Simulator

HIL_ACTUATOR_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
STAGES = ("waiting for heartbeat", "heartbeat, no actuators", "actuators, disarmed",
          "armed, all motors zero", "armed")


@dataclass
class Counters:
    sensor_msgs: int = 0
    gps_msgs: int = 0
    state_msgs: int = 0
    actuator_msgs: int = 0
    exchanges: int = 0
    nonfinite_controls: int = 0
    clamped_controls: int = 0
    failsafes: int = 0
    lockstep_timeouts: int = 0
    foreign_msgs: int = 0
    overruns: int = 0
    max_overrun_s: float = 0.0
    period_err_s: list = field(default_factory=list)


class HilNode:
    """Simulator <-> flight controller over messages; no sockets, no clocks."""

    def __init__(self, sim: Simulator, profile: Profile, pairs: list[tuple[int, int]], *,
                 rate_hz: float | None = None, epoch_us: int | None = None, pilot=None,
                 recorder=None, events=None):
        self.sim, self.profile, self.pairs = sim, profile, pairs
        self.dt_us = profile.sensor_dt_us(rate_hz)
        self.dt_s = self.dt_us * 1e-6
        self.epoch_us = int(time.time() * 1e6) if epoch_us is None else epoch_us
        self.k = 0                                  # sensor step index: t = k * dt
        self.pilot = pilot
        self.observers = [recorder] if recorder is not None else []   # .step(node) after each step
        self.events = events if events is not None else []
        self.c = Counters()
        self.controls = [0.0] * 16
        self.armed = False
        self.controller: tuple[int, int] | None = None   # (sysid, compid) locked on
        self.autopilot = None
        self.heartbeat_seen = False
        self.last_heartbeat_t = None
        self.heartbeat_lost = False
        self.last_actuator_t = None                  # sim time of the last actuator message
        self.failsafe = False
        self.state_period_s = 1.0 / profile.state_rate_hz if profile.ground_truth else 0.0
        self.next_state_t = 0.0
        self.next_sticks_t = 0.0
        self.next_time_t = 0.0
        n = len(sim.airframe.rotors)
        self.cmd = [0.0] * n
        span = profile.output_max - profile.output_min
        self._scale = (profile.output_min, profile.output_max, span)
        self._speed = sim.airframe.throttle_to_speed
        self._outs = [o for o, _ in pairs]
        self._armed_by_flag = profile.armed_from == "mode_flag_128"
        self.defer_observers = False        # the scheduler runs observers off the critical path
        self._observe_pending = False
        self.sticks = None          # last pilot sticks (roll, pitch, throttle, yaw, aux)
        self._sim_events = 0
        self.controller_debug = None   # emulated KK-2: rate set-points, P, I, angle estimate

    # -- time ------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def time_usec(self) -> int:
        return self.epoch_us + self.k * self.dt_us

    @property
    def started(self) -> bool:
        return self.heartbeat_seen or not self.profile.wait_for_heartbeat

    @property
    def stage(self) -> str:
        if not self.heartbeat_seen:
            return STAGES[0]
        if self.c.actuator_msgs == 0:
            return STAGES[1]
        if not self.armed:
            return STAGES[2]
        if not any(self.cmd):
            return STAGES[3]
        return STAGES[4]

    def diagnosis(self, link_stats: dict | None = None) -> str:
        """What the current stage most likely means (HIL_CONTRACT.md, what goes wrong)."""
        st = self.stage
        ls = link_stats or {}
        if st == STAGES[0]:
            if ls.get("rx_bytes", 0) and not ls.get("rx_msgs", 0):
                return ("bytes arrive but no MAVLink frame decodes: wrong baud rate, or not MAVLink 2"
                        " on this port")
            return ("nothing from the controller: wrong port or URL, the board's USB MAVLink instance "
                    "not started (PX4 waits for a heartbeat: is this program's heartbeat reaching it?), "
                    "or another program holds the port")
        if st == STAGES[1]:
            return ("heartbeat but no HIL_ACTUATOR_CONTROLS: HIL not enabled (SYS_HITL=1, airframe 1001 "
                    "'HIL Quadcopter X'), or the link is slower than 5000 B/s (a 57600-baud radio)")
        if st == STAGES[2]:
            return "actuators arrive, controller disarmed: arm it (ground station, safety switch, checks)"
        if st == STAGES[3]:
            return ("armed but all motors zero: output functions unset (HIL_ACT_FUNC*/PWM_MAIN_FUNC*), "
                    "or throttle at zero")
        return "flying"

    def event(self, kind: str, text: str) -> None:
        self.events.append((self.t_s, kind, text))

    # -- incoming ----------------------------------------------------------------
    def handle(self, msg) -> list:
        """Take one incoming message; returns messages to send in answer."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        t = msg.get_type()
        if self.controller is not None and src != self.controller:
            self.c.foreign_msgs += 1
            return []
        if t == "HEARTBEAT":
            if self.controller is None:
                self.controller = src
                self.autopilot = msg.autopilot
                self.event("handshake", f"heartbeat from system {src[0]} component {src[1]}, "
                           f"autopilot {msg.autopilot}, type {msg.type}")
            self.heartbeat_seen = True
            self.last_heartbeat_t = self.t_s
            self.heartbeat_lost = False
            if self._armed_by_flag and not msg.base_mode & codec.MODE_FLAG_SAFETY_ARMED and self.armed:
                self._set_armed(False)
            return []
        if t == "HIL_ACTUATOR_CONTROLS":
            if self.controller is None:
                self.controller = src
            self._actuators(msg)
            return []
        if t == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = mavlink.MAV_RESULT_UNSUPPORTED
            if int(msg.param1) == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and self.profile.ground_truth:
                if msg.param2 > 0:
                    self.state_period_s = msg.param2 * 1e-6
                ok = mavlink.MAV_RESULT_ACCEPTED
            return [mavlink.MAVLink_command_ack_message(msg.command, ok, 0, 0, src[0], src[1])]
        if t == "DEBUG_FLOAT_ARRAY":
            self.controller_debug = msg.data
            return []
        if t == "STATUSTEXT":
            self.event("controller", msg.text)
        return []

    def _set_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.event("arm" if armed else "disarm", f"controller {'armed' if armed else 'disarmed'}"
                       f" at t={self.t_s:.2f} s")

    def _actuators(self, msg) -> None:
        c = self.c
        c.actuator_msgs += 1
        self.last_actuator_t = self.t_s
        if self.failsafe:
            self.failsafe = False
            self.event("failsafe", f"actuators back at t={self.t_s:.2f} s: failsafe cleared")
        lo, hi, span = self._scale
        if self._armed_by_flag:
            self._set_armed(bool(msg.mode & codec.MODE_FLAG_SAFETY_ARMED))
        controls, mc = self.controls, msg.controls
        for k in self._outs:                # only outputs that drive a rotor can reach the state
            v = mc[k]
            if not math.isfinite(v):
                c.nonfinite_controls += 1
                v = 0.0
            elif v < lo or v > hi:
                c.clamped_controls += 1
                v = lo if v < lo else hi
            controls[k] = v
        if not self._armed_by_flag:
            self._set_armed(any(controls[k] > lo for k in self._outs))
        self._update_commands()

    def _update_commands(self) -> None:
        cmd = self.cmd
        if not self.armed or self.failsafe:
            for k in range(len(cmd)):
                cmd[k] = 0.0
            return
        lo, _, span = self._scale
        f = self._speed
        for out, slot in self.pairs:
            u = (self.controls[out] - lo) / span
            cmd[slot] = f(u) if u > 0.0 else 0.0

    def check_timeouts(self) -> None:
        """Failsafe: controller silent longer than the profile allows (sim time)."""
        p = self.profile
        if self.last_actuator_t is not None and not self.failsafe and \
                self.t_s - self.last_actuator_t > p.actuator_timeout_s:
            self.enter_failsafe(f"no actuator message for {p.actuator_timeout_s:.2f} s")
        hb = self.last_heartbeat_t
        if p.heartbeat_timeout_s and hb is not None and not self.heartbeat_lost and \
                self.t_s - hb > p.heartbeat_timeout_s:
            self.heartbeat_lost = True          # reported once; cleared by the next heartbeat
            self.event("handshake", f"no heartbeat for {p.heartbeat_timeout_s:.1f} s at t={self.t_s:.2f} s: "
                       f"controller rebooting or link lost?")

    def enter_failsafe(self, why: str) -> None:
        if not self.failsafe:
            self.failsafe = True
            self.c.failsafes += 1
            self.event("failsafe", f"{why} at t={self.t_s:.2f} s: motors stopped")
            self._update_commands()

    # -- outgoing ----------------------------------------------------------------
    def sensor_messages(self) -> list:
        """Messages for the current time t_k: HIL_SENSOR, and GPS/state/sticks when due."""
        sim, p, t, tu = self.sim, self.profile, self.t_s, self.time_usec
        out = [codec.hil_sensor(tu, sim.imu)]
        self.c.sensor_msgs += 1
        if sim.gps is not None:
            out.append(codec.hil_gps(tu, sim.gps))
            self.c.gps_msgs += 1
        if self.state_period_s and t + 1e-9 >= self.next_state_t:
            out.append(codec.hil_state_quaternion(tu, sim))
            self.c.state_msgs += 1
            self.next_state_t += self.state_period_s
        if self.pilot is not None and p.sticks != "none" and t + 1e-9 >= self.next_sticks_t:
            self.next_sticks_t += 1.0 / p.sticks_rate_hz
            s = self.pilot.sticks(t, sim)
            self.sticks = s
            if s is not None:
                if p.sticks == "hil_rc_inputs_raw":
                    out.append(codec.rc_inputs_raw(tu, self.pilot.pulses(s)))
                else:
                    tgt = self.controller[0] if self.controller else 1
                    out.append(codec.manual_control(tgt, s.roll, s.pitch, s.throttle, s.yaw))
            out.extend(self.pilot.messages(t))
        if p.system_time_rate_hz and t + 1e-9 >= self.next_time_t:
            self.next_time_t += 1.0 / p.system_time_rate_hz
            out.append(codec.SystemTime(tu, int(t * 1000) & 0xFFFFFFFF))
        return out

    def step(self) -> None:
        """Advance physics from t_k to t_k+1 with the current commands."""
        self.check_timeouts()
        self.sim.step(self.dt_s, self.cmd)
        self.k += 1
        self.c.exchanges += 1
        ev = self.sim.events
        if len(ev) > self._sim_events:
            for e in ev[self._sim_events:]:
                self.events.append((e.t_s, e.kind, e.text))
            self._sim_events = len(ev)
        if self.defer_observers:
            self._observe_pending = True
        else:
            for o in self.observers:
                o.step(self)

    def observe(self) -> None:
        """Run the observers (recorder, stats) for the last step, if the scheduler deferred them."""
        if self._observe_pending:
            self._observe_pending = False
            for o in self.observers:
                o.step(self)


class Scheduler:
    """Runs a HilNode on a Link: lockstep or real time, paced by `speed` (None = max)."""

    def __init__(self, link, node: HilNode, *, lockstep: bool, speed: float | None = 1.0,
                 status=None, spin_s: float = 0.01, boot_wait_s: float = 0.02, gcs=None):
        self.link, self.node, self.lockstep = link, node, lockstep
        self.gcs = gcs                     # Link to a ground station: the controller's other traffic
        self.speed = speed
        self.status = status               # callable(node, scheduler) once a second
        self.spin_s = spin_s
        self.boot_wait_s = boot_wait_s
        self.next_heartbeat = 0.0
        self.next_status = 0.0
        self.stop = False
        self.t_wall0 = None
        self._port_gen = 0
        self._port_lost = False
        self._disengaged_at = 0

    def _service(self, now: float) -> None:
        node, link = self.node, self.link
        lost = getattr(link.port, "lost", False)
        if lost != self._port_lost:
            self._port_lost = lost
            node.event("link", f"{link.port.url}: device lost, retrying (the simulation keeps its state)"
                       if lost else f"{link.port.url}: device back")
        gen = getattr(link.port, "accepts", 0) + getattr(link.port, "reopens", 0)
        if gen != self._port_gen:          # a (re)connected peer gets a heartbeat at once
            self._port_gen = gen
            self.next_heartbeat = now
        if now >= self.next_heartbeat:
            link.send(codec.heartbeat())
            self.next_heartbeat = now + 1.0 / node.profile.heartbeat_rate_hz
        if self.gcs is not None:           # ground station -> controller, raw (its own ids)
            for m in self.gcs.poll():
                link.send_raw(bytes(m.get_msgbuf()))
        if self.status is not None and now >= self.next_status:
            self.status(node, self)
            self.next_status = now + 1.0

    def _pump(self) -> int:
        n = 0
        gcs = self.gcs
        for m in self.link.poll():
            for reply in self.node.handle(m):
                self.link.send(reply)
            if gcs is not None and m.get_msgId() != HIL_ACTUATOR_ID:   # controller -> ground station
                gcs.send_raw(bytes(m.get_msgbuf()))
            n += 1
        return n

    def wait_handshake(self, timeout_s: float | None = None) -> bool:
        """Send heartbeats and read until the controller's first heartbeat (if the profile waits)."""
        t0 = time.monotonic()
        while not self.node.started and not self.stop:
            now = time.monotonic()
            self._service(now)
            self._pump()
            if timeout_s is not None and now - t0 > timeout_s:
                return False
            if not self.node.started:
                self.link.wait(0.02)
        return self.node.started

    def run(self, duration_s: float | None = None, handshake_timeout_s: float | None = None) -> None:
        node = self.node
        if not self.wait_handshake(handshake_timeout_s):
            return
        node.defer_observers = True
        try:
            self._loop(duration_s)
        finally:
            node.observe()
            node.defer_observers = False

    def _loop(self, duration_s: float | None) -> None:
        node = self.node
        self.t_wall0 = time.monotonic()
        step_wall = node.dt_s / self.speed if self.speed else 0.0
        next_tick = self.t_wall0
        errs = node.c.period_err_s
        while not self.stop and (duration_s is None or node.t_s < duration_s - 1e-9):
            now = time.monotonic()
            self._service(now)
            if not self.lockstep and step_wall:
                now = self._sleep_until(next_tick)
                err = now - next_tick
                if len(errs) < 2_000_000:
                    errs.append(err)
                if err > step_wall:
                    node.c.overruns += 1
                    node.c.max_overrun_s = max(node.c.max_overrun_s, err)
                    if err > 10 * step_wall:          # fell far behind: do not try to catch up
                        next_tick = now
                next_tick += step_wall
            self._pump()
            sent_acts = node.c.actuator_msgs
            for m in node.sensor_messages():
                self.link.send(m)
            node.observe()             # log the last step while the controller computes
            if self.lockstep:
                # Before the first answer (controller booting) wait only briefly per step,
                # so the step the first answer lands on does not depend on wall timing.
                self._wait_actuator(sent_acts, None if self.engaged else self.boot_wait_s)
            else:
                self._pump()
            node.step()
            if self.lockstep and step_wall:
                target = self.t_wall0 + node.t_s / self.speed
                self._sleep_until(target)

    @property
    def engaged(self) -> bool:
        """Lockstep proper: the controller answers every step (until a timeout)."""
        return self.node.c.actuator_msgs > self._disengaged_at

    @engaged.setter
    def engaged(self, v: bool) -> None:
        self._disengaged_at = -1 if v else self.node.c.actuator_msgs

    def _wait_actuator(self, before: int, grace_s: float | None = None) -> None:
        """Wait for an actuator message after `before`; grace_s: quiet short wait (boot)."""
        node, link = self.node, self.link
        t0 = time.monotonic()
        deadline = t0 + (grace_s if grace_s is not None else node.profile.lockstep_timeout_s)
        spin_until = t0 + self.spin_s
        while node.c.actuator_msgs == before:
            if self._pump():
                continue
            if node.c.actuator_msgs != before:
                break
            now = time.monotonic()
            if now > deadline:
                if grace_s is not None:
                    return
                node.c.lockstep_timeouts += 1
                self.engaged = False
                node.enter_failsafe(f"no answer in lockstep for {node.profile.lockstep_timeout_s:.1f} s")
                node.event("lockstep", f"lockstep: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR "
                           f"time_usec={node.time_usec} within {node.profile.lockstep_timeout_s:.1f} s "
                           f"(controller stopped, or not answering each sensor step?)")
                return
            if now > spin_until:
                link.wait(min(0.002, deadline - now))

    @staticmethod
    def _sleep_until(t: float) -> float:
        """Sleep-then-spin: coarse sleep to 1 ms before, then spin to the deadline."""
        now = time.monotonic()
        if t - now > 0.0015:
            time.sleep(t - now - 0.001)
        while True:
            now = time.monotonic()
            if now >= t:
                return now
