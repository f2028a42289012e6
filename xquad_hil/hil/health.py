"""Link health: the handshake stages, timeouts, failsafe, and what a stuck stage means.

Times are simulated seconds (the HIL node's clock), so a lockstep run behaves
the same at any speed. Events are appended to a shared list as (t_s, kind, text).
"""
from __future__ import annotations

from dataclasses import dataclass

STAGES = ("waiting for heartbeat", "heartbeat, no actuators", "actuators, disarmed",
          "armed, all motors zero", "armed")


@dataclass
class Counters:
    """What the HIL node has seen and done; every drop has a counter."""
    sensor_msgs: int = 0
    gps_msgs: int = 0
    state_msgs: int = 0
    actuator_msgs: int = 0          # accepted actuator messages
    exchanges: int = 0              # physics steps
    skipped_steps: int = 0          # real time: sensor steps not sent after a stall (physics caught up)
    nonfinite_controls: int = 0     # actuator messages dropped for NaN/inf in a mapped output
    clamped_controls: int = 0
    surplus_actuators: int = 0      # more than one actuator message for one sensor step (dropped)
    time_backwards: int = 0         # actuator messages whose time_usec went backwards (dropped)
    failsafes: int = 0
    lockstep_timeouts: int = 0
    foreign_msgs: int = 0           # from a system other than the locked-on controller
    bad_packets: int = 0            # ArduPilot's wire: datagrams that are no servo packet (dropped)
    repeated_frames: int = 0        # ArduPilot's wire: a frame sent again (answered again, no step)
    restarts: int = 0               # ArduPilot's wire: its frame count started over
    fault_drops: int = 0            # sensor messages a link fault dropped (sim/injection.py)


class LinkHealth:
    """Controller lock-on, heartbeat and actuator timeouts, failsafe, stage and diagnosis."""

    def __init__(self, profile, events: list, counters: Counters, hint: str = "usb"):
        self.p = profile
        self.events = events
        self.c = counters
        self.hint = hint                        # "sitl", "usb" or "kk2": what the hints assume
        self.controller: tuple[int, int] | None = None   # (system, component) locked on
        self.heartbeat_seen = False
        self.last_heartbeat_t: float | None = None
        self.heartbeat_lost = False
        self.last_actuator_t: float | None = None
        self.first_actuator_t: float | None = None
        self.failsafe = False

    def event(self, t: float, kind: str, text: str) -> None:
        self.events.append((t, kind, text))

    def accept_source(self, src: tuple[int, int]) -> bool:
        """False (and counted) for a message from another system than the controller's."""
        if self.controller is not None and src != self.controller:
            self.c.foreign_msgs += 1
            return False
        return True

    def heartbeat(self, t: float, src: tuple[int, int], msg) -> None:
        if self.controller is None:
            self.controller = src
            self.event(t, "handshake", f"heartbeat from system {src[0]} component {src[1]}, "
                       f"autopilot {msg.autopilot}, type {msg.type}")
        self.heartbeat_seen = True
        self.last_heartbeat_t = t
        self.heartbeat_lost = False

    def actuators(self, t: float, src: tuple[int, int]) -> None:
        if self.controller is None:
            self.controller = src
        if self.first_actuator_t is None:
            self.first_actuator_t = t
        self.last_actuator_t = t
        if self.failsafe:
            self.failsafe = False
            self.event(t, "failsafe", f"actuators back at t={t:.2f} s: failsafe cleared")

    @property
    def started(self) -> bool:
        return self.heartbeat_seen or not self.p.wait_for_heartbeat

    def check_timeouts(self, t: float) -> bool:
        """Failsafe on actuator silence; one report per heartbeat loss. True: just entered failsafe."""
        p = self.p
        entered = False
        if self.last_actuator_t is not None and not self.failsafe and \
                t - self.last_actuator_t > p.actuator_timeout_s:
            entered = self.enter_failsafe(t, f"no actuator message for {p.actuator_timeout_s:.2f} s")
        hb = self.last_heartbeat_t
        if p.heartbeat_timeout_s and hb is not None and not self.heartbeat_lost and \
                t - hb > p.heartbeat_timeout_s:
            self.heartbeat_lost = True
            self.event(t, "handshake", f"no heartbeat for {p.heartbeat_timeout_s:.1f} s at t={t:.2f} s: "
                       f"controller rebooting or link lost?")
        return entered

    def enter_failsafe(self, t: float, why: str) -> bool:
        if self.failsafe:
            return False
        self.failsafe = True
        self.c.failsafes += 1
        self.event(t, "failsafe", f"{why} at t={t:.2f} s: motors stopped")
        return True

    def stage(self, armed: bool, any_motor: bool) -> str:
        if not self.heartbeat_seen:
            return STAGES[0]
        if self.c.actuator_msgs == 0:
            return STAGES[1]
        if not armed:
            return STAGES[2]
        if not any_motor:
            return STAGES[3]
        return STAGES[4]

    def diagnosis(self, stage: str, link_stats: dict | None = None) -> str:
        """What a stage most likely means, for the link and controller in use."""
        ls = link_stats or {}
        h = self.hint
        if stage == STAGES[0]:
            if ls.get("rx_bytes", 0) and not ls.get("rx_msgs", 0):
                return "bytes arrive but no MAVLink 2 frame decodes: wrong baud rate or protocol"
            if h == "sitl":
                return "no PX4 yet: start PX4 SITL (none_iris, autostart 10016); it connects here"
            if h == "kk2":
                return "no KK-2 yet: start `xquad-hil kk2 --link URL` pointing at this link"
            return "nothing on the port: wrong device, MAVLink not on USB, or port held by another program"
        if stage == STAGES[1]:
            if h == "sitl":
                return "heartbeat but no actuators: PX4 still booting, or not a lockstep HIL build"
            if h == "kk2":
                return "heartbeat but no actuators: the KK-2 answers HIL_SENSOR only"
            return "heartbeat but no actuators: set SYS_HITL=1, airframe 1001; link >= 5000 B/s"
        if stage == STAGES[2]:
            if h == "kk2":
                return "disarmed: arm with the rudder gesture (--scenario, --joystick or MANUAL_CONTROL)"
            return "disarmed: arm it from a ground station (safety switch, preflight checks)"
        if stage == STAGES[3]:
            if h == "kk2":
                return "armed, motors at zero: raise the throttle"
            return "armed, motors zero: output functions unset (HIL_ACT_FUNC*), or throttle at zero"
        return "flying"
