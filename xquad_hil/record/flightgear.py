"""The pose as FlightGear native-FDM packets (version 24) over UDP, as the paper
watched its flights. The packet layout is pymavlink's `fgFDM`; position is
converted from NED to geodetic. Run FlightGear with `--native-fdm=socket,in,60,,5502,udp
--fdm=null`.
"""
from __future__ import annotations

import math
import socket
import time

from pymavlink.fgFDM import fgFDM

from ..sim.frames import euler_from_quat
from ..link.ports import LinkError, parse_url


class FlightGearOut:
    """Observer of a HilNode: one packet every 1/rate_hz of simulated time."""

    def __init__(self, url: str, rate_hz: float = 60.0):
        u = parse_url(url)
        if u.scheme != "udpout":
            raise LinkError(f"{url}: FlightGear output needs udpout://HOST:PORT")
        self.addr = (u.host, u.port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.period_s = 1.0 / rate_hz
        self.next_t = 0.0
        self.fdm = fgFDM()
        self.sent = 0

    def step(self, node) -> None:
        sim = node.sim
        if sim.t + 1e-9 < self.next_t:
            return
        self.next_t += self.period_s
        x = sim.x
        lat, lon, alt = sim.geo.ned_to_geodetic(x[0], x[1], x[2])
        roll, pitch, yaw = euler_from_quat(x[6:10])
        f = self.fdm
        f.set("latitude", math.radians(lat))
        f.set("longitude", math.radians(lon))
        f.set("altitude", alt, units="meters")
        f.set("agl", -x[2], units="meters")
        f.set("phi", roll)
        f.set("theta", pitch)
        f.set("psi", yaw)
        f.set("phidot", x[10])
        f.set("thetadot", x[11])
        f.set("psidot", x[12])
        f.set("v_north", x[3], units="mps")
        f.set("v_east", x[4], units="mps")
        f.set("v_down", x[5], units="mps")
        f.set("num_engines", len(sim.w))
        for k, w in enumerate(sim.w[:4]):
            f.set("rpm", w * 60 / (2 * math.pi), idx=k)
        f.set("cur_time", int(time.time()))
        try:
            self.sock.sendto(f.pack(), self.addr)
            self.sent += 1
        except OSError:
            pass                               # nobody listening: FlightGear is optional

    def close(self) -> None:
        self.sock.close()
