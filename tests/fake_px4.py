"""A small flight controller that behaves as docs/hil-contract.md describes PX4 SITL.

Heartbeat first plus SET_MESSAGE_INTERVAL(115, 5000 us); the first 12
HIL_SENSOR messages unanswered (boot); then exactly one HIL_ACTUATOR_CONTROLS
per HIL_SENSOR with the same time_usec, mode 129 armed / 1 disarmed, flags 1,
PX4 quad-X order (0 front-right, 1 rear-left, 2 front-left, 3 rear-right).
"""
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.link import Link, open_port
from xquad_hil.session import SessionConfig, build_session


class FakePx4(threading.Thread):
    def __init__(self, url, controls=(0.6, 0.0, 0.0, 0.0), armed=True, boot_unanswered=12,
                 max_sensors=None, send_heartbeat=True, answer=True, system_id=1, pause=None,
                 foreign_every=0, signing_key=None, port=None, mode=None, hostile=None):
        super().__init__(daemon=True)
        self.url, self.controls, self.armed = url, list(controls), armed
        self.boot_unanswered, self.max_sensors = boot_unanswered, max_sensors
        self.send_heartbeat, self.answer, self.system_id = send_heartbeat, answer, system_id
        self.sensors, self.gps, self.states, self.heartbeats, self.other = [], [], [], [], []
        self.recv_wall = []
        self.acks = []
        self.stop = False
        self.error = None
        self.pause = pause                  # (first, last) sensor numbers left unanswered
        self.foreign_every = foreign_every  # also send a heartbeat from system 42 every N sensors
        self.signing_key = signing_key
        self.given_port = port
        self.mode = mode                    # force the mode byte (e.g. 1 with non-zero controls)
        # a hostile controller: "flood" (9 more actuator messages per answer, other controls),
        # "backwards" (each answer preceded by one with time_usec 1 s back, other controls)
        self.hostile = hostile

    def run(self):
        try:
            self._run()
        except Exception as e:          # surfaced by the test
            self.error = e

    def _run(self):
        port = self.given_port
        for _ in range(0 if port is not None else 400):
            port = open_port(self.url)
            if port.connected or not self.url.startswith("tcpout"):
                break
            port.close()
            time.sleep(0.01)
        link = Link(port, system_id=self.system_id, component_id=1, signing_key=self.signing_key)
        foreign = mavlink.MAVLink(_Raw(port), srcSystem=42, srcComponent=1)
        if self.url.startswith("udpin"):
            while not self.stop and not port.connected:     # PX4 -u waits for the simulator first
                link.poll()
                link.wait(0.01)
        if self.send_heartbeat:
            link.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3))
        link.send(mavlink.MAVLink_command_long_message(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))
        while not self.stop:
            msgs = link.poll()
            if not msgs:
                link.wait(0.01)
                continue
            for m in msgs:
                t = m.get_type()
                if t == "HIL_SENSOR":
                    self.sensors.append(m)
                    self.recv_wall.append(time.monotonic())
                    n = len(self.sensors)
                    paused = self.pause is not None and self.pause[0] <= n <= self.pause[1]
                    if self.foreign_every and n % self.foreign_every == 0:
                        foreign.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
                    if self.answer and n > self.boot_unanswered and not paused:
                        c = (list(self.controls) + [0.0] * 16)[:16] if self.armed else [0.0] * 16
                        mode = self.mode if self.mode is not None else 129 if self.armed else 1
                        other = [0.95, 0.1, 0.95, 0.1] + [0.0] * 12
                        if self.hostile == "backwards":
                            link.send(mavlink.MAVLink_hil_actuator_controls_message(
                                m.time_usec - 1_000_000, other, 129, 1))
                        link.send(mavlink.MAVLink_hil_actuator_controls_message(m.time_usec, c, mode, 1))
                        if self.hostile == "flood":
                            for _ in range(9):
                                link.send(mavlink.MAVLink_hil_actuator_controls_message(
                                    m.time_usec, other, 129, 1))
                    if self.max_sensors and n >= self.max_sensors:
                        self.stop = True
                elif t == "HIL_GPS":
                    self.gps.append(m)
                elif t == "HIL_STATE_QUATERNION":
                    self.states.append(m)
                elif t == "HEARTBEAT":
                    self.heartbeats.append(m)
                elif t == "COMMAND_ACK":
                    self.acks.append(m)
                else:
                    self.other.append(m)
        link.close()


class _Raw:
    def __init__(self, port):
        self.port = port

    def write(self, buf):
        self.port.write(bytes(buf))


HANDSHAKE_S = 5.0       # tests give a controller this long to answer


def run_until_timeout(sess, duration_s: float) -> bool:
    """Run a session; True if it ended by --connect-timeout (no controller answered)."""
    from xquad_hil.errors import ConnectTimeout
    try:
        sess.scheduler.run(duration_s=duration_s)
    except ConnectTimeout:
        return True
    return False


def free_port(kind=socket.SOCK_STREAM):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def fly(bridge_url, fc_url, logdir, profile="px4-sitl", duration=3.0, lockstep=True, speed=None,
        fc_kw=None, seed=0, port=None, connect_s=HANDSHAKE_S, observers=()):
    sess = build_session(SessionConfig(profile, link_url=bridge_url, seed=seed, log_dir=logdir, lockstep=lockstep, speed=speed, tag="t", connect_timeout_s=connect_s), port=port, observers=observers)
    fc = FakePx4(fc_url, **(fc_kw or {}))
    fc.start()
    try:
        run_until_timeout(sess, duration)
    finally:
        fc.stop = True
        fc.join(5)
        sess.close()
    assert fc.error is None, fc.error
    return sess, fc


def wait_for_flight(log_dir, min_bytes=20_000, then_s=0.8, timeout_s=30.0):
    """Until a run's tlog in log_dir holds about half a second of flight, then a little more."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        tl = list(log_dir.glob("*.tlog"))
        if tl and tl[0].stat().st_size > min_bytes:
            break
        time.sleep(0.05)
    time.sleep(then_s)
