"""The pack's BATTERY_STATUS over a second MAVLink link: PX4 SITL's simulator link (TCP 4560)
reads none, so it goes to one of PX4's own MAVLink UDP ports (the profile's `battery_link`),
where PX4's receiver takes it as an external battery: from PX4's system id, from a component
other than the autopilot's (mavlink_receiver.cpp, handle_message_battery_status). With
SIM_BAT_ENABLE 0 PX4 starts no battery simulator of its own (init.d-posix/rcS)."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from . import codec

EPS_S = 1e-9
SIM_COMPONENT = 51           # the simulator's component, as on the HIL link


class BatteryOut:
    """Observer: the simulator's pack (sim.battery) at rate_hz of simulated time, framed as
    system `system_id`, component 51, written to `link` (a Link, send_raw) and to the session's
    tlog (`tap`: what the simulator said, whichever link carried it)."""

    def __init__(self, link, sim, rate_hz: float, system_id: int = 1, tap=None):
        self.link, self.sim, self.period, self.tap = link, sim, 1.0 / rate_hz, tap
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=SIM_COMPONENT)
        self.next_t = 0.0
        self.sent = 0

    def step(self, sample) -> None:
        t = sample.truth.t_s
        if t + EPS_S < self.next_t:
            return
        self.next_t += self.period
        msg = codec.battery_status(codec.battery_wire(self.sim.battery))
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.link.send_raw(buf)
        if self.tap is not None:
            self.tap.frame(buf)
        self.sent += 1
