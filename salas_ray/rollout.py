"""Deterministic episodes of a trained TD3 policy, outside RLlib's env runners (datasets, sweeps).

One action path: the policy's actions reach the env through the module-to-env connector
pipeline the checkpoint's own config builds (TD3Exploration with explore off, the latent map
for latent agents, UnsquashToEnvBounds), the very pieces training and evaluation run. Nothing
here re-implements a map, a squash or a rescaling. The episodes run in lockstep
(`td3.lockstep`), as evaluation's do.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np

from salas_ray.tune_io.relocation import relocated
from salas_ray.td3.checkpoints import module_path
from salas_ray.td3.lockstep import LOCKSTEP_WIDTH
from salas_ray.td3.td3 import checkpoint_config

logger = logging.getLogger(__name__)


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
    lockstep: str = "exact",
) -> Episodes:
    """One deterministic episode per seed (env.reset(seed=s)) of the checkpoint's actor.

    `lockstep` (as `TD3Config.evaluation(evaluation_lockstep=...)`): "exact" steps the episodes together,
    each action rounded as a one-row forward rounds it (the same episodes as "sequential", bit for bit);
    "batched" with plain batched matmuls (last bits may differ); "sequential" one episode at a time.
    """
    import torch

    import salas_ray.envs  # noqa: F401  (registers the SALAS envs in this worker)
    from salas_ray.envs.physics_table import make_env
    from salas_ray.td3.lockstep import NotExact, lockstep_actions, module_actions, run_lockstep
    from salas_ray.td3.td3 import LOCKSTEP_MODES
    from ray.rllib.core.rl_module.rl_module import RLModule

    if lockstep not in LOCKSTEP_MODES:
        raise ValueError(f"lockstep must be one of {LOCKSTEP_MODES}, got {lockstep!r}")
    torch.set_num_threads(1)
    module = RLModule.from_checkpoint(module_path(checkpoint))
    if lockstep == "exact" and not hasattr(module, "act_row_by_row"):
        lockstep = "sequential"  # no row-exact actor: exact only one episode at a time
    width = 1 if lockstep == "sequential" else max(1, min(len(seeds), LOCKSTEP_WIDTH))
    envs = [make_env(env, env_config) for _ in range(width)]
    to_env = rollout_connectors(checkpoint, envs[0], action_map)

    one_row = module_actions(module, to_env, row_by_row=False)
    stepped = one_row if lockstep == "sequential" else lockstep_actions(module, to_env, lockstep)
    start = lambda j, environment: environment.reset(seed=int(seeds[j]))  # noqa: E731
    try:
        try:
            done = run_lockstep(envs, start, stepped, len(seeds), keep=keep_actions)
        except NotExact as err:
            logger.warning("policy_episodes: running the episodes one at a time: %s", err)
            done = run_lockstep(envs[:1], start, one_row, len(seeds), keep=keep_actions)
    finally:
        for environment in envs:
            environment.close()
    physics = [dict(info.get("physics", {})) for info in done.infos]
    kept: Dict[str, Optional[np.ndarray]] = {"module": None, "env": None, "obs": None}
    if keep_actions:
        def stacked(per_episode, width_of):
            rows = [row for episode in per_episode for row in episode]
            return np.asarray(rows, np.float32) if rows else np.zeros((0, width_of), np.float32)

        kept = {"module": stacked(done.module_actions, module_action_dim(module)),
                "env": stacked(done.env_actions, envs[0].action_space.shape[0]),
                "obs": stacked([episode[:-1] for episode in done.observations], envs[0].observation_space.shape[0])}
    return Episodes(np.asarray(done.returns), np.asarray(done.lengths), physics,
                    kept["module"], kept["env"], kept["obs"])


def module_action_dim(module) -> int:
    """The width of an RLModule's actions (its action space's)."""
    return int(np.prod(module.action_space.shape))
