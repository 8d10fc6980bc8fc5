"""Latent action spaces: action datasets, PCA (or a nested autoencoder) of unsquashed actions, the latent connector."""

from salas_ray.latent.autoencoder import AutoencoderSpaces, fit_autoencoder_spaces
from salas_ray.latent.connector import LatentToNativeActions, resolve_latent_spaces
from salas_ray.latent.dataset import ActionDataset, collect_action_dataset
from salas_ray.latent.spaces import DEFAULT_EPS, LatentSpaces, fit_latent_spaces, load_latent_spaces, unsquash

__all__ = ["ActionDataset", "collect_action_dataset", "LatentSpaces", "fit_latent_spaces", "unsquash", "DEFAULT_EPS",
           "LatentToNativeActions", "resolve_latent_spaces", "AutoencoderSpaces", "fit_autoencoder_spaces",
           "load_latent_spaces"]
