"""Gymnasium environments on xquad-hil's physics (the `[gym]` extra; docs/gym.md).

Importing this package registers them:

    import gymnasium, xquad_hil.gym
    env = gymnasium.make("xquad-hil/Hover-v0")                       # one vehicle, the scalar Simulator
    env = gymnasium.make("xquad-hil/Track-v0", scenario="circle")    # a scenario's reference
    envs = gymnasium.make_vec("xquad-hil/Hover-v0", num_envs=4096,
                              vectorization_mode="vector_entry_point")   # the batch physics
"""
from __future__ import annotations

try:
    import gymnasium
except ImportError as e:                 # pragma: no cover - the extra is missing
    from ..errors import UserError
    raise UserError("xquad_hil.gym needs Gymnasium: pip install 'xquad-hil[gym]'") from e

ENVS = {"xquad-hil/Hover-v0": "hover", "xquad-hil/Track-v0": "track"}

for _id, _task in ENVS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="xquad_hil.gym.env:QuadEnv",
                           vector_entry_point="xquad_hil.gym.vector:QuadVectorEnv",
                           kwargs={"task": _task}, disable_env_checker=False)
