"""Nested autoencoder latent spaces (latent.method=autoencoder): nesting, fit quality,
reproducibility, the connector, save/load and bad input."""

import os

import gymnasium as gym
import numpy as np
import pytest

from ray.rllib.core.columns import Columns

from salas_ray.latent import (AutoencoderSpaces, LatentSpaces, LatentToNativeActions, fit_autoencoder_spaces,
                              fit_latent_spaces, load_latent_spaces)


def _curved_actions(n=3000, seed=0):
    """4-dim actions whose arctanh lies on a curved 2-dim surface: no 2-dim plane holds it."""
    t = np.random.default_rng(seed).uniform(-1, 1, (n, 2))
    return np.tanh(0.8 * np.stack([t[:, 0], t[:, 1], np.sin(2 * t[:, 0]), t[:, 0] * t[:, 1]], axis=1))


@pytest.fixture(scope="module")
def fitted():
    return fit_autoencoder_spaces(_curved_actions(), steps=3000, seed=1, metadata={"env": "test"})


def test_the_spaces_are_nested_exactly(fitted):
    latent = np.random.default_rng(2).uniform(-1, 1, (50, 3))
    for dim in (1, 2, 3):
        padded = np.c_[latent[:, :dim], np.zeros((50, 1))]
        np.testing.assert_allclose(fitted.to_native(latent[:, :dim], dim), fitted.to_native(padded, dim + 1),
                                   rtol=0, atol=1e-12)
    # ... and a code unit beyond dim does change the action (the spaces are not all the same)
    assert not np.allclose(fitted.to_native(np.c_[latent[:, :1], np.ones((50, 1))], 2),
                           fitted.to_native(latent[:, :1], 1), atol=1e-3)


def test_a_curved_action_manifold_is_reconstructed_better_than_by_pca(fitted):
    pca = fit_latent_spaces(_curved_actions())
    np.testing.assert_allclose(fitted.pca_r2, pca.r2, atol=1e-9)  # PCA's R^2 stored beside, the same numbers
    assert fitted.r2[1] > 0.97 > pca.r2[1]  # the 2-dim surface: AE finds it, a plane cannot hold it
    assert fitted.r2[0] > 0.3 and np.all(np.diff(fitted.r2) > -0.02)  # nested: more units, no worse
    # R^2 is what it says: recompute it from encoder + decoder by hand for k~ = 2
    from salas_ray.latent.autoencoder import reconstruction_r2
    from salas_ray.latent.spaces import unsquash

    z = unsquash(_curved_actions())
    z_hat = fitted.unsquashed_decoder(2)(fitted.to_latent(_curved_actions(), 2))
    assert reconstruction_r2(z, z_hat) == pytest.approx(fitted.r2[1], abs=1e-9)


def test_codes_stay_in_the_unit_box_and_the_decoder_is_its_inverse_on_the_data(fitted):
    actions = _curved_actions(500, seed=3)
    codes = fitted.to_latent(actions, 4)
    assert np.all(np.abs(codes) <= 1.0)
    assert np.mean(np.abs(fitted.to_native(codes, 4) - actions)) < 0.05


def test_the_fit_is_reproducible_from_its_seed_and_leaves_torch_as_it_was():
    import torch

    threads = torch.get_num_threads()
    state = torch.random.get_rng_state()
    a = fit_autoencoder_spaces(_curved_actions(600), steps=200, seed=5)
    b = fit_autoencoder_spaces(_curved_actions(600), steps=200, seed=5)
    c = fit_autoencoder_spaces(_curved_actions(600), steps=200, seed=6)
    for (wa, ba), (wb, bb) in zip(a.encoder + a.decoder, b.encoder + b.decoder):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    assert not np.array_equal(a.decoder[0][0], c.decoder[0][0])
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.random.get_rng_state(), state)  # the caller's torch RNG is untouched


def test_save_load_round_trip_and_one_loader_for_both_methods(fitted, tmp_path):
    path = str(tmp_path / "latent_spaces.npz")
    fitted.save(path)
    loaded = load_latent_spaces(path)
    assert isinstance(loaded, AutoencoderSpaces) and loaded.method == "autoencoder"
    assert loaded.metadata["env"] == "test" and loaded.metadata["hidden"] == [64] and loaded.metadata["seed"] == 1
    x = np.random.default_rng(4).uniform(-1, 1, (20, 3))
    np.testing.assert_array_equal(loaded.to_native(x, 3), fitted.to_native(x, 3))
    np.testing.assert_array_equal(loaded.r2, fitted.r2)
    with pytest.raises(ValueError, match="holds autoencoder latent spaces, not PCA"):
        LatentSpaces.load(path)
    pca_path = str(tmp_path / "pca.npz")
    fit_latent_spaces(_curved_actions(100)).save(pca_path)
    assert isinstance(load_latent_spaces(pca_path), LatentSpaces)


def test_the_connector_decodes_autoencoder_latents(fitted, tmp_path):
    path = str(tmp_path / "latent_spaces.npz")
    fitted.save(path)
    piece = LatentToNativeActions(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (4,)), path=path, dim=2)
    assert piece.method == "autoencoder" and piece.module_action_space.shape == (2,)
    latent = np.random.default_rng(5).uniform(-1, 1, (7, 2)).astype(np.float32)
    out = piece(rl_module=None, batch={Columns.ACTIONS: latent.copy()}, episodes=[None] * 7)
    assert out[Columns.ACTIONS_FOR_ENV].shape == (7, 4) and out[Columns.ACTIONS_FOR_ENV].dtype == np.float32
    np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV], fitted.to_native(latent, 2), atol=1e-5)
    mu_only = LatentToNativeActions(path=path, kind="native_plus_mu")  # the W = I baseline needs only mu
    out = mu_only(rl_module=None, batch={Columns.ACTIONS: np.zeros((1, 4), np.float32)}, episodes=[None])
    np.testing.assert_allclose(out[Columns.ACTIONS_FOR_ENV][0], np.tanh(fitted.mu), atol=1e-6)


def test_bad_input_names_the_problem(fitted):
    with pytest.raises(ValueError, match="latent dim 5 is not in 1..4"):
        fitted.to_native(np.zeros((1, 5)), 5)
    with pytest.raises(ValueError, match="too small for an autoencoder with hidden layers \\[64\\].*latent.dataset_episodes"):
        fit_autoencoder_spaces(_curved_actions(100), steps=10)
    actions = _curved_actions(600)
    actions[7, 2] = np.nan
    with pytest.raises(ValueError, match="NaN/inf entries \\(first rows: \\[7\\]\\)"):
        fit_autoencoder_spaces(actions, steps=10)
    with pytest.raises(ValueError, match="hidden must be a non-empty list"):
        fit_autoencoder_spaces(_curved_actions(600), hidden=[], steps=10)
    with pytest.raises(ValueError, match="lr > 0"):
        fit_autoencoder_spaces(_curved_actions(600), steps=10, lr=0.0)


def test_config_refuses_bad_autoencoder_settings():
    from salas_ray.pipeline.config import ConfigError, load_config

    from tests.helpers import SMOKE_CONFIG as smoke

    assert load_config(smoke, ["latent.method=autoencoder"]).latent.autoencoder.hidden == [64]
    for overrides, match in ((["latent.method=autoencoders"], "latent.method: must be one of pca, autoencoder.*did you mean 'autoencoder'"),
                             (["latent.method=autoencoder", "latent.scale=box"], "latent.scale: 'box' stretches PCA axes"),
                             (["latent.method=autoencoder", "latent.autoencoder.hidden=[]"], "hidden: must be a non-empty"),
                             (["latent.method=autoencoder", "latent.autoencoder.steps=0"], "steps: must be >= 1"),
                             (["latent.method=autoencoder", "latent.autoencoder.lr=0"], "lr: must be > 0")):
        with pytest.raises(ConfigError, match=match):
            load_config(smoke, overrides)
