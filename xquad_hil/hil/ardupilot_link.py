"""ArduPilot's own MAVLink beside its JSON wire: what `hil --profile ardupilot-sitl` reads and
sets there, on SITL's SERIAL1 (tcp 5762 + 10 x instance; SERIAL0, 5760, is the ground
station's and makes ArduPilot wait for a client before it starts).

- `ArduPilotWatch`: asks for its attitude and position streams, and turns its STATUSTEXT
  into events and its "PreArm: ..." lines into the face's handshake diagnosis (what it
  waits for: GPS, EKF, ...), cleared once SYS_STATUS says it is ready to arm.
- its estimate beside the truth in the recording (`EstimateTap`, source "ardupilot");
- `--ardupilot-params`: PARAM_SET of each value until ArduPilot echoes it;
- the tlog: this link's traffic, since the JSON wire carries no MAVLink.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from . import codec
from ..errors import UserError
from ..link.ports import parse_url

JSON_PORT, SERIAL1_PORT, PORTS_PER_INSTANCE = 9002, 5762, 10
STREAMS_HZ = ((mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0), (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0),
              (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0))
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def mavlink_url(json_url: str) -> str:
    """SERIAL1 of the SITL instance whose JSON wire is `json_url` (-I N: 9002 + 10 N)."""
    u = parse_url(json_url)
    n, rest = divmod(u.port - JSON_PORT, PORTS_PER_INSTANCE)
    if rest or n < 0:
        raise UserError(f"{json_url}: not an ArduPilot SITL JSON port (9002 + 10 x instance): "
                        f"name its MAVLink with --ardupilot-mavlink URL")
    return f"tcpout://127.0.0.1:{SERIAL1_PORT + PORTS_PER_INSTANCE * n}"


class ArduPilotWatch:
    """A router node on ArduPilot's MAVLink link (messages in, requests out; no I/O)."""

    def __init__(self, face):
        self.face = face
        self._texts = codec.TextJoiner()       # ArduPilot's long STATUSTEXT, whole again
        self.target: tuple[int, int] | None = None
        self.ready = False

    def handle(self, msg, link=None) -> list:
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "HEARTBEAT" and self.target is None and src[1] == 1 and \
                msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            self.target = src
            self.face.event("handshake", f"ArduPilot's MAVLink: system {src[0]}, vehicle type {msg.type}")
            return [mavlink.MAVLink_command_long_message(
                *src, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz, 0, 0, 0, 0, 0)
                for mid, hz in STREAMS_HZ]
        if src != self.target:
            return []
        if t == "STATUSTEXT":
            text = self._texts.feed(src, msg)
            if text is None:
                return []
            self.face.event("controller", text)
            if text.startswith("PreArm:") and not self.ready:
                self.face.ardupilot_status = text
        elif t == "SYS_STATUS":
            ready = bool(msg.onboard_control_sensors_health & PREARM_BIT)
            if ready != self.ready:
                self.ready = ready
                self.face.ardupilot_status = None if ready else self.face.ardupilot_status
                self.face.event("controller", "ArduPilot: ready to arm" if ready else
                                "ArduPilot: no longer ready to arm")
        return []


def attach(sess, url: str | None, params=None, report=print):
    """ArduPilot's MAVLink on the session: the watch, the estimate when recording, the
    parameters when given, the tlog. Returns the watch."""
    from .estimate import EstimateTap
    from .px4_params import ParamNode
    link = sess.extra_link(url or mavlink_url(str(sess.link.port.url)))
    link.tap = sess.link.tap
    watch = ArduPilotWatch(sess.node)
    nodes = [watch]
    if sess.recorder is not None:
        nodes.append(EstimateTap(sess.node, sess.recorder.series, source="ardupilot"))
    if params:
        nodes.append(ParamNode(params, report, name="ArduPilot"))
    sess.router.attach(link, *nodes)
    return watch
