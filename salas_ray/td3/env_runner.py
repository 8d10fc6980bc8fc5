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
behaviour on restore. Envs that cannot be captured (unknown wrappers, non-MuJoCo envs, async
vector envs) fall back to RLlib's reset on restore, with a warning.

Evaluation in lockstep (`TD3Config.evaluation(evaluation_lockstep="exact")`, the default): a round's episodes
run together (`td3.lockstep`), one batched actor forward per step, instead of one at a time. The
episodes are RLlib's: the runner's own env makes the same stream of resets RLlib's loop would (a
seeded reset, then unseeded ones), and each reset's snapshot starts an episode in a slot env. That
is exact as long as an episode's steps draw nothing from the RNGs the next reset draws from; each
episode's end checks it, and an env that breaks it is evaluated one episode at a time from then on
(the round rerun so), with one warning. Metrics and the episodes returned are RLlib's.
"""

from __future__ import annotations

import copy
import logging
import time
from typing import Any, Dict, List, Optional

from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import SAMPLE_TIMER
from ray.rllib.utils.typing import StateDict
from ray.util.debug import log_once

from salas_ray.td3.connectors import BatchLatestObservations, TD3Exploration, UnsquashToEnvBounds
from salas_ray.td3.env_state import capture_env, restore_env
from salas_ray.td3.lockstep import LOCKSTEP_WIDTH, NotExact, lockstep_actions, rng_states, run_lockstep, twin_env

logger = logging.getLogger(__name__)

ENV_STATE = "td3_envs"


class TD3EnvRunner(SingleAgentEnvRunner):
    """SingleAgentEnvRunner + the state of its envs and episodes in progress."""

    def __init__(self, *args, **kwargs):
        from salas_ray.td3.torch.lazy_dynamo import keep_dynamo_unloaded

        keep_dynamo_unloaded()  # before RLlib seeds torch (a remote runner's own process)
        super().__init__(*args, **kwargs)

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

    #: Slot envs of lockstep evaluation (built on first use), and why it is off (None: not off).
    _lockstep_envs: Optional[List[Any]] = None
    _lockstep_off: Optional[str] = None

    @override(SingleAgentEnvRunner)
    def sample(self, *, num_timesteps=None, num_episodes=None, explore=None, random_actions=False,
               force_reset=False):
        if (num_episodes is not None and num_timesteps is None and not random_actions
                and self.config.in_evaluation and getattr(self.config, "evaluation_lockstep", "sequential") != "sequential"
                and not (self.config.explore if explore is None else explore)):
            episodes = self._sample_in_lockstep(int(num_episodes))
            if episodes is not None:
                return episodes
        return super().sample(num_timesteps=num_timesteps, num_episodes=num_episodes, explore=explore,
                              random_actions=random_actions, force_reset=force_reset)

    @override(SingleAgentEnvRunner)
    def make_env(self) -> None:
        super().make_env()
        self._close_lockstep_envs()  # built from the old env's config

    @override(SingleAgentEnvRunner)
    def stop(self):
        self._close_lockstep_envs()
        super().stop()

    def _close_lockstep_envs(self) -> None:
        for env in self._lockstep_envs or ():
            env.close()
        self._lockstep_envs = None

    def _lockstep_refusal(self) -> Optional[str]:
        """Why this runner cannot evaluate in lockstep (None: it can)."""
        from ray.rllib.callbacks.callbacks import RLlibCallback

        if self._lockstep_off:
            return self._lockstep_off
        vector = self.env.unwrapped if self.env is not None else None
        if vector is None or not getattr(vector, "envs", None):
            return "its vector env is not a SyncVectorEnv"
        if self.module is None:
            return "it has no RLModule"
        if self.config.evaluation_lockstep == "exact" and not hasattr(self.module, "act_row_by_row"):
            return (f"its RLModule ({type(self.module).__name__}) has no act_row_by_row, which exact lockstep "
                    "needs (evaluation(evaluation_lockstep='batched') would do without)")
        if [type(c) for c in self._env_to_module.connectors] != [BatchLatestObservations]:
            return "its env-to-module pipeline has pieces besides TD3's"
        action_map = (self.config.action_map or {}).get("class")
        for piece in self._module_to_env.connectors:
            name = f"{type(piece).__module__}.{type(piece).__qualname__}"
            if type(piece) not in (TD3Exploration, UnsquashToEnvBounds) and name != action_map:
                return f"its module-to-env pipeline has a piece besides TD3's and the action map ({name})"
        if any(type(c) is not RLlibCallback for c in self._callbacks) or any(
                getattr(self.config, f"callbacks_on_{event}", None) for event in
                ("episode_created", "episode_start", "episode_step", "episode_end", "sample_end")):
            return "RLlib callbacks are configured (they see episodes step by step)"
        if capture_env(vector.envs[0]) is None:
            return "its env cannot be snapshotted (td3.env_state)"
        return None

    def _sample_in_lockstep(self, num_episodes: int) -> Optional[List[Any]]:
        """RLlib's `sample(num_episodes=...)` of an evaluation round, the episodes stepped together;
        None: this runner evaluates sequentially (the caller runs RLlib's loop)."""
        refusal = self._lockstep_refusal()
        if refusal is not None:
            if log_once(f"td3_lockstep_off_{refusal}"):
                logger.warning("TD3EnvRunner: evaluating one episode at a time: %s", refusal)
            return None
        from ray.rllib.env.single_agent_episode import SingleAgentEpisode

        vector = self.env.unwrapped
        stream = vector.envs[0]  # makes RLlib's resets: seeded at a round's start, then unseeded
        slots = self._lockstep_envs = self._lockstep_envs or []
        while len(slots) < min(num_episodes, LOCKSTEP_WIDTH):
            twin = twin_env(stream)  # each episode's start restores a reset's snapshot into it
            if twin is None:
                self._lockstep_off = f"its env {self.config.env!r} cannot be made again from its spec"
                logger.warning("TD3EnvRunner: evaluating one episode at a time: %s", self._lockstep_off)
                return None
            slots.append(twin)
        seed = self._seed if self._needs_initial_reset else None
        drawn, started, clock = {}, {}, {}

        def start(j, env):
            obs, info = stream.reset(seed=seed if j == 0 else None)
            restore_env(env, capture_env(stream))
            drawn[j], clock[j] = rng_states(env), time.perf_counter()
            return obs, info

        def on_end(j, env):
            started[j] = clock[j]
            return rng_states(env) == drawn[j], time.perf_counter()

        act = lockstep_actions(self.module, self._module_to_env, self.config.evaluation_lockstep)
        try:
            with self.metrics.log_time(SAMPLE_TIMER):
                result = run_lockstep(slots, start, act, num_episodes, keep=True, on_end=on_end)
        except NotExact as err:
            result, self._lockstep_off = None, str(err)
        self._needs_initial_reset = True  # as RLlib's: the next round starts seeded again
        if result is not None and not all(same for same, _ in result.ended):
            self._lockstep_off = (f"an episode of {self.config.env!r} draws from its RNG while it steps, so "
                                  "episodes started from snapshots would not be RLlib's")
        if self._lockstep_off:
            logger.warning("TD3EnvRunner: evaluating one episode at a time from now on (this round again "
                           "too): %s", self._lockstep_off)
            return None
        episodes = []
        for j in range(num_episodes):
            length = result.lengths[j]
            episode = SingleAgentEpisode(
                observations=result.observations[j], infos=[result.infos[j]] + [{}] * length,
                actions=result.module_actions[j], rewards=result.rewards[j],
                terminated=result.terminated[j], truncated=not result.terminated[j],
                observation_space=self.env.single_observation_space,
                action_space=self.env.single_action_space, len_lookback_buffer=0)
            episode._start_time, episode._last_step_time = started[j], result.ended[j][1]
            self._log_physics(result.infos[j])  # as on_episode_start does, in episode order
            episodes.append(episode.to_numpy() if self.config.episodes_to_numpy else episode)
        self._done_episodes_for_metrics.extend(episodes)
        self._increase_sampled_metrics(sum(result.lengths), num_episodes)
        return episodes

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
        if which == "on_episode_start" and len(episodes[idx].infos):
            self._log_physics(episodes[idx].get_infos(-1))
        super()._make_on_episode_callback(which, idx, episodes)

    def _log_physics(self, reset_info: Dict[str, Any]) -> None:
        physics = reset_info.get("physics")
        if isinstance(physics, dict):
            for name, value in physics.items():
                self.metrics.log_value(("physics", name), float(value), reduce="mean", clear_on_reduce=True)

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
