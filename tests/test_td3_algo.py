"""TD3 end to end on a local Ray: checkpoints, seeding, latent action spaces, SALAS envs."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

from salas_ray.td3 import TD3, TD3Config
from salas_ray.td3.connectors import TD3Exploration, UnsquashToEnvBounds

pytestmark = pytest.mark.slow
torch.set_num_threads(1)

SMALL = {"actor_hiddens": [32, 32], "critic_hiddens": [32, 32], "activation": "relu"}


def _config(seed=1, learning_starts=200, steps_per_iter=300, env="Pendulum-v1", **training):
    return (
        TD3Config()
        .environment(env)
        .training(num_steps_sampled_before_learning_starts=learning_starts,
                  train_batch_size_per_learner=64, actor_lr=1e-3, critic_lr=1e-3, **training)
        .env_runners(rollout_fragment_length=4)
        .rl_module(model_config=SMALL)
        .reporting(min_sample_timesteps_per_iteration=steps_per_iter)
        .debugging(seed=seed)
    )


def _learner_module(algo):
    return algo.learner_group._learner.module[DEFAULT_MODULE_ID]


def _runner_module(algo):
    m = algo.env_runner.module
    return m[DEFAULT_MODULE_ID] if DEFAULT_MODULE_ID in getattr(m, "_rl_modules", {}) else m


def _weights(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def _module_to_env(algo):
    return algo.env_runner._module_to_env


def _exploration_piece(algo):
    return next(p for p in _module_to_env(algo).connectors if isinstance(p, TD3Exploration))


OBS_BATCH = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (32, 3)).astype(np.float32))


def _actions(module):
    with torch.no_grad():
        return module.forward_inference({Columns.OBS: OBS_BATCH})[Columns.ACTIONS].clone()


def test_checkpoint_round_trip_is_exact(ray_session, tmp_path):
    algo = _config().build_algo()  # the buffer is in checkpoints by default
    restored = None
    try:
        for _ in range(2):
            algo.train()
        lifetime = algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME))
        assert lifetime >= 600 and len(algo.replay_buffer) == lifetime
        learner = algo.learner_group._learner
        assert learner._num_critic_updates[DEFAULT_MODULE_ID] > 300  # well past learning starts
        # The env runner acts with the learner's actor: in one process, its very parameters.
        torch.testing.assert_close(_actions(_runner_module(algo)), _actions(_learner_module(algo)), rtol=0, atol=0)
        assert algo._actor_shared
        assert all(p is q for p, q in zip(_runner_module(algo).actor.parameters(),
                                          _learner_module(algo).actor.parameters()))

        algo.save_to_path(str(tmp_path))
        restored = TD3.from_checkpoint(str(tmp_path))

        # Deterministic actions: learner and env-runner modules of both algos agree exactly.
        assert restored._actor_shared
        ref = _actions(_learner_module(algo))
        for m in (_learner_module(restored), _runner_module(restored)):
            torch.testing.assert_close(_actions(m), ref, rtol=0, atol=0)
        _assert_same_weights(_weights(_learner_module(restored)), _weights(_learner_module(algo)))

        # Replay buffer contents and ring position.
        b0, b1 = algo.replay_buffer, restored.replay_buffer
        assert (len(b1), b1._next, b1.num_added_lifetime) == (len(b0), b0._next, b0.num_added_lifetime)
        for k in b0._data:
            np.testing.assert_array_equal(b1._data[k][: len(b0)], b0._data[k][: len(b0)])

        # TD3's own counters and RNGs.
        l0, l1 = algo.learner_group._learner, restored.learner_group._learner
        assert l1._num_critic_updates == l0._num_critic_updates
        assert l1._num_actor_updates == l0._num_actor_updates
        assert torch.equal(l1._noise_generator.get_state(), l0._noise_generator.get_state())
        assert restored._updates_owed == algo._updates_owed
        assert restored._replay_rng.bit_generator.state == algo._replay_rng.bit_generator.state
        assert restored.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME)) == lifetime
        assert restored.training_iteration == algo.training_iteration
        e0, e1 = _exploration_piece(algo), _exploration_piece(restored)
        assert e1._num_explore_steps == e0._num_explore_steps
        assert e1._rng.bit_generator.state == e0._rng.bit_generator.state

        # One more replayed update (the path training_step takes) is bit-identical:
        # same replay indices, same smoothing noise, same Adam state, same delay phase.
        n, B = 3, algo.config.train_batch_size_per_learner
        results = []
        for a in (algo, restored):
            cols = a.replay_buffer.sample(n * B, a._replay_rng)
            batch = MultiAgentBatch({DEFAULT_MODULE_ID: SampleBatch(cols)}, env_steps=n * B)
            a.learner_group.update(batch=batch)
            results.append((cols, _weights(_learner_module(a))))
        for k in results[0][0]:
            np.testing.assert_array_equal(results[0][0][k], results[1][0][k])
        _assert_same_weights(results[0][1], results[1][1])
        assert l1._num_actor_updates == l0._num_actor_updates
        # And the weights did move (the comparison above is not vacuous).
        assert not torch.equal(_actions(_learner_module(algo)), ref)
    finally:
        algo.stop()
        if restored is not None:
            restored.stop()


def _first_iteration(seed):
    algo = _config(seed=seed, learning_starts=100, steps_per_iter=400).build_algo()
    try:
        r = algo.train()
        return (r[ENV_RUNNER_RESULTS]["episode_return_mean"], _weights(_learner_module(algo)),
                algo.replay_buffer._data[Columns.ACTIONS][:400].copy())
    finally:
        algo.stop()


def test_same_seed_same_run_different_seed_different_run(ray_session):
    ret_a, w_a, act_a = _first_iteration(7)
    ret_b, w_b, act_b = _first_iteration(7)
    ret_c, w_c, act_c = _first_iteration(8)
    assert np.isfinite(ret_a)
    assert ret_a == ret_b
    np.testing.assert_array_equal(act_a, act_b)
    _assert_same_weights(w_a, w_b)
    assert ret_c != ret_a
    assert not np.array_equal(act_a, act_c)
    assert any(not torch.equal(w_a[k], w_c[k]) for k in w_a)


def test_update_ratio_and_learning_starts(ray_session):
    # training_intensity 128 with batch 64: 2 gradient steps per env step once learning starts.
    algo = _config(learning_starts=204, steps_per_iter=200, training_intensity=128).build_algo()
    try:
        learner = algo.learner_group._learner
        algo.train()  # 200 steps (fragments of 4): all warm-up, no updates
        assert algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME)) == 200
        assert learner._num_critic_updates[DEFAULT_MODULE_ID] == 0
        algo.train()
        steps = algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME))
        # Updates start with the fragment that reaches learning_starts (steps 201-204) and
        # pay for that whole fragment.
        assert learner._num_critic_updates[DEFAULT_MODULE_ID] == 2 * (steps - 200)
        assert learner._num_actor_updates[DEFAULT_MODULE_ID] == steps - 200
    finally:
        algo.stop()


class FirstLatentToNative(ConnectorV2):
    """A stand-in latent-to-native map: the env gets the mean of the latent coordinates."""

    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        batch[Columns.ACTIONS_FOR_ENV] = np.asarray(batch[Columns.ACTIONS]).mean(-1, keepdims=True)
        return batch


def test_latent_module_action_space(ray_session):
    # The module acts in a 3-D latent box while Pendulum takes a 1-D torque in [-2, 2].
    latent = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    config = (
        _config(learning_starts=300, steps_per_iter=200)
        .rl_module(rl_module_spec=RLModuleSpec(action_space=latent, model_config=SMALL))
        .env_runners(module_to_env_connector=lambda env, spaces=None: FirstLatentToNative())
    )
    algo = config.build_algo()
    try:
        assert _learner_module(algo).act_dim == 3 and _runner_module(algo).act_dim == 3
        assert algo.replay_buffer.act_dim == 3
        algo.train()  # warm-up
        acts = algo.replay_buffer._data[Columns.ACTIONS][: len(algo.replay_buffer)]
        assert acts.shape[1] == 3 and len(acts) >= 200
        # Uniform over the latent box in all three coordinates.
        assert acts.min() >= -1 and acts.max() <= 1
        np.testing.assert_allclose(acts.var(0), 1 / 3, atol=0.08)
        algo.train()  # learning has started
        assert algo.learner_group._learner._num_critic_updates[DEFAULT_MODULE_ID] > 0
        # The module-to-env pipeline: noise in the latent box, then the user's map, then the
        # env's bounds (Pendulum: [-2, 2]).
        pieces = [type(p) for p in _module_to_env(algo).connectors]
        assert pieces.index(TD3Exploration) < pieces.index(FirstLatentToNative) < pieces.index(UnsquashToEnvBounds)
        latent_actions = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.0], [0.5, 0.5, -0.4]], np.float32)
        out = _module_to_env(algo)(rl_module=_runner_module(algo), batch={Columns.ACTIONS: torch.from_numpy(latent_actions)},
                                   episodes=[None] * 3, explore=False)
        np.testing.assert_array_equal(out[Columns.ACTIONS], latent_actions)  # what the buffer keeps
        np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV], 2.0 * latent_actions.mean(-1, keepdims=True), rtol=1e-6)
        # Episodes store the latent action.
        eps = algo.env_runner.sample(num_timesteps=8, explore=False)
        for ep in eps:
            assert np.asarray(ep.get_actions()).shape[-1] == 3
    finally:
        algo.stop()


def test_salas_env_one_iteration(ray_session):
    import salas_ray.envs  # noqa: F401  (registers the envs)

    algo = _config(env="salas/ReacherTracker4-v3", learning_starts=64, steps_per_iter=128).build_algo()
    try:
        r = algo.train()
        assert r[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED_LIFETIME] >= 128
        learner = r["learners"][DEFAULT_MODULE_ID]
        assert np.isfinite(learner["critic_loss"])
        assert algo.learner_group._learner._num_critic_updates[DEFAULT_MODULE_ID] > 0
        env_space = algo.env_runner.env.single_action_space
        assert _learner_module(algo).act_dim == int(np.prod(env_space.shape))
        assert algo.replay_buffer.obs_dim == int(np.prod(algo.env_runner.env.single_observation_space.shape))
    finally:
        algo.stop()


def test_reported_update_counters_are_lifetime_counts(ray_session):
    algo = _config(learning_starts=100, steps_per_iter=200).build_algo()
    try:
        algo.train()
        r = algo.train()
        learner = algo.learner_group._learner
        reported = r["learners"][DEFAULT_MODULE_ID]
        assert reported["num_critic_updates_lifetime"] == learner._num_critic_updates[DEFAULT_MODULE_ID]
        assert reported["num_actor_updates_lifetime"] == learner._num_actor_updates[DEFAULT_MODULE_ID]
    finally:
        algo.stop()


def test_step_and_episode_counters_add_up_with_the_lean_paths(ray_session):
    """The env runner logs its sampled counters once per iteration and the local learner takes
    the replayed columns directly (td3/env_runner.py, TD3TorchLearner.update_from_columns): the
    results must still count every env step, episode and trained row, per iteration and lifetime."""
    # Pendulum: 200-step episodes, so 2 iterations of 300 steps complete 3 episodes.
    algo = _config(learning_starts=100, steps_per_iter=300).build_algo()
    try:
        first, second = algo.train(), algo.train()
        runners = second[ENV_RUNNER_RESULTS]
        assert first[ENV_RUNNER_RESULTS]["num_env_steps_sampled"] == 300
        assert runners["num_env_steps_sampled"] == 300
        assert runners[NUM_ENV_STEPS_SAMPLED_LIFETIME] == 600
        assert runners["num_episodes_lifetime"] == 3
        assert runners["num_module_steps_sampled_lifetime"][DEFAULT_MODULE_ID] == 600
        learner = second["learners"]
        # One update per env step from the fragment that reaches the 100 warm-up steps (steps
        # 97-100) on, each of batch 64, in one learner call per 4-step fragment.
        updates = 600 - 96
        assert learner["__all_modules__"]["num_env_steps_trained_lifetime"] == updates * 64
        assert learner[DEFAULT_MODULE_ID]["num_critic_updates_lifetime"] == updates
        assert learner[DEFAULT_MODULE_ID]["weights_seq_no"] == updates // 4
    finally:
        algo.stop()


def test_training_step_timers_time_every_fragment(ray_session, monkeypatch):
    """TD3's training step looks its timers up once per iteration (TD3._timer): every fragment's
    sampling, and every learner call's replay sample, update and weight sync, is still pushed
    into the Stats object the results read, in every iteration; none before it first runs."""
    from ray.rllib.utils.metrics import TIMERS
    from ray.rllib.utils.metrics.stats.ema import EmaStats

    pushed = []
    push = EmaStats.push
    monkeypatch.setattr(EmaStats, "push", lambda self, value: (pushed.append(self), push(self, value))[1])
    names = ("env_runner_sampling_timer", "replay_buffer_sampling_timer", "learner_update_timer",
             "synch_weights")
    algo = _config(learning_starts=300, steps_per_iter=200).build_algo()  # fragments of 4 steps
    try:
        for iteration in range(3):
            pushed.clear()
            result = algo.train()
            timers = {name: algo.metrics._get_key((TIMERS, name)) for name in names
                      if (TIMERS, name) in algo.metrics}
            counts = {name: sum(p is stats for p in pushed) for name, stats in timers.items()}
            if iteration == 0:  # learning starts at step 300: no update yet, and no update timers
                assert counts == {"env_runner_sampling_timer": 50}
            else:  # the fragment that reaches step 300 is the first with updates
                fragments_with_updates = 50 if iteration == 2 else 26  # ends at 300, 304, ..., 400
                assert counts == {"env_runner_sampling_timer": 50,
                                  **{name: fragments_with_updates for name in names[1:]}}
            assert all(0 < result[TIMERS][name] < 10 for name in timers)
    finally:
        algo.stop()


def test_remote_env_runners_with_several_sub_envs(ray_session):
    """The RLlib way to scale sampling: remote env runners, several envs each; weights follow."""
    algo = (_config(learning_starts=100, steps_per_iter=200)
            .env_runners(num_env_runners=2, num_envs_per_env_runner=2, rollout_fragment_length=8)).build_algo()
    try:
        r = algo.train()
        steps = r["env_runners"]["num_env_steps_sampled_lifetime"]
        assert steps >= 200 and steps % 32 == 0  # 2 runners x 2 envs x 8 steps per fragment
        assert algo.replay_buffer.num_added_lifetime == steps
        learner = _learner_module(algo)
        assert r["learners"][DEFAULT_MODULE_ID]["num_critic_updates_lifetime"] == \
            algo.learner_group._learner._num_critic_updates[DEFAULT_MODULE_ID] > 0
        # Remote runners act with the learner's latest actor.
        remote = algo.env_runner_group.foreach_env_runner(
            lambda runner: {k: v.clone() for k, v in runner.module["default_policy"].actor.state_dict().items()}
            if DEFAULT_MODULE_ID in getattr(runner.module, "_rl_modules", {})
            else {k: v.clone() for k, v in runner.module.actor.state_dict().items()},
            local_env_runner=False,
        )
        assert len(remote) == 2
        for weights in remote:
            _assert_same_weights(weights, {k: v.detach() for k, v in learner.actor.state_dict().items()})
    finally:
        algo.stop()


def test_td3_runs_as_a_tune_trainable(ray_session, tmp_path):
    from ray import tune

    from salas_ray.td3 import TD3, EVAL_ENV_STEPS

    config = (_config(learning_starts=100, steps_per_iter=200)
              .evaluation(evaluation_interval=1, evaluation_duration=1, evaluation_duration_unit="episodes"))
    tuner = tune.Tuner(
        TD3,
        param_space=config,
        tune_config=tune.TuneConfig(num_samples=1),
        run_config=tune.RunConfig(name="td3_tune", storage_path=str(tmp_path),
                                  stop={"env_runners/num_env_steps_sampled_lifetime": 400},
                                  checkpoint_config=tune.CheckpointConfig(checkpoint_at_end=True)),
    )
    results = tuner.fit()
    assert not results.errors
    result = results[0]
    assert result.metrics["env_runners"]["num_env_steps_sampled_lifetime"] >= 400
    assert result.metrics["evaluation"][EVAL_ENV_STEPS] == result.metrics["env_runners"]["num_env_steps_sampled_lifetime"]
    assert result.checkpoint is not None
    restored = TD3.from_checkpoint(result.checkpoint.path)
    try:
        assert restored._num_env_steps_sampled == result.metrics["env_runners"]["num_env_steps_sampled_lifetime"]
    finally:
        restored.stop()


def test_fine_tuning_starts_from_the_source_networks_and_acts_with_them(ray_session, tmp_path):
    source = _config(seed=3, learning_starts=100, steps_per_iter=200).build_algo()
    try:
        source.train()  # 200 steps, 100 of them with updates: weights differ from any init
        source.save_to_path(str(tmp_path))
        source_weights = _weights(_learner_module(source))
        source_actions = _actions(_learner_module(source))
    finally:
        source.stop()
    fresh = _config(seed=4).build_algo()
    tuned = _config(seed=4, learning_starts=400, init_weights_from=str(tmp_path), warmup_actions="policy").build_algo()
    try:
        # Every network (actor, critics, both targets) and the env runner's actor start as the source's.
        _assert_same_weights(_weights(_learner_module(tuned)), source_weights)
        torch.testing.assert_close(_actions(_runner_module(tuned)), source_actions, rtol=0, atol=0)
        assert not torch.equal(_actions(_learner_module(fresh)), source_actions)
        tuned.train()  # 300 of a 400-step warm-up: no updates yet, but actions come from the policy + noise
        assert tuned.learner_group._learner._num_critic_updates[DEFAULT_MODULE_ID] == 0
        data = tuned.replay_buffer._data
        n = len(tuned.replay_buffer)
        with torch.no_grad():
            policy = _learner_module(tuned).forward_inference(
                {Columns.OBS: torch.as_tensor(data["obs"][:n])})[Columns.ACTIONS].numpy()
        gap = np.abs(data["actions"][:n] - policy).mean()
        assert gap < 0.1, gap  # Gaussian(0.1) noise: E|noise| ~ 0.08; uniform actions would be ~0.5 away
    finally:
        fresh.stop()
        tuned.stop()


def test_fine_tuning_rejects_a_checkpoint_that_does_not_fit(ray_session, tmp_path):
    with pytest.raises(ValueError, match="no TD3 checkpoint"):
        _config(init_weights_from=str(tmp_path / "missing")).validate()
    source = _config(seed=3, learning_starts=50, steps_per_iter=100).build_algo()
    try:
        source.save_to_path(str(tmp_path))
    finally:
        source.stop()
    wide = _config(init_weights_from=str(tmp_path)).rl_module(
        model_config={**SMALL, "actor_hiddens": [48, 48], "critic_hiddens": [48, 48]})
    with pytest.raises(ValueError, match="do not fit this config"):
        wide.build_algo()
    with pytest.raises(ValueError, match="warmup_actions must be"):
        _config(warmup_actions="random").validate()
