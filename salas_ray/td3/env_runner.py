"""TD3's env runner: RLlib's SingleAgentEnvRunner whose checkpoint also holds its envs.

A trial restored from a checkpoint (a Tune retry after a worker died, a pause and resume, a
continuation) must go on as if it had never stopped. RLlib's runner saves its connectors
and counters, then resets every env on restore: the episode in progress is lost, and with
it the physics draw, the target's phase and the env RNG's position. This runner adds to its
state every sub-env (`env_state.capture_env`), the vector env's autoreset flags, the
episodes in progress (and their earlier chunks, for the episode-return metrics), so the
next `sample()` after a restore steps the same envs from the same states.

It also sums RLlib's eight per-`sample()` step and episode counters and logs them once, when
the metrics are read (`get_metrics`): with TD3's one-step fragments they cost a tenth of an env
step each time; the reduced results are the same sums.

Evaluation runners re-seed and reset at every evaluation round, so they keep RLlib's
behaviour. Envs that cannot be captured (unknown wrappers, non-MuJoCo envs, async vector
envs) fall back to RLlib's reset on restore, with a warning.
"""

from __future__ import annotations

import copy
import logging
from typing import Any, Dict, Optional

from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.utils.annotations import override
from ray.rllib.utils.typing import StateDict
from ray.util.debug import log_once

from salas_ray.td3.env_state import capture_env, restore_env

logger = logging.getLogger(__name__)

ENV_STATE = "td3_envs"


class TD3EnvRunner(SingleAgentEnvRunner):
    """SingleAgentEnvRunner + the state of its envs and episodes in progress."""

    #: (env steps, episodes completed) sampled since the counters were last logged; None: no
    #: sample() since then.
    _unlogged_samples: Optional[list] = None

    @override(SingleAgentEnvRunner)
    def _increase_sampled_metrics(self, num_steps, num_episodes_completed):
        if self._unlogged_samples is None:
            self._unlogged_samples = [0, 0]
        self._unlogged_samples[0] += num_steps
        self._unlogged_samples[1] += num_episodes_completed
        return num_steps

    def _log_sampled_counters(self) -> None:
        if self._unlogged_samples is not None:
            steps, episodes = self._unlogged_samples
            self._unlogged_samples = None
            super()._increase_sampled_metrics(steps, episodes)

    @override(SingleAgentEnvRunner)
    def get_metrics(self):
        self._log_sampled_counters()
        return super().get_metrics()

    @override(SingleAgentEnvRunner)
    def get_state(self, components=None, *, not_components=None, **kwargs) -> StateDict:
        state = super().get_state(components, not_components=not_components, **kwargs)
        envs = self._capture_envs()
        if envs is not None:
            state[ENV_STATE] = envs
        return state

    @override(SingleAgentEnvRunner)
    def set_state(self, state: StateDict) -> None:
        super().set_state(state)
        envs = state.get(ENV_STATE)
        if envs is not None and not self.config.in_evaluation and self.env is not None:
            self._restore_envs(envs)

    @override(SingleAgentEnvRunner)
    def _make_on_episode_callback(self, which: str, idx: int, episodes) -> None:
        # An env that reports its episode's physics draw (reset info "physics", as the SALAS
        # envs and physics tables do) gets it logged: results show env_runners/physics/<name>,
        # the mean draw of the episodes started in the iteration.
        if which == "on_episode_start":
            physics = episodes[idx].get_infos(-1).get("physics") if len(episodes[idx].infos) else None
            if isinstance(physics, dict):
                for name, value in physics.items():
                    self.metrics.log_value(("physics", name), float(value), reduce="mean", clear_on_reduce=True)
        super()._make_on_episode_callback(which, idx, episodes)

    def _capture_envs(self) -> Optional[Dict[str, Any]]:
        if self.config.in_evaluation or self.env is None:
            return None
        if self._needs_initial_reset:  # nothing sampled yet: a restore resets as RLlib does
            return {"needs_initial_reset": True}
        vector = self.env.unwrapped
        sub_envs = getattr(vector, "envs", None)
        if sub_envs is None or not hasattr(vector, "_autoreset_envs"):  # e.g. an async vector env
            return None
        captured = [capture_env(env) for env in sub_envs]
        if any(c is None for c in captured):
            if log_once("td3_env_not_captured"):
                logger.warning("TD3EnvRunner: env %r (or a wrapper around it) cannot be saved in checkpoints; "
                               "a restored run resets it and starts new episodes", self.config.env)
            return None
        return {
            "needs_initial_reset": False,
            "sub_envs": captured,
            "autoreset": vector._autoreset_envs.copy(),
            "episodes": copy.deepcopy(self._ongoing_episodes),
            "episode_chunks": copy.deepcopy(dict(self._ongoing_episodes_for_metrics)),
            # What the next forward pass reads (for an episode that just ended: its last
            # observation, while the new episode waits for the vector env's autoreset).
            "cached_to_module": copy.deepcopy(self._cached_to_module),
        }

    def _restore_envs(self, state: Dict[str, Any]) -> None:
        if state["needs_initial_reset"]:
            self._needs_initial_reset = True
            return
        vector = self.env.unwrapped
        sub_envs = getattr(vector, "envs", None)
        if sub_envs is None or len(sub_envs) != len(state["sub_envs"]):
            logger.warning("TD3EnvRunner: the checkpoint's envs do not match this runner's; the envs are "
                           "reset instead of restored")
            return
        for env, env_state in zip(sub_envs, state["sub_envs"]):
            restore_env(env, env_state)
        vector._autoreset_envs[:] = state["autoreset"]
        self._ongoing_episodes = copy.deepcopy(state["episodes"])
        self._ongoing_episodes_for_metrics.clear()
        self._ongoing_episodes_for_metrics.update(copy.deepcopy(state["episode_chunks"]))
        self._shared_data = {}
        self._needs_initial_reset = False
        self._cached_to_module = copy.deepcopy(state["cached_to_module"])
