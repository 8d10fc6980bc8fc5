"""ReacherTracker reward and target path; Swimmer reward and layout."""


import gymnasium as gym
import mujoco
import numpy as np
import pytest

import salas_ray.envs  # noqa: F401  (registers the envs)
from salas_ray.envs import ReacherTrackerEnv, SwimmerEnv


@pytest.mark.parametrize("k", [20, 4, 3])
def test_reacher_reward_from_simulator(k):
    env = ReacherTrackerEnv(links=k, physics="target")
    m, d = env.model, env.data
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "fingertip")
    target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
    obs, _ = env.reset(seed=k)
    rng = np.random.default_rng(0)
    for t in range(1, 30):
        a = rng.uniform(-1, 1, k).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        # Positions as the simulator has them for the state after the step.
        check = mujoco.MjData(m)
        check.qpos[:] = d.qpos
        mujoco.mj_kinematics(m, check)
        np.testing.assert_array_equal(check.site_xpos[tip], d.site_xpos[tip])
        np.testing.assert_array_equal(check.xpos[target], d.xpos[target])
        diff = d.site_xpos[tip] - d.xpos[target]
        expected = -k * np.linalg.norm(diff) - float(np.sum(np.square(a.astype(np.float64))))
        assert r == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert not term and not trunc
        # Paper layout: cos/sin of first two angles, target xy, k velocities, tip - target.
        q = d.qpos
        np.testing.assert_allclose(obs[:2], np.cos(q[:2]))
        np.testing.assert_allclose(obs[2:4], np.sin(q[:2]))
        np.testing.assert_allclose(obs[4:6], d.xpos[target][:2])
        np.testing.assert_allclose(obs[6:6 + k], d.qvel[:k])
        np.testing.assert_allclose(obs[6 + k:], diff)
    # Fingertip is 0.01 past the end of the last link; reach 0.1 k + 0.01.
    env.reset(seed=0, options={"physics": "source"})
    d.qpos[:k] = 0.0
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.site_xpos[tip][:2], [0.1 * k + 0.01, 0.0], atol=1e-12)


def test_reacher_reset_noise_and_model():
    env = ReacherTrackerEnv(links=20)
    m = env.model
    assert m.opt.timestep == 0.01 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert env.frame_skip == 2 and env.dt == pytest.approx(0.02)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 200.0)
    np.testing.assert_array_equal(m.actuator_ctrlrange, np.tile([-1.0, 1.0], (20, 1)))
    np.testing.assert_array_equal(m.dof_armature[:20], 1.0)
    assert not m.jnt_limited[0] and m.jnt_limited[1:20].all()
    np.testing.assert_array_equal(m.jnt_range[1:20], np.tile([-3.14, 3.14], (19, 1)))
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    qs = np.array([env.reset(seed=i)[0] is not None and env.data.qpos[:20].copy()
                   for i in range(200)])
    assert qs.min() >= -0.1 and qs.max() <= 0.1 and qs.min() < -0.099 and qs.max() > 0.099
    np.testing.assert_array_equal(env.data.qvel, 0.0)


@pytest.mark.parametrize("env_id,k,h", [("salas/ReacherTracker20-v3", 20, 200),
                                        ("salas/ReacherTracker4-v3", 4, 600)])
def test_target_one_lap_per_episode(env_id, k, h):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    targets = [obs[4:6].copy()]
    steps = 0
    trunc = False
    while not trunc:
        obs, _, term, trunc, _ = env.step(np.zeros(k, np.float32))
        assert not term
        steps += 1
        targets.append(obs[4:6].copy())
        assert steps <= h
    assert steps == h
    g = np.array(targets)
    t = np.arange(h + 1)
    expect = np.stack([0.01 * k * np.cos(2 * np.pi * t / h) + 0.07 * k,
                       0.02 * k * np.sin(2 * np.pi * t / h) + 0.04 * k], axis=1)
    np.testing.assert_allclose(g, expect, atol=1e-12)
    # Exactly one lap: angles about the centre advance by 2 pi / h each step, total 2 pi.
    u, v = (g[:, 0] - 0.07 * k) / (0.01 * k), (g[:, 1] - 0.04 * k) / (0.02 * k)
    ang = np.unwrap(np.arctan2(v, u))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / h, atol=1e-9)
    assert ang[-1] - ang[0] == pytest.approx(2 * np.pi)
    np.testing.assert_allclose(g[-1], g[0], atol=1e-12)
    if k == 20:  # the paper's (0.2 cos + 1.4, 0.4 sin + 0.8)
        np.testing.assert_allclose(g[0], [1.6, 0.8])
        np.testing.assert_allclose(g[h // 4], [1.4, 1.2], atol=1e-12)
    # The next episode starts the lap again.
    obs, _ = env.reset()
    np.testing.assert_allclose(obs[4:6], g[0])


def test_the_precursor_variant_laps_every_200_steps_resets_wider_and_rewards_the_distance_before():
    """variant="precursor" (issue 26, run 5): the authors' precursor code's three details."""
    k = 4
    env = gym.make("salas/ReacherTracker4-v3", variant="precursor")
    base = env.unwrapped
    obs, _ = env.reset(seed=3)
    last = np.linalg.norm(obs[-3:])  # fingertip - target at reset
    rng = np.random.default_rng(1)
    targets = [obs[4:6].copy()]
    for t in range(1, 601):
        a = rng.uniform(-1, 1, k).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        # The distance in the reward is the one before the step; the action cost this step's.
        expected = -k * last - float(np.sum(np.square(a.astype(np.float64))))
        assert r == pytest.approx(expected, rel=1e-12, abs=1e-12)
        last = info["distance"]
        targets.append(obs[4:6].copy())
    assert trunc and len(targets) == 601  # the paper's horizon: 600 steps
    g = np.array(targets)
    np.testing.assert_allclose(g[200], g[0], atol=1e-12)  # a lap every 200 steps: 3 per episode
    np.testing.assert_allclose(g[400], g[0], atol=1e-12)
    assert np.linalg.norm(g[100] - g[0]) > 0.05
    qs = np.array([(base.reset(seed=i), base.data.qpos[:k].copy())[1] for i in range(200)])
    assert qs.min() >= -0.2 and qs.max() <= 0.2 and qs.min() < -0.19 and qs.max() > 0.19
    with pytest.raises(ValueError, match="unknown variant 'v2'; allowed: paper, precursor"):
        ReacherTrackerEnv(links=4, variant="v2")


def test_the_precursor_variant_continues_its_reward_after_a_state_restore():
    env = ReacherTrackerEnv(links=4, variant="precursor")
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    state = env.get_env_state()
    a = rng.uniform(-1, 1, 4).astype(np.float32)
    _, r, *_ = env.step(a)
    other = ReacherTrackerEnv(links=4, variant="precursor")
    other.reset(seed=9)
    other.set_env_state(state)
    assert other.step(a)[1] == r  # the distance before the step came back with the state


def test_swimmer_reward_is_head_velocity():
    env = SwimmerEnv(links=20, physics="target")
    m, d = env.model, env.data
    assert m.nq == 21 and m.nv == 21 and m.nu == 19
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    np.testing.assert_array_equal(m.jnt_axis[0], [1.0, 0.0, 0.0])
    assert (m.jnt_type[1:] == mujoco.mjtJoint.mjJNT_HINGE).all()
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 150.0)
    np.testing.assert_allclose(np.rad2deg(m.jnt_range[2:]), np.tile([-100, 100], (19, 1)))
    assert env.frame_skip == 4 and m.opt.timestep == 0.01
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(m.dof_armature, 0.1)
    obs, _ = env.reset(seed=3)
    assert d.qpos[0] == 0.0 and np.abs(d.qpos[1:]).max() <= 0.1
    rng = np.random.default_rng(1)
    xs, vel_sum = [d.qpos[0]], 0.0
    for _ in range(100):
        a = rng.uniform(-1, 1, 19).astype(np.float32)
        x0 = float(d.qpos[0])
        obs, r, term, trunc, info = env.step(a)
        v = (float(d.qpos[0]) - x0) / 0.04
        assert r == pytest.approx(v - 1e-4 * float(np.sum(np.square(a.astype(np.float64)))),
                                  rel=1e-9, abs=1e-12)
        assert info["x_velocity"] == pytest.approx(v)
        np.testing.assert_array_equal(obs, np.concatenate([d.qpos[2:], d.qvel]))
        xs.append(float(d.qpos[0]))
        vel_sum += v
    assert vel_sum * 0.04 == pytest.approx(xs[-1] - xs[0])
    assert np.ptp(xs) > 0  # the head really moves


def test_swimmer_density_changes_dynamics():
    def final_x(density):
        env = SwimmerEnv(links=6, physics={"density": density})
        env.reset(seed=0)
        for i in range(60):
            env.step(np.sin(0.3 * i + np.arange(5)).astype(np.float32))
        return env.data.qpos.copy()

    assert not np.allclose(final_x(2000.0), final_x(6000.0))
