"""Episodes in lockstep (issue 29, section 1): the same episodes as one at a time, faster.

"exact" lockstep must give RLlib's sequential evaluation bit for bit (every metric but timers),
on a SALAS env and on a Gymnasium env with a physics table whose episodes end early; datasets
and sweeps (`rollout.policy_episodes`) likewise. "batched" may differ in the last bits only.
An env that draws from its RNG while it steps cannot be started from snapshots: the runner
notices, warns and evaluates that env one episode at a time, with RLlib's results.
"""

import copy
import logging

import gymnasium as gym
import numpy as np
import pytest
import torch
from ray.tune.utils import flatten_dict

import salas_ray.envs  # noqa: F401  (registers the SALAS envs)
from salas_ray.envs.reacher_tracker import ReacherTrackerEnv
from salas_ray.latent.actions import row_by_row
from salas_ray.td3 import TD3Config
from salas_ray.td3.env_state import capture_env, restore_env
from salas_ray.td3.lockstep import NotExact, checked_first_batch, rng_states, run_lockstep, twin_env, wrapper_chain
from salas_ray.td3.torch.td3_torch_rl_module import Actor
from tests.helpers import checkpoint_after_one_iteration

RT4 = "salas/ReacherTracker4-v3"
HOPPER_TABLE = {"torso_mass": {"field": "body_mass", "names": ["torso"], "range": [0.5, 2.0], "mode": "scale"},
                "friction": {"field": "geom_friction", "names": "all", "range": [0.5, 1.5], "mode": "scale"}}


# ---- the loop ----------------------------------------------------------------------------------

class CountdownEnv(gym.Env):
    """Episode j lasts 2 + (j * 7) % 5 steps; obs = [j, steps left]; reward = the action's sum."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def start(self, j):
        self.j, self.left = j, 2 + (j * 7) % 5
        return np.array([j, self.left], np.float64), {"episode": j}

    def step(self, action):
        self.left -= 1
        return np.array([self.j, self.left], np.float64), float(action[0]), self.left == 0, False, {}


def _act(obs):
    actions = np.tanh(obs[:, :1] * 0.1 + obs[:, 1:] * 0.01).astype(np.float32)
    return actions, actions


@pytest.mark.parametrize("width", [1, 3, 10])
def test_episodes_come_back_in_order_whatever_the_width_and_leave_as_they_end(width):
    envs = [CountdownEnv() for _ in range(width)]
    ended = []
    done = run_lockstep(envs, lambda j, env: env.start(j), _act, 10, keep=True,
                        on_end=lambda j, env: ended.append(j) or env.j)
    lengths = [2 + (j * 7) % 5 for j in range(10)]
    assert done.lengths == lengths
    assert [info["episode"] for info in done.infos] == list(range(10))
    assert done.ended == list(range(10))  # on_end saw each episode in the env it ran in
    assert sorted(ended) == list(range(10)) and (width == 1) == (ended == sorted(ended))
    for j in range(10):
        assert len(done.observations[j]) == lengths[j] + 1 and len(done.env_actions[j]) == lengths[j]
        expected = [float(_act(np.array([[j, lengths[j] - t]], np.float32))[0][0, 0]) for t in range(lengths[j])]
        assert done.rewards[j] == expected
        assert done.returns[j] == sum(expected)
    assert all(done.terminated)


def test_a_batch_checked_against_one_row_refuses_a_difference():
    exact = checked_first_batch(_act, _act)
    assert exact(np.ones((4, 2), np.float32))[0].shape == (4, 1)

    def off_by_a_bit(obs):
        a, b = _act(obs)
        return a, np.nextafter(b, 2).astype(np.float32)

    with pytest.raises(NotExact):
        checked_first_batch(off_by_a_bit, _act)(np.ones((4, 2), np.float32))


# ---- rounding: each row as a one-row product -----------------------------------------------------

@pytest.mark.parametrize("hiddens, obs_dim, act_dim", [([256, 256], 13, 4), ([64, 64], 13, 4), ([400, 300], 27, 8)])
def test_the_actor_row_by_row_rounds_as_its_one_row_forward(hiddens, obs_dim, act_dim):
    from ray.rllib.core.columns import Columns
    from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule

    torch.manual_seed(0)
    module = TD3TorchRLModule(observation_space=gym.spaces.Box(-10, 10, (obs_dim,)),
                              action_space=gym.spaces.Box(-1, 1, (act_dim,)), inference_only=False,
                              model_config={"actor_hiddens": hiddens, "critic_hiddens": hiddens, "activation": "relu"})
    obs = torch.randn(100, obs_dim) * 3
    one_row = torch.cat([module.forward_inference({Columns.OBS: obs[i:i + 1]})[Columns.ACTIONS] for i in range(100)])
    assert torch.equal(module.act_row_by_row(obs), one_row)
    assert isinstance(module.actor, Actor)


@pytest.mark.parametrize("dim, k", [(1, 4), (3, 20), (19, 64)])
def test_numpy_row_by_row_rounds_as_one_row_products(dim, k):
    rng = np.random.default_rng(dim)
    w = rng.standard_normal((k, dim)).astype(np.float32).T  # a transposed view, as the decoders pass
    x = rng.uniform(-1, 1, (64, dim)).astype(np.float32)
    one_row = np.concatenate([x[i:i + 1] @ w for i in range(64)])
    assert np.array_equal(row_by_row(x, w), one_row)


# ---- slot envs ---------------------------------------------------------------------------------

def test_a_twin_env_started_from_a_snapshot_runs_the_same_episode():
    env = gym.make(RT4, physics="target")
    twin = twin_env(env)
    assert wrapper_chain(twin) == wrapper_chain(env)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 4).astype(np.float32) for _ in range(600)]
    for j in range(3):
        obs, _ = env.reset(seed=5 if j == 0 else None)
        after_reset = copy.deepcopy(capture_env(env))
        restore_env(twin, after_reset)
        drawn = rng_states(twin)
        own = [env.step(a)[:2] for a in actions]
        theirs = [twin.step(a)[:2] for a in actions]
        assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(own, theirs))
        assert rng_states(twin) == drawn  # stepping drew nothing: the next reset is the same
        restore_env(env, after_reset)
    # A deep copy would not do: the env's observation views would point at the original's MjData.
    copied = copy.deepcopy(env)
    restore_env(copied, capture_env(env))
    assert not all(np.array_equal(env.step(a)[0], copied.step(a)[0]) for a in actions[:50])


# ---- evaluation: RLlib's sequential results, bit for bit -----------------------------------------

class NoisyStepReacher(ReacherTrackerEnv):
    """ReacherTracker4 whose every step draws from the env's RNG: snapshots cannot start its episodes."""

    def step(self, action):
        self.np_random.uniform()
        return super().step(action)


gym.register("test/NoisyStepReacher-v0", entry_point=NoisyStepReacher, kwargs={"links": 4}, max_episode_steps=100)


def _evaluations(env, env_config, lockstep, episodes=6, iterations=2, hiddens=None):
    if env == "Hopper-v5":
        from salas_ray.envs.physics_table import register_table_env

        register_table_env(env)
    config = (TD3Config().environment(env, env_config=env_config)
              .training(num_steps_sampled_before_learning_starts=100)
              .reporting(min_sample_timesteps_per_iteration=300)
              .evaluation(evaluation_interval=1, evaluation_duration=episodes, evaluation_lockstep=lockstep)
              .debugging(seed=5))
    if hiddens:
        config.rl_module(model_config={**config.model_config, "actor_hiddens": hiddens, "critic_hiddens": hiddens})
    algo = config.build_algo()
    try:
        results = [{k: v for k, v in flatten_dict(algo.train()["evaluation"]).items()
                    if not any(word in k for word in ("time", "timer", "sample", "duration", "weights_seq_no"))}
                   for _ in range(iterations)]
        # lockstep ran (it falls back to RLlib's loop when it cannot be exact, and says why here)
        if lockstep != "sequential":
            assert (algo.eval_env_runner._lockstep_off is None) == (not env.startswith("test/"))
        return results
    finally:
        algo.stop()


@pytest.mark.slow
@pytest.mark.parametrize("env, env_config, hiddens", [
    (RT4, {"physics": "target"}, None),
    (RT4, {"physics": "target"}, [64, 64]),  # small layers: torch's own kernel, rows one by one
    ("Hopper-v5", {"physics": "target", "physics_table": HOPPER_TABLE}, None),  # episodes end early
])
def test_exact_lockstep_evaluation_is_rllibs_sequential_one_bit_for_bit(ray_session, env, env_config, hiddens):
    sequential = _evaluations(env, env_config, "sequential", hiddens=hiddens)
    assert _evaluations(env, env_config, "exact", hiddens=hiddens) == sequential
    assert sequential[0]["env_runners/num_episodes"] == 6
    batched = _evaluations(env, env_config, "batched", hiddens=hiddens)
    assert batched[0].keys() == sequential[0].keys()
    for got, want in zip(batched, sequential):
        key = "env_runners/episode_return_mean"
        assert got[key] == pytest.approx(want[key], rel=1e-3)


@pytest.mark.slow
def test_an_env_that_draws_while_it_steps_is_evaluated_one_episode_at_a_time(ray_session, caplog):
    sequential = _evaluations("test/NoisyStepReacher-v0", {}, "sequential")
    with caplog.at_level(logging.WARNING):
        got = _evaluations("test/NoisyStepReacher-v0", {}, "exact")
    assert got == sequential
    assert "draws from its RNG while it steps" in caplog.text


# ---- datasets and sweeps ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rt4_checkpoint(tmp_path_factory, ray_session):
    config = (TD3Config().environment(RT4, env_config={"physics": "target"})
              .training(num_steps_sampled_before_learning_starts=100).reporting(min_sample_timesteps_per_iteration=300)
              .debugging(seed=3))
    return checkpoint_after_one_iteration(config, str(tmp_path_factory.mktemp("rt4") / "ckpt"))


@pytest.mark.slow
def test_policy_episodes_in_exact_lockstep_are_the_sequential_ones(rt4_checkpoint, caplog):
    from salas_ray.rollout import policy_episodes

    seeds = list(range(7))
    with caplog.at_level(logging.WARNING):
        runs = {mode: policy_episodes(rt4_checkpoint, RT4, {"physics": "target"}, seeds, keep_actions=True,
                                      lockstep=mode) for mode in ("sequential", "exact", "batched")}
    assert "one at a time" not in caplog.text  # exact lockstep ran, not its sequential fallback
    off, exact = runs["sequential"], runs["exact"]
    for field in ("returns", "lengths", "module_actions", "env_actions", "observations"):
        assert np.array_equal(getattr(exact, field), getattr(off, field)), field
    assert exact.physics == off.physics and len({p["mass"] for p in off.physics}) == 7
    assert off.env_actions.shape == (7 * 600, 4) and off.observations.shape[0] == 7 * 600
    np.testing.assert_allclose(runs["batched"].returns, off.returns, rtol=1e-4)
    with pytest.raises(ValueError, match="lockstep must be one of"):
        policy_episodes(rt4_checkpoint, RT4, {}, seeds, lockstep="fast")
