"""The module-to-env connector piece that maps latent actions to native actions.

The RLModule acts in the latent box [-1, 1]^k~ (so episodes, the replay buffer and the
critic Q(s, a~) all see latent actions); this piece writes the env's action,
tanh(W_k~ diag(scale) a~ + mu) for PCA latent spaces, tanh(mu + sigma decoder(a~)) for
autoencoder ones (the file says which), as ACTIONS_FOR_ENV in [-1, 1]^k. TD3's last piece
(`UnsquashToEnvBounds`) then rescales it to the env's bounds. Training and evaluation env
runners build the same pipeline from the same config, so both use the same map.

It is TD3's `action_map` plug-in (salas_ray.td3.action_map): an agent gets it with
`TD3Config().training(action_map=salas_ray.layout.latent_action_map(path, dim))`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns
from ray.rllib.utils.annotations import override

from salas_ray.latent.spaces import LatentSpaces, load_latent_spaces

#: "latent": act in latent space `dim` of the file (PCA or autoencoder, as the file says);
#: "native_plus_mu": the paper's W = I baseline, native actions shifted by the dataset's mu.
KINDS = ("latent", "native_plus_mu")


def resolve_latent_spaces(path: str, dim, kind: str = "latent"):
    """(LatentSpaces, dim) of a latent action map's settings; validates everything."""
    if kind not in KINDS:
        raise ValueError(f"unknown latent action space kind {kind!r}; allowed: {', '.join(KINDS)}")
    spaces = load_latent_spaces(path)
    if kind == "native_plus_mu":
        spaces = LatentSpaces.identity(spaces.mu, spaces.metadata)
        if dim is None:
            dim = spaces.native_dim
        if dim != spaces.native_dim:
            raise ValueError(f"native_plus_mu uses all {spaces.native_dim} native dims, got dim={dim}")
    return spaces, spaces.check_dim(dim)


class LatentToNativeActions(ConnectorV2):
    """ACTIONS (latent, (N, k~)) -> ACTIONS_FOR_ENV (N, k): the latent spaces' action_decoder."""

    def __init__(self, input_observation_space=None, input_action_space=None, *, path: str = None, dim=None,
                 kind: str = "latent", **unknown):
        if path is None or unknown:
            raise ValueError(f"the latent action map takes path, dim and kind, got {sorted(unknown) or 'no path'}: "
                             "e.g. salas_ray.layout.latent_action_map('latent_spaces.npz', 3)")
        spaces, dim = resolve_latent_spaces(path, dim, kind)
        self.dim = dim
        self.method = spaces.method
        self._decode = spaces.action_decoder(dim, np.float32)
        self.env_action_dim = spaces.native_dim
        #: the box the RLModule acts in (the action_map protocol of salas_ray.td3.action_map)
        self.module_action_space = gym.spaces.Box(-1.0, 1.0, (dim,), np.float32)
        super().__init__(input_observation_space, input_action_space)

    @override(ConnectorV2)
    def recompute_output_action_space(self, input_observation_space, input_action_space):
        if input_action_space is not None:
            env_dim = int(np.prod(input_action_space.shape))
            if env_dim != self.env_action_dim:
                raise ValueError(
                    f"the latent spaces map to {self.env_action_dim} native action dims but the env's "
                    f"action space is {input_action_space}: use latent spaces fitted on this env"
                )
        return input_action_space

    @override(ConnectorV2)
    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        batch[Columns.ACTIONS_FOR_ENV] = self._decode(batch[Columns.ACTIONS])
        return batch
