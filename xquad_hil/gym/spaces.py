"""What the gym envs pay: the reward's terms (one formula for floats and arrays) and when an
episode ends early. The observation and action faces are the controller slot's
(control/observation.py), imported here for the envs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from ..control.observation import (  # noqa: F401  (the envs' face, re-exported)
    ACTIONS, GPS_AGE_MAX_S, HOME_ALT_M, OBSERVES, REF_FIELDS, SENSOR_FIELDS, TRUTH_FIELDS, ZERO_REF, Actuator,
    Observer, RateLoop, SensorHold, clip, ctbr_wrench, describe, layout, observe_truth, offsets, ref_values,
    rotors_from_action, size, thrust_max_n)


# -- reward ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RewardWeights:
    """reward = alive - pos |p - p_ref| - att (1 - cos tilt) - rate |omega|^2 - effort mean(a^2)
    - change mean((a - a_prev)^2), each term in info["reward_terms"]; an episode ended early
    (terminated: a crash, out of bounds, the ground) costs `terminated` once. The defaults keep
    a step's reward above 0 while within bounds, so that ending an episode never pays."""
    alive: float = 1.0
    pos: float = 0.25             # per m of position error
    att: float = 0.25             # per unit of 1 - cos(tilt): thrust axis against NED down
    rate: float = 0.002           # per (rad/s)^2
    effort: float = 0.02          # per mean squared action
    change: float = 0.05          # per mean squared action change
    terminated: float = 10.0


TERMS = ("alive", "pos", "att", "rate", "effort", "change", "terminated")


def reward_terms(w: RewardWeights, pos, ref_pos, q, omega, effort, change) -> tuple[dict, object]:
    """Each term of the reward but `terminated` (the caller's, once it knows), and the position
    error (m), from floats or (N,) arrays alike. pos, ref_pos: NED m; q: [w, x, y, z]; omega:
    FRD rad/s; effort and change: the mean square of the action and of its change (`mean_square`)."""
    dn, de, dd = pos[0] - ref_pos[0], pos[1] - ref_pos[1], pos[2] - ref_pos[2]
    err = (dn * dn + de * de + dd * dd) ** 0.5
    tilt = 2.0 * (q[1] * q[1] + q[2] * q[2])           # 1 - R22 = 1 - cos(tilt)
    rate = omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
    return {"alive": w.alive + 0.0 * err, "pos": -w.pos * err, "att": -w.att * tilt, "rate": -w.rate * rate,
            "effort": -w.effort * effort, "change": -w.change * change}, err


def mean_square(a, b=None):
    """mean(a^2) or mean((a - b)^2) over an action's components: lists of floats, or (k, N) arrays."""
    if isinstance(a, np.ndarray):
        d = a if b is None else a - b
        return (d * d).mean(axis=0)
    if b is None:
        return sum(x * x for x in a) / len(a)
    return sum((x - y) * (x - y) for x, y in zip(a, b)) / len(a)


def weights_from(d) -> RewardWeights:
    """RewardWeights from a mapping of some of its names (the env's `reward=` keyword)."""
    names = {f.name for f in fields(RewardWeights)}
    bad = sorted(set(d) - names)
    if bad:
        raise ValueError(f"reward: unknown term {bad[0]!r} (terms: {', '.join(sorted(names))})")
    return RewardWeights(**{k: float(v) for k, v in d.items()})


class Bounds(NamedTuple):
    """When an episode ends early (terminated): a crash; farther than pos_err_m from the
    reference; tilted past tilt_deg; touching the ground after starting in the air."""
    pos_err_m: float = 3.0
    tilt_deg: float = 80.0

    @property
    def cos_tilt(self) -> float:
        return math.cos(math.radians(self.tilt_deg))
