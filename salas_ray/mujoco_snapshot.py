"""A MuJoCo env's dynamic state as plain data: its whole `MjData` and its RNG.

Everything a Gymnasium MuJoCo env (the `MujocoEnv` family, the SALAS envs) keeps between
steps, apart from what a subclass adds (drawn physics, a target's phase). Shared by TD3's env
snapshots (td3/env_state.py) and the SALAS envs' own `get_env_state` (envs/base.py).
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Optional


def capture(env) -> Optional[Dict[str, Any]]:
    """The env's `MjData` (a copy) and RNG state; None if it is not a MuJoCo env."""
    import mujoco

    data, model = getattr(env, "data", None), getattr(env, "model", None)
    if not isinstance(data, mujoco.MjData) or not isinstance(model, mujoco.MjModel):
        return None
    rng = env._np_random  # None before the first reset
    return {"data": copy.copy(data), "np_random": None if rng is None else rng.bit_generator.state,
            "np_random_seed": getattr(env, "_np_random_seed", None)}


def restore(env, state: Dict[str, Any]) -> None:
    """Copy a `capture` back into the env's own `MjData` (views into it stay valid) and RNG."""
    import mujoco

    mujoco.mj_copyData(env.data, env.model, state["data"])
    if state["np_random"] is not None:
        env.np_random.bit_generator.state = state["np_random"]
        env._np_random_seed = state["np_random_seed"]
