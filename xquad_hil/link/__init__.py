"""MAVLink links: ports move bytes; `Link` frames and routes messages (pymavlink).

The HIL node never knows which port it is on (jMAVSim's port/connection split).
"""
from .ports import Port, open_port, parse_url
from .link import Link
from .mem import MemPort, mem_pair
from .router import Router

__all__ = ["Link", "MemPort", "Port", "Router", "mem_pair", "open_port", "parse_url"]
