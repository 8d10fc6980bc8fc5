"""Shapes, env_checker, physics modes, reproducibility: every SALAS env family."""

import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import salas_ray.envs  # noqa: F401  (registers the envs)
from salas_ray.envs import (
    ENV_IDS,
    PHYSICS_PARAMS,
    SalasAntEnv,
    reacher_tracker_id,
    register_envs,
    swimmer_id,
)
from salas_ray.envs.ant import ant_gravity

# id -> (obs dim, action dim, family, max_episode_steps)
SHAPES = {
    "salas/ReacherTracker20-v3": (29, 20, "reacher_tracker", 200),
    "salas/ReacherTracker8-v3": (17, 8, "reacher_tracker", 200),
    "salas/ReacherTracker4-v3": (13, 4, "reacher_tracker", 600),
    "salas/Swimmer20-v3": (40, 19, "swimmer", 1000),
    "salas/Ant-v5": (105, 8, "ant", 1000),
}
FIXED = {
    "reacher_tracker": {"mass": 1.7, "damping": 6.5},
    "swimmer": {"density": 2500.0, "damping": 3.5},
    "ant": {"torso_mass": 0.6, "friction": 1.3, "slope": -0.08, "gravity": 1.6},
}


def _family(env_id):
    return SHAPES[env_id][2]


def test_registered_ids():
    assert set(SHAPES) | {"salas/ReacherTracker-v3", "salas/Swimmer-v3"} == set(ENV_IDS)
    from ray.tune.registry import ENV_CREATOR, _global_registry

    for env_id in ENV_IDS:
        assert env_id in gym.registry
        assert _global_registry.contains(ENV_CREATOR, env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # re-registering would warn "Overriding environment"
        register_envs()
        register_envs()


@pytest.mark.parametrize("env_id", list(SHAPES))
def test_shapes(env_id):
    obs_dim, act_dim, _, steps = SHAPES[env_id]
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == steps
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    obs, info = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and obs.dtype == np.float64
    obs, r, term, trunc, _ = env.step(env.action_space.sample())
    assert obs.shape == (obs_dim,) and np.isfinite(obs).all() and np.isfinite(r)


@pytest.mark.parametrize("k", [2, 3, 7])
def test_reacher_any_k(k):
    env_id = reacher_tracker_id(k)
    assert env_id == f"salas/ReacherTracker{k}-v3"
    env = gym.make(env_id)
    assert env.observation_space.shape == (k + 9,) and env.action_space.shape == (k,)
    assert env.spec.max_episode_steps == 200
    full = gym.make("salas/ReacherTracker-v3", links=k, obs_layout="full")
    assert full.observation_space.shape == (3 * k + 5,)
    obs, _ = full.reset(seed=1)
    q = full.unwrapped.data.qpos[:k]
    np.testing.assert_array_equal(obs[:k], np.cos(q))
    np.testing.assert_array_equal(obs[k:2 * k], np.sin(q))
    assert full.unwrapped.model.nu == k and full.unwrapped.model.nq == k + 2


def test_swimmer_any_n():
    env = gym.make(swimmer_id(5))
    assert env.observation_space.shape == (10,) and env.action_space.shape == (4,)
    env = gym.make("salas/Swimmer-v3", links=3)
    assert env.observation_space.shape == (6,) and env.spec.max_episode_steps == 1000


@pytest.mark.parametrize("mode", ["source", "target", "fixed"])
@pytest.mark.parametrize("env_id", list(SHAPES))
def test_check_env(env_id, mode):
    physics = FIXED[_family(env_id)] if mode == "fixed" else mode
    env = gym.make(env_id, physics=physics)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded Box warnings
        check_env(env.unwrapped, skip_render_check=True)


def _model_physics(env):
    m = env.unwrapped.model
    return {
        "body_mass": m.body_mass.copy(), "body_inertia": m.body_inertia.copy(),
        "body_subtreemass": m.body_subtreemass.copy(), "dof_damping": m.dof_damping.copy(),
        "geom_friction": m.geom_friction.copy(), "gravity": m.opt.gravity.copy(),
        "density": float(m.opt.density),
    }


@pytest.mark.parametrize("env_id", list(SHAPES))
def test_target_within_bounds_and_covering(env_id):
    family = _family(env_id)
    env = gym.make(env_id, physics="target")
    draws = []
    for i in range(300):
        _, info = env.reset(seed=i)
        draws.append(info["physics"])
        assert env.unwrapped.physics_values == info["physics"]
    for p in PHYSICS_PARAMS[family]:
        vals = np.array([d[p.name] for d in draws])
        span = p.high - p.low
        assert vals.min() >= p.low and vals.max() <= p.high
        assert vals.min() < p.low + 0.03 * span and vals.max() > p.high - 0.03 * span
        assert len(np.unique(vals)) == 300


@pytest.mark.parametrize("env_id", list(SHAPES))
def test_no_compounding(env_id):
    family = _family(env_id)
    nominal = _model_physics(gym.make(env_id))
    env = gym.make(env_id, physics="target")
    seen_change = False
    for i in range(200):
        env.reset(seed=i)
        now = _model_physics(env)
        seen_change |= any(not np.array_equal(now[k], nominal[k]) for k in nominal)
    assert seen_change
    defaults = {p.name: p.default for p in PHYSICS_PARAMS[family]}
    _, info = env.reset(options={"physics": defaults})
    assert info["physics"] == defaults
    after = _model_physics(env)
    for key in nominal:
        np.testing.assert_array_equal(after[key], nominal[key], err_msg=key)
    # And the next reset is a target draw again (options apply to one reset only).
    _, info = env.reset()
    assert info["physics"] != defaults


@pytest.mark.parametrize("env_id", list(SHAPES))
def test_seed_reproducible(env_id):
    def rollout(seed):
        env = gym.make(env_id, physics="target")
        obs, info = env.reset(seed=seed)
        env.action_space.seed(123)
        out = [obs]
        for _ in range(40):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out.append(np.append(obs, r))
            if term or trunc:
                break
        return info["physics"], out

    p1, t1 = rollout(5)
    p2, t2 = rollout(5)
    p3, t3 = rollout(6)
    assert p1 == p2 and len(t1) == len(t2)
    for a, b in zip(t1, t2):
        np.testing.assert_array_equal(a, b)
    assert p1 != p3
    assert not np.array_equal(t1[-1], t3[-1])


def test_fixed_reacher_sets_model():
    env = gym.make("salas/ReacherTracker8-v3", physics={"mass": 1.7, "damping": 6.5})
    nominal = gym.make("salas/ReacherTracker8-v3").unwrapped.model
    _, info = env.reset(seed=0)
    assert info["physics"] == {"mass": 1.7, "damping": 6.5}
    m = env.unwrapped.model
    links = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(8)]
    target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
    np.testing.assert_array_equal(m.body_mass[links], nominal.body_mass[links] * 1.7)
    np.testing.assert_array_equal(m.body_inertia[links], nominal.body_inertia[links] * 1.7)
    assert m.body_mass[target] == nominal.body_mass[target] > 0
    capsule = 1000 * np.pi * 0.01**2 * (0.1 + 4 / 3 * 0.01)  # density * volume
    np.testing.assert_allclose(m.body_mass[links], 1.7 * capsule)
    np.testing.assert_array_equal(m.dof_damping[:8], 6.5)
    np.testing.assert_array_equal(m.dof_damping[8:], 0.0)  # the target slides
    np.testing.assert_allclose(m.body_subtreemass[links[0]], 8 * 1.7 * nominal.body_mass[links[0]])
    # Partial dict: the other parameter stays at its default.
    env = gym.make("salas/ReacherTracker8-v3", physics={"damping": 2.0})
    env.reset(seed=0)
    np.testing.assert_array_equal(env.unwrapped.model.body_mass, nominal.body_mass)
    np.testing.assert_array_equal(env.unwrapped.model.dof_damping[:8], 2.0)


def test_fixed_swimmer_sets_model():
    nominal = gym.make("salas/Swimmer20-v3").unwrapped.model
    assert nominal.opt.density == 4000.0 and nominal.opt.viscosity == 0.1
    np.testing.assert_array_equal(nominal.dof_damping, [0.0, 0.0] + [1.0] * 19)
    env = gym.make("salas/Swimmer20-v3", physics={"density": 2500.0, "damping": 3.5})
    _, info = env.reset(seed=0)
    assert info["physics"] == {"density": 2500.0, "damping": 3.5}
    m = env.unwrapped.model
    assert m.opt.density == 2500.0
    np.testing.assert_array_equal(m.dof_damping, [0.0, 0.0] + [3.5] * 19)
    np.testing.assert_array_equal(m.body_mass, nominal.body_mass)


def test_fixed_ant_sets_model():
    nominal = gym.make("salas/Ant-v5").unwrapped.model
    values = {"torso_mass": 0.6, "friction": 1.3, "slope": -0.08, "gravity": 1.6}
    env = gym.make("salas/Ant-v5", physics=values)
    _, info = env.reset(seed=0)
    assert info["physics"] == values
    m = env.unwrapped.model
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    expect_mass = nominal.body_mass.copy()
    expect_mass[torso] *= 0.6
    np.testing.assert_array_equal(m.body_mass, expect_mass)
    np.testing.assert_array_equal(m.geom_friction, nominal.geom_friction * 1.3)
    g = 9.81 * 1.6
    np.testing.assert_allclose(m.opt.gravity, [g * np.sin(0.08), 0.0, -g * np.cos(0.08)],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.opt.gravity, ant_gravity(values), rtol=0, atol=1e-12)
    assert np.linalg.norm(m.opt.gravity) == pytest.approx(g)
    np.testing.assert_allclose(m.body_subtreemass[torso],
                               nominal.body_subtreemass[torso] - 0.4 * nominal.body_mass[torso])
    # Uphill slope: gravity pulls towards -x.
    env = gym.make("salas/Ant-v5", physics={"slope": 0.1})
    env.reset(seed=0)
    assert env.unwrapped.model.opt.gravity[0] < 0
    np.testing.assert_array_equal(env.unwrapped.model.body_mass, nominal.body_mass)


def test_ant_pickles_with_its_physics():
    env = SalasAntEnv(physics={"gravity": 0.7})
    clone = pickle.loads(pickle.dumps(env))
    _, info = clone.reset(seed=0)
    assert info["physics"]["gravity"] == 0.7


@pytest.mark.parametrize("env_id", ["salas/ReacherTracker4-v3", "salas/Swimmer20-v3"])
def test_lean_env_returns_fresh_obs_and_lazy_renderer(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    assert env.unwrapped._renderer is None  # nothing built until render()
    obs0, _ = env.reset(seed=0)
    keep = obs0.copy()
    obs1, *_ = env.step(env.action_space.sample())
    obs2, *_ = env.step(env.action_space.sample())
    np.testing.assert_array_equal(obs0, keep)  # not a view of an internal buffer
    assert obs1 is not obs2 and not np.array_equal(obs1, obs2)
    assert env.unwrapped._renderer is None
    assert env.metadata["render_fps"] == round(1 / env.unwrapped.dt)
    with pytest.raises(ValueError, match="unknown render_mode 'human'; allowed: rgb_array"):
        type(env.unwrapped)(render_mode="human")
