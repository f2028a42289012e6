"""The pilot's sticks as the bridge carries them: `Sticks` (roll, pitch, yaw -1..1, positive =
roll right, nose up, nose right; throttle 0..1) and their receiver pulses (KK-2 channel order
aileron, elevator, throttle, rudder, aux: 1500 +- 500 us, throttle 1000..2000 us). Every stick
source (pilot.py, a ground station's MANUAL_CONTROL) hands the bridge these.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Sticks:
    roll: float
    pitch: float
    throttle: float
    yaw: float
    aux: float | None = None        # -1..1, None: channel absent


def pulses(s: Sticks) -> list[int]:
    """Receiver pulses (us) of channels 1-5; aux 0 when absent."""
    ch = [1500 + 500 * s.roll, 1500 + 500 * s.pitch, 1000 + 1000 * s.throttle, 1500 + 500 * s.yaw,
          0 if s.aux is None else 1500 + 500 * s.aux]
    return [int(round(v)) for v in ch]
