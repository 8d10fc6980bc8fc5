"""Deterministic episodes of a trained TD3 policy, outside RLlib (action datasets, sweeps).

One function serves both users so that "the policy a checkpoint holds" means the same thing
everywhere: the actor's tanh output (module units, [-1, 1]^d), mapped through the latent
action space when the agent has one, then rescaled to the env's bounds exactly as
`UnsquashToEnvBounds` does during training.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np

MODULE_SUBDIR = os.path.join("learner_group", "learner", "rl_module", "default_policy")


def module_path(checkpoint: str) -> str:
    """The RLModule folder inside an algorithm checkpoint (or the folder itself if it is one)."""
    candidate = os.path.join(checkpoint, MODULE_SUBDIR)
    if os.path.isdir(candidate):
        return candidate
    if os.path.isfile(os.path.join(checkpoint, "module_state.pkl")) or os.path.isfile(
        os.path.join(checkpoint, "module_state.pt")
    ):
        return checkpoint
    raise FileNotFoundError(
        f"no TD3 checkpoint at {checkpoint!r} (expected {MODULE_SUBDIR} inside): pass the folder "
        "written by algo.save_to_path(...) or by a Tune trial's checkpoint"
    )


@dataclass
class Episodes:
    """What `policy_episodes` saw, one entry per seed (actions only when asked for)."""

    returns: np.ndarray  # (num_episodes,)
    lengths: np.ndarray  # (num_episodes,)
    physics: List[Dict[str, float]]  # info["physics"] of each episode ({} for non-SALAS envs)
    module_actions: Optional[np.ndarray] = None  # (total steps, d), the actor's [-1, 1] outputs


def policy_episodes(
    checkpoint: str,
    env: str,
    env_config: Dict[str, Any],
    seeds: List[int],
    *,
    latent_action_space: Optional[Dict[str, Any]] = None,
    keep_actions: bool = False,
) -> Episodes:
    """One deterministic episode per seed (env.reset(seed=s)) of the checkpoint's actor."""
    import gymnasium as gym
    import torch

    import salas_ray  # noqa: F401  (registers the SALAS envs in this worker)
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    torch.set_num_threads(1)
    module = RLModule.from_checkpoint(module_path(checkpoint))
    to_native = lambda a: a  # noqa: E731
    if latent_action_space:
        from salas_ray.latent.connector import resolve_latent_spaces

        spaces, dim = resolve_latent_spaces(latent_action_space["path"], latent_action_space.get("dim"),
                                            latent_action_space.get("kind", "pca"))
        to_native = lambda a: spaces.to_native(a[None], dim)[0].astype(np.float32)  # noqa: E731
    environment = gym.make(env, **env_config)
    low, high = environment.action_space.low, environment.action_space.high
    actions, returns, lengths, physics = [], [], [], []
    try:
        for seed in seeds:
            obs, info = environment.reset(seed=int(seed))
            physics.append(dict(info.get("physics", {})))
            done, total, steps = False, 0.0, 0
            while not done:
                with torch.no_grad():
                    out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)[None]})
                unit = out[Columns.ACTIONS][0].numpy().astype(np.float32)
                native = to_native(unit)
                obs, reward, terminated, truncated, _ = environment.step(low + (native + 1.0) * (high - low) / 2.0)
                if keep_actions:
                    actions.append(unit)
                total += float(reward)
                steps += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(steps)
    finally:
        environment.close()
    return Episodes(np.asarray(returns), np.asarray(lengths), physics,
                    np.asarray(actions, np.float32) if keep_actions else None)
