"""TD3 (Fujimoto et al. 2018) as an RLlib algorithm on the new API stack.

RLlib 2.60 ships no TD3. This one follows RLlib's own layout (config / algorithm /
torch learner / torch RLModule, as `rllib/algorithms/tqc/` does on top of SAC) and keeps
the algorithm visible in a few places:

- `td3.losses`: the clipped double-Q target with target policy smoothing, the critic and
  actor losses;
- `TD3TorchLearner._update`: the update loop (critic every step, actor and Polyak-averaged
  targets every `policy_delay` steps);
- `connectors.TD3Exploration`: uniform warm-up and Gaussian / Ornstein-Uhlenbeck noise;
- `TD3.training_step` (below): sample, store, replay, update, sync.
"""

from __future__ import annotations

import logging
import os
import secrets
import time

from typing import Any, Dict, List, Optional, Type, Union

import gymnasium as gym
import numpy as np

from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.learner.learner import Learner
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.execution.rollout_ops import synchronous_parallel_sample
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    ENV_RUNNER_SAMPLING_TIMER,
    LEARNER_RESULTS,
    LEARNER_UPDATE_TIMER,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    REPLAY_BUFFER_SAMPLE_TIMER,
    SYNCH_WORKER_WEIGHTS_TIMER,
    TIMERS,
)
from ray.rllib.utils.typing import StateDict

from salas_ray.td3.env_runner import TD3EnvRunner
from salas_ray.td3.connectors import (BatchLatestObservations, TD3EnvToModulePipeline, TD3Exploration,
                                      TD3ModuleToEnvPipeline, UnsquashToEnvBounds, timed_as_a_whole)
from salas_ray.td3.noise import NOISE_TYPES
from salas_ray.td3.replay_buffer import TransitionReplayBuffer

from ray.util.debug import log_once

# RLlib warns "You are running TD3 on the new API stack!" once per process; TD3 exists only
# there, so the warning carries no information: mark it as already shown.
log_once("TD3_on_new_api_stack")

#: Result key: the lifetime env-step count at which an evaluation was taken.
EVAL_ENV_STEPS = "env_steps_sampled_lifetime_at_evaluation"

logger = logging.getLogger(__name__)

#: AlgorithmConfig settings TD3's learner and training step do not use: {name: (the value
#: that means "unused", what to do instead)}. validate() refuses any other value, so no
#: setting is silently ignored.
#: Result key: the CPU seconds (all threads) this trial's process spent since its previous result
#: (the first: since the process started, so building the algorithm counts too). Summed over a
#: stage's results, it is what the stage's trials kept the CPUs busy with.
CPU_S_THIS_ITER = "cpu_s_this_iter"
#: Result key, in a process's first result only: the CPU seconds it spent before its first
#: training iteration began (start-up: imports, building the algorithm, a restore). Part of that
#: result's CPU_S_THIS_ITER.
CPU_S_STARTUP = "cpu_s_startup"
#: Result key: which update this trial's learner runs ("fused onednn", "fused mkl", "autograd";
#: TD3TorchLearner.update_kernels), decided in the trial's own process.
UPDATE_KERNELS = "update_kernels"
_cpu_reported = [0.0]  # this process's CPU seconds at its last result
_cpu_at_first_step: List[Optional[float]] = [None]  # ... when its first training iteration began


def _cpu_seconds_since_last_report() -> float:
    now = time.process_time()
    spent, _cpu_reported[0] = now - _cpu_reported[0], now
    return round(spent, 3)


#: evaluation(evaluation_lockstep=...): how an evaluation round steps its episodes (see TD3Config.__init__).
LOCKSTEP_MODES = ("exact", "batched", "sequential")

IGNORED_SETTINGS = {
    "lr": (None, "TD3 has two optimizers: set actor_lr and critic_lr"),
    "grad_clip": (None, "TD3 clips no gradients (Fujimoto's reference does not)"),
    "grad_clip_by": ("global_norm", "TD3 clips no gradients"),
    "log_gradients": (False, "the TD3 learner logs losses and Q means, not gradients"),
    "num_epochs": (1, "TD3's update rate is training_intensity (one gradient step per env step by default)"),
    "minibatch_size": (None, "TD3's batch is train_batch_size_per_learner"),
    "shuffle_batch_per_epoch": (False, "TD3 replays uniformly at random"),
    "_learner_connector": (None, "TD3 hands the learner ready batches from its flat replay buffer"),
    "_torch_grad_scaler_class": (None, "use bf16_matmul for lower precision"),
    "_torch_lr_scheduler_classes": (None, "TD3's learning rates are constant"),
    "num_aggregator_actors_per_learner": (0, "TD3 builds its batches in the algorithm"),
    "count_steps_by": ("env_steps", "TD3 counts env steps"),
}


class TD3Config(AlgorithmConfig):
    """TD3's configuration; defaults are those of Fujimoto's reference implementation.

    Example:
        >>> from salas_ray.td3 import TD3Config
        >>> config = (
        ...     TD3Config()
        ...     .environment("Pendulum-v1")
        ...     .training(actor_lr=1e-3, critic_lr=1e-3, gamma=0.98)
        ... )
        >>> algo = config.build_algo()
        >>> algo.train()  # doctest: +SKIP
    """

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or TD3)
        # Fujimoto et al. (2018), and the authors' reference code (TD3.py, main.py).
        self.gamma = 0.99
        self.lr = None  # TD3 has two optimizers: actor_lr and critic_lr.
        self.actor_lr = 3e-4
        self.critic_lr = 3e-4
        self.tau = 0.005
        self.policy_delay = 2
        self.policy_noise = 0.2
        self.target_noise_clip = 0.5
        self.exploration_noise = "gaussian"
        self.exploration_noise_sigma = 0.1
        self.num_steps_sampled_before_learning_starts = 25_000
        self.train_batch_size_per_learner = 256
        self.replay_buffer_config = {"capacity": 1_000_000}
        # Exact resume (SPEC section 8): a restored trial continues with its replay buffer,
        # RNGs, counters and (TD3EnvRunner) its envs mid-episode.
        self.store_buffer_in_checkpoints = True
        self.env_runner_cls = TD3EnvRunner
        # RLlib's meaning: replayed timesteps / sampled timesteps. None = TD3's one
        # gradient step per env step (training_intensity = train batch size).
        self.training_intensity = None
        # Speed knobs of the update loop (see benchmarks/speed/td3_throughput.py).
        self.bf16_matmul = False
        # Act in another action space: a ConnectorV2 mapping the module's actions to the env's
        # (td3/action_map.py), e.g. SALAS's latent spaces; None = the env's own action space.
        self.action_map = None
        # Fine-tuning: start from another run's networks (an algorithm checkpoint), and
        # let the warm-up steps act with that policy (+ noise) instead of uniformly.
        self.init_weights_from = None
        self.warmup_actions = "uniform"
        # Continuation: restore everything (networks, optimizers, replay buffer, RNGs, counters,
        # envs) from an algorithm checkpoint of the same config and train on from there.
        self.restore_from = None
        self.torch_compile_update = False
        # The update's hand-written backward (bit-identical to autograd, ~1.2x faster on CPU).
        self.fused_update = True
        # The fused update's matmul kernels: "mkl" (autograd's, bit-identical to it) or "onednn".
        self.matmul_kernels = "mkl"
        self._model_config = {"actor_hiddens": [256, 256], "critic_hiddens": [256, 256], "activation": "relu"}

        # Sampling: one env step per training_step, as in the reference; the lean TD3
        # connectors replace RLlib's per-item default pipelines.
        self.rollout_fragment_length = 1
        self.add_default_connectors_to_env_to_module_pipeline = False
        self.add_default_connectors_to_module_to_env_pipeline = False
        self.min_sample_timesteps_per_iteration = 1000
        self.min_time_s_per_iteration = None
        # Deterministic evaluation; the module-to-env connector adds no noise then.
        self.evaluation_config = {"explore": False}
        self.evaluation_duration_unit = "episodes"
        # How an evaluation round steps its episodes (td3/lockstep.py): "exact" (together, each
        # action rounded as a one-row forward rounds it: RLlib's loop's results bit for bit),
        # "batched" (together, plain batched matmuls: faster, last bits may differ) or "sequential"
        # (RLlib's loop, one episode at a time).
        self.evaluation_lockstep = "exact"

    @override(AlgorithmConfig)
    def evaluation(self, *, evaluation_lockstep: Optional[str] = NotProvided, **kwargs) -> "TD3Config":
        """RLlib's evaluation settings, plus `evaluation_lockstep` ("exact", "batched" or "sequential"):
        how a round's episodes are stepped (see `td3.lockstep` and `TD3Config.__init__`)."""
        super().evaluation(**kwargs)
        if evaluation_lockstep is not NotProvided:
            self.evaluation_lockstep = evaluation_lockstep
        return self

    @override(AlgorithmConfig)
    def training(
        self,
        *,
        actor_lr: Optional[float] = NotProvided,
        critic_lr: Optional[float] = NotProvided,
        tau: Optional[float] = NotProvided,
        policy_delay: Optional[int] = NotProvided,
        policy_noise: Optional[float] = NotProvided,
        target_noise_clip: Optional[float] = NotProvided,
        exploration_noise: Optional[str] = NotProvided,
        exploration_noise_sigma: Optional[float] = NotProvided,
        num_steps_sampled_before_learning_starts: Optional[int] = NotProvided,
        replay_buffer_config: Optional[Dict[str, Any]] = NotProvided,
        store_buffer_in_checkpoints: Optional[bool] = NotProvided,
        training_intensity: Optional[float] = NotProvided,
        bf16_matmul: Optional[Union[bool, str]] = NotProvided,
        torch_compile_update: Optional[bool] = NotProvided,
        fused_update: Optional[bool] = NotProvided,
        matmul_kernels: Optional[str] = NotProvided,
        action_map: Optional[Dict[str, Any]] = NotProvided,
        init_weights_from: Optional[str] = NotProvided,
        warmup_actions: Optional[str] = NotProvided,
        restore_from: Optional[str] = NotProvided,
        **kwargs,
    ) -> "TD3Config":
        """TD3's knobs (plus AlgorithmConfig.training's: gamma, train_batch_size_per_learner, ...).

        Args:
            actor_lr, critic_lr: Adam learning rates.
            tau: Polyak coefficient of the target networks.
            policy_delay: critic updates per actor (and target) update.
            policy_noise, target_noise_clip: target policy smoothing noise sigma and clip,
                in the module's action units ([-1, 1]).
            exploration_noise: "gaussian" or "ou" (Ornstein-Uhlenbeck, SB3's parameters).
            exploration_noise_sigma: its sigma, in the module's action units.
            num_steps_sampled_before_learning_starts: uniform random actions (in the
                module's action box) and no updates before this many env steps.
            replay_buffer_config: {"capacity": int}.
            store_buffer_in_checkpoints: include the replay buffer in checkpoints.
            training_intensity: replayed / sampled timesteps (RLlib's meaning); the
                default None is one gradient step per env step.
            bf16_matmul: run the learner's hidden-to-hidden matmuls in bfloat16 (True,
                False, or "auto": where the hardware has native bf16, e.g. AMX CPUs).
                Weights, gradients and optimizer state stay fp32.
            torch_compile_update: torch.compile the critic and actor steps.
            fused_update: run the update with hand-written backward passes into preallocated
                buffers (td3/torch/fused_update.py): the same kernels on the same operands as
                autograd, so bit-identical weights, with less per-op overhead. It applies to
                fp32 Linear/ReLU networks on the CPU without torch_compile_update; elsewhere,
                and with False, the update runs through autograd.
            matmul_kernels: the fused update's matmuls (td3/torch/fused_update.py): "mkl",
                the kernels autograd runs (torch's addmm/mm: MKL's sgemm, whose kernels
                depend on the CPU's vendor), or "onednn", oneDNN's fp32 matmul (kernels
                picked by the instruction set: 1.6-2x MKL's on a CPU that is not Intel's).
                "onednn" rounds differently, so its weights are close to, not equal to,
                autograd's. The autograd update always runs MKL's.
            action_map: {"class": import path of a ConnectorV2, **its kwargs} that maps the
                module's actions to the env's (td3/action_map.py), e.g. SALAS's latent spaces
                (`salas_ray.layout.latent_action_map`). None: act in the env's own action space.
            init_weights_from: an algorithm checkpoint (e.g. a Tune trial's checkpoint_*)
                whose actor, critics and target networks this run starts from (fine-tuning);
                optimizer state, replay buffer and counters start fresh. Its latent action
                map, if any, must be the same as this config's.
            warmup_actions: what the first num_steps_sampled_before_learning_starts steps do:
                "uniform" (random actions, TD3's default) or "policy" (the current policy
                plus exploration noise: for fine-tuning, where the policy is already good).
            restore_from: an algorithm checkpoint of a run with this same config to continue
                exactly (everything init_weights_from leaves fresh comes back too): e.g. a
                search agent that early stop ended, trained on to its full budget.
        """
        super().training(**kwargs)
        for name, value in dict(
            actor_lr=actor_lr, critic_lr=critic_lr, tau=tau, policy_delay=policy_delay,
            policy_noise=policy_noise, target_noise_clip=target_noise_clip,
            exploration_noise=exploration_noise, exploration_noise_sigma=exploration_noise_sigma,
            num_steps_sampled_before_learning_starts=num_steps_sampled_before_learning_starts,
            store_buffer_in_checkpoints=store_buffer_in_checkpoints,
            training_intensity=training_intensity, bf16_matmul=bf16_matmul,
            torch_compile_update=torch_compile_update, fused_update=fused_update, matmul_kernels=matmul_kernels,
            action_map=action_map,
            init_weights_from=init_weights_from, warmup_actions=warmup_actions, restore_from=restore_from,
        ).items():
            if value is not NotProvided:
                setattr(self, name, value)
        if replay_buffer_config is not NotProvided:
            self.replay_buffer_config = {**self.replay_buffer_config, **replay_buffer_config}
        return self

    @property
    def gradient_steps_per_env_step(self) -> float:
        """TD3's update-to-data ratio, derived from `training_intensity`."""
        if self.training_intensity is None:
            return 1.0
        return self.training_intensity / self.train_batch_size_per_learner

    @override(AlgorithmConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule

        action_space = self._action_map().module_action_space if self.action_map else None
        return RLModuleSpec(module_class=TD3TorchRLModule, action_space=action_space)

    def _action_map(self):
        from salas_ray.td3.action_map import build_action_map

        return build_action_map(self.action_map)

    @override(AlgorithmConfig)
    def get_default_learner_class(self) -> Type[Learner]:
        from salas_ray.td3.torch.td3_torch_learner import TD3TorchLearner

        return TD3TorchLearner

    @override(AlgorithmConfig)
    def build_env_to_module_connector(self, env=None, spaces=None, device=None):
        pipeline = super().build_env_to_module_connector(env=env, spaces=spaces, device=device)
        pipeline.append(BatchLatestObservations(device=device))
        return timed_as_a_whole(pipeline, TD3EnvToModulePipeline)

    @override(AlgorithmConfig)
    def build_module_to_env_connector(self, env=None, spaces=None):
        pipeline = super().build_module_to_env_connector(env=env, spaces=spaces)
        pipeline.prepend(
            TD3Exploration(
                noise_type=self.exploration_noise,
                noise_sigma=self.exploration_noise_sigma,
                learning_starts=(self.num_steps_sampled_before_learning_starts
                                 if self.warmup_actions == "uniform" else 0),
                num_env_runners=self.num_env_runners,
                seed=self.seed,
            )
        )
        if self.action_map:
            # Right after the noise (which lives in the module's box), before user pieces.
            pipeline.insert_after(TD3Exploration, self._action_map())
        pipeline.append(UnsquashToEnvBounds())
        return timed_as_a_whole(pipeline, TD3ModuleToEnvPipeline)

    @override(AlgorithmConfig)
    def validate(self) -> None:
        super().validate()
        problems = []
        if self.seed is None:
            # One meaning for "no seed": fresh entropy, drawn once here and logged, from which
            # the learner's noise, replay sampling, exploration and the envs all derive.
            self.seed = secrets.randbits(31)
            logger.warning("TD3: seed=None, drew seed=%d (pass .debugging(seed=%d) to repeat this run)",
                           self.seed, self.seed)
        for name, (unused, instead) in IGNORED_SETTINGS.items():
            value = getattr(self, name, unused)
            if value != unused:
                problems.append(f"{name}={value!r} has no effect on TD3 ({instead}); leave it at {unused!r}")

        def need(ok: bool, message: str):
            if not ok:
                problems.append(message)

        need(isinstance(self.policy_delay, int) and self.policy_delay >= 1,
             f"policy_delay must be an int >= 1 (critic steps per actor step), got {self.policy_delay!r}")
        need(self.policy_noise >= 0, f"policy_noise must be >= 0, got {self.policy_noise}")
        need(self.target_noise_clip >= 0, f"target_noise_clip must be >= 0, got {self.target_noise_clip}")
        need(0 < self.tau <= 1, f"tau must be in (0, 1], got {self.tau}")
        need(0 <= self.gamma <= 1, f"gamma must be in [0, 1], got {self.gamma}")
        need(self.actor_lr > 0 and self.critic_lr > 0,
             f"actor_lr and critic_lr must be > 0, got {self.actor_lr} and {self.critic_lr}")
        need(self.exploration_noise in NOISE_TYPES,
             f"exploration_noise must be one of {NOISE_TYPES}, got {self.exploration_noise!r}")
        need(self.exploration_noise_sigma >= 0,
             f"exploration_noise_sigma must be >= 0, got {self.exploration_noise_sigma}")
        need(self.num_steps_sampled_before_learning_starts >= 0,
             "num_steps_sampled_before_learning_starts must be >= 0, got "
             f"{self.num_steps_sampled_before_learning_starts}")
        capacity = self.replay_buffer_config.get("capacity")
        unknown = set(self.replay_buffer_config) - {"capacity"}
        need(not unknown, f"replay_buffer_config takes only 'capacity' (TD3 uses a flat "
                          f"transition buffer), got extra keys {sorted(unknown)}")
        need(isinstance(capacity, int) and capacity >= 1,
             f"replay_buffer_config['capacity'] must be an int >= 1, got {capacity!r}")
        need(isinstance(capacity, int) and self.train_batch_size_per_learner <= capacity,
             f"train_batch_size_per_learner ({self.train_batch_size_per_learner}) is larger than "
             f"the replay buffer ({capacity}): lower the batch or raise replay_buffer_config['capacity']")
        need(self.training_intensity is None or self.training_intensity > 0,
             f"training_intensity must be > 0 or None, got {self.training_intensity}")
        need(isinstance(self.rollout_fragment_length, int) and self.rollout_fragment_length >= 1,
             f"rollout_fragment_length must be an int >= 1 for TD3, got {self.rollout_fragment_length!r}")
        need(self.warmup_actions in ("uniform", "policy"),
             f"warmup_actions must be 'uniform' or 'policy', got {self.warmup_actions!r}")
        if self.init_weights_from is not None:
            from salas_ray.td3.checkpoints import module_path

            try:
                module_path(self.init_weights_from)
            except FileNotFoundError as err:
                problems.append(f"init_weights_from: {err}")
        if self.restore_from is not None:
            from salas_ray.td3.checkpoints import is_algorithm_checkpoint

            need(self.init_weights_from is None, "restore_from and init_weights_from exclude each other: "
                 "restore_from continues a run, init_weights_from starts a new one from its networks")
            need(os.path.isdir(str(self.restore_from)) and is_algorithm_checkpoint(str(self.restore_from)),
                 f"restore_from {self.restore_from!r} is not an algorithm checkpoint (algo.save_to_path or a "
                 "Tune trial's checkpoint_* folder)")
        need(self.evaluation_lockstep in LOCKSTEP_MODES,
             f"evaluation(evaluation_lockstep=...) must be one of {LOCKSTEP_MODES}, got {self.evaluation_lockstep!r}")
        need(self.fused_update in (True, False), f"fused_update must be True or False, got {self.fused_update!r}")
        from salas_ray.td3.torch.fused_update import MATMUL_KERNELS

        need(self.matmul_kernels in MATMUL_KERNELS,
             f"matmul_kernels must be one of {MATMUL_KERNELS}, got {self.matmul_kernels!r}")
        need(self.bf16_matmul in (True, False, "auto"),
             f"bf16_matmul must be True, False or 'auto', got {self.bf16_matmul!r}")
        need(self.num_learners <= 1,
             f"TD3 runs on one learner (num_learners <= 1), got {self.num_learners}: use "
             "num_gpus_per_learner for a GPU, env runners for more sampling")
        need(not self.add_default_connectors_to_module_to_env_pipeline
             and not self.add_default_connectors_to_env_to_module_pipeline,
             "TD3 builds its own env-to-module and module-to-env pipelines: keep "
             "add_default_connectors_to_*_pipeline=False (add your pieces via env_runners())")
        if not problems and (self.env is not None or self.action_space is not None):
            space = self._env_action_space()
            need(isinstance(space, gym.spaces.Box),
                 f"TD3 needs a continuous (Box) action space; env {self.env!r} has {space}")
            mapped = self._action_map() if self.action_map else None  # raises on a bad spec
            if mapped is not None and isinstance(space, gym.spaces.Box):
                need(mapped.env_action_dim == int(np.prod(space.shape)),
                     f"action_map {self.action_map!r} maps to {mapped.env_action_dim} native dims, env "
                     f"{self.env!r} has {space}: e.g. fit the latent spaces on this env's actions")
        if problems:
            raise ValueError("Invalid TD3 config:\n- " + "\n- ".join(problems))

    def _env_action_space(self) -> gym.Space:
        """The env's action space, from the config or from one throwaway env."""
        if self.action_space is not None:
            return self.action_space
        from ray.rllib.env.env_context import EnvContext
        from ray.tune.registry import ENV_CREATOR, _global_registry

        if isinstance(self.env, str) and _global_registry.contains(ENV_CREATOR, self.env):
            env = _global_registry.get(ENV_CREATOR, self.env)(EnvContext(self.env_config, worker_index=0))
        elif isinstance(self.env, str):
            env = gym.make(self.env, **self.env_config)
        else:
            env = self.env(EnvContext(self.env_config, worker_index=0))
        try:
            return env.action_space
        finally:
            env.close()


def _share_parameters(into, source) -> bool:
    """Makes `into`'s parameters `source`'s own tensors (two modules of one layout, equal weights:
    the env runner's actor and the local learner's). False, and nothing changed, where the two
    differ in layout or in value."""
    import torch

    ours, theirs = list(into.modules()), list(source.modules())
    if len(ours) != len(theirs):
        return False
    pairs = list(zip(ours, theirs))
    for a, b in pairs:
        if a._parameters.keys() != b._parameters.keys():
            return False
        for name, p in a._parameters.items():
            q = b._parameters[name]
            if (p is None) != (q is None) or (p is not None and not (p.shape == q.shape and p.dtype == q.dtype
                                                                    and torch.equal(p, q))):
                return False
    for a, b in pairs:
        for name in a._parameters:
            a._parameters[name] = b._parameters[name]
    return True


def checkpoint_config(checkpoint: str) -> Optional[TD3Config]:
    """The TD3Config an algorithm checkpoint was trained with, or None for a bare module folder."""
    from salas_ray.td3.checkpoints import read_ctor_config

    config = read_ctor_config(checkpoint)
    if config is None:
        return None
    return config if isinstance(config, TD3Config) else TD3Config().update_from_dict(config)


class TD3(Algorithm):
    """TD3 on RLlib's new API stack: sample -> flat replay -> n updates per learner call."""

    @classmethod
    @override(Algorithm)
    def get_default_config(cls) -> TD3Config:
        return TD3Config()

    @override(Algorithm)
    def setup(self, config: AlgorithmConfig) -> None:
        from salas_ray.td3.torch.lazy_dynamo import keep_dynamo_unloaded

        keep_dynamo_unloaded()  # before RLlib seeds torch: ~2 CPU s less start-up
        super().setup(config)
        obs_dim, act_dim = next(iter(self.learner_group.foreach_learner(
            lambda learner: (learner.module[DEFAULT_MODULE_ID].obs_dim, learner.module[DEFAULT_MODULE_ID].act_dim)
        ))).get()
        self.replay_buffer = TransitionReplayBuffer(self.config.replay_buffer_config["capacity"], obs_dim, act_dim)
        self._replay_rng = np.random.default_rng(
            np.random.SeedSequence(None if self.config.seed is None else [int(self.config.seed), 0xD3])
        )
        self._updates_owed = 0.0
        self._num_env_steps_sampled = 0  # lifetime, all env runners
        self._iteration_timers: Dict[str, Any] = {}  # {timer name: its Stats object}, this iteration
        import ray

        # Reported with every result: which node of a cluster ran this trial.
        self._node_id = ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
        # A local learner takes the replayed columns directly (TD3TorchLearner.update_from_columns)
        # and its metrics are reduced once per iteration instead of once per call.
        self._local_learner = self.learner_group._learner if self.learner_group.is_local else None
        # With one process doing both (no remote env runners, a local learner) the env runner's
        # actor acts with the learner's actor's parameters themselves (_share_parameters): no copy
        # after each learner call, and no second copy of the weights in the cache.
        self._local_actor_pair = None
        self._actor_shared = False
        if self.config.init_weights_from is not None:
            self._load_initial_weights(self.config.init_weights_from)
        if self.config.num_env_runners == 0 and self._local_learner is not None and self.env_runner is not None:
            learner_module = self._local_learner.module[DEFAULT_MODULE_ID]
            runner_module = self.env_runner.module
            runner_module = runner_module[DEFAULT_MODULE_ID] if DEFAULT_MODULE_ID in getattr(runner_module, "_rl_modules", {}) else runner_module
            self._actor_shared = _share_parameters(runner_module.actor, learner_module.actor)
            if not self._actor_shared:  # then copied tensor to tensor after each learner call
                self._local_actor_pair = (list(runner_module.actor.parameters()),
                                          list(learner_module.actor.parameters()))
        if self.config.restore_from is not None:
            self.restore_from_path(os.path.abspath(self.config.restore_from))

    def _load_initial_weights(self, checkpoint: str) -> None:
        """Networks (actor, critics, targets) from `checkpoint` into the learner and runners."""
        from salas_ray.td3.checkpoints import module_path

        path = os.path.abspath(module_path(checkpoint))

        def restore(learner):
            learner.module[DEFAULT_MODULE_ID].restore_from_path(path)  # module_state.pkl: every network

        try:
            if self.learner_group.is_local:
                restore(self.learner_group._learner)
            else:
                self.learner_group.foreach_learner(restore).get()
        except RuntimeError as err:  # torch's load_state_dict: missing keys or other shapes
            raise ValueError(
                f"init_weights_from {checkpoint!r}: its networks do not fit this config ({str(err)[:300]}); "
                "use a checkpoint of the same env, hiddens and latent space"
            ) from None
        self.env_runner_group.sync_weights(from_worker_or_learner_group=self.learner_group, inference_only=True)
        if self.eval_env_runner_group is not None:
            self.eval_env_runner_group.sync_weights(from_worker_or_learner_group=self.learner_group,
                                                   inference_only=True)

    @override(Algorithm)
    def step(self) -> Dict[str, Any]:
        first = _cpu_at_first_step[0] is None
        if first:
            _cpu_at_first_step[0] = time.process_time()
        results = super().step()
        results["node_id"] = self._node_id
        # Which update ran (its kernels round differently): the trial's own record of it.
        if self.learner_group.is_local:
            results[UPDATE_KERNELS] = self.learner_group._learner.update_kernels()
        results[CPU_S_THIS_ITER] = _cpu_seconds_since_last_report()
        if first:
            results[CPU_S_STARTUP] = round(_cpu_at_first_step[0], 3)
        return results

    @override(Algorithm)
    def _create_local_replay_buffer_if_necessary(self, config):
        return None  # TD3 keeps its own TransitionReplayBuffer (see setup)

    @override(Algorithm)
    def training_step(self) -> None:
        """One iteration: fragments of sampling, each followed by its owed updates.

        RLlib's metrics (env runner `get_metrics`, learner `reduce`) cost a few ms per call,
        more than a TD3 update; they are gathered once per iteration here, not per fragment.
        """
        cfg = self.config
        steps_per_iteration = max(1, cfg.min_sample_timesteps_per_iteration or 0)
        sampled = 0
        updated = False
        self._iteration_timers = {}
        while sampled < steps_per_iteration:
            # 1. Sample one fragment per env runner (exploration noise is in the connector).
            with self._timer(ENV_RUNNER_SAMPLING_TIMER):
                episodes = synchronous_parallel_sample(
                    worker_set=self.env_runner_group,
                    concat=True,
                    sample_timeout_s=cfg.sample_timeout_s,
                    _uses_new_env_runners=True,
                )
            num_new = self.replay_buffer.add_episodes(episodes)
            if num_new == 0:  # every env runner failed or timed out: let RLlib handle it
                break
            sampled += num_new
            self._num_env_steps_sampled += num_new
            if self._num_env_steps_sampled < cfg.num_steps_sampled_before_learning_starts:
                continue
            # 2. The updates these steps are owed, all in one learner call.
            self._updates_owed += num_new * cfg.gradient_steps_per_env_step
            num_updates = int(self._updates_owed)
            if num_updates == 0:
                continue
            self._updates_owed -= num_updates
            self._update(num_updates)
            updated = True
            # 3. New actor weights to the env runners.
            with self._timer(SYNCH_WORKER_WEIGHTS_TIMER):
                self._sync_actor_weights()

        self.metrics.aggregate(self._env_runner_metrics(), key=ENV_RUNNER_RESULTS)
        if updated and self._local_learner is not None:
            self._local_learner.log_unlogged_metrics()
            self.metrics.aggregate([self._local_learner.metrics.reduce()], key=LEARNER_RESULTS)

    def _timer(self, name: str):
        """`metrics.log_time((TIMERS, name))`, looked up once per iteration: the Stats object
        times the block as log_time's does (the same pushes), without the key lookup and the
        creation check on every fragment (a few per env step at f=1)."""
        timer = self._iteration_timers.get(name)
        if timer is None:
            timer = self._iteration_timers[name] = self.metrics.log_time((TIMERS, name))
        return timer

    def _update(self, num_updates: int) -> None:
        batch_size = self.config.train_batch_size_per_learner
        with self._timer(REPLAY_BUFFER_SAMPLE_TIMER):
            columns = self.replay_buffer.sample(num_updates * batch_size, self._replay_rng)
        timesteps = {NUM_ENV_STEPS_SAMPLED_LIFETIME: self._num_env_steps_sampled}
        if self._local_learner is not None:
            with self._timer(LEARNER_UPDATE_TIMER):
                self._local_learner.update_from_columns(DEFAULT_MODULE_ID, columns, timesteps)
            return
        batch = MultiAgentBatch({DEFAULT_MODULE_ID: SampleBatch(columns)}, env_steps=num_updates * batch_size)
        with self._timer(LEARNER_UPDATE_TIMER):
            results = self.learner_group.update(batch=batch, timesteps=timesteps)
        self.metrics.aggregate(results, key=LEARNER_RESULTS)

    def _env_runner_metrics(self):
        if self.env_runner_group.num_remote_env_runners() == 0:
            return [self.env_runner_group.local_env_runner.get_metrics()]
        return self.env_runner_group.foreach_env_runner(lambda runner: runner.get_metrics(), local_env_runner=False)

    def _sync_actor_weights(self) -> None:
        if self._actor_shared:  # the runner's actor is the learner's: nothing to copy
            return
        if self._local_actor_pair is not None:
            import torch

            with torch.no_grad():
                torch._foreach_copy_(*self._local_actor_pair)
        else:
            self.env_runner_group.sync_weights(
                from_worker_or_learner_group=self.learner_group, inference_only=True
            )

    @override(Algorithm)
    def evaluate(self, *args, **kwargs):
        results = super().evaluate(*args, **kwargs)
        results[EVAL_ENV_STEPS] = self._num_env_steps_sampled
        return results

    @override(Algorithm)
    def get_state(self, components=None, *, not_components=None, **kwargs) -> StateDict:
        state = super().get_state(components, not_components=not_components, **kwargs)
        state["td3"] = {
            "replay_rng": self._replay_rng.bit_generator.state,
            "updates_owed": self._updates_owed,
            "num_env_steps_sampled": self._num_env_steps_sampled,
        }
        if self.config.store_buffer_in_checkpoints:
            state["replay_buffer"] = self.replay_buffer.get_state()
        return state

    @override(Algorithm)
    def set_state(self, state: StateDict) -> None:
        super().set_state(state)
        if "td3" in state:
            self._replay_rng.bit_generator.state = state["td3"]["replay_rng"]
            self._updates_owed = float(state["td3"]["updates_owed"])
            self._num_env_steps_sampled = int(state["td3"]["num_env_steps_sampled"])
        if "replay_buffer" in state:
            self.replay_buffer.set_state(state["replay_buffer"])
        # RLlib's set_state syncs through the learner group; keep the local copy exact too.
        self._sync_actor_weights()
