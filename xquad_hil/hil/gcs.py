"""The ground-station face: what QGroundControl or a MAVSDK script sees of a flight.

A router node on two links, the controller's and the ground station's, and an
observer of the HIL node's steps. It shows the emulated vehicle as one system
(the vehicle's id, component 1, like an autopilot):
- HEARTBEAT once a wall-clock second (a ground station's link-loss timer runs
  on the wall clock), quadrotor, generic autopilot, the controller's armed flag
  and system status (from the controller's own heartbeats);
- SYS_STATUS, ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, VFR_HUD and
  GPS_RAW_INT from the simulator's truth at the rates of PX4's `normal` stream
  set, which QGroundControl is built around. They are scheduled in simulated
  time, so in lockstep faster than real time they come faster too, and their
  time stamps (time_boot_ms) are simulated time;
- the controller's parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ,
  PARAM_SET are passed to the controller link, PARAM_VALUE comes back) and its
  STATUSTEXT;
- MANUAL_CONTROL (QGroundControl's virtual joystick, or a gamepad through it)
  becomes the pilot's sticks (`ManualControlPilot`); once heard, its silence
  for MANUAL_CONTROL_TIMEOUT_S of wall time stops the receiver frames, which the
  controller treats as signal loss.
Requests no controller of this kind answers (autopilot version, mission list,
arming by command) get a quick answer here, so a ground station does not wait
for time-outs. Like every node it does no I/O and reads no clock.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from . import codec
from .sticks import Sticks, pulses

MANUAL_CONTROL_TIMEOUT_S = 0.5       # wall clock; QGC sends MANUAL_CONTROL at 25 Hz while enabled
HEARTBEAT_PERIOD_S = 1.0             # wall clock
STREAM_PERIODS_S = {                 # simulated time (PX4's `normal` stream set)
    "ATTITUDE": 1 / 20, "GLOBAL_POSITION_INT": 1 / 10, "LOCAL_POSITION_NED": 1 / 10,
    "VFR_HUD": 1 / 4, "GPS_RAW_INT": 1 / 5, "SYS_STATUS": 1.0,
}
EPS_S = 1e-9
HOLD_MAX = 64                        # requests kept while the controller is not up yet

S = mavlink
KK2_SENSORS = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
               | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
CAPABILITIES = S.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | S.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
TO_CONTROLLER = frozenset(("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"))
TO_GCS = frozenset(("PARAM_VALUE", "STATUSTEXT", "COMMAND_ACK"))
ARM_HINT = b"KK-2 arms by rudder: throttle idle, yaw right 1 s"


class GcsFace:
    """The vehicle's face on a ground station's link (see the module docstring)."""

    def __init__(self, system_id: int = 1):
        self.sysid = system_id
        self.fc = self.gcs = None            # controller link, ground-station link (`connect`)
        self.now_s: float | None = None      # wall time of the last timer call
        self.next_heartbeat_s: float | None = None
        self.base_mode = 0                   # from the controller's last heartbeat
        self.system_status = mavlink.MAV_STATE_BOOT
        self.next_t = {k: 0.0 for k in STREAM_PERIODS_S}
        self.queue: list = []                # telemetry made at a step, sent at the next timer call
        self.manual: Sticks | None = None    # the last MANUAL_CONTROL
        self.manual_wall_s: float | None = None
        self.controller_heard = False
        self.held: list = []                 # ground station -> controller before the controller is up
        self.battery = lambda: None          # the simulator's pack (sim.BatteryState) or None: session sets it
        self.counts = {"to_gcs": 0, "to_controller": 0, "manual_control": 0, "telemetry": 0}

    def connect(self, controller_link, gcs_link) -> None:
        self.fc, self.gcs = controller_link, gcs_link

    # -- sticks ---------------------------------------------------------------------
    @property
    def manual_heard(self) -> bool:
        return self.manual_wall_s is not None

    def manual_sticks(self) -> Sticks | None:
        """The ground station's sticks; None once they are MANUAL_CONTROL_TIMEOUT_S old."""
        if self.manual_wall_s is None or (self.now_s or 0.0) - self.manual_wall_s > MANUAL_CONTROL_TIMEOUT_S:
            return None
        return self.manual

    def pilot(self, fallback=None) -> "ManualControlPilot":
        return ManualControlPilot(self, fallback)

    # -- messages -------------------------------------------------------------------
    def handle(self, msg, link) -> list:
        t = msg.get_type()
        if link is self.fc:
            if t == "HEARTBEAT":
                self.base_mode = msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                self.system_status = msg.system_status
                if not self.controller_heard:    # its link knows where to send now
                    self.controller_heard = True
                    held, self.held = self.held, []
                    return held
                return []
            if t in TO_GCS:
                self.counts["to_gcs"] += 1
                return [(self.gcs, msg)]         # repacked: the vehicle's one sequence on this link
            return []
        if link is not self.gcs:
            return []
        if t in TO_CONTROLLER:
            self.counts["to_controller"] += 1
            r = (self.fc, bytes(msg.get_msgbuf()))
            if not self.controller_heard:
                if len(self.held) < HOLD_MAX:
                    self.held.append(r)
                return []
            return [r]
        if t == "MANUAL_CONTROL":
            if msg.target in (0, self.sysid):
                self.manual = Sticks(*codec.sticks_from_manual_control(msg))
                self.manual_wall_s = self.now_s or 0.0
                self.counts["manual_control"] += 1
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, src)
        if t == "MISSION_REQUEST_LIST":           # no missions on this vehicle
            return [mavlink.MAVLink_mission_count_message(src[0], src[1], 0, msg.mission_type)]
        return []

    def _command(self, msg, src) -> list:
        cmd = msg.command
        ack = lambda r: mavlink.MAVLink_command_ack_message(cmd, r, 0, 0, src[0], src[1])  # noqa: E731
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
                cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
            return [ack(mavlink.MAV_RESULT_ACCEPTED), codec.autopilot_version(CAPABILITIES, self.sysid)]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return [ack(mavlink.MAV_RESULT_DENIED),
                    mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, ARM_HINT)]
        return [ack(mavlink.MAV_RESULT_UNSUPPORTED)]

    # -- timer: heartbeat and the telemetry made since the last call ------------------
    def tick(self, now_s: float) -> list:
        self.now_s = now_s
        out, self.queue = self.queue, []
        if self.next_heartbeat_s is None or now_s >= self.next_heartbeat_s:
            self.next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
            out.append((self.gcs, self.heartbeat()))
        return out

    def heartbeat(self):
        return codec.vehicle_heartbeat(self.base_mode | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
                                       self.system_status)

    # -- observer: telemetry from the simulator's truth, in simulated time --------------
    def step(self, sample) -> None:
        tr = sample.truth
        t = tr.t_s
        nt = self.next_t
        due = [k for k, v in nt.items() if t + EPS_S >= v]
        if not due:
            return
        ms = int(round(t * 1000))
        q, gcs = self.queue, self.gcs
        for k in due:
            period = STREAM_PERIODS_S[k]
            nt[k] = nt[k] + period if nt[k] + period > t else t + period   # no catching up
            if k == "ATTITUDE":
                m = codec.attitude(ms, tr)
            elif k == "GLOBAL_POSITION_INT":
                m = codec.global_position_int(ms, tr)
            elif k == "LOCAL_POSITION_NED":
                m = codec.local_position_ned(ms, tr)
            elif k == "VFR_HUD":
                m = codec.vfr_hud(tr, sample.sticks.throttle if sample.sticks is not None else 0.0)
            elif k == "GPS_RAW_INT":
                m = codec.gps_raw_int(int(round(t * 1e6)), tr)
            else:
                rc = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                health = KK2_SENSORS & ~rc if sample.sticks is None else KK2_SENSORS
                b = self.battery()
                m = codec.sys_status(KK2_SENSORS, KK2_SENSORS, health,
                                     codec.battery_wire(b) if b is not None else None)
                if b is not None:                # the pack's own message beside SYS_STATUS, 1 Hz
                    q.append((gcs, codec.battery_status(codec.battery_wire(b))))
            q.append((gcs, m))
        self.counts["telemetry"] += len(due)


class ManualControlPilot:
    """A pilot whose sticks are the ground station's MANUAL_CONTROL.

    Before the first MANUAL_CONTROL the `fallback` pilot flies (a scenario, a
    joystick, or None: receiver silent); from then on the ground station has the
    sticks, and its silence is receiver silence (signal loss on the KK-2)."""

    def __init__(self, face: GcsFace, fallback=None):
        self.face, self.fallback = face, fallback

    def sticks(self, t: float, truth) -> Sticks | None:
        if self.face.manual_heard:
            return self.face.manual_sticks()
        return self.fallback.sticks(t, truth) if self.fallback is not None else None

    pulses = staticmethod(pulses)

    def messages(self, t: float) -> list:
        return self.fallback.messages(t) if self.fallback is not None else []

    def reference(self, t: float):
        ref = getattr(self.fallback, "reference", None)
        return ref(t) if ref is not None else None
