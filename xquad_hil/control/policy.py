"""A trained policy flown through the controller slot: `--controller policy:FILE.npz`.

The file is a small multilayer perceptron in numpy (no torch at flight time), with what it
was trained on: the observation ("sensors" or "truth"), the action ("rotors" or "ctbr") and
the ctbr rate loop's constants. `PolicyController` builds the observation from the slot's
Inputs with the envs' own code (control/observation.py), asks the policy and turns its action
into rotor commands as the env does (its Actuator): the flight `fly` flies is the env's.

    policy = MlpPolicy.from_sb3(model)                      # a Stable-Baselines3 PPO/A2C/SAC actor
    policy.save("hover.npz", observes="sensors", action="ctbr")
    xquad-hil fly --scenario hover --controller policy:hover.npz --link direct --rate 100
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError
from . import observation as S
from .api import Command, NoParams
from .observation import Actuator, clip

FORMAT = "xquad-hil-mlp-1"
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}


@dataclass(frozen=True)
class MlpPolicy:
    """action = W_k act(... act(W_1 obs + b_1) ...) + b_k (float32), clipped to [-1, 1] by its user.
    weights: (out, in) matrices, biases (out,); obs (in,) or (N, in)."""
    weights: tuple
    biases: tuple
    activation: str = "tanh"
    meta: tuple = ()                      # (key, value) pairs saved with it: observes, action, rate loop

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        act = ACTIVATIONS[self.activation]
        x = np.asarray(obs, np.float32)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w.T + b
            if k < last:
                x = act(x)
        return x

    @property
    def info(self) -> dict:
        return dict(self.meta)

    def save(self, path, **meta) -> Path:
        """Write the policy and `meta` (observes, action, max_rate_rad_s, kp_rate_1_s, ...) atomically."""
        path = Path(path)
        m = {**dict(self.meta), **meta, "format": FORMAT, "activation": self.activation}
        arrays = {f"w{k}": w for k, w in enumerate(self.weights)} | {f"b{k}": b for k, b in enumerate(self.biases)}
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(m)), **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "MlpPolicy":
        """A policy file; ConfigError (one line naming it) when it is not one."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                n = sum(1 for k in z.files if k.startswith("w"))
                ws = tuple(z[f"w{k}"].astype(np.float32) for k in range(n))
                bs = tuple(z[f"b{k}"].astype(np.float32) for k in range(n))
        except (OSError, ValueError, KeyError) as e:
            raise ConfigError(f"{path}: not a policy file ({FORMAT} .npz): {e}") from None
        if meta.get("format") != FORMAT or meta.get("activation") not in ACTIVATIONS or not ws:
            raise ConfigError(f"{path}: not a {FORMAT} policy (format {meta.get('format')!r})")
        if meta.get("observes") not in S.OBSERVES or meta.get("action") not in S.ACTIONS:
            raise ConfigError(f"{path}: observes must be one of {S.OBSERVES} and action one of {S.ACTIONS}")
        return cls(ws, bs, meta["activation"], tuple((k, v) for k, v in meta.items()
                                                     if k not in ("format", "activation")))

    @classmethod
    def from_sb3(cls, model) -> "MlpPolicy":
        """The deterministic actor of a Stable-Baselines3 MlpPolicy (PPO, A2C: the mean action)."""
        import torch.nn as nn
        pol = model.policy
        layers = [m for m in pol.mlp_extractor.policy_net if isinstance(m, nn.Linear)] + [pol.action_net]
        acts = {type(m).__name__ for m in pol.mlp_extractor.policy_net if not isinstance(m, nn.Linear)}
        name = {"Tanh": "tanh", "ReLU": "relu"}.get(acts.pop() if acts else "", "identity")
        return cls(tuple(m.weight.detach().cpu().numpy().astype(np.float32) for m in layers),
                   tuple(m.bias.detach().cpu().numpy().astype(np.float32) for m in layers), name)


def pd_policy(task, gains) -> MlpPolicy:
    """A linear "truth"/"ctbr" hover-and-track policy from PD gains (kp_xy 1/s^2, kd_xy 1/s,
    kp_z 1/s^2, kd_z 1/s, k_att 1/s, k_yaw 1/s): desired NED acceleration kp (ref - p) + kd
    (ref_v - v), thrust m (g - a_d), small-angle tilt set-points (pitch -a_n / g, roll a_e / g at
    heading 0) flown by body rates k_att (set-point - 2 q_xy), yaw rate -k_yaw 2 q_z. The
    cheap policy of the tests' cross-entropy search and a baseline to beat."""
    from ..sim.environment import G0_M_S2 as g
    kp_xy, kd_xy, kp_z, kd_z, k_att, k_yaw = (float(v) for v in gains)
    af, lp = task.airframe, task.rate_loop
    lay = S.offsets("truth")
    P, V, Q, RP, RV = lay["pos_ned_m"], lay["vel_ned_m_s"], lay["q_ned_frd"], lay["ref_pos_ned_m"], lay["ref_vel_ned_m_s"]
    W = np.zeros((4, S.size("truth")))
    b = np.zeros(4)
    tm = S.thrust_max_n(af)
    c = 2.0 * af.mass_kg / tm                # a0 = c (g - a_d) - 1
    W[0, P + 2], W[0, RP + 2], W[0, V + 2], W[0, RV + 2] = c * kp_z, -c * kp_z, c * kd_z, -c * kd_z
    b[0] = c * g - 1.0
    r = k_att / lp.max_rate_rad_s
    # roll rate: k_att (a_e / g - 2 q_x); pitch rate: k_att (-a_n / g - 2 q_y)
    for row, axis, sign, qi in ((1, 1, 1.0, 1), (2, 0, -1.0, 2)):
        W[row, RP + axis], W[row, P + axis] = sign * r * kp_xy / g, -sign * r * kp_xy / g
        W[row, RV + axis], W[row, V + axis] = sign * r * kd_xy / g, -sign * r * kd_xy / g
        W[row, Q + qi] = -2.0 * r
    W[3, Q + 3] = -2.0 * k_yaw / lp.max_rate_rad_s
    return MlpPolicy((W.astype(np.float32),), (b.astype(np.float32),), "identity",
                     (("observes", "truth"), ("action", "ctbr"), ("max_rate_rad_s", lp.max_rate_rad_s),
                      ("kp_rate_1_s", lp.kp_rate_1_s)))


class PolicyController:
    """A policy in the controller slot (control/api.py's face). Disarmed while the scenario
    gives no reference, as the env stops the rotors then."""
    Params = NoParams
    observes = "sensors"
    policy: MlpPolicy = None

    def __init__(self, airframe, rate_hz, params):
        info = self.policy.info
        self.params = params
        self.observe = S.Observer(self.observes).observe
        loop = S.RateLoop(info.get("max_rate_rad_s", S.RateLoop.max_rate_rad_s),
                          info.get("kp_rate_1_s", S.RateLoop.kp_rate_1_s))
        self.actuator = Actuator(airframe, info["action"], loop)
        self.idle = (0.0,) * len(airframe.rotors)

    def tune(self, params) -> None:
        self.params = params

    def update(self, inp) -> Command:
        obs = self.observe(inp)               # every loop: the GPS fix is held as in the env
        if inp.ref is None:
            return Command(self.idle, armed=False)
        a = clip(self.policy(obs))
        gyro = inp.imu.gyro_frd_rad_s if self.observes == "sensors" else inp.truth.omega_frd_rad_s
        return Command(self.actuator.rotors(a, gyro))


def policy_class(path: str, spec: str) -> type:
    """`--controller policy:FILE`: a PolicyController class for the policy in FILE."""
    if not Path(path).is_file():
        raise ConfigError(f"--controller {spec!r}: {path}: file not found")
    pol = MlpPolicy.load(path)
    return type("Policy", (PolicyController,), {"policy": pol, "observes": pol.info["observes"],
                                                "__qualname__": f"Policy[{Path(path).name}]"})
