"""Any controller's MAVLink face (a router node): HIL_SENSOR in, HIL_ACTUATOR_CONTROLS
out once per sensor message (so lockstep runs are deterministic), with heartbeats,
the parameter protocol, STATUSTEXT and telemetry. The inputs are decoded by the
same codec functions the direct placement uses. `run(url, ...)` is
`xquad-hil controller SPEC --link URL` (and `xquad-hil kk2`).

Outputs go out in the bridge's profile numbering: `controls[index] = rotors[slot]`
for each (output index, airframe slot) of the profile's output map.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from ..hil import codec
from . import wire
from .api import Inputs
from .slot import ControllerFault, Slot

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
ZEROS_16 = [0.0] * 16


class ControllerNode:
    """One controller behind MAVLink. No sockets, no clock.

    HEARTBEAT goes out once a second of controller time while sensors arrive (so a
    lockstep run is deterministic), and from the wall-clock timer when they do not.
    A fault (raise, NaN, wrong rotor count) stops the motors for good: `fault` holds
    it and `on_fault(fault)` is told once.
    """

    def __init__(self, controller, airframe, profile, rate_hz: float | None = None,
                 system_id: int = 1, on_fault=None):
        from ..hil.profiles import map_outputs
        from ..sim.environment import GeoFrame, Home
        self.controller = controller
        self.slot = Slot(controller, len(airframe.rotors), rate_hz or profile.sensor_rate_hz)
        self.pairs = map_outputs(profile, airframe, force=True)
        self.sysid = system_id
        self.geo = GeoFrame(Home())
        self.on_fault = on_fault
        self.fault: ControllerFault | None = None
        self.armed = False
        self.last_hb_t = None            # controller time of the last heartbeat (s)
        self._hb_since_tick = True
        self.next_hb_wall_s = 0.0
        self.t0_us = None
        self.loops = 0
        self._gps = self._frame = self._frame_t = self._ref = self._truth = self._battery = None
        self._n_out = max(16, max(i for i, _ in self.pairs) + 1)
        self._text_id = 0                # the last chunked STATUSTEXT's id

    def _t(self, time_usec: int) -> float:
        """Controller time (s) from the first message: integer us first, so dt is exact."""
        if self.t0_us is None:
            self.t0_us = time_usec
        return (time_usec - self.t0_us) * 1e-6

    # -- parameters -------------------------------------------------------------------
    def params(self) -> list[tuple[str, float]]:
        return self.slot.param_list()

    def set_param(self, name: str, value: float) -> bool:
        return self.slot.set_param(name, value)

    def _param_value(self, name: str):
        plist = self.params()
        names = [n for n, _ in plist]
        i = names.index(name)
        return mavlink.MAVLink_param_value_message(name.encode(), plist[i][1],
                                                   mavlink.MAV_PARAM_TYPE_REAL32, len(plist), i)

    # -- messages ---------------------------------------------------------------------
    def handle(self, msg, link=None) -> list:
        t = msg.get_type()
        if t == "HIL_SENSOR":
            return self._loop(msg)
        if t == "HIL_RC_INPUTS_RAW":
            self._frame, self._frame_t = wire.stick_frame(codec.rc_channels(msg)), self._t(msg.time_usec)
            return []
        if t == "BATTERY_STATUS":
            self._battery = wire.battery_from_wire(codec.battery_status_wire(msg))
            return []
        if t == "HIL_GPS":
            self._gps = wire.gps_from_wire(codec.hil_gps_wire(msg), self.geo)
            return []
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            w = codec.position_target_wire(msg)
            self._ref = wire.reference_from_wire(w) if w is not None else None
            return []
        if t == "ODOMETRY":
            self._t(msg.time_usec)
            self._truth = wire.state_from_wire(codec.odometry_wire(msg))
            return []
        if t == "PARAM_REQUEST_LIST":
            plist = self.params()
            return [mavlink.MAVLink_param_value_message(n.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32,
                                                        len(plist), i) for i, (n, v) in enumerate(plist)]
        if t == "PARAM_REQUEST_READ":
            names = [n for n, _ in self.params()]
            name = msg.param_id if msg.param_index < 0 else \
                names[msg.param_index] if msg.param_index < len(names) else None
            return [self._param_value(name)] if name in names else []
        if t == "PARAM_SET":
            if self.set_param(msg.param_id, msg.param_value):
                return [self._param_value(msg.param_id)]
            return self._text(f"PARAM_SET {msg.param_id}: rejected", mavlink.MAV_SEVERITY_WARNING)
        return []

    def _text(self, text: str, severity=mavlink.MAV_SEVERITY_INFO) -> list:
        """STATUSTEXT carrying the text whole (in chunks when longer than 50 bytes)."""
        self._text_id = self._text_id % 65535 + 1
        return codec.statustexts(severity, text, self._text_id)

    def _loop(self, msg) -> list:
        ts = self._t(msg.time_usec)
        replies = []
        controls = ZEROS_16 if self._n_out == 16 else [0.0] * self._n_out
        if self.fault is None:
            inp = Inputs(ts, wire.imu_from_wire(ts, codec.hil_sensor_wire(msg)), self._gps, self._frame,
                         self._frame_t, self._ref, self._truth if self.slot.truth_fed else None, self._battery)
            self._gps = None
            try:
                cmd = self.slot.call(inp)
            except ControllerFault as e:
                self.fault = e
                self.armed = False
                replies += self._text(f"controller fault: {e}", mavlink.MAV_SEVERITY_CRITICAL)
                if self.on_fault is not None:
                    self.on_fault(e)
            else:
                for m in cmd.messages:
                    replies += self._text(m)
                self.armed = cmd.armed
                controls = [0.0] * self._n_out
                rotors = codec.controls_wire(cmd.rotors)
                for index, slot in self.pairs:
                    controls[index] = rotors[slot]
                if cmd.telemetry is not None:
                    replies += self._telemetry(msg.time_usec, cmd.telemetry)
        if self.last_hb_t is None or ts - self.last_hb_t >= 1.0:
            self.last_hb_t = ts
            self._hb_since_tick = True
            replies.append(self.heartbeat())
        self.loops += 1
        replies.append(mavlink.MAVLink_hil_actuator_controls_message(
            msg.time_usec, controls[:16], (ARMED if self.armed else 0) | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 1))
        return replies

    def _telemetry(self, time_usec: int, tel) -> list:
        arr = getattr(self.controller, "debug_array", None)
        if arr is not None:                   # the board's own DEBUG_FLOAT_ARRAY
            return [mavlink.MAVLink_debug_float_array_message(time_usec, b"KK2", 0, arr(tel))]
        ms = time_usec // 1000 & 0xFFFFFFFF
        return [mavlink.MAVLink_named_value_float_message(ms, k.encode()[:10], float(v)) for k, v in tel.items()]

    def tick(self, now_s: float) -> list:
        """Wall-clock timer: a heartbeat when a second passed without one from controller time."""
        if self._hb_since_tick:
            self._hb_since_tick = False
            self.next_hb_wall_s = now_s + 1.0
            return []
        if now_s < self.next_hb_wall_s:
            return []
        self.next_hb_wall_s = now_s + 1.0
        return [self.heartbeat()]

    def heartbeat(self):
        """Quadrotor, generic autopilot, the armed flag; status active (armed), standby, or
        critical (the controller's own failsafe: a KK-2 after a receiver loss, or a fault)."""
        critical = self.fault is not None or getattr(self.controller, "status", None) == "critical"
        state = mavlink.MAV_STATE_CRITICAL if critical else \
            mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
            (ARMED if self.armed else 0) | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0, state, 3)


def serve(url: str, node, stop=lambda: False, connect_timeout_s: float | None = None, clock=None,
          exit_after_silence_s: float | None = None, status=None, ready=None, what: str = "controller") -> None:
    """Serve one controller node on a link until stopped (or its bridge goes silent)."""
    from ..clock import Clock
    from ..errors import ConnectTimeout
    from ..hil.scheduler import Scheduler
    from ..link import Link, Router, open_port
    clock = clock or Clock()
    link = Link(open_port(url), system_id=1, component_id=1)
    if ready is not None:
        ready(link)
    router = Router()
    router.attach(link, node)
    sched = Scheduler(router, clock, status=(lambda _n, sc, now: status(node, link, now)) if status else None)
    t0 = clock.monotonic()
    heard_msgs, heard_t = 0, t0            # messages seen, and when that count last moved

    def until() -> bool:
        nonlocal heard_msgs, heard_t
        if stop():
            return True
        now = clock.monotonic()
        if connect_timeout_s is not None and not link.rx_msgs and now - t0 > connect_timeout_s:
            raise ConnectTimeout(f"{url}: no bridge talked to the {what} within {connect_timeout_s:g} s")
        if link.rx_msgs != heard_msgs:
            heard_msgs, heard_t = link.rx_msgs, now
        # the bridge that talked to us is gone (killed): do not outlive it
        return exit_after_silence_s is not None and heard_msgs > 0 and now - heard_t > exit_after_silence_s
    try:
        link.send(node.heartbeat())        # say hello first (a udpout peer learns our address)
        sched.serve(until)
    finally:
        link.close()
