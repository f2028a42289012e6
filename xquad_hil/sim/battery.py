"""The flight pack: a LiPo's open-circuit voltage against its state of charge, less I R sag,
drained by the current the rotors' shaft power draws through ESC and motor.

The model is ArduPilot's (libraries/SITL/SIM_Battery.cpp): a table of cell voltage against
state of charge, the terminal voltage V = V_oc(soc) - I R, and motors whose top speed scales
with V / V_full (SIM_Motor.cpp), none below a tenth of it ("battery is dead"). The current
here comes from the power: the rotors' shaft power sum K_D w^3 (W) over the ESC's and the
motor's efficiencies is the electrical power P = V I = (V_oc - I R) I, solved for I exactly.
SI units: volts, amperes, ohms, seconds; capacity and charge drawn in mAh as packs are labelled.
"""
from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from typing import NamedTuple

# ArduPilot's SIM_Battery.cpp soc_table (cell volts at rest, state of charge %), ascending in
# charge: a LiPo cell measured at rest. Below 3.85 % it falls steeply to nothing.
LIPO_CELL_CURVE: tuple[tuple[float, float], ...] = (
    (0.001, 0.001), (0.01, 0.01), (0.2, 0.3), (0.4, 0.6), (0.6, 1.0), (0.7, 1.3), (0.8, 1.6), (0.9, 1.9),
    (1.0, 2.1), (1.1, 2.3), (1.2, 2.5), (1.3, 2.7), (1.5, 2.8), (2.0, 2.977), (3.85, 3.091), (7.69, 3.165),
    (11.54, 3.218), (15.38, 3.296), (19.23, 3.379), (23.08, 3.462), (26.92, 3.503), (30.77, 3.543),
    (34.62, 3.588), (38.46, 3.636), (42.31, 3.679), (46.15, 3.715), (50.0, 3.742), (53.85, 3.783),
    (57.69, 3.801), (61.54, 3.833), (65.38, 3.854), (69.23, 3.887), (73.08, 3.908), (76.92, 3.943),
    (80.77, 3.987), (84.62, 4.039), (88.46, 4.071), (92.31, 4.085), (96.15, 4.112), (100.0, 4.173))
_new = tuple.__new__      # a NamedTuple from its fields without its Python-level __new__ (each step)
DEAD_SCALE = 0.1          # V / V_full below which the motors make nothing (SIM_Motor.cpp)
MAH_PER_C = 1.0 / 3.6     # 1 mAh = 3.6 C


@dataclass(frozen=True)
class BatteryConfig:
    """An airframe's `[battery]`: cells in series, capacity (mAh), the pack's internal
    resistance (ohm), the ESC's and the motor's efficiencies (0..1] that turn shaft power into
    electrical power, and the cell's rest voltage against state of charge ((percent, V) pairs,
    ascending; LIPO_CELL_CURVE by default)."""
    cells: int
    capacity_mah: float
    resistance_ohm: float
    esc_efficiency: float
    motor_efficiency: float
    cell_curve: tuple[tuple[float, float], ...] = LIPO_CELL_CURVE

    @property
    def full_v(self) -> float:
        """The pack's rest voltage when full (V)."""
        return self.cells * self.cell_curve[-1][1]

    def cell_v(self, soc_pct: float) -> float:
        """A cell's rest voltage (V) at a state of charge (percent), linear between points
        (and from 0 V at 0 % to the first)."""
        c = self.cell_curve
        k = bisect_left(c, (soc_pct,))
        if k == 0:
            return c[0][1] * max(soc_pct, 0.0) / c[0][0]
        if k == len(c):
            return c[-1][1]
        (s0, v0), (s1, v1) = c[k - 1], c[k]
        return v0 + (v1 - v0) * (soc_pct - s0) / (s1 - s0)


class BatteryState(NamedTuple):
    """The pack after a step."""
    voltage_v: float           # terminal voltage, under load
    rest_voltage_v: float      # open-circuit voltage at this charge
    current_a: float
    consumed_mah: float
    remaining_pct: float       # of the nominal capacity
    cells: int                 # cells still working
    motor_scale: float         # V / V_full: the motors' top speed as a share of a full pack's (0: dead)
    failed_cells: int = 0      # cells whose voltage is gone (a fault)


def load_current_a(rest_v: float, resistance_ohm: float, power_w: float) -> float:
    """The current (A) that delivers `power_w` at the terminals of a source of `rest_v` with
    internal resistance R: P = (V_oc - I R) I, the smaller root. A load beyond the source's
    most, V_oc^2 / 4R, gets that most (I = V_oc / 2R)."""
    if power_w <= 0.0 or rest_v <= 0.0:
        return 0.0
    if resistance_ohm <= 0.0:
        return power_w / rest_v
    disc = rest_v * rest_v - 4.0 * resistance_ohm * power_w
    if disc <= 0.0:
        return rest_v / (2.0 * resistance_ohm)
    return 2.0 * power_w / (rest_v + math.sqrt(disc))     # the smaller root, without cancellation


class Battery:
    """One pack's charge. `step(dt_s, shaft_power_w)` draws the step's current; `state` is the
    pack after it. Faults: `fail_cell()` (a cell's voltage gone), `lose_capacity(share)`."""

    def __init__(self, cfg: BatteryConfig):
        self.cfg = cfg
        self.eta = cfg.esc_efficiency * cfg.motor_efficiency
        self.r, self.full_v, self.cell_v = cfg.resistance_ohm, cfg.full_v, cfg.cell_v
        self.used_mah = 0.0
        self.lost_mah = 0.0               # capacity lost to a fault
        self.cells = cfg.cells
        self.state = self._state(0.0)

    def _state(self, current_a: float) -> BatteryState:
        cap, lost = self.cfg.capacity_mah, self.lost_mah
        left = cap - lost - self.used_mah
        if left < 0.0:
            left = 0.0
        rest = self.cells * self.cell_v(100.0 * left / (cap - lost) if left > 0.0 else 0.0)
        v = rest - current_a * self.r
        if v < 0.0:
            v = 0.0
        scale = v / self.full_v
        return _new(BatteryState, (v, rest, current_a, self.used_mah, 100.0 * left / cap, self.cells,
                                   scale if scale >= DEAD_SCALE else 0.0, self.cfg.cells - self.cells))

    def step(self, dt_s: float, shaft_power_w: float) -> BatteryState:
        """Draw the current of the rotors' shaft power (W) for dt_s at this step's charge."""
        i = load_current_a(self.state.rest_voltage_v, self.r, shaft_power_w / self.eta)
        self.used_mah += i * dt_s * MAH_PER_C
        self.state = s = self._state(i)
        return s

    def fail_cell(self) -> None:
        self.cells = max(self.cells - 1, 0)
        self.state = self._state(self.state.current_a)

    def restore_cell(self) -> None:
        self.cells = min(self.cells + 1, self.cfg.cells)
        self.state = self._state(self.state.current_a)

    def lose_capacity(self, share: float) -> None:
        """A share (0..1) of the nominal capacity gone (a damaged cell's charge)."""
        self.lost_mah = share * self.cfg.capacity_mah
        self.state = self._state(self.state.current_a)


def shaft_power_w(k_torque, speeds_rad_s) -> float:
    """The rotors' shaft power (W): sum of K_D w^3, drag torque times speed."""
    return sum(k * w * w * abs(w) for k, w in zip(k_torque, speeds_rad_s))
