"""Replayed-transition batches for learner tests: what TD3.training_step hands the learner."""

import numpy as np

from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch


def replay_batch(n: int, B: int, obs_dim: int, act_dim: int, seed: int) -> MultiAgentBatch:
    """n * B random transitions (observations and actions in [-1, 1], a fifth terminated)."""
    rng = np.random.default_rng(seed)
    N = n * B
    cols = {
        Columns.OBS: rng.uniform(-1, 1, (N, obs_dim)).astype(np.float32),
        Columns.ACTIONS: rng.uniform(-1, 1, (N, act_dim)).astype(np.float32),
        Columns.REWARDS: rng.normal(size=N).astype(np.float32),
        Columns.NEXT_OBS: rng.uniform(-1, 1, (N, obs_dim)).astype(np.float32),
        Columns.TERMINATEDS: (rng.uniform(size=N) < 0.2).astype(np.float32),
    }
    return MultiAgentBatch({DEFAULT_MODULE_ID: SampleBatch(cols)}, env_steps=N)
