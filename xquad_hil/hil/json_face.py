"""ArduPilot's face: the simulator side of its JSON SITL wire, on the same scheduler as
the MAVLink HIL node.

ArduPilot drives the loop: each frame it sends its servo outputs and blocks until one
state line answers. In the scheduler's lockstep step that is the controller's answer
(a new frame), one physics step of 1 / frame_rate seconds with those outputs, and the
state after it going back as the next step's "sensors". A frame sent again (ArduPilot
resends after 1 s without an answer) gets the same line again, without a step.
The line's timestamp counts from the first frame of the ArduPilot being served: ArduPilot
sets its frame rate to 1 / (timestamp step) when that is below 0.1 s, so a first step of
our whole boot wait (say 60 ms) would pin it at 16 Hz, the step following it ever after.

`JsonLink` moves datagrams (servo packets in, with their sender; lines out to the
sender being answered); `JsonFace` decides which sender it serves, keeps frames,
restarts and drops counted, and builds the line through `json_codec`.
"""
from __future__ import annotations

from typing import NamedTuple

from . import json_codec
from .health import STAGES
from .node import NO_REPLY, HilNode
from .outputs import armed_by_outputs, check_controls

MIN_DT_US, MAX_DT_US = 50, 99_000     # ArduPilot's clock advances only for steps below 0.1 s
JSON_STAGES = ("waiting for servo packets", STAGES[2], STAGES[4])


class Received(NamedTuple):
    """One datagram: a servo packet, or why it is not one."""
    src: tuple                     # (host, port) of the sender
    packet: json_codec.ServoPacket | None
    error: json_codec.BadPacket | None


class JsonLink:
    """The JSON wire over a bound UDP port (udpin). `poll()` never blocks."""

    def __init__(self, port):
        self.port = port
        self.peer = None           # where lines go: the sender the face serves
        self.tap = None            # no MAVLink here: the tlog taps ArduPilot's MAVLink link
        self.rx_msgs = self.tx_msgs = self.bad_frames = 0

    def poll(self) -> list:
        out = []
        for data, src in self.port.datagrams():
            try:
                out.append(Received(src, json_codec.parse_servo(data), None))
                self.rx_msgs += 1
            except json_codec.BadPacket as e:
                self.bad_frames += 1
                out.append(Received(src, None, e))
        return out

    def send_all(self, lines) -> None:
        for line in lines:
            self.send(line)

    def send(self, line: bytes) -> None:
        if self.peer is None:
            self.port.tx_dropped += 1
            return
        self.port.send_to(line, self.peer)
        self.tx_msgs += 1

    def stats(self) -> dict:
        p = self.port
        return {"rx_msgs": self.rx_msgs, "tx_msgs": self.tx_msgs, "bad_frames": self.bad_frames,
                "bad_signatures": 0, "rx_bytes": p.rx_bytes, "tx_bytes": p.tx_bytes,
                "tx_dropped": p.tx_dropped}

    @property
    def pending(self) -> bool:
        return False

    def close(self) -> None:
        self.port.close()


class JsonFace(HilNode):
    """Simulator <-> ArduPilot over its JSON wire. Simulated time is integer microseconds,
    advanced by each frame's step (1 / frame_rate, as ArduPilot asks)."""

    def __init__(self, sim, profile, output_map, *, rate_hz: float | None = None, pilot=None,
                 lockstep: bool = True, hint: str = "ardupilot"):
        super().__init__(sim, profile, output_map, rate_hz=rate_hz, pilot=pilot, lockstep=lockstep,
                         hint=hint)
        self.t_us = 0
        self.stamp0_us = 0                   # t_us when the ArduPilot served now sent its first frame
        self.peer = None
        self.frame: int | None = None        # count of the last frame taken
        self.frame_dt_us = self.dt_us        # its step
        self.frame_rate_hz = 0
        self.channels = 0
        self.stepped = True                  # the last frame taken has had its step
        self.reply: bytes | None = None      # the line that answered it
        self.reply_due = False
        self.ardupilot_status: str | None = None   # what ArduPilot's MAVLink says it waits for
        self._reported: set = set()

    # -- time: accumulated, since the step follows the frame rate -----------------
    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def time_usec(self) -> int:
        return self.epoch_us + self.t_us

    # -- incoming ------------------------------------------------------------------
    def _once(self, key, kind: str, text: str) -> None:
        if key not in self._reported:
            self._reported.add(key)
            self.event(kind, text)

    def handle(self, rx: Received, link=None) -> list:
        c = self.c
        if rx.packet is None:
            c.bad_packets += 1
            self._once(("bad", rx.error.kind), "json",
                       f"dropped a datagram from {rx.src[0]}:{rx.src[1]} that is no servo packet: "
                       f"{rx.error} (counted as bad_packets)")
            return NO_REPLY
        pkt, src = rx.packet, rx.src
        if src != self.peer:
            if self.peer is not None and not self.health.failsafe:
                c.foreign_msgs += 1
                self._once(("foreign", src), "json",
                           f"servo packets from a second sender {src[0]}:{src[1]} dropped: one "
                           f"ArduPilot per port (give each instance its own -I)")
                return NO_REPLY
            self._adopt(src, pkt, link)
        fc = pkt.frame_count
        if self.frame is not None and fc <= self.frame:
            if fc == self.frame:
                c.repeated_frames += 1
                # answered already: the answer again (it was lost); not yet: it is coming
                return [self.reply] if self.stepped and self.reply is not None else NO_REPLY
            c.restarts += 1
            self.stamp0_us = self.t_us
            self.event("restart", f"ArduPilot's frame count went back from {self.frame} to {fc} at "
                       f"t={self.t_s:.2f} s: ArduPilot restarted; the simulation keeps its state")
        self._take(pkt)
        return NO_REPLY

    def _adopt(self, src, pkt, link) -> None:
        if self.peer is None:
            self.event("handshake", f"servo packets from {src[0]}:{src[1]}: {len(pkt.pwm_us)} channels, "
                       f"frame rate {pkt.frame_rate_hz} Hz, frame {pkt.frame_count}")
        else:
            self.c.restarts += 1
            self.event("restart", f"servo packets now from {src[0]}:{src[1]} (frame {pkt.frame_count}) "
                       f"after {self.peer[0]}:{self.peer[1]} went silent: ArduPilot restarted?")
            self.frame = None
        self.peer = src
        self.stamp0_us = self.t_us
        if link is not None:
            link.peer = src

    def _take(self, pkt) -> None:
        """A new frame: its outputs become the rotor commands of the coming step."""
        c = self.c
        ctl = check_controls(pkt.pwm_us, self.map)
        if ctl.clamped:
            c.clamped_controls += ctl.clamped
        if not self.stepped:
            c.surplus_actuators += 1         # a newer frame before the last had its step: take it
        else:
            c.actuator_msgs += 1
            self.health.actuators(self.t_s, self.peer)
        self.frame, self.stepped = pkt.frame_count, False
        rate = pkt.frame_rate_hz
        if rate != self.frame_rate_hz:
            self.frame_rate_hz, self.channels = rate, len(pkt.pwm_us)
            dt = round(1e6 / rate) if rate > 0 else self.dt_us
            self.frame_dt_us = min(MAX_DT_US, max(MIN_DT_US, dt))
        self.values = ctl.values
        armed = armed_by_outputs(ctl.values, self.map)
        if armed != self.armed:
            self._set_armed(armed)
        self._update_commands()

    # -- outgoing and stepping -----------------------------------------------------
    def tick(self, now_s: float) -> list:
        return NO_REPLY                      # no heartbeat on this wire

    def sensor_messages(self) -> list:
        """The line answering the frame just stepped, once; nothing while none is due."""
        if not self.reply_due:
            return NO_REPLY
        self.reply_due = False
        self.c.sensor_msgs += 1
        return [self.reply]

    def step(self) -> None:
        """One physics step: the frame's 1 / frame_rate with its outputs, or the nominal step
        while no frame waits (ArduPilot not yet started, or gone); then the answer."""
        answering = not self.stepped
        dt_us = self.frame_dt_us if answering else self.dt_us
        self._physics(self.t_s, dt_us * 1e-6)
        self.t_us += dt_us
        if answering:
            self.stepped = True
            tr = self.sim.truth       # ideal IMU: ArduPilot's SITL adds its own sensor noise (SIM_ACC*_RND, ...)
            self.reply = json_codec.state_line(
                (self.t_us - self.stamp0_us) * 1e-6, tr.omega_frd_rad_s, tr.specific_force_frd_m_s2,
                tr.pos_ned_m, tr.vel_ned_m_s, tr.q_ned_frd, json_codec.rangefinder_m(tr.pos_ned_m, tr.q_ned_frd))
            self.reply_due = True

    def unanswered(self, timeout_s: float) -> str:
        return (f"lockstep: no servo packet after frame {self.frame} within {timeout_s:.1f} s "
                f"(ArduPilot stopped or restarting? the simulation goes on, motors stopped)")

    # -- handshake stages ------------------------------------------------------------
    @property
    def stage(self) -> str:
        if self.peer is None:
            return JSON_STAGES[0]
        return JSON_STAGES[2] if self.armed else JSON_STAGES[1]

    def diagnosis(self, link_stats: dict | None = None) -> str:
        stage = self.stage
        if stage == JSON_STAGES[0]:
            if self.c.bad_packets:
                return (f"{self.c.bad_packets} datagrams here but no servo packet: not ArduPilot's "
                        f"JSON wire (its magic is 18458 or 29569)")
            return ("no servo packets: start arducopter --model JSON:127.0.0.1 -I N (it sends to "
                    "udp 9002 + 10 N), then connect a ground station to its tcp 5760 + 10 N: "
                    "it waits for one before its first packet")
        if stage == JSON_STAGES[1]:
            if self.ardupilot_status:
                return f"ArduPilot is not ready to arm: {self.ardupilot_status}"
            return ("servo packets, motors at minimum: arm from the ground station (GUIDED, "
                    "arm throttle); ArduPilot's PreArm messages say what it waits for (GPS, EKF)")
        return "flying"
