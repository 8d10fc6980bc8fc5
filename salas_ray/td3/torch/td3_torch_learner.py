"""TD3's torch Learner: many TD3 updates per `update()` call, each one fused by hand.

RLlib's stock `_update` runs one forward/loss/backward/step per call, with one optimizer
step over the summed loss. TD3 needs two optimizers stepped at different rates (the actor
and the targets only every `policy_delay` critic steps), and the fleet needs many updates
per call so RLlib's per-call overhead (batch conversion, metrics, weight sync) is paid once
per fragment, not once per update. So `_update` receives `n * B` replayed transitions and
runs `n` updates of batch `B` on consecutive slices. Each update is, by default, the fused
one of `fused_update.py` (forward and backward written out for the MLPs, Adam as one kernel),
bit-identical to the plain autograd update (`fused_update=False`, the losses of `td3.losses`),
which stays the reference and the fallback (tanh hidden layers, bf16 matmuls, torch.compile).
"""

from __future__ import annotations

import secrets
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch

from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.learner import Learner
from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import (
    ALL_MODULES, MODULE_TRAIN_BATCH_SIZE_MEAN, NUM_ENV_STEPS_TRAINED, NUM_ENV_STEPS_TRAINED_LIFETIME,
    NUM_MODULE_STEPS_TRAINED, NUM_MODULE_STEPS_TRAINED_LIFETIME, WEIGHTS_SEQ_NO,
)
from ray.rllib.utils.metrics.ray_metrics import TimerAndPrometheusLogger
from ray.rllib.utils.typing import ModuleID, StateDict

from salas_ray.td3 import losses
from salas_ray.td3.torch import fused_update, lazy_dynamo
from salas_ray.td3.torch.td3_torch_rl_module import set_hidden_matmul_dtype

ACTOR_LOSS = "actor_loss"
CRITIC_LOSS = "critic_loss"
Q_MEAN = "q_mean"
NUM_CRITIC_UPDATES = "num_critic_updates_lifetime"
NUM_ACTOR_UPDATES = "num_actor_updates_lifetime"


def use_bf16_matmul(setting, device: torch.device) -> bool:
    """`bf16_matmul`: True, False, or "auto" (bf16 where the hardware does it natively:
    CPUs with AMX tiles, CUDA GPUs with bf16 support)."""
    if setting == "auto":
        if device.type == "cuda":
            return torch.cuda.is_bf16_supported()
        return device.type == "cpu" and bool(torch.cpu._is_amx_tile_supported())
    return bool(setting)


def use_fused_update(cfg, module, device: torch.device) -> bool:
    """`fused_update`: True (wherever it applies), False (always autograd). It applies to fp32
    Linear/ReLU networks on the CPU, without torch.compile (td3/torch/fused_update.py)."""
    return (bool(cfg.fused_update) and device.type == "cpu" and not cfg.torch_compile_update
            and not use_bf16_matmul(cfg.bf16_matmul, device) and fused_update.supports(module))


class TD3TorchLearner(TorchLearner):
    """Critic step every update; actor step and Polyak averaging every `policy_delay` steps.

    Targets are averaged inside the delayed actor step, not in `after_gradient_based_update`
    (which runs once per call, i.e. once per fragment, not once per update).
    """

    def __init__(self, *args, **kwargs):
        lazy_dynamo.keep_dynamo_unloaded()  # before RLlib seeds torch (a remote learner's own process)
        super().__init__(*args, **kwargs)

    @override(TorchLearner)
    def build(self) -> None:
        super().build()
        self.module.foreach_module(lambda mid, mod: mod.make_target_networks())
        # Target-smoothing noise has its own generator so a checkpoint can restore it and
        # the next update after a restore is bit-identical.
        # seed=None: fresh entropy, as for replay sampling and exploration (TD3Config.validate
        # normally drew a seed already).
        seed = secrets.randbits(31) if self.config.seed is None else int(self.config.seed)
        self._noise_generator = torch.Generator(device=self._device)
        self._noise_generator.manual_seed(seed + 1)
        self._num_critic_updates: Dict[ModuleID, int] = {mid: 0 for mid in self.module.keys()}
        self._num_actor_updates: Dict[ModuleID, int] = {mid: 0 for mid in self.module.keys()}
        self._update_steps: Dict[ModuleID, Any] = {}
        self._unlogged: Optional[_UnloggedCalls] = None  # see update_from_columns

    @override(TorchLearner)
    def configure_optimizers_for_module(self, module_id: ModuleID, config=None) -> None:
        module = self._module[module_id]
        # `fused` Adam does the whole parameter update in one kernel instead of one per
        # tensor (benchmarks/speed/td3_throughput.py); it exists for CPU and CUDA tensors alike.
        fused = self._device.type in ("cpu", "cuda")
        for name, net, lr in (
            ("actor", module.actor, config.actor_lr),
            ("critic", module.critic, config.critic_lr),
        ):
            params = self.get_parameters(net)
            self.register_optimizer(
                module_id=module_id,
                optimizer_name=name,
                optimizer=torch.optim.Adam(params, lr=lr, fused=fused),
                params=params,
                lr_or_lr_schedule=lr,
            )

    @override(Learner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        raise NotImplementedError(
            "TD3 steps its actor and critic optimizers separately (the actor only every "
            "`policy_delay` critic steps); see TD3TorchLearner._update and td3.losses."
        )

    def update_kernels(self, module_id: ModuleID = DEFAULT_MODULE_ID) -> str:
        """Which update `module_id` runs here, decided as `_make_update_step` decides it, in this
        process: "fused onednn", "fused mkl" (td3/torch/fused_update.py) or "autograd"."""
        module = self.module[module_id].unwrapped()
        cfg = self.config.get_config_for_module(module_id)
        if not use_fused_update(cfg, module, self._device):
            return "autograd"
        return f"fused {cfg.matmul_kernels}"

    def _make_update_step(self, module_id: ModuleID):
        """One TD3 update on a (B, ...) batch: the fused one (fp32 ReLU networks, bit-identical
        to autograd), or through autograd: optionally torch.compile'd, bf16 hidden matmuls."""
        module = self.module[module_id].unwrapped()
        cfg = self.config.get_config_for_module(module_id)
        actor_opt = self.get_optimizer(module_id, "actor")
        critic_opt = self.get_optimizer(module_id, "critic")
        if use_fused_update(cfg, module, self._device):
            fused = fused_update.FusedTD3Update(
                module, cfg.train_batch_size_per_learner, actor_opt=actor_opt, critic_opt=critic_opt,
                gamma=cfg.gamma, tau=cfg.tau, policy_noise=cfg.policy_noise,
                noise_clip=cfg.target_noise_clip, generator=self._noise_generator, kernels=cfg.matmul_kernels,
            )
            return fused.critic_step, fused.actor_step
        actor_params = list(module.actor.parameters())
        pairs = module.get_target_network_pairs()  # (online, target) for the Polyak averaging
        online = [p for net, _ in pairs for p in net.parameters()]
        target = [p for _, net in pairs for p in net.parameters()]
        set_hidden_matmul_dtype(module, torch.bfloat16 if use_bf16_matmul(cfg.bf16_matmul, self._device) else None)
        generator = self._noise_generator

        def critic_step(obs, actions, rewards, next_obs, terminateds):
            y = losses.critic_targets(
                module, rewards, next_obs, terminateds, gamma=cfg.gamma,
                policy_noise=cfg.policy_noise, noise_clip=cfg.target_noise_clip,
                generator=generator,
            )
            loss, q = losses.critic_loss(module, obs, actions, y)
            critic_opt.zero_grad(set_to_none=True)
            loss.backward()
            critic_opt.step()
            return loss.detach(), q.detach().mean()

        def actor_step(obs):
            loss = losses.actor_loss(module, obs)
            # Gradients w.r.t. the actor only: the critic's weight gradients are not needed.
            grads = torch.autograd.grad(loss, actor_params)
            for p, g in zip(actor_params, grads):
                p.grad = g
            actor_opt.step()
            with torch.no_grad():
                torch._foreach_lerp_(target, online, cfg.tau)
            return loss.detach()

        if cfg.torch_compile_update:
            lazy_dynamo.inductor_deterministic_as_eager()  # as torch.use_deterministic_algorithms would
            critic_step = torch.compile(critic_step)
            actor_step = torch.compile(actor_step)
        return critic_step, actor_step

    @override(TorchLearner)
    def _update(self, batch: Dict[str, Any], **kwargs) -> Tuple[Any, Any, Any]:
        loss_per_module = {}
        for module_id, module_batch in batch.items():
            cfg = self.config.get_config_for_module(module_id)
            if module_id not in self._update_steps:
                self._update_steps[module_id] = self._make_update_step(module_id)
            critic_step, actor_step = self._update_steps[module_id]
            B = cfg.train_batch_size_per_learner
            n = len(module_batch[Columns.REWARDS]) // B
            if n < 1:
                raise ValueError(f"TD3 update got {len(module_batch[Columns.REWARDS])} rows, "
                                 f"fewer than one batch of {B}")
            cols = [
                module_batch[Columns.OBS],
                module_batch[Columns.ACTIONS],
                module_batch[Columns.REWARDS],
                module_batch[Columns.NEXT_OBS],
                module_batch[Columns.TERMINATEDS],
            ]
            # One batch (f=1) is used as it comes: each op here costs a few us, an update a few ms.
            cols = [c.float() for c in cols]  # (the replay buffer's are float32: no copy)
            if n == 1 and len(cols[0]) == B:
                batches = [cols]
            else:
                cols = [c[: n * B].reshape(n, B, *c.shape[1:]) for c in cols]
                batches = ([c[i] for c in cols] for i in range(n))
            critic_losses: List[torch.Tensor] = []
            actor_losses: List[torch.Tensor] = []
            q_means: List[torch.Tensor] = []
            for obs, actions, rewards, next_obs, terminateds in batches:
                c_loss, q_mean = critic_step(obs, actions, rewards, next_obs, terminateds)
                critic_losses.append(c_loss)
                q_means.append(q_mean)
                self._num_critic_updates[module_id] += 1
                if self._num_critic_updates[module_id] % cfg.policy_delay == 0:
                    actor_losses.append(actor_step(obs))
                    self._num_actor_updates[module_id] += 1
            stats = {
                CRITIC_LOSS: _mean(critic_losses),
                Q_MEAN: _mean(q_means),
                NUM_CRITIC_UPDATES: self._num_critic_updates[module_id],
                NUM_ACTOR_UPDATES: self._num_actor_updates[module_id],
            }
            if actor_losses:
                stats[ACTOR_LOSS] = _mean(actor_losses)
            if self._unlogged is not None:  # update_from_columns: logged once per iteration
                self._unlogged.add_stats(module_id, stats)
                loss_per_module[module_id] = stats[CRITIC_LOSS]
            else:
                loss_per_module[module_id] = self._log_update_stats(module_id, stats)
        return {}, loss_per_module, {}

    def _log_update_stats(self, module_id: ModuleID, stats: Dict[str, Any]) -> float:
        """Logs one call's losses, Q mean and lifetime update counters; returns the critic loss."""
        values = {key: value.item() if isinstance(value, torch.Tensor) else value for key, value in stats.items()}
        for key, value in values.items():
            # Lifetime counters are monotone: "max" stays right when RLlib merges the
            # results of several learner calls (a mean would average them).
            reduce = "max" if key in (NUM_CRITIC_UPDATES, NUM_ACTOR_UPDATES) else "mean"
            self.metrics.log_value((module_id, key), value, reduce=reduce, window=1)
        return values[CRITIC_LOSS]

    def update_from_columns(self, module_id: ModuleID, columns: Dict[str, np.ndarray],
                            timesteps: Dict[str, Any]) -> None:
        """`Learner.update` for a ready batch of numpy columns, in this process (a local learner).

        What `update` does for one epoch of one minibatch, without what TD3's batch does not
        need: the MultiAgentBatch, the conversion pass over it and the minibatch iterator
        (about 0.3 ms per call here, a tenth of a TD3 update). The columns become tensors
        without a copy. The same hooks run per call; the metrics that are sums or last values
        (steps trained, losses, counters: a dozen `log_value` calls, ~0.15 ms per call) are
        kept and logged by `log_unlogged_metrics`, which the caller runs before it reduces
        the metrics: the reduced results are the same.
        """
        self._check_is_built()
        self.before_gradient_based_update(timesteps=timesteps)
        self._weights_seq_no += 1
        tensors = {key: torch.from_numpy(value).to(self._device) for key, value in columns.items()}
        if self._unlogged is None:
            self._unlogged = _UnloggedCalls()
        with TimerAndPrometheusLogger(self._metrics_learner_inner_update):
            self._update({module_id: tensors})
        self._unlogged.add_rows(module_id, len(columns[Columns.REWARDS]))
        self.after_gradient_based_update(timesteps=timesteps)

    def log_unlogged_metrics(self) -> None:
        """Logs what `update_from_columns` calls kept since the last time (see there)."""
        unlogged, self._unlogged = self._unlogged, None
        if unlogged is None:
            return
        for module_id, stats in unlogged.stats.items():
            loss = self._log_update_stats(module_id, stats)
            self.metrics.log_value(key=(module_id, self.TOTAL_LOSS_KEY), value=loss, window=1)
        for module_id, (rows, calls) in unlogged.rows.items():
            # Learner._log_metrics and _log_steps_trained_metrics, for `calls` batches of
            # `rows` rows in all: sums are logged once, the mean batch size as their mean.
            counts = _BatchCounts(module_id, rows)
            self._log_metrics(batch=counts)
            self.metrics.log_value((module_id, WEIGHTS_SEQ_NO), self._weights_seq_no, window=1)
            self.metrics.log_value((module_id, MODULE_TRAIN_BATCH_SIZE_MEAN), rows / calls, reduce="mean")
            for key, reduce in ((NUM_MODULE_STEPS_TRAINED, "sum"), (NUM_MODULE_STEPS_TRAINED_LIFETIME, "lifetime_sum")):
                self.metrics.log_value((module_id, key), rows, reduce=reduce, with_throughput=reduce != "sum")
                self.metrics.log_value((ALL_MODULES, key), rows, reduce=reduce, with_throughput=True)
            self.metrics.log_value((ALL_MODULES, NUM_ENV_STEPS_TRAINED), rows, reduce="sum", with_throughput=True)
            self.metrics.log_value((ALL_MODULES, NUM_ENV_STEPS_TRAINED_LIFETIME), rows, reduce="lifetime_sum",
                                   with_throughput=True)

    @override(Learner)
    def get_state(self, components=None, *, not_components=None, **kwargs) -> StateDict:
        state = super().get_state(components, not_components=not_components, **kwargs)
        state["td3"] = {
            "noise_generator": self._noise_generator.get_state().numpy(),
            "num_critic_updates": dict(self._num_critic_updates),
            "num_actor_updates": dict(self._num_actor_updates),
        }
        return state

    @override(Learner)
    def set_state(self, state: StateDict) -> None:
        super().set_state(state)
        td3 = state.get("td3")
        if td3 is not None:
            self._noise_generator.set_state(torch.from_numpy(np.asarray(td3["noise_generator"])))
            self._num_critic_updates.update(td3["num_critic_updates"])
            self._num_actor_updates.update(td3["num_actor_updates"])


def _mean(values: List[torch.Tensor]) -> torch.Tensor:
    """The mean of scalar tensors; one value is its own mean (the same bits as stack().mean())."""
    return values[0] if len(values) == 1 else torch.stack(values).mean()


class _UnloggedCalls:
    """Per module: the last call's stats (the actor loss of the last call that had one) and
    the rows and number of calls since the metrics were last logged."""

    def __init__(self):
        self.stats: Dict[ModuleID, Dict[str, Any]] = {}
        self.rows: Dict[ModuleID, List[int]] = {}

    def add_stats(self, module_id: ModuleID, stats: Dict[str, Any]) -> None:
        previous = self.stats.get(module_id, {})
        if ACTOR_LOSS not in stats and ACTOR_LOSS in previous:
            stats = {**stats, ACTOR_LOSS: previous[ACTOR_LOSS]}
        self.stats[module_id] = stats

    def add_rows(self, module_id: ModuleID, rows: int) -> None:
        total = self.rows.setdefault(module_id, [0, 0])
        total[0] += rows
        total[1] += 1


class _BatchCounts:
    """What `Learner`'s step metrics read of a batch: the rows per module and the env steps."""

    def __init__(self, module_id: ModuleID, num_rows: int):
        self.policy_batches = {module_id: range(num_rows)}  # len() is all they ask of it
        self._num_rows = num_rows

    def env_steps(self) -> int:
        return self._num_rows
