"""The controller's side of the wire: the values a MAVLink message (or, in process,
hil/codec.py's wire functions) carries -> the typed inputs of control/api.py. Both
placements decode here, so a controller sees the same rounded numbers over a link and
called directly; the wire's units stay in the codec.
"""
from __future__ import annotations

from ..hil.codec import UNKNOWN_CELL_MV, gps_si, sticks_from_pulses
from .api import BatteryReading, GpsFix, ImuReading, Reference, StickFrame, VehicleState

_new = tuple.__new__      # a NamedTuple from its fields without its Python-level __new__ (hot path)


def imu_from_wire(t_s: float, w) -> ImuReading:
    """A controller's ImuReading from imu_wire's values (or a HIL_SENSOR's, same order)."""
    return _new(ImuReading, (t_s, w[0:3], w[3:6], w[6:9], w[9], w[11], w[12]))


def gps_from_wire(w, geo) -> GpsFix:
    """A controller's GpsFix from gps_wire's values; NED from `geo` (home) and the rounded fix."""
    lat, lon, alt, vel, eph, epv, fix, sats = gps_si(w)
    return GpsFix(lat, lon, alt, tuple(geo.geodetic_to_ned(lat, lon, alt)), vel, eph, epv, fix, sats)


def state_from_wire(w) -> VehicleState:
    return VehicleState((w[0], w[1], w[2]), (w[7], w[8], w[9]), (w[3], w[4], w[5], w[6]),
                        (w[10], w[11], w[12]))


def reference_from_wire(w) -> Reference:
    return Reference((w[0], w[1], w[2]), (w[3], w[4], w[5]), (w[6], w[7], w[8]), w[9], w[10])


def stick_frame(ch) -> StickFrame:
    """A controller's StickFrame from receiver pulses (us): HIL_RC_INPUTS_RAW channels 1-5
    (aileron, elevator, throttle, rudder, aux; aux 0 = absent)."""
    return StickFrame(*sticks_from_pulses(ch))


def battery_from_wire(w) -> BatteryReading:
    """A controller's BatteryReading from battery_wire's values (or a BATTERY_STATUS's): the
    voltage is the known cells' sum."""
    cells, ca, mah, pct = w
    return BatteryReading(sum(c for c in cells if c != UNKNOWN_CELL_MV) * 1e-3, ca * 0.01, float(mah), float(pct))
