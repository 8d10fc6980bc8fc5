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

MODULE_SUBDIR = os.path.join("learner_group", "learner", "rl_module", "default_policy")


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


def rollout_actions(checkpoint: str, env: str, env_config: Dict[str, Any], seeds: List[int]):
    """Deterministic episodes of the checkpoint's policy, one per seed: (actions, returns, lengths)."""
    import gymnasium as gym
    import torch

    import salas_ray  # noqa: F401  (registers the SALAS envs in this worker)
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    torch.set_num_threads(1)
    module = RLModule.from_checkpoint(module_path(checkpoint))
    environment = gym.make(env, **env_config)
    actions, returns, lengths = [], [], []
    try:
        for seed in seeds:
            obs, _ = environment.reset(seed=int(seed))
            done, total, steps = False, 0.0, 0
            while not done:
                with torch.no_grad():
                    out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)[None]})
                unit = out[Columns.ACTIONS][0].numpy().astype(np.float32)
                low, high = environment.action_space.low, environment.action_space.high
                obs, reward, terminated, truncated, _ = environment.step(low + (unit + 1.0) * (high - low) / 2.0)
                actions.append(unit)
                total += float(reward)
                steps += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(steps)
    finally:
        environment.close()
    return np.asarray(actions, np.float32), np.asarray(returns), np.asarray(lengths)


def collect_action_dataset(
    checkpoint: str,
    *,
    env: str,
    env_config: Optional[Dict[str, Any]] = None,
    num_episodes: int = 1000,
    seed: int = 0,
    num_workers: Optional[int] = None,
) -> ActionDataset:
    """Roll out `checkpoint` deterministically for `num_episodes` in `env` on Ray workers."""
    from salas_ray.parallel import map_seed_chunks

    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    module_path(checkpoint)  # fail here, not in a worker
    env_config = dict(env_config or {})
    seeds = [seed + i for i in range(num_episodes)]
    parts = map_seed_chunks(rollout_actions, seeds, checkpoint, env, env_config, num_workers=num_workers)
    return ActionDataset(
        actions=np.concatenate([p[0] for p in parts]),
        episode_returns=np.concatenate([p[1] for p in parts]),
        episode_lengths=np.concatenate([p[2] for p in parts]),
        metadata={"env": env, "env_config": env_config, "checkpoint": os.path.abspath(checkpoint),
                  "num_episodes": num_episodes, "seed": seed},
    )
