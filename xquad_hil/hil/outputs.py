"""Output mapping: a controller's normalised outputs -> rotor speed commands.

Pure functions over an `OutputMap` (from the firmware profile): the only place
where a controller's output index meets an airframe rotor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence


@dataclass(frozen=True)
class OutputMap:
    pairs: tuple[tuple[int, int], ...]     # (controller output index, airframe rotor slot)
    output_min: float
    output_max: float
    n_rotors: int
    armed_by_flag: bool                    # armed from mode & 128, else from any output above min

    @property
    def outputs(self) -> tuple[int, ...]:
        return tuple(o for o, _ in self.pairs)


class Controls:
    """Checked controls of one actuator message: values of the mapped outputs only."""
    __slots__ = ("values", "nonfinite", "clamped")

    def __init__(self, values: dict[int, float], nonfinite: int, clamped: int):
        self.values, self.nonfinite, self.clamped = values, nonfinite, clamped


def check_controls(raw: Sequence[float], m: OutputMap) -> Controls:
    """The mapped outputs of `raw`, clamped to [min, max]; non-finite ones are counted
    (the caller drops a message holding any, rather than stopping a motor)."""
    lo, hi = m.output_min, m.output_max
    vals, bad, clamped = {}, 0, 0
    n = len(raw)
    for k, _ in m.pairs:
        v = raw[k] if k < n else lo
        if lo <= v <= hi:                 # the usual case (False for NaN)
            vals[k] = v
            continue
        if not math.isfinite(v):
            bad += 1
            continue
        clamped += 1
        vals[k] = lo if v < lo else hi
    return Controls(vals, bad, clamped)


def armed_by_outputs(values: dict[int, float], m: OutputMap) -> bool:
    return any(v > m.output_min for v in values.values())


def rotor_commands(values: dict[int, float], m: OutputMap,
                   throttle_to_speed: Callable[[float], float]) -> list[float]:
    """Rotor speed commands (rad/s, airframe order) from mapped output values."""
    lo, span = m.output_min, m.output_max - m.output_min
    cmd = [0.0] * m.n_rotors
    get = values.get
    for out, slot in m.pairs:
        u = (get(out, lo) - lo) / span
        if u > 0.0:
            cmd[slot] = throttle_to_speed(u)
    return cmd
