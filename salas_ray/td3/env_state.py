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

from salas_ray import mujoco_snapshot

# Wrappers whose whole dynamic state is these attributes.
_WRAPPER_FIELDS = {
    wrappers.TimeLimit: ("_elapsed_steps",),
    wrappers.OrderEnforcing: ("_has_reset",),
    wrappers.PassiveEnvChecker: ("checked_reset", "checked_step", "checked_render"),
}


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
        core = mujoco_snapshot.capture(env)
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
        mujoco_snapshot.restore(env, state["env"])
