"""The paper's figures, drawn with matplotlib from results on disk (PNG and PDF)."""

from __future__ import annotations

import os
from typing import List, Optional, Sequence, Union

import numpy as np


def _save(fig, path: str) -> List[str]:
    """Write `path` as given plus a PDF twin; returns the files written."""
    import matplotlib.pyplot as plt

    root, _ = os.path.splitext(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    written = []
    for ext in (".png", ".pdf"):
        fig.savefig(root + ext, dpi=150, bbox_inches="tight")
        written.append(root + ext)
    plt.close(fig)
    return written


def explained_variance(
    spaces: Union[str, "LatentSpaces"],  # noqa: F821
    path: str,
    *,
    dims: Optional[Sequence[int]] = None,
    title: Optional[str] = None,
) -> List[str]:
    """Fig. 4: cumulative explained variance of arctanh(D) against the latent dimension.

    `spaces` is a LatentSpaces or the path of a latent_spaces.npz; `dims` (e.g. the
    experiment's K) are marked on the curve.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from salas_ray.latent import LatentSpaces

    if isinstance(spaces, str):
        spaces = LatentSpaces.load(spaces)
    ratio = np.asarray(spaces.explained_variance_ratio, dtype=float)
    cumulative = np.cumsum(ratio)
    k = np.arange(1, len(ratio) + 1)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.bar(k, ratio, color="#9ecae1", label="per component")
    ax.plot(k, cumulative, "o-", color="#08519c", ms=3, label="cumulative")
    for d in dims or ():
        ax.annotate(f"{cumulative[d - 1]:.2f}", (d, cumulative[d - 1]), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7)
    ax.set_xlabel("latent dimension $\\tilde{k}$")
    ax.set_ylabel("explained variance of arctanh(D)")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(k if len(k) <= 20 else k[::2])
    env = spaces.metadata.get("env", "")
    ax.set_title(title or f"Explained variance{' - ' + env if env else ''}", fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    ax.grid(alpha=0.3)
    return _save(fig, path)
