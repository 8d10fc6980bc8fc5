"""Native action arrays as every latent method takes them: checked, clipped, unsquashed.

Shared by the PCA spaces (`spaces.py`) and the autoencoder (`autoencoder.py`), which both fit
on z = arctanh(a) of a tanh-squashed policy's actions a in (-1, 1)^k.
"""

from __future__ import annotations

import numpy as np

DEFAULT_EPS = 1e-4


def unsquash(actions: np.ndarray, eps: float = DEFAULT_EPS) -> np.ndarray:
    """arctanh of the actions clipped to (-1 + eps, 1 - eps): finite for every input."""
    if not 0 < eps < 1:
        raise ValueError(f"eps must be in (0, 1), got {eps}")
    clipped = np.clip(np.asarray(actions, dtype=np.float64), -1.0 + eps, 1.0 - eps)
    return np.arctanh(clipped)


def check_actions(actions: np.ndarray) -> np.ndarray:
    """The action dataset as float64 (n >= 2, k >= 1), refused with the rows at fault if not finite."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim != 2 or actions.shape[0] < 2 or actions.shape[1] < 1:
        raise ValueError(f"the action dataset must be (n >= 2, k >= 1), got shape {actions.shape}")
    bad = ~np.isfinite(actions)
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])
        raise ValueError(
            f"the action dataset has {int(bad.sum())} NaN/inf entries (first rows: {rows[:5].tolist()}); "
            "recollect it from a healthy checkpoint"
        )
    return actions


def check_latent_dim(dim: int, native_dim: int) -> int:
    """`dim` as an int, if it is a latent dimension of spaces over `native_dim` native dims."""
    if not isinstance(dim, (int, np.integer)) or isinstance(dim, bool) or not 1 <= dim <= native_dim:
        raise ValueError(f"latent dim {dim!r} is not in 1..{native_dim} (the native action dimension "
                         "of these latent spaces)")
    return int(dim)


def row_by_row(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x (n, d) @ w (d, k), each row rounded exactly as a one-row product (1, d) @ w rounds it.

    A plain `x @ w` hands BLAS one (n, d) matrix, whose kernels may sum a row's products in
    another order than for n = 1, so the last float bit of a row can depend on the batch. As a
    stack of n one-row products, numpy runs the one-row kernel on each: an action map used on one
    env step at a time (training) and on a batch of episodes in lockstep (evaluation) gives the
    same actions bit for bit.
    """
    return np.matmul(x[:, None, :], w)[:, 0, :]

