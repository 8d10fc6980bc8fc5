"""SalasAntEnv's lean ``step`` against Gymnasium's ``AntEnv.step``: bit-identical results."""

import numpy as np
import pytest
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from salas_ray.envs import SalasAntEnv

INFO_KEYS = [
    "x_position", "y_position", "distance_from_origin", "x_velocity", "y_velocity",
    "reward_forward", "reward_ctrl", "reward_contact", "reward_survive",
]


def _assert_same_step(ref, got, where):
    (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = ref, got
    assert o2.dtype == o1.dtype == np.float64, where
    np.testing.assert_array_equal(o2, o1, err_msg=where)
    assert r2 == r1, (where, r1, r2)
    assert isinstance(r2, float), where
    assert te2 == te1 and type(te2) is type(te1), (where, te1, te2)
    assert tr2 is tr1 is False, where
    assert list(i2) == list(i1) == INFO_KEYS, where
    for k in INFO_KEYS:
        # Same value; the same NumPy dtype where Gymnasium's depends on the action's
        # (reward_ctrl is float32 for a float32 action), a float (maybe np.float64) else.
        assert i2[k] == i1[k], (where, k, i1[k], i2[k])
        assert isinstance(i2[k], float) == isinstance(i1[k], float), (where, k)
        if k == "reward_ctrl":
            assert type(i2[k]) is type(i1[k]), (where, k, type(i1[k]), type(i2[k]))


def _run_pair(ref_env, env, *, episodes=3, steps=300, scale=1.0, dtype=np.float32,
              ref_step=None, seed=0):
    """Step both envs with the same actions; return (steps taken, episodes terminated)."""
    ref_step = ref_step or ref_env.step
    rng = np.random.default_rng(seed)
    n = terminated = 0
    for ep in range(episodes):
        o1, i1 = ref_env.reset(seed=100 + ep)
        o2, i2 = env.reset(seed=100 + ep)
        np.testing.assert_array_equal(o2, o1)
        for t in range(steps):
            a = (scale * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(dtype)
            ref = ref_step(a)
            got = env.step(a)
            assert got[0] is not env._buf and not np.shares_memory(got[0], env._buf)
            _assert_same_step(ref, got, f"episode {ep} step {t}")
            n += 1
            if ref[2]:
                terminated += 1
                break
    return n, terminated


def test_lean_step_is_used():
    env = SalasAntEnv()
    assert env._lean


def test_matches_gymnasium_ant_source_physics():
    n, terminated = _run_pair(AntEnv(), SalasAntEnv())
    assert n > 200


@pytest.mark.parametrize("physics, kwargs, z_side", [
    # Low gravity, light torso: the ant jumps out of the healthy range (z > 1).
    ({"gravity": 0.5, "torso_mass": 0.5}, {}, "high"),
    # Heavy torso under strong gravity, min z raised to 0.45: it sinks below (z < min z).
    ({"gravity": 2.0, "torso_mass": 2.0}, {"healthy_z_range": (0.45, 1.0)}, "low"),
])
def test_matches_gymnasium_ant_through_termination(physics, kwargs, z_side):
    # The reference is AntEnv.step itself on an identically built SalasAntEnv (a plain
    # AntEnv has no physics randomization); every episode terminates.
    ref, got = SalasAntEnv(physics=physics, **kwargs), SalasAntEnv(physics=physics, **kwargs)
    assert got._lean
    ends = []

    def ref_step(a):
        out = AntEnv.step(ref, a)
        if out[2]:
            ends.append(float(ref.data.qpos[2]))
            assert out[4]["reward_survive"] == 0.0
        return out

    n, terminated = _run_pair(ref, got, ref_step=ref_step)
    assert terminated == 3 and n < 3 * 300
    min_z, max_z = ref._healthy_z_range
    assert all((z > max_z) if z_side == "high" else (z < min_z) for z in ends), ends


def test_matches_gymnasium_ant_target_physics_float64_actions():
    ref = SalasAntEnv(physics="target")
    got = SalasAntEnv(physics="target")
    _run_pair(ref, got, ref_step=lambda a: AntEnv.step(ref, a), dtype=np.float64,
              episodes=2, steps=150)


def test_matches_gymnasium_ant_nondefault_kwargs():
    kwargs = dict(
        forward_reward_weight=2, ctrl_cost_weight=0.1, contact_cost_weight=1e-3,
        healthy_reward=-0.5, main_body="torso", healthy_z_range=(0.3, 0.9),
        contact_force_range=(-0.5, 0.25), exclude_current_positions_from_observation=False,
        include_cfrc_ext_in_observation=False, frame_skip=3,
    )
    ref, got = AntEnv(**kwargs), SalasAntEnv(**kwargs)
    assert got.observation_space.shape == (29,)
    _run_pair(ref, got, episodes=2, steps=150)
    kwargs = dict(terminate_when_unhealthy=False, contact_force_range=(None, 0.5),
                  reset_noise_scale=0.3)
    ref, got = AntEnv(**kwargs), SalasAntEnv(**kwargs)
    n, terminated = _run_pair(ref, got, episodes=1, steps=150)
    assert n == 150 and terminated == 0


def test_falls_back_to_gymnasium_step():
    ref, got = AntEnv(), SalasAntEnv()
    ref.reset(seed=1)
    got.reset(seed=1)
    a = [0.5, -0.5, 0.25, 0.0, 1.0, -1.0, 0.1, 0.2]  # a list: AntEnv.step's own path
    _assert_same_step(ref.step(a), got.step(a), "list action")
    a = np.full(8, 0.3, dtype=np.float16)  # a dtype the lean path has no buffer for
    _assert_same_step(ref.step(a), got.step(a), "float16 action")
    with pytest.raises(ValueError, match="Action dimension mismatch"):
        got.step(np.zeros(7, dtype=np.float32))
    with pytest.raises(ValueError, match="Action dimension mismatch"):
        got.step(np.float32(0.5))  # would broadcast into data.ctrl

    class Custom(SalasAntEnv):
        def _get_rew(self, x_velocity, action):
            reward, info = super()._get_rew(x_velocity, action)
            return reward + 100.0, info

    assert not SalasAntEnv(forward_reward_weight=np.float32(1.0))._lean
    env = Custom()
    assert not env._lean
    env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(8, dtype=np.float32))
    assert reward > 90.0
