"""Action datasets: every native action of a trained policy's deterministic rollouts (§4.2).

Rollouts run as parallel Ray tasks; episode i is seeded with `seed + i`, so the dataset is
the same whatever the number of workers. Actions are stored in the module's units, [-1, 1]^k
(the tanh outputs that `fit_latent_spaces` unsquashes), with the episode returns.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

from salas_ray.atomic import save_npz

from salas_ray.rollout import policy_episodes
from salas_ray.td3.checkpoints import module_path

@dataclass(frozen=True)
class ActionDataset:
    actions: np.ndarray  # (n, k) float32, in [-1, 1]
    episode_returns: np.ndarray  # (num_episodes,)
    episode_lengths: np.ndarray  # (num_episodes,)
    metadata: Dict[str, Any] = field(default_factory=dict)

    def save(self, path: str) -> None:
        """npz with actions, episode_returns, episode_lengths, metadata (JSON); atomic."""
        save_npz(path, self.metadata, actions=self.actions, episode_returns=self.episode_returns,
                 episode_lengths=self.episode_lengths)

    @classmethod
    def load(cls, path: str, *, expected_action_dim: Optional[int] = None) -> "ActionDataset":
        if not os.path.isfile(path):
            raise FileNotFoundError(f"action dataset {path!r} does not exist: run the action-dataset stage first")
        with np.load(path, allow_pickle=False) as data:
            missing = {"actions", "episode_returns", "episode_lengths"} - set(data.files)
            if missing:
                raise ValueError(f"{path!r} is not an action dataset: missing {sorted(missing)}")
            dataset = cls(data["actions"], data["episode_returns"], data["episode_lengths"],
                          json.loads(str(data["metadata"])) if "metadata" in data.files else {})
        if expected_action_dim is not None and dataset.actions.shape[1] != expected_action_dim:
            raise ValueError(
                f"action dataset {path!r} has {dataset.actions.shape[1]}-dim actions but the env has "
                f"{expected_action_dim}: collect the dataset in the same env"
            )
        return dataset


def rollout_actions(checkpoint: str, env: str, env_config: Dict[str, Any], lockstep: str, seeds: List[int]):
    """Deterministic episodes of the checkpoint's policy, one per seed: (actions, returns, lengths)."""
    episodes = policy_episodes(checkpoint, env, env_config, seeds, keep_actions=True, lockstep=lockstep)
    return episodes.module_actions, episodes.returns, episodes.lengths


def collect_action_dataset(
    checkpoint: str,
    *,
    env: str,
    env_config: Optional[Dict[str, Any]] = None,
    num_episodes: int = 1000,
    seed: int = 0,
    num_workers: Optional[int] = None,
    lockstep: str = "exact",
) -> ActionDataset:
    """Roll out `checkpoint` deterministically for `num_episodes` in `env` on Ray workers
    (`lockstep`: how each worker steps its episodes, as `rollout.policy_episodes`)."""
    from salas_ray.parallel import map_seed_chunks

    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    module_path(checkpoint)  # fail here, not in a worker
    env_config = dict(env_config or {})
    seeds = [seed + i for i in range(num_episodes)]
    parts = map_seed_chunks(rollout_actions, seeds, checkpoint, env, env_config, lockstep, num_workers=num_workers)
    return ActionDataset(
        actions=np.concatenate([p[0] for p in parts]),
        episode_returns=np.concatenate([p[1] for p in parts]),
        episode_lengths=np.concatenate([p[2] for p in parts]),
        metadata={"env": env, "env_config": env_config, "checkpoint": os.path.abspath(checkpoint),
                  "num_episodes": num_episodes, "seed": seed},
    )
