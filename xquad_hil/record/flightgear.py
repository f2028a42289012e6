"""The pose as FlightGear native-FDM packets (version 24) over UDP, as the paper
watched its flights. The packet layout is pymavlink's `fgFDM`; position is
converted from NED to geodetic. Run FlightGear with `--native-fdm=socket,in,60,,5502,udp
--fdm=null`.
"""
from __future__ import annotations

import math
import socket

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

    def step(self, sample) -> None:
        """Send the pose of a step's truth when due (rate_hz of simulated time)."""
        truth = sample.truth
        if truth.t_s + 1e-9 < self.next_t:
            return
        self.next_t += self.period_s
        roll, pitch, yaw = euler_from_quat(truth.q_ned_frd)
        vn, ve, vd = truth.vel_ned_m_s
        p, q, r = truth.omega_frd_rad_s
        f = self.fdm
        f.set("latitude", math.radians(truth.lat_deg))
        f.set("longitude", math.radians(truth.lon_deg))
        f.set("altitude", truth.alt_m, units="meters")
        f.set("agl", -truth.pos_ned_m[2], units="meters")
        f.set("phi", roll)
        f.set("theta", pitch)
        f.set("psi", yaw)
        f.set("phidot", p)
        f.set("thetadot", q)
        f.set("psidot", r)
        f.set("v_north", vn, units="mps")
        f.set("v_east", ve, units="mps")
        f.set("v_down", vd, units="mps")
        w = truth.rotor_speed_rad_s
        f.set("num_engines", len(w))
        for k, wk in enumerate(w[:4]):
            f.set("rpm", wk * 60 / (2 * math.pi), idx=k)
        f.set("cur_time", int(sample.wall_unix_s))
        try:
            self.sock.sendto(f.pack(), self.addr)
            self.sent += 1
        except OSError:
            pass                               # nobody listening: FlightGear is optional

    def close(self) -> None:
        self.sock.close()
