"""Nested linear latent action spaces from PCA of unsquashed native actions (paper §4.2).

Native actions a in (-1, 1)^k come from a tanh-squashed policy. PCA runs on z = arctanh(a)
(after clipping to (-1 + eps, 1 - eps), so no action maps to +-inf), giving W (k x k, the
principal components as columns, in order) and mu (the mean of z). The latent space of
dimension k~ uses the first k~ columns, so the spaces are nested by construction:

    native(a~) = tanh(W_k~ diag(scale_k~) a~ + mu),    a~ in [-1, 1]^k~

`scale="unit"` (the default, the paper's section 4.2) is the plain box a~ in [-1, 1]^k~
(scale 1). `scale="box"` (an ablation, SPEC section 4) stretches each latent axis to cover the
projected dataset: scale_i = max over the dataset of |W_i^T (z - mu)|; it changes every latent
agent's exploration and smoothing noise per PC to 0.1 scale_i, so it is not the paper's method.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Optional

import numpy as np

from salas_ray.atomic import save_npz
from salas_ray.latent.actions import DEFAULT_EPS, check_actions, check_latent_dim, row_by_row, unsquash  # noqa: F401

SCALES = ("box", "unit")

def load_latent_spaces(path: str):
    """The latent spaces in `path`, whichever method fit them: LatentSpaces (PCA) or
    AutoencoderSpaces. Both have native_dim, mu, check_dim, to_native, to_latent, action_decoder,
    r2 (fit quality per k~) and metadata."""
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"latent spaces file {path!r} does not exist: run the latent-spaces stage "
            f"(or salas_ray.latent.fit_latent_spaces(...).save(path)) first"
        )
    with np.load(path, allow_pickle=False) as data:
        metadata = json.loads(str(data["metadata"])) if "metadata" in data.files else {}
        method = metadata.get("method", "pca")
        if method == "pca":
            return LatentSpaces.from_npz(data, metadata, path)
        if method == "autoencoder":
            from salas_ray.latent.autoencoder import AutoencoderSpaces

            return AutoencoderSpaces.from_npz(data, metadata, path)
        raise ValueError(f"{path!r}: unknown latent method {method!r} (this version knows pca, autoencoder)")


@dataclass(frozen=True)
class LatentSpaces:
    """The full PCA basis of one action dataset; `dim` picks a nested latent space."""

    W: np.ndarray  # (k, k); column i = i-th principal component
    mu: np.ndarray  # (k,)
    scale: np.ndarray  # (k,); latent unit i spans +-scale[i] along column i
    explained_variance_ratio: np.ndarray  # (k,)
    metadata: Dict[str, Any] = field(default_factory=dict)
    method = "pca"

    @property
    def native_dim(self) -> int:
        return int(self.W.shape[0])

    @property
    def r2(self) -> np.ndarray:
        """Reconstruction R^2 of arctanh(D) from k~ = 1..k components: the cumulative explained variance."""
        return np.cumsum(self.explained_variance_ratio)

    def check_dim(self, dim: int) -> int:
        return check_latent_dim(dim, self.native_dim)

    def basis(self, dim: int) -> np.ndarray:
        """W_k~ diag(scale_k~): the (k, k~) matrix mapping a latent action to unsquashed space."""
        dim = self.check_dim(dim)
        return self.W[:, :dim] * self.scale[:dim]

    def action_decoder(self, dim: int, dtype=np.float32):
        """latent (n, dim) -> tanh(W_k~ diag(scale) a~ + mu), (n, k): the connector's map."""
        basis_t, mu = self.basis(dim).T.astype(dtype).copy(), self.mu.astype(dtype)
        return lambda latent: np.tanh(row_by_row(np.asarray(latent, dtype=dtype).reshape(-1, dim), basis_t) + mu)

    def to_native(self, latent: np.ndarray, dim: int) -> np.ndarray:
        """tanh(W_k~ diag(scale) a~ + mu): native actions in (-1, 1)^k for latent (n, k~)."""
        latent = np.asarray(latent, dtype=np.float64)
        return np.tanh(latent @ self.basis(dim).T + self.mu)

    def to_latent(self, native: np.ndarray, dim: int, eps: float = DEFAULT_EPS) -> np.ndarray:
        """The projection of native actions onto latent space `dim` (inverse where unsaturated)."""
        dim = self.check_dim(dim)
        z = unsquash(native, eps) - self.mu
        return (z @ self.W[:, :dim]) / self.scale[:dim]

    @classmethod
    def identity(cls, mu: np.ndarray, metadata: Optional[Dict[str, Any]] = None) -> "LatentSpaces":
        """The paper's "native + mu" baseline: W = I, scale 1, the dataset's mu (k~ = k)."""
        mu = np.asarray(mu, dtype=np.float64)
        k = mu.shape[0]
        return cls(np.eye(k), mu, np.ones(k), np.full(k, 1.0 / k), {**(metadata or {}), "kind": "native_plus_mu"})

    def save(self, path: str) -> None:
        """One .npz (W, mu, scale, explained_variance_ratio, metadata as JSON), written atomically."""
        save_npz(path, self.metadata, W=self.W, mu=self.mu, scale=self.scale,
                 explained_variance_ratio=self.explained_variance_ratio)

    @classmethod
    def load(cls, path: str) -> "LatentSpaces":
        """PCA latent spaces only; `load_latent_spaces` reads either method."""
        spaces = load_latent_spaces(path)
        if not isinstance(spaces, cls):
            raise ValueError(f"{path!r} holds {spaces.method} latent spaces, not PCA: read it with "
                             "salas_ray.latent.load_latent_spaces")
        return spaces

    @classmethod
    def from_npz(cls, data, metadata: Dict[str, Any], path: str) -> "LatentSpaces":
        missing = {"W", "mu", "scale", "explained_variance_ratio"} - set(data.files)
        if missing:
            raise ValueError(f"{path!r} is not a latent spaces file: missing {sorted(missing)}")
        return cls(data["W"], data["mu"], data["scale"], data["explained_variance_ratio"], metadata)


def fit_latent_spaces(
    actions: np.ndarray,
    *,
    eps: float = DEFAULT_EPS,
    scale: str = "unit",
    metadata: Optional[Dict[str, Any]] = None,
) -> LatentSpaces:
    """PCA (scikit-learn, full SVD) of arctanh(clip(actions)); actions is (n, k) in [-1, 1]."""
    from sklearn.decomposition import PCA

    actions = check_actions(actions)
    if scale not in SCALES:
        raise ValueError(f"unknown latent scale {scale!r}; allowed: {', '.join(SCALES)}")
    z = unsquash(actions, eps)
    pca = PCA(n_components=z.shape[1], svd_solver="full").fit(z)
    W = pca.components_.T.copy()  # (k, k), columns = components
    mu = pca.mean_.copy()
    if scale == "box":
        extent = np.abs((z - mu) @ W).max(axis=0)
        scale_vec = np.where(extent > 1e-12, extent, 1.0)
    else:
        scale_vec = np.ones(z.shape[1])
    meta = {"eps": eps, "scale": scale, "num_actions": int(actions.shape[0]), **(metadata or {})}
    return LatentSpaces(W, mu, scale_vec, pca.explained_variance_ratio_.copy(), meta)
