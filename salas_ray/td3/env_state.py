"""Snapshots of a Gymnasium env's dynamic state, so a checkpoint taken mid-episode resumes exactly.

RLlib's env runner checkpoints its connectors and counters, not its envs: a restored run
resets every env and starts new episodes. For the "continue exactly" contract the env runner
(`td3.env_runner.TD3EnvRunner`) also saves each sub-env with `capture_env` and puts it back
with `restore_env`. What an env needs saved:

- an env that defines `get_env_state()` / `set_env_state(state)` (the SALAS envs: MuJoCo
  state, the physics drawn for this episode, the target's phase, the physics sampler's RNG)
  says so itself;
- any other MuJoCo env (Gymnasium's `MujocoEnv` family): its whole `MjData` and its
  `np_random`, which is all the state those envs keep;
- the wrappers Gymnasium and the SALAS registrations put around an env: their counters;
  a wrapper with `get_env_state` / `set_env_state` (the physics-table wrapper) saves itself.

An env or wrapper not known here gives `None`: the caller then falls back to RLlib's reset.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Optional

import gymnasium as gym
from gymnasium import wrappers

# Wrappers whose whole dynamic state is these attributes.
_WRAPPER_FIELDS = {
    wrappers.TimeLimit: ("_elapsed_steps",),
    wrappers.OrderEnforcing: ("_has_reset",),
    wrappers.PassiveEnvChecker: ("checked_reset", "checked_step", "checked_render"),
}


def mujoco_state(env: gym.Env) -> Optional[Dict[str, Any]]:
    """All of a MuJoCo env's `MjData` (integration state and derived quantities) and its RNG."""
    import mujoco

    data, model = getattr(env, "data", None), getattr(env, "model", None)
    if not isinstance(data, mujoco.MjData) or not isinstance(model, mujoco.MjModel):
        return None
    rng = env._np_random  # None before the first reset
    return {"data": copy.copy(data), "np_random": None if rng is None else rng.bit_generator.state,
            "np_random_seed": getattr(env, "_np_random_seed", None)}


def set_mujoco_state(env: gym.Env, state: Dict[str, Any]) -> None:
    """Copy a `mujoco_state` back into the env's own `MjData` (views into it stay valid)."""
    import mujoco

    mujoco.mj_copyData(env.data, env.model, state["data"])
    if state["np_random"] is not None:
        env.np_random.bit_generator.state = state["np_random"]
        env._np_random_seed = state["np_random_seed"]


def capture_env(env: gym.Env) -> Optional[Dict[str, Any]]:
    """The dynamic state of `env` and its wrappers, or None if it cannot be captured exactly."""
    layers = []
    while isinstance(env, gym.Wrapper):
        if hasattr(type(env), "get_env_state"):  # a wrapper that saves itself
            layers.append(env.get_env_state())
        else:
            fields = _WRAPPER_FIELDS.get(type(env))
            if fields is None:
                return None
            layers.append({name: copy.deepcopy(getattr(env, name)) for name in fields})
        env = env.env
    if hasattr(env, "get_env_state"):
        core = env.get_env_state()
    else:
        core = mujoco_state(env)
    if core is None:
        return None
    return {"wrappers": layers, "env": core}


def restore_env(env: gym.Env, state: Dict[str, Any]) -> None:
    """Put a `capture_env` state back into an env of the same kind."""
    for layer in state["wrappers"]:
        if hasattr(type(env), "set_env_state"):
            env.set_env_state(layer)
        else:
            for name, value in layer.items():
                setattr(env, name, copy.deepcopy(value))
        env = env.env
    if hasattr(env, "set_env_state"):
        env.set_env_state(state["env"])
    else:
        set_mujoco_state(env, state["env"])
