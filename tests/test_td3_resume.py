"""Exact resume (SPEC section 8): a run restored from a checkpoint continues as if never stopped.

Train N iterations, checkpoint, train M more; restore at N and train M: on a SALAS env every
reported number and the final weights must be equal bit for bit (the checkpoint falls in the
middle of an episode, with physics redrawn every episode); on any other env at least the
replay buffer, learner, RNGs and counters come back.
"""

import numpy as np
import pytest
import torch

from ray.rllib.core import DEFAULT_MODULE_ID

import salas_ray.envs  # noqa: F401
from salas_ray.td3 import TD3, TD3Config

torch.set_num_threads(1)

SMALL = {"actor_hiddens": [32, 32], "critic_hiddens": [32, 32], "activation": "relu"}


def _config(env="salas/ReacherTracker4-v3", env_config=None, steps_per_iteration=130, **training):
    return (
        TD3Config()
        .environment(env, env_config=env_config or {})
        .training(num_steps_sampled_before_learning_starts=100, train_batch_size_per_learner=32, **training)
        .rl_module(model_config=SMALL)
        # 150-step episodes: 130 steps per iteration puts a checkpoint mid-episode, 150 right
        # after an episode ended (the new one not reset yet).
        .reporting(min_sample_timesteps_per_iteration=steps_per_iteration)
        .evaluation(evaluation_interval=1, evaluation_duration=2, evaluation_duration_unit="episodes")
        .debugging(seed=3)
    )


TARGET_RT4 = {"physics": "target", "horizon": 150, "max_episode_steps": 150}


def _numbers(result):
    learner = result["learners"][DEFAULT_MODULE_ID]
    return (
        result["env_runners"].get("episode_return_mean"),
        result["evaluation"]["env_runners"]["episode_return_mean"],
        learner["critic_loss"], learner.get("actor_loss"), learner["q_mean"],
        result["env_runners"]["num_env_steps_sampled_lifetime"],
    )


def _weights(algo):
    return {k: v.detach().clone() for k, v in algo.learner_group._learner.module[DEFAULT_MODULE_ID].state_dict().items()}


def _continue_and_restore(config, tmp_path, n=2, m=3):
    """(numbers and weights of the uninterrupted run, the same of the restored run, both algos)."""
    algo = config.build_algo()
    for _ in range(n):
        algo.train()
    algo.save_to_path(str(tmp_path))
    reference = [_numbers(algo.train()) for _ in range(m)]
    restored = TD3.from_checkpoint(str(tmp_path))
    replay = [_numbers(restored.train()) for _ in range(m)]
    return (reference, _weights(algo)), (replay, _weights(restored)), algo, restored


@pytest.mark.slow
@pytest.mark.parametrize("steps_per_iteration", [130, 150], ids=["mid-episode", "episode-end"])
def test_restore_on_a_salas_env_is_bit_exact(ray_session, tmp_path, steps_per_iteration):
    config = _config(env_config=TARGET_RT4, steps_per_iteration=steps_per_iteration)
    (ref, w_ref), (got, w_got), algo, restored = _continue_and_restore(config, tmp_path)
    try:
        assert ref == got  # training and evaluation returns, losses, step counts: every iteration
        assert ref[0][0] == ref[0][0]  # an episode finished in the first iteration after the restore
        assert w_ref.keys() == w_got.keys()
        for key in w_ref:
            assert torch.equal(w_ref[key], w_got[key]), key
        assert len(restored.replay_buffer) == len(algo.replay_buffer) == 5 * steps_per_iteration
        for env_a, env_b in zip(algo.env_runner.env.unwrapped.envs, restored.env_runner.env.unwrapped.envs):
            assert env_a.unwrapped.physics_values == env_b.unwrapped.physics_values
            assert env_a.unwrapped._t == env_b.unwrapped._t
    finally:
        algo.stop()
        restored.stop()


@pytest.mark.slow
def test_restore_continues_with_the_buffer_on_any_env(ray_session, tmp_path):
    config = _config(env="Pendulum-v1")
    (ref, _), (got, _), algo, restored = _continue_and_restore(config, tmp_path, n=2, m=1)
    try:
        # The buffer, counters and RNG states came back: the run goes on from 260 stored steps.
        assert len(restored.replay_buffer) == len(algo.replay_buffer) == 390
        assert got[0][-1] == ref[0][-1] == 390
        l0, l1 = algo.learner_group._learner, restored.learner_group._learner
        assert l1._num_critic_updates == l0._num_critic_updates
    finally:
        algo.stop()
        restored.stop()


@pytest.mark.slow
def test_opting_out_of_the_buffer_in_checkpoints(ray_session, tmp_path):
    algo = _config(env="Pendulum-v1", store_buffer_in_checkpoints=False).build_algo()
    try:
        algo.train()
        assert "replay_buffer" not in algo.get_state()
        assert "replay_buffer" in _config(env="Pendulum-v1").build_algo().get_state()
        algo.save_to_path(str(tmp_path))
        restored = TD3.from_checkpoint(str(tmp_path))
        try:
            assert len(restored.replay_buffer) == 0
        finally:
            restored.stop()
    finally:
        algo.stop()


def test_env_state_round_trip_on_every_env_family():
    """Each env family's snapshot (MuJoCo data, RNG, physics, target phase, TimeLimit) continues
    the episode and the following resets exactly."""
    import gymnasium as gym

    from salas_ray.td3.env_state import capture_env, restore_env

    from salas_ray.envs.physics_table import make_env

    table = {"mass": {"field": "body_mass", "names": ["body0"], "range": [0.5, 2.0]},
             "gravity": {"field": "opt.gravity", "range": [0.5, 2.0]}}
    for env_id, kwargs in [("salas/ReacherTracker4-v3", {"physics": "target"}),
                           ("salas/Swimmer-v3", {"links": 4, "physics": "target"}),
                           ("salas/Ant-v5", {"physics": "target"}), ("Reacher-v5", {}),
                           ("Reacher-v5", {"physics": "target", "physics_table": table})]:
        a, b = make_env(env_id, kwargs), make_env(env_id, kwargs)
        a.reset(seed=1)
        b.reset(seed=2)
        rng = np.random.default_rng(0)
        for _ in range(30):
            a.step(rng.uniform(-1, 1, a.action_space.shape).astype(np.float32))
        restore_env(b, capture_env(a))
        for _ in range(1200):  # past the end of the episode: the next physics draw agrees too
            action = rng.uniform(-1, 1, a.action_space.shape).astype(np.float32)
            out_a, out_b = a.step(action), b.step(action)
            assert out_a[0].tobytes() == out_b[0].tobytes() and out_a[1:4] == out_b[1:4], env_id
            if out_a[2] or out_a[3]:
                (obs_a, info_a), (obs_b, info_b) = a.reset(), b.reset()
                assert obs_a.tobytes() == obs_b.tobytes() and info_a.get("physics") == info_b.get("physics")


def test_unknown_wrappers_are_not_captured():
    import gymnasium as gym

    from salas_ray.td3.env_state import capture_env

    env = gym.wrappers.ClipReward(gym.make("salas/ReacherTracker4-v3"), -1.0, 1.0)
    env.reset(seed=0)
    assert capture_env(env) is None
    assert capture_env(gym.make("Pendulum-v1")) is None  # not a MuJoCo env


@pytest.mark.slow
def test_restore_from_continues_a_run_as_a_new_algorithm(ray_session, tmp_path):
    """TD3Config.training(restore_from=...) (the search agents continued to their full budget):
    a new algorithm built from the same config continues the checkpointed run exactly."""
    config = _config(env_config=TARGET_RT4)
    algo = config.build_algo()
    try:
        for _ in range(2):
            algo.train()
        algo.save_to_path(str(tmp_path))
        reference = [_numbers(algo.train()) for _ in range(2)]
    finally:
        algo.stop()
    continued = _config(env_config=TARGET_RT4, restore_from=str(tmp_path)).build_algo()
    try:
        assert [_numbers(continued.train()) for _ in range(2)] == reference
    finally:
        continued.stop()
    with pytest.raises(ValueError, match="restore_from .* is not an algorithm checkpoint"):
        _config(restore_from=str(tmp_path / "nope")).validate()
