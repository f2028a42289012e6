"""Stable-Baselines3 on the vector env (SB3 is the user's install, not a dependency): its
VecEnv face over `QuadVectorEnv` with same-step autoreset, as SB3 expects.

    from xquad_hil.gym.sb3 import Sb3VecEnv
    venv = Sb3VecEnv(4096, observes="truth", action="ctbr")
    PPO("MlpPolicy", venv).learn(1_000_000)
"""
from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .vector import QuadVectorEnv


class Sb3VecEnv(VecEnv):
    """num_envs vehicles on the batch physics; keywords as the envs' (docs/gym.md)."""

    def __init__(self, num_envs: int, task: str = "hover", seed: int = 0, **kw):
        self.env = QuadVectorEnv(num_envs, task, seed=seed, autoreset_mode="same_step", **kw)
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)
        self._seed, self._actions = seed, None

    def reset(self):
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        return obs

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        obs, r, te, tr, info = self.env.step(self._actions)
        done = te | tr
        infos = [{} for _ in range(self.num_envs)]
        if done.any():
            final = info["final_obs"]
            for i in np.flatnonzero(done):
                infos[i] = {"terminal_observation": final[i], "TimeLimit.truncated": bool(tr[i] and not te[i])}
        return obs, r.astype(np.float32), done, infos

    def close(self):
        pass

    def get_attr(self, name, indices=None):
        return [getattr(self.env, name)] * len(self._idx(indices))

    def set_attr(self, name, value, indices=None):
        setattr(self.env, name, value)

    def env_method(self, name, *args, indices=None, **kw):
        return [getattr(self.env, name)(*args, **kw)] * len(self._idx(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._idx(indices))

    def seed(self, seed=None):
        self._seed = seed
        return [seed] * self.num_envs

    def _idx(self, indices):
        return range(self.num_envs) if indices is None else [indices] if isinstance(indices, int) else indices
