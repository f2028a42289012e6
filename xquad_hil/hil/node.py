"""The HIL node: the simulator's side of one session, as a router node.

It turns the controller's messages into rotor commands (`outputs`), keeps the
link's health (`health`) and builds what goes out each step (`outgoing`). It
does no I/O and reads no clock: the scheduler gives it the wall time of its
heartbeat timer and the epoch of its `time_usec`, and decides when it steps.
Simulated time is integer: t = k * dt.
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from . import codec
from .health import STAGES, Counters, LinkHealth
from .outgoing import Outgoing
from .outputs import OutputMap, armed_by_outputs, check_controls, rotor_commands

HIL_ACTUATOR_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
NO_REPLY: tuple = ()
FAULT_EVENTS = {"fault": mavlink.MAV_SEVERITY_WARNING, "fault-end": mavlink.MAV_SEVERITY_NOTICE}
__all__ = ["HilNode", "StepSample", "STAGES", "Counters", "HIL_ACTUATOR_ID"]


class StepSample(NamedTuple):
    """What observers (recorder, statistics, FlightGear) get after each step."""
    truth: object                    # sim.Truth
    imu: object                      # sim.ImuSample
    rotor_cmd_rad_s: tuple
    sticks: object                   # hil.sticks.Sticks or None
    controller_debug: object         # emulated KK-2: rate set-points, P, I, angle estimate (or None)
    counters: Counters
    period_err_s: float              # real time: lateness of this step's tick (0 in lockstep)
    overruns: int
    wall_unix_s: float
    events: list                     # the run's events so far, (t_s, kind, text)


class HilNode:
    """Simulator <-> flight controller over messages."""

    def __init__(self, sim, profile, output_map: OutputMap, *, rate_hz: float | None = None,
                 pilot=None, lockstep: bool = True, hint: str = "usb"):
        self.sim, self.profile, self.map = sim, profile, output_map
        self.dt_us = profile.sensor_dt_us(rate_hz)
        self.dt_s = self.dt_us * 1e-6
        self.epoch_us = 0
        self.k = 0
        self.pilot = pilot
        self.lockstep = lockstep
        self.events: list = []
        self.c = Counters()
        self.health = LinkHealth(profile, self.events, self.c, hint)
        self.out = Outgoing(profile, self.c)
        self.values: dict[int, float] = {}
        self._last_raw = self._last_ctl = None   # the last accepted controls, as sent and checked
        self._cmd_for = None                  # (armed, failsafe) self.cmd was computed for
        self.armed = False
        self.cmd = [0.0] * len(sim.airframe.rotors)
        self.controller_debug = None
        self._texts = codec.TextJoiner()      # a controller's long STATUSTEXT, whole again
        self._speed = sim.airframe.throttle_to_speed
        self._answered_k = -1             # step index the last accepted actuator message answered
        self._last_act_us = -1
        self._sim_events = 0
        self._held_gps = None             # a fix released during skipped steps, not yet sent
        self._text_id = 0                 # the last STATUSTEXT chunk id used
        self.next_heartbeat_s = 0.0

    # -- time ------------------------------------------------------------------
    def start(self, epoch_us: int) -> None:
        """Fix the wall-clock epoch that time_usec counts from (the scheduler's clock)."""
        self.epoch_us = epoch_us

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def time_usec(self) -> int:
        return self.epoch_us + self.k * self.dt_us

    # -- health, for status lines and callers -----------------------------------
    @property
    def started(self) -> bool:
        return self.health.started

    @property
    def failsafe(self) -> bool:
        return self.health.failsafe

    @property
    def controller(self):
        return self.health.controller

    @property
    def stage(self) -> str:
        return self.health.stage(self.armed, any(self.cmd))

    def diagnosis(self, link_stats: dict | None = None) -> str:
        return self.health.diagnosis(self.stage, link_stats)

    @property
    def sticks(self):
        return self.out.sticks

    def event(self, kind: str, text: str) -> None:
        self.events.append((self.t_s, kind, text))

    # -- incoming ----------------------------------------------------------------
    def handle(self, msg, link=None) -> list:
        """Take one message from the controller's link; returns replies for that link."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not self.health.accept_source(src):
            return NO_REPLY
        t = msg.get_type()
        if t == "HIL_ACTUATOR_CONTROLS":
            self._actuators(msg, src)
            return NO_REPLY
        if t == "HEARTBEAT":
            self.health.heartbeat(self.t_s, src, msg)
            if self.map.armed_by_flag and self.armed and not msg.base_mode & codec.MODE_FLAG_SAFETY_ARMED:
                self._set_armed(False)
            return []
        if t == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = mavlink.MAV_RESULT_UNSUPPORTED
            if int(msg.param1) == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and \
                    self.out.set_state_interval(msg.param2):
                ok = mavlink.MAV_RESULT_ACCEPTED
            return [mavlink.MAVLink_command_ack_message(msg.command, ok, 0, 0, src[0], src[1])]
        if t == "DEBUG_FLOAT_ARRAY":
            self.controller_debug = msg.data
        elif t == "STATUSTEXT":
            text = self._texts.feed(src, msg)
            if text is not None:
                self.event("controller", text)
        return []

    def _actuators(self, msg, src) -> None:
        c = self.c
        if msg.time_usec < self._last_act_us or (self.lockstep and msg.time_usec < self.epoch_us):
            c.time_backwards += 1             # before the last answer, or before this run began
            return
        if self.lockstep and (self._answered_k == self.k or
                              (c.actuator_msgs and msg.time_usec < self.time_usec)):
            c.surplus_actuators += 1          # one answer per sensor step (late ones for an earlier
            return                            # step included); the rest change nothing
        raw = msg.controls
        same = raw == self._last_raw          # a controller idle on the ground repeats itself
        if not same:
            ctl = check_controls(raw, self.map)
            if ctl.nonfinite:
                c.nonfinite_controls += 1     # hold the last good controls
                return
            self._last_raw, self._last_ctl = raw, ctl
        ctl = self._last_ctl
        if ctl.clamped:
            c.clamped_controls += ctl.clamped
        self._last_act_us = msg.time_usec
        self._answered_k = self.k
        c.actuator_msgs += 1
        self.health.actuators(self.k * self.dt_s, src)
        self.values = ctl.values
        if self.map.armed_by_flag:
            armed = bool(msg.mode & codec.MODE_FLAG_SAFETY_ARMED)
        else:
            armed = armed_by_outputs(ctl.values, self.map)
        if armed != self.armed:
            self._set_armed(armed)
        if not (same and self._cmd_for == (armed, self.health.failsafe)):
            self._update_commands()           # else: the commands of these outputs already

    def _set_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.event("arm" if armed else "disarm",
                       f"controller {'armed' if armed else 'disarmed'} at t={self.t_s:.2f} s")

    def _update_commands(self) -> None:
        self._cmd_for = (self.armed, self.health.failsafe)     # with self.values
        if not self.armed or self.health.failsafe:
            self.cmd = [0.0] * self.map.n_rotors
        else:
            self.cmd = rotor_commands(self.values, self.map, self._speed)

    def enter_failsafe(self, why: str) -> None:
        if self.health.enter_failsafe(self.t_s, why):
            self._update_commands()

    def unanswered(self, timeout_s: float) -> str:
        """The event text of a lockstep step the controller did not answer."""
        return (f"lockstep: no HIL_ACTUATOR_CONTROLS for HIL_SENSOR time_usec={self.time_usec} "
                f"within {timeout_s:.1f} s (controller stopped, or not answering each sensor step?)")

    @property
    def answered(self) -> int:
        """Accepted actuator messages so far (the scheduler waits for this to move)."""
        return self.c.actuator_msgs

    # -- timers and outgoing -----------------------------------------------------
    def reconnected(self, now_s: float) -> None:
        """A (re)connected peer gets a heartbeat at once."""
        self.next_heartbeat_s = now_s

    def tick(self, now_s: float) -> list:
        """Wall-clock timer: our heartbeat at the profile's rate (HITL boards wait for it)."""
        if now_s < self.next_heartbeat_s:
            return []
        self.next_heartbeat_s = now_s + 1.0 / self.profile.heartbeat_rate_hz
        return [codec.heartbeat()]

    def sensor_messages(self) -> list:
        """Messages for the current time t_k: HIL_SENSOR, and GPS/state/sticks when due."""
        ctl = self.health.controller
        gps, self._held_gps = self.sim.gps or self._held_gps, None
        return self.out.messages(self.t_s, self.time_usec, self.sim, gps, self.pilot, ctl[0] if ctl else 1)

    def step(self) -> None:
        """Advance physics from t_k to t_k+1 with the current commands."""
        self._physics(self.k * self.dt_s, self.dt_s)

    def _physics(self, t_s: float, dt_s: float) -> None:
        """Timeouts at t_s, one physics step of dt_s with the current commands, its events."""
        sim = self.sim
        if self.health.check_timeouts(t_s):
            self._update_commands()
        sim.step(dt_s, self.cmd)
        self.k += 1
        self.c.exchanges += 1
        ev = sim.events
        if len(ev) > self._sim_events:
            for e in ev[self._sim_events:]:
                self.events.append((e.t_s, e.kind, e.text))
                if e.kind in FAULT_EVENTS:
                    self._text_id = self._text_id % 65535 + 1      # a long one goes in chunks
                    self.out.texts += codec.statustexts(FAULT_EVENTS[e.kind], f"{e.kind}: {e.text}", self._text_id)
            self._sim_events = len(ev)

    def skip(self, n: int) -> None:
        """Advance physics n steps whose sensors are never sent (real time, after a stall):
        counted; the newest GPS fix released meanwhile goes out with the next sensor step."""
        for _ in range(n):
            self.step()
            self._held_gps = self.sim.gps or self._held_gps
        self.c.skipped_steps += n

    def sample(self, period_err_s: float, overruns: int, wall_unix_s: float) -> StepSample:
        sim = self.sim
        return StepSample(sim.truth, sim.imu, tuple(self.cmd), self.out.sticks, self.controller_debug,
                          self.c, period_err_s, overruns, wall_unix_s, self.events)
