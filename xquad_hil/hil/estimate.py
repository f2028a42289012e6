"""The controller's own estimate beside the truth: what a HIL simulator is for; and a
controller's named telemetry (TelemetryTap).

A router node on a link where the flight controller streams its estimate (PX4 SITL:
its onboard link, udp 14540; a board: its own link). GLOBAL_POSITION_INT is put in
the simulator's NED frame (PX4's local frame starts at its EKF origin, not at our
home, so the geodetic position is the one to compare), ATTITUDE as Euler angles;
both go to a sink as (entity, t_s, values) on the simulated clock, with the
estimate's error against the truth of the same step.
"""
from __future__ import annotations

import math

from . import codec


class EstimateTap:
    def __init__(self, node, sink, source: str = "px4"):
        self.node = node                 # the HIL node: simulated time and truth
        self.sink = sink                 # callable(entity, t_s, values)
        self.source = source
        self.counts = {"GLOBAL_POSITION_INT": 0, "ATTITUDE": 0}

    def handle(self, msg, link=None) -> list:
        t = msg.get_type()
        if t not in self.counts:
            return []
        self.counts[t] += 1
        node = self.node
        ts = node.t_s                    # lockstep: PX4 stamps the step it is on, ours
        truth = node.sim.truth
        p = f"plots/{self.source}"
        if t == "GLOBAL_POSITION_INT":
            n, e, d = node.sim.geo.geodetic_to_ned(*codec.geodetic(msg))
            tn, te, td = truth.pos_ned_m
            self.sink(f"{p}/pos_ned_m", ts, (n, e, d))
            self.sink(f"{p}/error_ned_m", ts, (n - tn, e - te, d - td))
            self.sink(f"{p}/error_m", ts, (math.hypot(n - tn, e - te), abs(d - td)))
        else:
            self.sink(f"{p}/attitude_deg", ts, tuple(math.degrees(a) for a in (msg.roll, msg.pitch, msg.yaw)))
        return []


class TelemetryTap:
    """A controller's NAMED_VALUE_FLOAT telemetry (control/node.py) into the recording as
    plots/ctrl/NAME, on the simulated clock: what the direct placement records itself."""

    def __init__(self, node, sink):
        self.node, self.sink = node, sink     # the HIL node (simulated time); callable(entity, t_s, values)

    def handle(self, msg, link=None) -> list:
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            self.sink(f"plots/ctrl/{msg.name}", self.node.t_s, [msg.value])
        return []
