"""Deterministic episodes of a trained TD3 policy, outside RLlib's env runners (datasets, sweeps).

One action path: the policy's actions reach the env through the module-to-env connector
pipeline the checkpoint's own config builds (TD3Exploration with explore off, the latent map
for latent agents, UnsquashToEnvBounds), the very pieces training and evaluation run. Nothing
here re-implements a map, a squash or a rescaling.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np

from salas_ray.tune_io.relocation import relocated
from salas_ray.td3.checkpoints import module_path
from salas_ray.td3.td3 import checkpoint_config


@dataclass
class Episodes:
    """What `policy_episodes` saw, one entry per seed (per-step arrays only when asked for)."""

    returns: np.ndarray  # (num_episodes,)
    lengths: np.ndarray  # (num_episodes,)
    physics: List[Dict[str, float]]  # info["physics"] of each episode ({} for non-SALAS envs)
    module_actions: Optional[np.ndarray] = None  # (total steps, d): the actor's [-1, 1] outputs
    env_actions: Optional[np.ndarray] = None  # (total steps, k): what env.step received
    observations: Optional[np.ndarray] = None  # (total steps, obs dim): what the actor saw


def rollout_connectors(checkpoint: str, env, action_map: Optional[Dict[str, Any]] = None):
    """The module-to-env pipeline of `checkpoint`'s config for `env` (bare module folders: the
    default TD3 pipeline, with `action_map` if given)."""
    from salas_ray.td3 import TD3Config

    config = checkpoint_config(checkpoint)
    if config is None:
        config = TD3Config().training(action_map=action_map)
    elif config.action_map and "path" in config.action_map:  # the experiment folder may have moved
        config.action_map = {**config.action_map, "path": relocated(config.action_map["path"], checkpoint)}
    return config.build_module_to_env_connector(env=env)


def policy_episodes(
    checkpoint: str,
    env: str,
    env_config: Dict[str, Any],
    seeds: List[int],
    *,
    action_map: Optional[Dict[str, Any]] = None,
    keep_actions: bool = False,
) -> Episodes:
    """One deterministic episode per seed (env.reset(seed=s)) of the checkpoint's actor."""
    import torch

    import salas_ray.envs  # noqa: F401  (registers the SALAS envs in this worker)
    from salas_ray.envs.physics_table import make_env
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    torch.set_num_threads(1)
    module = RLModule.from_checkpoint(module_path(checkpoint))
    environment = make_env(env, env_config)
    to_env = rollout_connectors(checkpoint, environment, action_map)
    kept: Dict[str, list] = {"module": [], "env": [], "obs": []}
    returns, lengths, physics = [], [], []
    try:
        for seed in seeds:
            obs, info = environment.reset(seed=int(seed))
            physics.append(dict(info.get("physics", {})))
            done, total, steps = False, 0.0, 0
            while not done:
                with torch.no_grad():
                    out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)[None]})
                out = to_env(rl_module=module, batch=out, episodes=[None], explore=False, shared_data={})
                action = out[Columns.ACTIONS_FOR_ENV][0]
                if keep_actions:
                    kept["module"].append(out[Columns.ACTIONS][0])
                    kept["env"].append(action)
                    kept["obs"].append(np.asarray(obs, np.float32))
                obs, reward, terminated, truncated, _ = environment.step(action)
                total += float(reward)
                steps += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(steps)
    finally:
        environment.close()
    stacked = {k: np.asarray(v, np.float32) if keep_actions else None for k, v in kept.items()}
    return Episodes(np.asarray(returns), np.asarray(lengths), physics,
                    stacked["module"], stacked["env"], stacked["obs"])
