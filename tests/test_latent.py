"""Latent action spaces: unsquashing, PCA, nesting, save/load, the connector, latent TD3."""

import os

import gymnasium as gym
import numpy as np
import pytest

from ray.rllib.core.columns import Columns

import salas_ray.envs  # noqa: F401  (registers the salas/ env ids: importing salas_ray.td3 registers none)
from salas_ray.latent import (
    ActionDataset,
    LatentSpaces,
    LatentToNativeActions,
    collect_action_dataset,
    fit_latent_spaces,
    unsquash,
)
from salas_ray.layout import LATENT_MAP_CLASS, latent_action_map
from tests.helpers import checkpoint_after_one_iteration


def _subspace_actions(n=4000, k=8, d=2, seed=0):
    """Actions whose arctanh lies exactly in a d-dim affine subspace of R^k."""
    rng = np.random.default_rng(seed)
    basis, _ = np.linalg.qr(rng.normal(size=(k, d)))
    mu = rng.uniform(-0.3, 0.3, size=k)
    z = rng.normal(scale=0.5, size=(n, d)) @ basis.T + mu
    return np.tanh(z), basis, mu


def test_unsquash_is_finite_even_for_saturated_actions():
    actions = np.array([[-1.0, 1.0, 0.0, 2.0, -5.0]])
    z = unsquash(actions, eps=1e-4)
    assert np.all(np.isfinite(z))
    assert z[0, 1] == pytest.approx(np.arctanh(1 - 1e-4)) and z[0, 0] == pytest.approx(-np.arctanh(1 - 1e-4))
    assert z[0, 3] == z[0, 1] and z[0, 2] == 0.0
    with pytest.raises(ValueError, match="eps"):
        unsquash(actions, eps=0.0)


def test_pca_recovers_a_known_2d_subspace_of_8d():
    actions, basis, mu = _subspace_actions()
    spaces = fit_latent_spaces(actions)
    assert spaces.explained_variance_ratio[:2].sum() == pytest.approx(1.0, abs=1e-8)
    W2 = spaces.W[:, :2]
    # Same subspace: the projectors onto span(W2) and span(basis) coincide.
    np.testing.assert_allclose(W2 @ W2.T, basis @ basis.T, atol=1e-8)
    np.testing.assert_allclose(spaces.mu, np.arctanh(actions).mean(axis=0), atol=1e-12)
    # ... and a latent-2 agent can reproduce every dataset action.
    latent = spaces.to_latent(actions, 2)
    np.testing.assert_allclose(spaces.to_native(latent, 2), actions, atol=1e-6)


def test_columns_are_orthonormal_and_spaces_nested():
    rng = np.random.default_rng(1)
    spaces = fit_latent_spaces(np.tanh(rng.normal(size=(500, 6)) @ rng.normal(size=(6, 6))))
    np.testing.assert_allclose(spaces.W.T @ spaces.W, np.eye(6), atol=1e-10)
    assert np.all(np.diff(spaces.explained_variance_ratio) <= 1e-12)  # components in order
    for d in range(1, 6):
        np.testing.assert_array_equal(spaces.basis(d), spaces.basis(d + 1)[:, :d])
        # A latent-d action is a latent-(d+1) action with a zero last coordinate.
        a = rng.uniform(-1, 1, size=(3, d))
        np.testing.assert_allclose(spaces.to_native(a, d), spaces.to_native(np.c_[a, np.zeros(3)], d + 1))


def test_box_scale_makes_the_latent_box_cover_the_projected_dataset():
    actions, _, _ = _subspace_actions(k=5, d=3, seed=2)
    spaces = fit_latent_spaces(actions, scale="box")
    projected = spaces.to_latent(actions, 5)
    assert np.abs(projected).max(axis=0)[:3] == pytest.approx(np.ones(3))  # each used dim reaches +-1
    assert np.abs(projected).max() <= 1 + 1e-9
    unit = fit_latent_spaces(actions, scale="unit")
    np.testing.assert_array_equal(unit.scale, np.ones(5))
    with pytest.raises(ValueError, match="unknown latent scale 'huge'"):
        fit_latent_spaces(actions, scale="huge")


def test_map_then_project_recovers_the_latent_action():
    rng = np.random.default_rng(3)
    spaces = fit_latent_spaces(np.tanh(rng.normal(scale=0.6, size=(2000, 7))))
    latent = rng.uniform(-0.5, 0.5, size=(100, 4))
    np.testing.assert_allclose(spaces.to_latent(spaces.to_native(latent, 4), 4), latent, atol=1e-6)


def test_bad_inputs_name_the_problem(tmp_path):
    rng = np.random.default_rng(4)
    actions = np.tanh(rng.normal(size=(50, 4)))
    bad = actions.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match="NaN/inf.*first rows: \\[7\\]"):
        fit_latent_spaces(bad)
    spaces = fit_latent_spaces(actions)
    for dim in (0, 5, -1):
        with pytest.raises(ValueError, match=f"latent dim {dim} is not in 1..4"):
            spaces.basis(dim)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        LatentSpaces.load(str(tmp_path / "nope.npz"))
    with pytest.raises(ValueError, match="must be \\(n >= 2, k >= 1\\)"):
        fit_latent_spaces(np.zeros(5))


def test_save_load_round_trip_is_atomic(tmp_path):
    rng = np.random.default_rng(5)
    spaces = fit_latent_spaces(np.tanh(rng.normal(size=(100, 3))), metadata={"env": "x"})
    path = str(tmp_path / "latent_spaces.npz")
    spaces.save(path)
    loaded = LatentSpaces.load(path)
    for name in ("W", "mu", "scale", "explained_variance_ratio"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(spaces, name))
    assert loaded.metadata["env"] == "x" and loaded.metadata["scale"] == "unit"  # the default
    assert sorted(os.listdir(tmp_path)) == ["latent_spaces.npz"]  # no temp file left behind


def test_a_save_that_dies_midway_leaves_the_old_file_whole(tmp_path, monkeypatch):
    """Atomic: a writer killed after half the bytes never replaces (or truncates) the old file."""
    rng = np.random.default_rng(5)
    old = fit_latent_spaces(np.tanh(rng.normal(size=(100, 3))))
    path = str(tmp_path / "latent_spaces.npz")
    old.save(path)

    def dies_midway(file, *args, **kwargs):
        with open(file, "wb") as f:
            f.write(b"PK\x03\x04 half an archive")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", dies_midway)
    with pytest.raises(OSError, match="disk full"):
        fit_latent_spaces(np.tanh(rng.normal(size=(100, 3)))).save(path)
    monkeypatch.undo()
    np.testing.assert_array_equal(LatentSpaces.load(path).W, old.W)
    assert sorted(os.listdir(tmp_path)) == ["latent_spaces.npz"]


def test_connector_sends_native_actions_while_the_module_sees_latent(tmp_path):
    rng = np.random.default_rng(6)
    spaces = fit_latent_spaces(np.tanh(rng.normal(size=(300, 4))))
    path = str(tmp_path / "ls.npz")
    spaces.save(path)
    piece = LatentToNativeActions(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (4,)), path=path, dim=2)
    latent = rng.uniform(-1, 1, size=(5, 2)).astype(np.float32)
    out = piece(rl_module=None, batch={Columns.ACTIONS: latent.copy()}, episodes=[None] * 5)
    assert out[Columns.ACTIONS].shape == (5, 2)  # what the episode / replay buffer keep
    assert out[Columns.ACTIONS_FOR_ENV].shape == (5, 4)  # what the env gets
    np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV], spaces.to_native(latent, 2), atol=1e-5)
    with pytest.raises(ValueError, match="map to 4 native action dims"):
        LatentToNativeActions(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (8,)), path=path, dim=2)
    mu_only = LatentToNativeActions(path=path, kind="native_plus_mu")
    assert mu_only.dim == 4
    out = mu_only(rl_module=None, batch={Columns.ACTIONS: np.zeros((2, 4), np.float32)}, episodes=[None] * 2)
    np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV], np.tanh(np.tile(spaces.mu, (2, 1))), atol=1e-6)


def test_explained_variance_figure(tmp_path):
    from salas_ray.analysis.plots import explained_variance

    rng = np.random.default_rng(7)
    spaces = fit_latent_spaces(np.tanh(rng.normal(size=(300, 6)) @ rng.normal(size=(6, 6))))
    written = explained_variance(spaces, str(tmp_path / "fig4.png"), dims=[1, 3, 6])
    assert [os.path.basename(p) for p in written] == ["fig4.png", "fig4.pdf"]
    assert all(os.path.getsize(p) > 5000 for p in written)


# ---- end to end with a real TD3 agent and a real env -------------------------------------

ENV = "salas/ReacherTracker4-v3"


def _td3(**training):
    from salas_ray.td3 import TD3Config

    return (
        TD3Config()
        .environment(ENV)
        .training(num_steps_sampled_before_learning_starts=100, train_batch_size_per_learner=32,
                  replay_buffer_config={"capacity": 5000}, **training)
        .rl_module(model_config={"actor_hiddens": [32, 32], "critic_hiddens": [32, 32]})
        .reporting(min_sample_timesteps_per_iteration=200)
        .evaluation(evaluation_interval=1, evaluation_duration=1, evaluation_duration_unit="episodes")
        .debugging(seed=0)
    )


@pytest.fixture(scope="module")
def native_checkpoint(tmp_path_factory, ray_session):
    return checkpoint_after_one_iteration(_td3(), str(tmp_path_factory.mktemp("native") / "ckpt"))


@pytest.mark.slow
def test_action_dataset_is_reproducible_and_independent_of_workers(native_checkpoint, tmp_path):
    a = collect_action_dataset(native_checkpoint, env=ENV, num_episodes=3, seed=11, num_workers=3)
    b = collect_action_dataset(native_checkpoint, env=ENV, num_episodes=3, seed=11, num_workers=1)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
    assert a.actions.shape == (3 * 600, 4) and np.all(np.abs(a.actions) <= 1)
    assert a.episode_lengths.tolist() == [600, 600, 600]
    c = collect_action_dataset(native_checkpoint, env=ENV, num_episodes=3, seed=12, num_workers=3)
    assert not np.array_equal(a.actions, c.actions)
    path = str(tmp_path / "action_dataset.npz")
    a.save(path)
    loaded = ActionDataset.load(path, expected_action_dim=4)
    np.testing.assert_array_equal(loaded.actions, a.actions)
    assert loaded.metadata["env"] == ENV and loaded.metadata["num_episodes"] == 3
    with pytest.raises(ValueError, match="4-dim actions but the env has 8"):
        ActionDataset.load(path, expected_action_dim=8)
    with pytest.raises(FileNotFoundError, match="no TD3 checkpoint"):
        collect_action_dataset(str(tmp_path), env=ENV, num_episodes=1)


@pytest.mark.slow
def test_latent_td3_trains_and_evaluates_end_to_end(native_checkpoint, tmp_path):
    dataset = collect_action_dataset(native_checkpoint, env=ENV, num_episodes=2, seed=0, num_workers=2)
    path = str(tmp_path / "latent_spaces.npz")
    fit_latent_spaces(dataset.actions, metadata={"env": ENV}).save(path)
    algo = _td3(action_map=latent_action_map(path, 2)).build_algo()
    try:
        result = algo.train()
        assert algo.replay_buffer.act_dim == 2  # the buffer holds latent actions
        module = algo.learner_group._learner.module["default_policy"]
        assert module.action_space.shape == (2,) and module.act_dim == 2
        assert algo.env_runner.env.single_action_space.shape == (4,)
        for runner in (algo.env_runner, algo.eval_env_runner):  # training and evaluation alike
            pieces = [type(p).__name__ for p in runner._module_to_env.connectors]
            assert pieces == ["TD3Exploration", "LatentToNativeActions", "UnsquashToEnvBounds"]
        assert np.isfinite(result["evaluation"]["env_runners"]["episode_return_mean"])
        assert np.all(np.abs(algo.replay_buffer._data["actions"][:200]) <= 1.0)
    finally:
        algo.stop()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pca", "autoencoder"])
def test_rollout_actions_are_the_connector_pipelines(native_checkpoint, tmp_path, method):
    """One action path: a latent checkpoint's rollout (datasets, sweeps) sends env.step exactly
    what the trained agent's own module-to-env pipeline sends on the same observations, for
    PCA and autoencoder latent spaces alike."""
    import torch
    from ray.rllib.core.columns import Columns

    from salas_ray.latent import fit_autoencoder_spaces
    from salas_ray.rollout import policy_episodes

    dataset = collect_action_dataset(native_checkpoint, env=ENV, num_episodes=1, seed=0, num_workers=1)
    path = str(tmp_path / "latent_spaces.npz")
    if method == "pca":
        spaces = fit_latent_spaces(dataset.actions, metadata={"env": ENV})
    else:
        spaces = fit_autoencoder_spaces(dataset.actions, steps=300, metadata={"env": ENV})
    spaces.save(path)
    algo = _td3(action_map=latent_action_map(path, 2)).build_algo()
    try:
        algo.train()
        checkpoint = str(tmp_path / "ckpt")
        algo.save_to_path(checkpoint)
        episodes = policy_episodes(checkpoint, ENV, {}, [5], keep_actions=True)
        assert episodes.module_actions.shape[1] == 2 and episodes.env_actions.shape[1] == 4
        runner = algo.env_runner
        for i in range(0, len(episodes.observations), 37):  # one env, batch of one: as in training
            with torch.no_grad():
                out = runner.module.forward_inference({Columns.OBS: torch.from_numpy(episodes.observations[i:i + 1])})
            out = runner._module_to_env(rl_module=runner.module, batch=out, episodes=[None], explore=False,
                                        shared_data={})
            np.testing.assert_array_equal(episodes.module_actions[i:i + 1], out[Columns.ACTIONS])
            np.testing.assert_array_equal(episodes.env_actions[i:i + 1], out[Columns.ACTIONS_FOR_ENV])
        # ... and that is the latent map (tanh(W a~ + mu), or the decoder's), not the identity.
        np.testing.assert_allclose(episodes.env_actions, spaces.to_native(episodes.module_actions, 2),
                                   atol=1e-6 if method == "pca" else 1e-5)
        assert not np.allclose(episodes.env_actions[:, :2], episodes.module_actions, atol=1e-3)
    finally:
        algo.stop()


def test_latent_config_errors(tmp_path):
    from salas_ray.td3 import TD3Config

    rng = np.random.default_rng(8)
    path8 = str(tmp_path / "ls8.npz")
    fit_latent_spaces(np.tanh(rng.normal(size=(100, 8)))).save(path8)
    with pytest.raises(ValueError, match="maps to 8 native dims"):
        _td3(action_map=latent_action_map(path8, 3)).validate()
    with pytest.raises(FileNotFoundError, match="run the latent-spaces stage"):
        _td3(action_map=latent_action_map(str(tmp_path / "missing.npz"), 3)).validate()
    path4 = str(tmp_path / "ls4.npz")
    fit_latent_spaces(np.tanh(rng.normal(size=(100, 4)))).save(path4)
    with pytest.raises(ValueError, match="latent dim 5 is not in 1..4"):
        _td3(action_map=latent_action_map(path4, 5)).validate()
    with pytest.raises(ValueError, match="takes path, dim and kind"):
        TD3Config().training(action_map={"class": LATENT_MAP_CLASS, "file": path4}).get_default_rl_module_spec()
    with pytest.raises(ValueError, match="cannot be imported"):
        TD3Config().training(action_map={"class": "salas_ray.nowhere.Map"}).get_default_rl_module_spec()
    with pytest.raises(ValueError, match="must be a dict with 'class'"):
        TD3Config().training(action_map={"path": path4, "dim": 3}).get_default_rl_module_spec()
