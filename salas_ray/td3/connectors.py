"""TD3's lean connector pieces, and pipelines that time them as a whole.

RLlib's default env-to-module and module-to-env pipelines unbatch and rebatch every item,
a sizeable slice of a TD3 update per env step (benchmarks/speed/td3_throughput.py). TD3 needs far less:
stack the newest observations, add exploration noise in the module's action box, scale to
the env's bounds. User pieces (e.g. the latent-to-native action map) run between the noise
and the scaling, and may set `ACTIONS_FOR_ENV` in [-1, 1] native units.

RLlib's pipelines also time every piece and log the episodes' lengths on every call: with
TD3's one-row batches that bookkeeping (about 0.1 ms per env step here) costs more than the
pieces themselves. TD3's pipelines keep RLlib's whole-pipeline timer only.
"""

from __future__ import annotations

import contextlib
from typing import Any, Dict, List, Optional

import gymnasium as gym
import numpy as np
import torch

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.connectors.env_to_module import EnvToModulePipeline
from ray.rllib.connectors.module_to_env import ModuleToEnvPipeline
from ray.rllib.core.columns import Columns
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import CONNECTOR_PIPELINE_TIMER

from salas_ray.td3.noise import make_noise


class _TimedAsAWhole:
    """A connector pipeline's call: its pieces in order, under RLlib's pipeline timer only."""

    def __call__(self, *, rl_module, batch=None, episodes, explore=None, shared_data=None, metrics=None, **kwargs):
        batch = {} if batch is None else batch
        shared_data = {} if shared_data is None else shared_data
        timer = (metrics.log_time(kwargs.get("metrics_prefix_key", ()) + (CONNECTOR_PIPELINE_TIMER,))
                 if metrics else contextlib.nullcontext())
        with timer:
            for connector in self.connectors:
                batch = connector(rl_module=rl_module, batch=batch, episodes=episodes, explore=explore,
                                  shared_data=shared_data, metrics=metrics, data=batch, **kwargs)
                if not isinstance(batch, dict):
                    raise ValueError(f"connector piece {connector} returned {type(batch).__name__}, not the batch "
                                     "dict: its __call__ must return the `batch` it was given (altered or not)")
        return batch


class TD3EnvToModulePipeline(_TimedAsAWhole, EnvToModulePipeline):
    """RLlib's EnvToModulePipeline, timed as a whole (see the module docstring)."""


class TD3ModuleToEnvPipeline(_TimedAsAWhole, ModuleToEnvPipeline):
    """RLlib's ModuleToEnvPipeline, timed as a whole (see the module docstring)."""


def timed_as_a_whole(pipeline, cls):
    """`pipeline`'s pieces and spaces in a new `cls` pipeline."""
    return cls(input_observation_space=pipeline.input_observation_space,
               input_action_space=pipeline.input_action_space, connectors=pipeline.connectors)


class BatchLatestObservations(ConnectorV2):
    """Env-to-module: the newest observation of every sub-env as one float32 tensor (N, d)."""

    def __init__(self, input_observation_space=None, input_action_space=None, *, device=None, **kw):
        super().__init__(input_observation_space, input_action_space, **kw)
        self._device = device

    @override(ConnectorV2)
    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        obs = np.stack([np.asarray(ep.get_observations(-1), dtype=np.float32).ravel() for ep in episodes])
        batch[Columns.OBS] = torch.from_numpy(obs).to(self._device) if self._device else torch.from_numpy(obs)
        return batch


class TD3Exploration(ConnectorV2):
    """Module-to-env: module actions to numpy; when exploring, warm-up or noise, then clip.

    - The first `learning_starts` (global) env steps take uniform random actions in the
      module's box [-1, 1]^d: for a latent agent that is the latent box, not the env's space.
    - Afterwards: a + noise (Gaussian or Ornstein-Uhlenbeck, one process per sub-env, reset
      at every episode start), clipped to [-1, 1]. The noisy action is what the episode and
      the replay buffer keep.
    """

    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        noise_type: str,
        noise_sigma: float,
        learning_starts: int,
        num_env_runners: int,
        seed: Optional[int],
        **kw,
    ):
        super().__init__(input_observation_space, input_action_space, **kw)
        self.learning_starts = int(learning_starts)
        self._steps_per_env_step = max(1, int(num_env_runners))
        self._noise = make_noise(noise_type, noise_sigma)
        # The env runner seeds numpy's global RNG with seed + worker index (+1e6 for
        # evaluation runners) just before it builds its connectors: derive ours from it.
        seed_seq = np.random.SeedSequence(np.random.randint(2**31) if seed is not None else None)
        self._rng = np.random.default_rng(seed_seq)
        self._num_explore_steps = 0  # this runner's exploring env steps (all sub-envs)

    @override(ConnectorV2)
    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        actions = batch[Columns.ACTIONS]
        if isinstance(actions, torch.Tensor):
            actions = actions.detach().cpu().numpy()
        actions = np.asarray(actions, dtype=np.float32).reshape(len(episodes), -1)
        if explore:
            global_steps = self._num_explore_steps * self._steps_per_env_step
            self._num_explore_steps += len(episodes)
            for i, ep in enumerate(episodes):
                if len(ep) == 0:  # a fresh episode: restart its noise process
                    self._noise.reset(i)
            if global_steps < self.learning_starts:
                actions = self._rng.uniform(-1.0, 1.0, size=actions.shape).astype(np.float32)
            else:
                actions = np.clip(actions + self._noise.sample(self._rng, actions.shape), -1.0, 1.0)
        batch[Columns.ACTIONS] = actions
        return batch

    @override(ConnectorV2)
    def get_state(self, components=None, *, not_components=None, **kwargs) -> Dict[str, Any]:
        return {
            "rng": self._rng.bit_generator.state,
            "noise": self._noise.get_state(),
            "num_explore_steps": self._num_explore_steps,
        }

    @override(ConnectorV2)
    def merge_states(self, states: List[Dict[str, Any]]) -> Dict[str, Any]:
        # Noise state is private to each env runner: never averaged or broadcast.
        return {}

    @override(ConnectorV2)
    def set_state(self, state: Dict[str, Any]) -> None:
        if not state:  # a broadcast of merged states (see merge_states): keep our own
            return
        self._rng.bit_generator.state = state["rng"]
        self._noise.set_state(state["noise"])
        self._num_explore_steps = int(state["num_explore_steps"])


class UnsquashToEnvBounds(ConnectorV2):
    """Module-to-env, last piece: ACTIONS_FOR_ENV in [-1, 1] -> the env's Box [low, high].

    Takes `ACTIONS_FOR_ENV` if an earlier piece wrote it (the latent map does), else the
    module's `ACTIONS`.
    """

    @override(ConnectorV2)
    def recompute_output_action_space(self, input_observation_space, input_action_space):
        if input_action_space is not None:
            if not isinstance(input_action_space, gym.spaces.Box) or not (
                np.all(np.isfinite(input_action_space.low)) and np.all(np.isfinite(input_action_space.high))
            ):
                raise ValueError(
                    f"TD3 needs a bounded Box action space, got {input_action_space}"
                )
            self._low = input_action_space.low.astype(np.float32).ravel()
            self._half_range = ((input_action_space.high - input_action_space.low) / 2).astype(np.float32).ravel()
        return input_action_space

    @override(ConnectorV2)
    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        unit = batch.get(Columns.ACTIONS_FOR_ENV, batch[Columns.ACTIONS])
        unit = np.clip(np.asarray(unit, dtype=np.float32), -1.0, 1.0)
        batch[Columns.ACTIONS_FOR_ENV] = self._low + (unit + 1.0) * self._half_range
        return batch
