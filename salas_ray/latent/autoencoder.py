"""Nested nonlinear latent action spaces: an autoencoder of unsquashed native actions.

The paper's conclusion names nonlinear dimensionality reduction as the next step. This is its
drop-in beside PCA, fit on the same z = arctanh(clip(a, eps)) and used through the same
connector slot:

    native(a~) = tanh(mu + sigma * decoder(a~ (+) 0)),    a~ in [-1, 1]^k~

One model serves every k~ (nested like PCA): the encoder's k outputs are tanh-bounded, so the
codes of the dataset fill the agent's box [-1, 1]^k, and the k~-dim space is the first k~ code
units with the rest held at 0. Nested (ordered) dropout while training (Rippel et al. 2014)
makes that truncation a good reconstruction for each k~: every sample draws k~ uniformly from
1..k and keeps only its first k~ code units. The nesting is exact, as for PCA:
native(a~, k~) == native((a~, 0), k~ + 1).

The decoder runs in numpy in the connector (one small matmul per layer per env step); torch is
used only to fit. Fit quality per k~ is the reconstruction R^2 of arctanh(D) (total, in z
space), the analogue of PCA's cumulative explained variance, which is stored beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from salas_ray.atomic import save_npz
from salas_ray.latent.actions import DEFAULT_EPS, check_actions, check_latent_dim, row_by_row, unsquash

METHOD = "autoencoder"
Layers = List[Tuple[np.ndarray, np.ndarray]]  # (weight (out, in), bias (out,)) per layer


def _mlp(layers: Layers, x: np.ndarray, last: Callable = lambda y: y, *, rows: bool = False) -> np.ndarray:
    """tanh MLP in numpy: tanh on every hidden layer, `last` on the output (`rows`: each row's
    products rounded as for a one-row input, `actions.row_by_row`)."""
    for i, (w, b) in enumerate(layers):
        x = (row_by_row(x, w.T) if rows else x @ w.T) + b
        x = np.tanh(x) if i < len(layers) - 1 else last(x)
    return x


@dataclass(frozen=True)
class AutoencoderSpaces:
    """A nested autoencoder of arctanh(D); `dim` picks the latent space of the first dim units."""

    encoder: Layers
    decoder: Layers
    mu: np.ndarray  # (k,) mean of z
    sigma: float  # the overall std of z - mu: the nets see unit-scale data
    r2: np.ndarray  # (k,) reconstruction R^2 of z with k~ = 1..k code units
    pca_r2: np.ndarray  # (k,) PCA's on the same data (cumulative explained variance), to compare
    metadata: Dict[str, Any] = field(default_factory=dict)
    method = METHOD

    @property
    def native_dim(self) -> int:
        return int(self.mu.shape[0])

    def check_dim(self, dim: int) -> int:
        return check_latent_dim(dim, self.native_dim)

    def unsquashed_decoder(self, dim: int, dtype=np.float64) -> Callable[[np.ndarray], np.ndarray]:
        """latent (n, dim) -> z-hat (n, k), before the tanh. The first layer keeps only the
        columns of the dim code units used (the others are 0)."""
        dim = self.check_dim(dim)
        (w0, b0), rest = self.decoder[0], self.decoder[1:]
        layers = [(w0[:, :dim].astype(dtype), b0.astype(dtype))] + [(w.astype(dtype), b.astype(dtype)) for w, b in rest]
        mu, sigma = self.mu.astype(dtype), dtype(self.sigma)
        return lambda latent: _mlp(layers, np.asarray(latent, dtype=dtype).reshape(-1, dim), rows=True) * sigma + mu

    def action_decoder(self, dim: int, dtype=np.float32) -> Callable[[np.ndarray], np.ndarray]:
        """latent (n, dim) -> native actions (n, k) in (-1, 1): the connector's map."""
        unsquashed = self.unsquashed_decoder(dim, dtype)
        return lambda latent: np.tanh(unsquashed(latent))

    def to_native(self, latent: np.ndarray, dim: int) -> np.ndarray:
        return self.action_decoder(dim, np.float64)(latent)

    def to_latent(self, native: np.ndarray, dim: int, eps: float = DEFAULT_EPS) -> np.ndarray:
        """The code of native actions in latent space `dim` (the encoder's first dim units)."""
        dim = self.check_dim(dim)
        return _mlp(self.encoder, (unsquash(native, eps) - self.mu) / self.sigma, np.tanh)[:, :dim]

    def save(self, path: str) -> None:
        arrays = {"mu": self.mu, "sigma": np.array(self.sigma), "r2": self.r2, "pca_r2": self.pca_r2}
        for part, layers in (("encoder", self.encoder), ("decoder", self.decoder)):
            for i, (w, b) in enumerate(layers):
                arrays[f"{part}_w{i}"], arrays[f"{part}_b{i}"] = w, b
        save_npz(path, {**self.metadata, "method": METHOD, "encoder_layers": len(self.encoder),
                        "decoder_layers": len(self.decoder)}, **arrays)

    @classmethod
    def from_npz(cls, data, metadata: Dict[str, Any], path: str) -> "AutoencoderSpaces":
        try:
            layers = {part: [(data[f"{part}_w{i}"], data[f"{part}_b{i}"]) for i in range(int(metadata[f"{part}_layers"]))]
                      for part in ("encoder", "decoder")}
            return cls(layers["encoder"], layers["decoder"], data["mu"], float(data["sigma"]), data["r2"],
                       data["pca_r2"], metadata)
        except KeyError as err:
            raise ValueError(f"{path!r} is not a whole autoencoder latent spaces file: missing {err}") from None


def reconstruction_r2(z: np.ndarray, z_hat: np.ndarray) -> float:
    """1 - SSE / SST of z (all dims together): PCA's cumulative explained variance for PCA."""
    sst = float(((z - z.mean(axis=0)) ** 2).sum())
    return 1.0 - float(((z - z_hat) ** 2).sum()) / sst if sst > 0 else 1.0


def fit_autoencoder_spaces(
    actions: np.ndarray,
    *,
    hidden: Sequence[int] = (64,),
    steps: int = 20000,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    eps: float = DEFAULT_EPS,
    metadata: Optional[Dict[str, Any]] = None,
) -> AutoencoderSpaces:
    """Fit the nested autoencoder on arctanh(clip(actions)) with torch on CPU (one thread, seeded:
    the same inputs give the same weights)."""
    import torch

    actions = check_actions(actions)
    n, k = actions.shape
    hidden = [int(h) for h in hidden]
    if not hidden or any(h < 1 for h in hidden):
        raise ValueError(f"latent.autoencoder.hidden must be a non-empty list of layer widths >= 1, got {hidden}")
    if steps < 1 or batch_size < 1 or not lr > 0:
        raise ValueError(f"latent.autoencoder needs steps >= 1, batch_size >= 1 and lr > 0, got steps={steps}, "
                         f"batch_size={batch_size}, lr={lr}")
    widths = [k] + hidden + [k]
    params = 2 * sum(a * b + b for a, b in zip(widths[:-1], widths[1:]))
    if n * k < params:
        raise ValueError(f"the action dataset ({n} actions x {k} dims = {n * k} numbers) is too small for an "
                         f"autoencoder with hidden layers {hidden} ({params} parameters): collect more episodes "
                         "(latent.dataset_episodes) or narrow latent.autoencoder.hidden")
    z = unsquash(actions, eps)
    mu = z.mean(axis=0)
    sigma = float(np.sqrt(((z - mu) ** 2).mean())) or 1.0
    x_all = torch.as_tensor((z - mu) / sigma, dtype=torch.float32)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(int(seed))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            enc, dec = _net(widths, torch), _net(widths, torch)
        opt = torch.optim.Adam([*enc.parameters(), *dec.parameters()], lr=lr)
        units = torch.arange(k)
        batch = min(batch_size, n)
        for _ in range(steps):
            x = x_all[torch.randint(n, (batch,), generator=gen)]
            keep = torch.randint(1, k + 1, (batch, 1), generator=gen)  # nested dropout: k~ per sample
            code = torch.tanh(enc(x)) * (units < keep)
            loss = ((dec(code) - x) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        layers = {name: [(m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy())
                         for m in net if isinstance(m, torch.nn.Linear)] for name, net in (("enc", enc), ("dec", dec))}
    finally:
        torch.set_num_threads(threads)

    spaces = AutoencoderSpaces(layers["enc"], layers["dec"], mu, sigma, np.zeros(k), np.zeros(k))
    codes = _mlp(spaces.encoder, (z - mu) / sigma, np.tanh)
    r2 = np.array([reconstruction_r2(z, spaces.unsquashed_decoder(d)(codes[:, :d])) for d in range(1, k + 1)])
    from sklearn.decomposition import PCA

    pca_r2 = np.cumsum(PCA(n_components=k, svd_solver="full").fit(z).explained_variance_ratio_)
    meta = {"eps": eps, "scale": "unit", "num_actions": int(n), "hidden": hidden, "steps": int(steps),
            "batch_size": int(batch_size), "lr": float(lr), "seed": int(seed), **(metadata or {})}
    return AutoencoderSpaces(spaces.encoder, spaces.decoder, mu, sigma, r2, pca_r2, meta)


def _net(widths: Sequence[int], torch):
    """Linear layers with tanh between them (no activation after the last)."""
    mods: list = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        mods.append(torch.nn.Linear(a, b, dtype=torch.float32))
        if i < len(widths) - 2:
            mods.append(torch.nn.Tanh())
    return torch.nn.Sequential(*mods)
