"""`xquad-hil ports`: serial ports (pyserial's list), each probed for a MAVLink heartbeat."""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink

from .ports import LinkError, SerialPort, Url
from .link import Link

AUTOPILOTS = {v: k[len("MAV_AUTOPILOT_"):] for k, v in vars(mavlink).items() if k.startswith("MAV_AUTOPILOT_")
              and isinstance(v, int)}
TYPES = {v: k[len("MAV_TYPE_"):] for k, v in vars(mavlink).items() if k.startswith("MAV_TYPE_")
         and isinstance(v, int)}


def probe(device: str, baud: int, seconds: float, hello) -> str:
    """Send `hello()`, a HEARTBEAT (a PX4 USB port starts MAVLink only after one; the caller's
    codec builds it), every 0.5 s and wait for an answer."""
    try:
        port = SerialPort(Url("serial", device=device, baud=baud))
    except LinkError as e:
        return f"cannot open: {e}"
    link = Link(port, system_id=1, component_id=51)
    try:
        t_end = time.monotonic() + seconds
        next_hb = 0.0
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_hb:
                link.send(hello())
                next_hb = now + 0.5
            for m in link.poll():
                if m.get_type() == "HEARTBEAT":
                    return (f"MAVLink heartbeat: system {m.get_srcSystem()} component {m.get_srcComponent()}, "
                            f"autopilot {AUTOPILOTS.get(m.autopilot, m.autopilot)}, "
                            f"type {TYPES.get(m.type, m.type)}")
            link.wait(0.02)
        if port.rx_bytes:
            return f"{port.rx_bytes} bytes but no MAVLink heartbeat (wrong baud, or not MAVLink)"
        return "nothing answers"
    finally:
        link.close()


def probe_all(devices: list[str] | None, baud: int, seconds: float, hello) -> list[dict]:
    from serial.tools import list_ports
    if devices is None:
        found = [(p.device, p.description or "") for p in list_ports.comports()]
    else:
        found = [(d, "") for d in devices]
    return [{"device": d, "description": desc, "answer": probe(d, baud, seconds, hello)} for d, desc in found]
