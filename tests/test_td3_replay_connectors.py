"""TD3's flat replay buffer, its exploration / unsquash connector pieces and pipelines, and its noise."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_episode import SingleAgentEpisode

from salas_ray.td3.connectors import (BatchLatestObservations, TD3Exploration, TD3ModuleToEnvPipeline,
                                      UnsquashToEnvBounds, timed_as_a_whole)
from salas_ray.td3.noise import OrnsteinUhlenbeckNoise
from salas_ray.td3.replay_buffer import COLUMNS, TransitionReplayBuffer

# ----------------------------------------------------------------------------- replay buffer


def _cols(start, n, obs_dim=2, act_dim=1, terminated=None):
    """Transition i has obs = [i, i], action = [-i], reward = i, next_obs = [i+1, i+1]."""
    i = np.arange(start, start + n, dtype=np.float32)
    return {
        Columns.OBS: np.repeat(i[:, None], obs_dim, 1),
        Columns.ACTIONS: -np.repeat(i[:, None], act_dim, 1),
        Columns.REWARDS: i.copy(),
        Columns.NEXT_OBS: np.repeat(i[:, None] + 1, obs_dim, 1),
        Columns.TERMINATEDS: np.zeros(n, np.float32) if terminated is None else terminated,
    }


def test_buffer_ring_wraparound_and_capacity():
    buf = TransitionReplayBuffer(5, obs_dim=2, act_dim=1)
    assert len(buf) == 0
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1, np.random.default_rng(0))
    buf.add(_cols(0, 3))
    assert len(buf) == 3 and buf.num_added_lifetime == 3
    buf.add(_cols(3, 4))  # 7 added into 5 slots: 0 and 1 are overwritten
    assert len(buf) == 5 and buf.num_added_lifetime == 7
    stored = sorted(buf._data[Columns.REWARDS].tolist())
    assert stored == [2.0, 3.0, 4.0, 5.0, 6.0]
    # Slots 0, 1 hold the wrapped transitions 5, 6; the row stays consistent across columns.
    np.testing.assert_array_equal(buf._data[Columns.REWARDS], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf._data[Columns.NEXT_OBS][:, 0], buf._data[Columns.REWARDS] + 1)
    np.testing.assert_array_equal(buf._data[Columns.ACTIONS][:, 0], -buf._data[Columns.REWARDS])
    # More than the capacity in one add: only the newest survive.
    buf.add(_cols(100, 12))
    assert len(buf) == 5 and buf.num_added_lifetime == 19
    assert sorted(buf._data[Columns.REWARDS].tolist()) == [107, 108, 109, 110, 111]
    with pytest.raises(ValueError, match="capacity"):
        TransitionReplayBuffer(0, 2, 1)


def test_buffer_sample_shapes_and_uniform_support():
    buf = TransitionReplayBuffer(100, obs_dim=3, act_dim=2)
    buf.add(_cols(0, 10, obs_dim=3, act_dim=2))
    s = buf.sample(4000, np.random.default_rng(0))
    assert set(s) == set(COLUMNS)
    assert s[Columns.OBS].shape == (4000, 3) and s[Columns.NEXT_OBS].shape == (4000, 3)
    assert s[Columns.ACTIONS].shape == (4000, 2)
    assert s[Columns.REWARDS].shape == (4000,) and s[Columns.TERMINATEDS].shape == (4000,)
    assert all(v.dtype == np.float32 for v in s.values())
    # Only filled slots are drawn (the 90 zero rows never appear), roughly uniformly.
    counts = np.bincount(s[Columns.REWARDS].astype(int), minlength=10)
    assert len(counts) == 10 and counts.min() > 300
    np.testing.assert_array_equal(s[Columns.NEXT_OBS], s[Columns.OBS] + 1)


def _episode(T, obs_dim, terminated=False, truncated=False, numpy=True, start=0.0):
    obs = [np.full(obs_dim, start + t, np.float32) for t in range(T + 1)]
    ep = SingleAgentEpisode(
        observations=obs,
        actions=[np.full(1, -(start + t), np.float32) for t in range(T)],
        rewards=[float(start + t) for t in range(T)],
        terminated=terminated,
        truncated=truncated,
        len_lookback_buffer=0,
    )
    return ep.to_numpy() if numpy else ep


@pytest.mark.parametrize("numpy", [True, False])
def test_buffer_episode_ends_terminated_vs_truncated(numpy):
    buf = TransitionReplayBuffer(100, obs_dim=2, act_dim=1)
    eps = [
        _episode(3, 2, terminated=True, numpy=numpy, start=0),
        _episode(4, 2, truncated=True, numpy=numpy, start=10),
        _episode(2, 2, numpy=numpy, start=20),  # a chunk of an ongoing episode
        _episode(0, 2, numpy=numpy, start=30),  # an empty chunk
    ]
    assert buf.add_episodes(eps) == 9
    assert len(buf) == 9
    d = {k: v[:9] for k, v in buf._data.items()}
    np.testing.assert_array_equal(d[Columns.REWARDS], [0, 1, 2, 10, 11, 12, 13, 20, 21])
    # Only the last step of the terminated episode cuts the return; truncation bootstraps.
    np.testing.assert_array_equal(d[Columns.TERMINATEDS], [0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(d[Columns.NEXT_OBS][:, 0], d[Columns.OBS][:, 0] + 1)
    np.testing.assert_array_equal(d[Columns.ACTIONS][:, 0], -d[Columns.REWARDS])


def test_buffer_state_round_trip_and_capacity_mismatch():
    buf = TransitionReplayBuffer(8, obs_dim=2, act_dim=1)
    buf.add(_cols(0, 11, terminated=(np.arange(11) % 4 == 3).astype(np.float32)))  # wrapped
    state = buf.get_state()
    restored = TransitionReplayBuffer(8, obs_dim=2, act_dim=1)
    restored.set_state(state)
    assert len(restored) == len(buf) and restored.num_added_lifetime == buf.num_added_lifetime
    for k in COLUMNS:
        np.testing.assert_array_equal(restored._data[k], buf._data[k])
    r1, r2 = np.random.default_rng(42), np.random.default_rng(42)
    for _ in range(3):
        a, b = buf.sample(16, r1), restored.sample(16, r2)
        for k in COLUMNS:
            np.testing.assert_array_equal(a[k], b[k])
    # Adding continues at the same ring position in both.
    buf.add(_cols(50, 2))
    restored.add(_cols(50, 2))
    for k in COLUMNS:
        np.testing.assert_array_equal(restored._data[k], buf._data[k])
    # A partly filled buffer round-trips too.
    small = TransitionReplayBuffer(8, 2, 1)
    small.add(_cols(0, 3))
    other = TransitionReplayBuffer(8, 2, 1)
    other.set_state(small.get_state())
    assert len(other) == 3
    np.testing.assert_array_equal(other.sample(5, np.random.default_rng(1))[Columns.REWARDS],
                                  small.sample(5, np.random.default_rng(1))[Columns.REWARDS])
    with pytest.raises(ValueError, match="capacity"):
        TransitionReplayBuffer(16, 2, 1).set_state(state)


# ----------------------------------------------------------------------------- connectors


def _fresh(obs_dim=4):
    return SingleAgentEpisode(observations=[np.zeros(obs_dim, np.float32)], len_lookback_buffer=0)


def _advance(ep, obs_dim=4, act_dim=3):
    ep.add_env_step(np.zeros(obs_dim, np.float32), np.zeros(act_dim, np.float32), 0.0)
    return ep


def _explore(conn, actions, episodes, explore=True):
    batch = {Columns.ACTIONS: torch.as_tensor(actions)}
    return conn(rl_module=None, batch=batch, episodes=episodes, explore=explore)[Columns.ACTIONS]


def _exploration(noise="gaussian", sigma=0.1, learning_starts=0, num_env_runners=0, seed=0):
    np.random.seed(seed)  # the env runner seeds numpy's global RNG before building connectors
    return TD3Exploration(noise_type=noise, noise_sigma=sigma, learning_starts=learning_starts,
                          num_env_runners=num_env_runners, seed=seed)


def test_warmup_is_uniform_over_the_module_box():
    # Module action dim 3; the env (whatever it is) plays no part in the warm-up draw.
    conn = _exploration(learning_starts=2000)
    eps = [_advance(_fresh()) for _ in range(4)]
    module_actions = np.full((4, 3), 0.9, np.float32)
    draws = np.concatenate([_explore(conn, module_actions, eps) for _ in range(500)])  # 2000 steps
    assert draws.shape == (2000, 3) and draws.dtype == np.float32
    assert draws.min() >= -1.0 and draws.max() <= 1.0
    assert draws.min() < -0.99 and draws.max() > 0.99
    np.testing.assert_allclose(draws.mean(0), 0.0, atol=0.05)  # not centred on the module's 0.9
    np.testing.assert_allclose(draws.var(0), 1 / 3, atol=0.03)  # U(-1, 1)
    hist = np.histogram(draws[:, 0], bins=4, range=(-1, 1))[0]
    assert hist.min() > 400  # flat
    # Learning starts at the global step: the next call adds noise around the module action.
    after = _explore(conn, module_actions, eps)
    assert np.all(np.abs(after - 0.9) < 0.6) and not np.allclose(after, 0.9)


def test_warmup_counts_global_steps_across_env_runners():
    # With 4 env runners each runner's step stands for 4 global steps: warm-up of 40 global
    # steps is 10 local env steps.
    conn = _exploration(learning_starts=40, num_env_runners=4, sigma=0.0)
    eps = [_advance(_fresh())]
    a = np.full((1, 3), 0.5, np.float32)
    outs = [_explore(conn, a, eps) for _ in range(12)]
    assert all(not np.allclose(o, 0.5) for o in outs[:10])
    assert all(np.array_equal(o, a) for o in outs[10:])  # sigma 0: exactly the module's action


def test_gaussian_noise_std_and_clip():
    conn = _exploration(sigma=0.1)
    eps = [_advance(_fresh()) for _ in range(8)]
    base = np.tile(np.array([[0.0, 0.5, -0.3]], np.float32), (8, 1))
    draws = np.stack([_explore(conn, base, eps) for _ in range(1000)])  # (1000, 8, 3)
    noise = (draws - base).reshape(-1, 3)
    np.testing.assert_allclose(noise.mean(0), 0.0, atol=0.005)
    np.testing.assert_allclose(noise.std(0), 0.1, rtol=0.03)
    # Independent across sub-envs.
    corr = np.corrcoef(draws[:, 0, 0], draws[:, 1, 0])[0, 1]
    assert abs(corr) < 0.1
    # Clipped to the module box.
    edge = _explore(conn, np.ones((8, 3), np.float32), eps)
    assert edge.max() <= 1.0 and (edge == 1.0).any()


def test_explore_false_is_deterministic():
    conn = _exploration(learning_starts=10_000, sigma=0.5)
    eps = [_advance(_fresh()) for _ in range(3)]
    a = np.random.default_rng(0).uniform(-1, 1, (3, 3)).astype(np.float32)
    for _ in range(3):
        out = _explore(conn, a, eps, explore=False)
        assert isinstance(out, np.ndarray)
        np.testing.assert_array_equal(out, a)
    assert conn._num_explore_steps == 0  # evaluation steps do not eat the warm-up


def test_ou_noise_is_correlated_and_resets_at_episode_start():
    sigma, theta, dt = 0.3, 0.15, 1e-2
    conn = _exploration(noise="ou", sigma=sigma)
    eps = [_advance(_fresh()), _advance(_fresh())]
    zero = np.zeros((2, 3), np.float32)
    xs = np.stack([_explore(conn, zero, eps) for _ in range(200)])
    # Strongly autocorrelated (OU with theta*dt = 0.0015), unlike white noise.
    lag1 = np.corrcoef(xs[:-1, 0, 0], xs[1:, 0, 0])[0, 1]
    assert lag1 > 0.9
    x_prev = conn._noise._x.copy()
    assert np.all(np.abs(x_prev) > 0)
    # Sub-env 0 starts a new episode: its process restarts from 0; sub-env 1's continues.
    rng_copy = np.random.default_rng()
    rng_copy.bit_generator.state = conn._rng.bit_generator.state
    eps[0] = _fresh()
    out = _explore(conn, zero, eps)
    z = rng_copy.normal(size=(2, 3))
    expected = np.zeros((2, 3), np.float32)
    expected[1] = x_prev[1]
    expected = (expected - theta * expected * dt + sigma * np.sqrt(dt) * z).astype(np.float32)
    np.testing.assert_allclose(out, np.clip(expected, -1, 1), rtol=1e-6, atol=1e-7)
    assert np.abs(out[0]).max() < 0.2  # one fresh step from 0


def test_ou_noise_process_variance():
    # Stationary std of SB3's discretized OU: sigma * sqrt(dt / (1 - (1 - theta dt)^2)).
    noise = OrnsteinUhlenbeckNoise(0.2)
    rng = np.random.default_rng(0)
    xs = np.stack([noise.sample(rng, (64, 1)) for _ in range(4000)])[2000:]
    a = 1 - noise.theta * noise.dt
    expected = 0.2 * np.sqrt(noise.dt / (1 - a * a))
    assert xs.std() == pytest.approx(expected, rel=0.15)


def test_exploration_state_round_trip():
    conn = _exploration(noise="ou", sigma=0.2, learning_starts=5)
    eps = [_advance(_fresh()) for _ in range(2)]
    a = np.zeros((2, 3), np.float32)
    for _ in range(8):
        _explore(conn, a, eps)
    other = _exploration(noise="ou", sigma=0.2, learning_starts=5, seed=99)
    other.set_state(conn.get_state())
    for _ in range(5):
        np.testing.assert_array_equal(_explore(conn, a, eps), _explore(other, a, eps))
    # Merged (broadcast) states do not overwrite a runner's own noise.
    before = other.get_state()
    other.set_state(other.merge_states([conn.get_state(), other.get_state()]))
    assert other.get_state()["num_explore_steps"] == before["num_explore_steps"]


def test_exploration_seeding_is_reproducible():
    eps = [_advance(_fresh())]
    a = np.zeros((1, 3), np.float32)
    c1, c2, c3 = _exploration(seed=1, learning_starts=3), _exploration(seed=1, learning_starts=3), _exploration(seed=2, learning_starts=3)
    o1 = [_explore(c1, a, eps) for _ in range(6)]
    o2 = [_explore(c2, a, eps) for _ in range(6)]
    o3 = [_explore(c3, a, eps) for _ in range(6)]
    assert all(np.array_equal(x, y) for x, y in zip(o1, o2))
    assert not np.array_equal(np.concatenate(o1), np.concatenate(o3))


def test_unsquash_to_env_bounds():
    env_space = gym.spaces.Box(np.array([-2.0, 0.0, 10.0], np.float32), np.array([2.0, 1.0, 30.0], np.float32))
    conn = UnsquashToEnvBounds(input_observation_space=gym.spaces.Box(-1, 1, (4,)), input_action_space=env_space)
    unit = np.array([[-1, -1, -1], [1, 1, 1], [0, 0, 0], [0.5, -0.5, 2.0]], np.float32)
    out = conn(rl_module=None, batch={Columns.ACTIONS: unit.copy()}, episodes=[None] * 4)
    env_a = out[Columns.ACTIONS_FOR_ENV]
    np.testing.assert_allclose(env_a[0], env_space.low)
    np.testing.assert_allclose(env_a[1], env_space.high)
    np.testing.assert_allclose(env_a[2], [0.0, 0.5, 20.0])
    np.testing.assert_allclose(env_a[3], [1.0, 0.25, 30.0])  # out-of-box input is clipped
    np.testing.assert_array_equal(out[Columns.ACTIONS], unit)  # the module's action is kept
    # An earlier piece's ACTIONS_FOR_ENV (e.g. a latent-to-native map) takes precedence.
    out = conn(rl_module=None, batch={Columns.ACTIONS: np.zeros((1, 1), np.float32),
                                      Columns.ACTIONS_FOR_ENV: np.array([[1, -1, 0]], np.float32)},
               episodes=[None])
    np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV], [[2.0, 0.0, 20.0]])
    with pytest.raises(ValueError, match="bounded Box"):
        UnsquashToEnvBounds(input_observation_space=gym.spaces.Box(-1, 1, (4,)),
                            input_action_space=gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_batch_latest_observations():
    eps = []
    for k in range(3):
        ep = SingleAgentEpisode(observations=[np.full(4, k, np.float64)], len_lookback_buffer=0)
        ep.add_env_step(np.full(4, 10 + k, np.float64), np.zeros(3, np.float32), 0.0)
        eps.append(ep)
    out = BatchLatestObservations()(rl_module=None, batch={}, episodes=eps)[Columns.OBS]
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == (3, 4)
    np.testing.assert_array_equal(out.numpy()[:, 0], [10, 11, 12])


def test_td3_pipeline_runs_rllibs_pieces_alike_and_times_only_the_whole():
    from ray.rllib.connectors.connector_v2 import ConnectorV2
    from ray.rllib.connectors.module_to_env import ModuleToEnvPipeline
    from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

    class Halve(ConnectorV2):  # a user piece between the noise and the scaling
        def __call__(self, *, rl_module, batch, episodes, **kwargs):
            batch[Columns.ACTIONS_FOR_ENV] = np.asarray(batch[Columns.ACTIONS]) / 2
            return batch

    env_space = gym.spaces.Box(np.array([0.0, -4.0], np.float32), np.array([2.0, 4.0], np.float32))
    obs_space = gym.spaces.Box(-1, 1, (3,))

    def pieces():
        return [TD3Exploration(noise_type="gaussian", noise_sigma=0.3, learning_starts=0, num_env_runners=1, seed=None),
                Halve(), UnsquashToEnvBounds()]

    def run(pipeline, metrics):
        pipeline.connectors[0]._rng = np.random.default_rng(7)
        episodes = [SingleAgentEpisode(observations=[np.zeros(3)], len_lookback_buffer=0) for _ in range(2)]
        batch = {Columns.ACTIONS: torch.tensor([[0.2, -0.9], [0.7, 0.1]])}
        return pipeline(rl_module=None, batch=batch, episodes=episodes, explore=True, metrics=metrics,
                        metrics_prefix_key=("module_to_env_connector",))

    rllib = ModuleToEnvPipeline(input_observation_space=obs_space, input_action_space=env_space, connectors=pieces())
    ours = timed_as_a_whole(ModuleToEnvPipeline(input_observation_space=obs_space, input_action_space=env_space,
                                                connectors=pieces()), TD3ModuleToEnvPipeline)
    rllib_metrics, our_metrics = MetricsLogger(), MetricsLogger()
    expected, got = run(rllib, rllib_metrics), run(ours, our_metrics)
    assert [type(c) for c in ours.connectors] == [type(c) for c in rllib.connectors]
    for key in (Columns.ACTIONS, Columns.ACTIONS_FOR_ENV):
        np.testing.assert_array_equal(got[key], expected[key])
    assert not np.array_equal(got[Columns.ACTIONS_FOR_ENV], expected[Columns.ACTIONS])  # Halve ran
    timers = our_metrics.peek(())["module_to_env_connector"]
    assert set(timers) == {"connector_pipeline_timer"}  # RLlib's also has one timer per piece
    assert "connector_pipeline_timer" in rllib_metrics.peek(())["module_to_env_connector"]

    class Forgetful(ConnectorV2):
        def __call__(self, *, rl_module, batch, episodes, **kwargs):
            return None

    broken = TD3ModuleToEnvPipeline(input_observation_space=obs_space, input_action_space=env_space,
                                    connectors=[Forgetful()])
    with pytest.raises(ValueError, match="must return the `batch`"):
        broken(rl_module=None, batch={}, episodes=[])
