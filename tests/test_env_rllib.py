"""The SALAS envs inside RLlib's SingleAgentEnvRunner (Ray registry path and gym-id path)."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.env_context import EnvContext
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.tune.registry import ENV_CREATOR, _global_registry

import salas_ray.envs  # noqa: F401  (registers the envs)


def _runner(env, env_config, seed=11, n=3):
    config = (
        PPOConfig()
        .environment(env, env_config=env_config)
        .env_runners(num_envs_per_env_runner=n)
        .debugging(seed=seed)
    )
    return SingleAgentEnvRunner(config=config)


def _episode_physics(episodes):
    out = []
    for ep in episodes:
        info = ep.get_infos(0)
        if "physics" in info:  # the reset info (episode chunks that began with a reset)
            out.append(tuple(float(v) for v in info["physics"].values()))
    return out


@pytest.mark.parametrize("env,env_config,obs_dim,env_id,kwargs", [
    ("salas/ReacherTracker4-v3", {"physics": "target"}, 13, "salas/ReacherTracker4-v3", {}),
    ("salas/ReacherTracker-v3", {"physics": "target", "links": 3, "horizon": 40}, 12,
     "salas/ReacherTracker-v3", {"links": 3, "horizon": 40}),
    ("salas/Swimmer20-v3", {"physics": "target"}, 40, "salas/Swimmer20-v3", {}),
    ("salas/Ant-v5", {"physics": "target"}, 105, "salas/Ant-v5", {}),
])
def test_env_runner_ray_registry_path(env, env_config, obs_dim, env_id, kwargs):
    assert _global_registry.contains(ENV_CREATOR, env)
    runner = _runner(env, env_config)
    try:
        episodes = runner.sample(num_timesteps=300, random_actions=True)
        subs = [e.unwrapped for e in runner.env.unwrapped.envs]
        # RLlib took the Ray-registry path (its own gym id around our creator).
        assert all(e.spec.id == "rllib-single-agent-env-v0" for e in runner.env.unwrapped.envs)
        assert runner.env.single_observation_space.shape == (obs_dim,)
        assert sum(len(ep) for ep in episodes) >= 300
        for ep in episodes:
            assert np.asarray(ep.get_observations()).shape[1:] == (obs_dim,)
        # Every sub-env drew its own physics, from its own seed (config seed + index).
        current = [tuple(e.physics_values.values()) for e in subs]
        assert len(set(current)) == 3
        drawn = _episode_physics(episodes)
        assert len(drawn) >= 3 and len(set(drawn)) == len(drawn)
        for i in range(3):
            _, info = gym.make(env_id, physics="target", **kwargs).reset(seed=11 + i)
            assert tuple(info["physics"].values()) in drawn
        if env == "salas/ReacherTracker-v3":  # auto-resets drew fresh physics
            assert len(drawn) >= 6
    finally:
        runner.stop()


def test_env_runner_gym_id_path():
    # Not in Ray's registry: RLlib calls gym.make_vec(id, **env_config); "module:id" makes
    # the gym registration importable in a fresh process.
    env = "salas_ray:salas/ReacherTracker4-v3"
    assert not _global_registry.contains(ENV_CREATOR, env)
    runner = _runner(env, {"physics": "target"})
    try:
        episodes = runner.sample(num_timesteps=300, random_actions=True)
        subs = runner.env.unwrapped.envs
        assert all(e.spec.id == "salas/ReacherTracker4-v3" for e in subs)
        assert all(e.spec.max_episode_steps == 600 for e in subs)
        assert sum(len(ep) for ep in episodes) >= 300
        assert len({tuple(e.unwrapped.physics_values.values()) for e in subs}) == 3
        assert all(e.unwrapped.physics_mode == "target" for e in subs)
    finally:
        runner.stop()


def test_ray_creator_from_env_context_and_pickle():
    creator = _global_registry.get(ENV_CREATOR, "salas/ReacherTracker-v3")
    creator = pickle.loads(pickle.dumps(creator))
    ctx = EnvContext({"physics": {"mass": 2.0}, "links": 5}, worker_index=1) | {"num_envs": 3}
    env = creator(ctx)
    assert isinstance(env, gym.wrappers.TimeLimit) and env._max_episode_steps == 200
    _, info = env.reset(seed=0)
    assert info["physics"] == {"mass": 2.0, "damping": 1.0}
    assert env.unwrapped.links == 5
    env = _global_registry.get(ENV_CREATOR, "salas/ReacherTracker4-v3")({})
    assert env._max_episode_steps == 600 and env.unwrapped.links == 4
    env = _global_registry.get(ENV_CREATOR, "salas/Ant-v5")({"physics": "target"})
    assert env._max_episode_steps == 1000 and env.unwrapped.physics_mode == "target"
    with pytest.raises(ValueError, match="unknown physics mode 'tgt'"):
        _global_registry.get(ENV_CREATOR, "salas/Swimmer20-v3")({"physics": "tgt"})
