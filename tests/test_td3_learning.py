"""TD3 learns Pendulum-v1 in a few thousand steps (deterministic evaluation)."""

import numpy as np
import pytest
import torch

from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

from salas_ray.td3 import EVAL_ENV_STEPS, TD3Config

pytestmark = pytest.mark.slow
torch.set_num_threads(1)

# Random actions score about -1200 to -1500 on Pendulum-v1. With this seed TD3 reaches about
# -160 by 7k steps here (seeds 1, 2, 3 gave -164, -467, -224 at 6k steps and -155, -173, -176
# at 8k when the test was written).
THRESHOLD = -600.0


def test_td3_learns_pendulum(ray_session):
    iterations = 7
    algo = (
        TD3Config()
        .environment("Pendulum-v1")
        .env_runners(rollout_fragment_length=16)
        .training(num_steps_sampled_before_learning_starts=1000, actor_lr=1e-3, critic_lr=1e-3)
        .rl_module(model_config={"actor_hiddens": [64, 64], "critic_hiddens": [64, 64]})
        .reporting(min_sample_timesteps_per_iteration=1000)
        .evaluation(evaluation_interval=iterations, evaluation_duration=5,
                    evaluation_duration_unit="episodes")
        .debugging(seed=1)
        .build_algo()
    )
    try:
        first_returns = None
        for i in range(iterations):
            r = algo.train()
            if i == 0:
                first_returns = r[ENV_RUNNER_RESULTS]["episode_return_mean"]
                assert "evaluation" not in r or EVAL_ENV_STEPS not in r["evaluation"]
        lifetime = r[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED_LIFETIME]
        assert 7000 <= lifetime <= 7100
        ev = r["evaluation"]
        assert ev[EVAL_ENV_STEPS] == lifetime
        assert ev[ENV_RUNNER_RESULTS]["num_episodes"] == 5
        eval_return = ev[ENV_RUNNER_RESULTS]["episode_return_mean"]
        print(f"first-iteration (random) return {first_returns:.0f}, eval return at {lifetime} steps {eval_return:.0f}")
        assert first_returns < -900  # warm-up is random
        assert eval_return > THRESHOLD, f"TD3 did not learn Pendulum: eval return {eval_return}"
        learner = algo.learner_group._learner
        assert learner._num_critic_updates[DEFAULT_MODULE_ID] == lifetime - 1008 + 16
        assert np.isfinite(r["learners"][DEFAULT_MODULE_ID]["critic_loss"])
    finally:
        algo.stop()
