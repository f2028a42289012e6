"""The other end of a link, each in its own process so the CPU figures are the
bridge's own: a PX4-like `peer` (one HIL_ACTUATOR_CONTROLS per HIL_SENSOR) and a bare
pymavlink `pong`. Started as `python -m xquad_hil.perf peer URL | pong`."""
from __future__ import annotations

import socket
import subprocess
import sys
import time
from contextlib import contextmanager

PX4_ARMED = 129           # MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ECHO_THROTTLE = 0.52      # near hover for paper-x through PX4's output mapping: the physics flies


def sensor_msg(mavlink, time_usec: int = 1):
    return mavlink.MAVLink_hil_sensor_message(time_usec, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4,
                                              955.0, 0, 488.0, 12.0, 0x1BFF, 0)


def free_udp_addr() -> tuple[str, int]:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    addr = probe.getsockname()
    probe.close()
    return addr


def free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def pong(port_out) -> None:
    """Child of `pingpong_floor`: pymavlink only, blocking reads; parse every HIL_SENSOR and
    answer one HIL_ACTUATOR_CONTROLS."""
    from pymavlink.dialects.v20 import common as mavlink
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port_out.write(f"{s.getsockname()[1]}\n")
    port_out.flush()
    mav = mavlink.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    controls = [ECHO_THROTTLE] * 4 + [0.0] * 12
    while True:
        d, a = s.recvfrom(65536)
        if d == b"q":
            return
        for m in mav.parse_buffer(d) or ():
            if m.get_type() == "HIL_SENSOR":
                s.sendto(mavlink.MAVLink_hil_actuator_controls_message(
                    m.time_usec, controls, PX4_ARMED, 1).pack(mav), a)


def child(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "xquad_hil.perf", *args], stdout=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)


@contextmanager
def pong_link():
    """A bare pymavlink echo (`pong`) in its own process: yields (connected UDP socket,
    MAVLink packer/parser); tells it to quit and waits for it afterwards."""
    from pymavlink.dialects.v20 import common as mavlink
    p = child("pong")
    try:
        port = int(p.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        mav = mavlink.MAVLink(None, 1, 51)
        mav.robust_parsing = True
        try:
            yield s, mav
        finally:
            s.send(b"q")
            s.close()
    finally:
        p.wait(5)


def peer(url: str, throttle: float = ECHO_THROTTLE) -> None:
    """A PX4-like controller (own process): heartbeat, SET_MESSAGE_INTERVAL for ground
    truth at 200 Hz as PX4 SITL asks, then one armed HIL_ACTUATOR_CONTROLS per HIL_SENSOR
    with its time_usec. Blocks in select between messages; ends when the link closes."""
    import select
    from pymavlink.dialects.v20 import common as mavlink
    from ..link import Link, open_port
    for _ in range(500):
        port = open_port(url)
        if port.connected:
            break
        port.close()
        time.sleep(0.01)
    link = Link(port, system_id=1, component_id=1)
    link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                PX4_ARMED, 0, mavlink.MAV_STATE_ACTIVE, 3))
    link.send(mavlink.MAVLink_command_long_message(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))
    controls = [throttle] * 4 + [0.0] * 12
    while True:
        msgs = link.poll()
        if not msgs:
            fd = port.fileno()
            if fd < 0:                       # the bridge closed the link: done
                return
            select.select([fd], [], [], 0.5)
            continue
        for m in msgs:
            if m.get_type() == "HIL_SENSOR":
                link.send(mavlink.MAVLink_hil_actuator_controls_message(m.time_usec, controls, PX4_ARMED, 1))
