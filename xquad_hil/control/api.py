"""The controller slot's typed face: what a controller is told, what it gets each
loop and what it answers. Frames and units are in every field name (NED Earth,
FRD body, quaternions [w, x, y, z] body-to-NED, SI).

    class Mine(Controller):
        Params = MyParams                     # a frozen dataclass (control/params.py)
        observes = "sensors"                  # or "truth"
        def __init__(self, airframe, rate_hz, params): ...
        def update(self, inp: Inputs) -> Command: ...

`Command.rotors` holds one normalised command 0..1 per rotor in the airframe's
order (for paper-x the paper's M1..M4), with the meaning of HIL_ACTUATOR_CONTROLS'
outputs: 0 stops a motor, 1 is full throttle through the airframe's throttle curve.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, NamedTuple, Sequence

OBSERVES = ("sensors", "truth")


class ImuReading(NamedTuple):
    """One HIL_SENSOR's worth, as the wire carries it (float32)."""
    t_s: float
    accel_frd_m_s2: tuple[float, float, float]      # specific force
    gyro_frd_rad_s: tuple[float, float, float]
    mag_frd_ga: tuple[float, float, float]
    abs_pressure_hpa: float
    baro_alt_m: float                               # pressure altitude
    temperature_c: float


class GpsFix(NamedTuple):
    """One HIL_GPS fix as the wire carries it (degE7, mm, cm/s), with its NED position
    relative to home (the take-off point) computed from those rounded values."""
    lat_deg: float
    lon_deg: float
    alt_m: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


class VehicleState(NamedTuple):
    """The true state (for controllers with observes = "truth"), float32 as on the wire."""
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    omega_frd_rad_s: tuple[float, float, float]


class Reference(NamedTuple):
    """The scenario's position reference and its derivatives (NED), and heading."""
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    acc_ned_m_s2: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float


class StickFrame(NamedTuple):
    """One receiver frame: roll, pitch, yaw -1..1 (roll right, nose up, nose right
    positive), throttle 0..1, aux -1..1 or None; from pulses of 1 us."""
    roll: float
    pitch: float
    throttle: float
    yaw: float
    aux: float | None


class BatteryReading(NamedTuple):
    """The flight pack as BATTERY_STATUS carries it (mV, cA, mAh, %), in SI."""
    voltage_v: float                    # the pack's terminal voltage (its cells' sum)
    current_a: float
    consumed_mah: float
    remaining_pct: float                # -1: unknown


class Inputs(NamedTuple):
    """What a controller gets at each loop."""
    t_s: float                          # loop time from the first sensor step
    imu: ImuReading
    gps: GpsFix | None                  # a fix that arrived since the last loop, else None
    sticks: StickFrame | None           # the latest receiver frame (None: none yet)
    sticks_t_s: float | None            # when that frame arrived (a board's receiver-loss clock)
    ref: Reference | None               # None: the scenario gives no reference now (stay idle)
    truth: VehicleState | None          # only for observes = "truth"
    battery: BatteryReading | None = None   # the pack (an airframe with a [battery]), else None


class Command(NamedTuple):
    """A controller's answer: rotors 0..1 in airframe order; armed False stops them all.
    telemetry: named numbers for the recording (plots/ctrl/NAME); messages: text the
    controller says (STATUSTEXT over a link, events in the recording)."""
    rotors: Sequence[float]
    armed: bool = True
    telemetry: Mapping[str, float] | None = None
    messages: Sequence[str] = ()


@dataclass(frozen=True)
class NoParams:
    """A controller without parameters."""


class Controller:
    """Base class for a controller (optional: any class with this face will do).

    Told the airframe (sim.Airframe), the loop rate (Hz) and its parameters (an instance
    of `Params`) once; `update` runs each loop. `params` may be replaced between loops
    (a ground station's PARAM_SET): read it each loop, or override `tune`.
    """
    Params: type = NoParams
    observes: str = "sensors"
    status: str | None = None          # "critical" (a board's own failsafe), else None

    def __init__(self, airframe, rate_hz: float, params):
        self.airframe, self.rate_hz, self.params = airframe, rate_hz, params

    def tune(self, params) -> None:
        """New parameter values (already checked) while flying."""
        self.params = params

    def update(self, inp: Inputs) -> Command:
        raise NotImplementedError
