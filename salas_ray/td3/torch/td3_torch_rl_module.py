"""TD3's RLModule: a deterministic tanh actor and twin Q critics, plus their targets.

Actions live in the module's own box [-1, 1]^d. The env's bounds (or, for latent agents, the
latent-to-native map) are applied by module-to-env connector pieces, so the replay buffer and
the critic always see the module's action, whatever the env expects.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.utils import make_target_network
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI, TargetNetworkAPI
from ray.rllib.core.rl_module.rl_module import RLModule
from ray.rllib.core.rl_module.torch.torch_rl_module import TorchRLModule
from ray.rllib.utils.annotations import override

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}
#: Activations that may overwrite their input: every one follows a Linear, whose backward needs
#: its own input and weight, not its output, and ReLU's backward reads its result. It saves one
#: (B, hidden) allocation per layer and pass (benchmarks/speed/td3_throughput.py); values are identical.
INPLACE = {"relu"}


class HiddenLinear(nn.Linear):
    """A hidden-to-hidden Linear that can run its matmul in a lower precision (bf16).

    Only these layers are worth it: on CPUs with AMX a 256x256x256 bf16 matmul is several
    times faster than fp32, while the thin input (K = obs dim) and output (N = 1) layers are
    slower in bf16 (benchmarks/speed/td3_throughput.py). Weights, gradients and Adam stay fp32;
    the output is cast back.
    """

    compute_dtype: Optional[torch.dtype] = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        dtype = self.compute_dtype
        if dtype is None:
            return super().forward(x)
        return F.linear(x.to(dtype), self.weight.to(dtype), self.bias.to(dtype)).to(x.dtype)


def mlp(in_dim: int, hiddens: Sequence[int], out_dim: int, activation: str) -> nn.Sequential:
    """A plain MLP: Linear -> act -> ... -> Linear (no output activation)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; allowed: {sorted(ACTIVATIONS)}")
    layers: List[nn.Module] = []
    dim = in_dim
    for i, h in enumerate(hiddens):
        act = ACTIVATIONS[activation](inplace=True) if activation in INPLACE else ACTIVATIONS[activation]()
        layers += [(HiddenLinear if i > 0 else nn.Linear)(dim, h), act]
        dim = h
    layers.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*layers)


def set_hidden_matmul_dtype(module: nn.Module, dtype: Optional[torch.dtype]) -> None:
    """Run every HiddenLinear inside `module` in `dtype` (None: the weights' own fp32)."""
    for layer in module.modules():
        if isinstance(layer, HiddenLinear):
            layer.compute_dtype = dtype


class Actor(nn.Module):
    """mu(s) = tanh(MLP(s)): a deterministic policy into [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hiddens: Sequence[int], activation: str):
        super().__init__()
        self.net = mlp(obs_dim, hiddens, act_dim, activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class TwinQ(nn.Module):
    """Two independent critics Q_i(s, a) = MLP_i([s, a]); forward returns both, stacked (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hiddens: Sequence[int], activation: str):
        super().__init__()
        self.q1 = mlp(obs_dim + act_dim, hiddens, 1, activation)
        self.q2 = mlp(obs_dim + act_dim, hiddens, 1, activation)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, actions], dim=-1)
        return torch.stack([self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)])

    def q1_value(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q_1 alone: the actor's objective (Fujimoto et al. use the first critic only)."""
        return self.q1(torch.cat([obs, actions], dim=-1)).squeeze(-1)


def flat_dim(space: gym.Space) -> int:
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"TD3 needs Box spaces, got {space}")
    return int(np.prod(space.shape))


class TD3TorchRLModule(TorchRLModule, InferenceOnlyAPI, TargetNetworkAPI):
    """Actor, twin critics and target copies of both.

    model_config keys: ``actor_hiddens``, ``critic_hiddens`` (lists of ints), ``activation``.
    The env runners build it with ``inference_only=True`` and hold only the actor.
    """

    @override(RLModule)
    def setup(self):
        cfg = {"actor_hiddens": [256, 256], "critic_hiddens": [256, 256], "activation": "relu"}
        cfg.update(self.model_config or {})
        self.obs_dim = flat_dim(self.observation_space)
        self.act_dim = flat_dim(self.action_space)
        self.actor = Actor(self.obs_dim, self.act_dim, cfg["actor_hiddens"], cfg["activation"])
        if not self.inference_only:
            self.critic = TwinQ(self.obs_dim, self.act_dim, cfg["critic_hiddens"], cfg["activation"])

    @override(TargetNetworkAPI)
    def make_target_networks(self) -> None:
        self.target_actor = make_target_network(self.actor)
        self.target_critic = make_target_network(self.critic)

    @override(TargetNetworkAPI)
    def get_target_network_pairs(self) -> List[Tuple[nn.Module, nn.Module]]:
        return [(self.actor, self.target_actor), (self.critic, self.target_critic)]

    @override(TargetNetworkAPI)
    def forward_target(self, batch: Dict[str, Any]) -> Dict[str, Any]:
        # Part of RLlib's TargetNetworkAPI; td3.losses calls the target networks directly.
        return {Columns.ACTIONS: self.target_actor(self._obs(batch))}

    @override(InferenceOnlyAPI)
    def get_non_inference_attributes(self) -> List[str]:
        return ["critic", "target_actor", "target_critic"]

    def _obs(self, batch: Dict[str, Any]) -> torch.Tensor:
        # MuJoCo observations arrive as float64; the networks are float32.
        return batch[Columns.OBS].float().reshape(-1, self.obs_dim)

    @override(TorchRLModule)
    def forward_exploration(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        # RLlib's version switches the module to eval mode and back around every call (twice
        # per env step); TD3's networks have no mode-dependent layers (no dropout, no norm).
        with torch.no_grad():
            return self._forward(batch, **kwargs)

    @override(TorchRLModule)
    def forward_inference(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        with torch.no_grad():
            return self._forward(batch, **kwargs)

    @override(RLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        # Deterministic in all modes: exploration noise is added by a module-to-env
        # connector piece, which owns per-episode noise state (Ornstein-Uhlenbeck).
        obs = self._obs(batch)
        if not torch.is_grad_enabled():
            return {Columns.ACTIONS: self._act(obs)}
        return {Columns.ACTIONS: self.actor(obs)}

    def _act(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's forward (no grad) without nn.Module's call machinery: for the env
        runner's one-row batches its seven nested module calls cost about as much as the
        matmuls. The same ops as `self.actor(obs)`; modules other than plain fp32 Linear and
        ReLU layers go through their own call."""
        x = obs
        for layer in self.actor.net:
            kind = type(layer)
            if kind is nn.ReLU:
                x = F.relu(x, inplace=layer.inplace)
            elif kind is nn.Linear or (kind is HiddenLinear and layer.compute_dtype is None):
                x = F.linear(x, layer.weight, layer.bias)
            else:
                x = layer(x)
        return torch.tanh(x)

    def act_row_by_row(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's actions for a batch of observations (n, obs dim), each row rounded exactly
        as a one-row forward (`forward_inference` of that row alone) rounds it.

        A batched matmul hands BLAS an (n, in) matrix, whose kernels may sum a row's products in
        another order than the one-row kernel does, so the last bit of an action would depend on
        the batch. Here a Linear is n one-row products in one `baddbmm` call (each (1, in) @
        (in, out), the one-row kernel's shape), where that call rounds as the one-row forward
        does (`_row_exact_layers`), else one F.linear per row; activations act element by
        element. Lockstep evaluation uses it so its episodes are RLlib's sequential ones.
        """
        with torch.no_grad():
            x = self._obs({Columns.OBS: obs})
            exact = self._row_exact_layers()
            for layer in self.actor.net:
                if isinstance(layer, nn.Linear) and getattr(layer, "compute_dtype", None) is None:
                    if exact[id(layer)]:
                        x = _rows_baddbmm(x, layer.weight, layer.bias)
                    else:
                        x = torch.cat([F.linear(row, layer.weight, layer.bias) for row in x.split(1)])
                elif type(layer) is nn.ReLU:
                    x = F.relu(x)
                else:
                    x = layer(x)
            return torch.tanh(x)

    def _row_exact_layers(self) -> Dict[int, bool]:
        """{id(Linear): whether `_rows_baddbmm` rounds as one-row F.linear does}, probed once per
        layer shape on seeded inputs (torch sends small products to its own kernel, large ones
        to BLAS's: which shapes match is the build's and machine's)."""
        cache = self.__dict__.setdefault("_row_exact_cache", {})
        generator = torch.Generator().manual_seed(0)
        for layer in self.actor.net:
            if isinstance(layer, nn.Linear) and id(layer) not in cache:
                probe = torch.randn(16, layer.in_features, generator=generator)
                weight = torch.randn(layer.weight.shape, generator=generator)
                bias = torch.randn(layer.bias.shape, generator=generator)
                one_row = torch.cat([F.linear(row, weight, bias) for row in probe.split(1)])
                cache[id(layer)] = bool(torch.equal(_rows_baddbmm(probe, weight, bias), one_row))
        return cache

    @override(RLModule)
    def _forward_train(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return {Columns.ACTIONS: self.actor(self._obs(batch))}


def _rows_baddbmm(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """x (n, in) -> (n, out): n one-row products (1, in) @ (in, out) + bias in one call."""
    n, weight_t = x.shape[0], weight.t()
    return torch.baddbmm(bias.expand(n, 1, weight_t.shape[1]), x[:, None, :], weight_t.expand(n, *weight_t.shape))[:, 0, :]

