"""The ground-station relay: a router node between the controller's link and a
ground station's (QGroundControl on a board in HITL). Frames pass raw, with the
controller's own ids and signature; actuator traffic stays on the HIL link.
"""
from __future__ import annotations

from .node import HIL_ACTUATOR_ID


class GcsRelay:
    def __init__(self, controller_link, gcs_link):
        self.fc, self.gcs = controller_link, gcs_link

    def handle(self, msg, link) -> list:
        if link is self.fc:
            if msg.get_msgId() == HIL_ACTUATOR_ID:
                return []
            return [(self.gcs, bytes(msg.get_msgbuf()))]
        return [(self.fc, bytes(msg.get_msgbuf()))]
