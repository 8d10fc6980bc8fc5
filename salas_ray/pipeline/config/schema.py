"""The experiment config's schema: a tree of dataclasses, one per YAML section, and its constants.

Each field's comment says what it means and, where the paper leaves it open, what SPEC decided.
`coercion.py` builds these from YAML, `checks.py` checks them.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

#: latent.method: the paper's PCA, or the nested autoencoder (beyond the paper).
LATENT_METHODS = ("pca", "autoencoder")
#: td3.precision -> TD3Config.training(bf16_matmul=...).
PRECISIONS = {"fp32": False, "bf16": True, "bf16-auto": "auto"}
#: tracking.wandb.mode: wandb.init(mode=...).
WANDB_MODES = ("offline", "online", "disabled")
#: TD3Config.training() arguments that have a field of their own in the experiment config.
TD3_FIELDS = {"bf16_matmul": "td3.precision", "matmul_kernels": "td3.kernels",
              "store_buffer_in_checkpoints": "td3.exact_resume",
              "action_map": "latent / the search", "init_weights_from": "target.finetune"}


class ConfigError(ValueError):
    """A config problem, phrased for the person who wrote the YAML."""


def did_you_mean(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass
class Evaluation:
    every: int = 10_000  # env steps between evaluations (each budget is a multiple of it)
    episodes: int = 100  # deterministic episodes per evaluation
    # How the episodes are stepped (evaluation, datasets, sweeps; salas_ray.td3.lockstep): "exact"
    # together, each action as a one-row forward rounds it (the same results as "sequential", faster);
    # "batched" together with plain batched matmuls (faster still; last bits may differ); "sequential"
    # one at a time. A project choice: the paper says only "deterministic episodes".
    lockstep: str = "exact"


@dataclass
class Seeds:
    source: int = 10  # native and latent agents in M_source
    target: int = 20  # agents of each kind in the target distribution
    finetune_per_agent: int = 5  # fine-tuning runs per source agent


@dataclass
class Budgets:
    """Env steps per trial, by stage: each a multiple of evaluation.every (a trial trains whole
    evaluation intervals; `salas run` and `salas plan` refuse any other, stage_table.check_budgets)."""

    native_source: int = 2_000_000
    latent_source: int = 2_000_000
    target: int = 2_000_000
    finetune: int = 2_000_000


@dataclass
class Autoencoder:
    """latent.method=autoencoder: the nested autoencoder's fit (salas_ray.latent.autoencoder)."""
    hidden: List[int] = field(default_factory=lambda: [64])  # tanh layers of the encoder and of the decoder
    steps: int = 20000  # Adam steps
    batch_size: int = 256
    lr: float = 1e-3


@dataclass
class Latent:
    dims: List[int] = field(default_factory=lambda: [3, 6, 9, 12, 15, 18, 20])  # K
    method: str = "pca"  # the paper's; "autoencoder": nested nonlinear latent spaces (beyond the paper)
    autoencoder: Autoencoder = field(default_factory=Autoencoder)
    scale: str = "unit"  # the paper's box [-1, 1]^k~; "box" (stretched to the dataset) for ablations
    eps: float = 1e-4  # actions are clipped to (-1 + eps, 1 - eps) before arctanh
    dataset_episodes: int = 1000
    dataset_seed: int = 0


@dataclass
class Search:
    threshold_fraction: float = 0.9  # beta = r_random + fraction (r_native - r_random)
    # "binary": Algorithm 1 (the paper). "exhaustive" (for checking it): every dim of K with the
    # same stopping rule; k~* is the binary search played on the measured times, and search.json
    # adds the argmin of t beside it (App. B's "SALAS selects the most data efficient k~").
    mode: str = "binary"
    # The test "does dim k beat native?" (salas_ray.search.criteria; docs/selection_rules.md):
    # "time_to_beta" (the paper's: t_beta(k) < t_native), or two rules beyond the paper, judged and
    # not shipped: "auc" (total reward over the latent budget) and "guarded_time" (time to beta,
    # ending level with native). Each picked the p_M best on RT8 and not on RT4 (as did the
    # paper's rule), so neither is a documented option; they stay for replaying the judgment.
    criterion: str = "time_to_beta"
    early_stop: bool = True  # stop a dimension's trials once its outcome is decided
    speculative: bool = False  # also run both possible next midpoints
    # SPEC section 5: all seeds of a dimension run at once, on any machine: when they outnumber
    # the cluster's CPUs, each search trial gets a fraction of a CPU (resources.cpus_per_trial
    # at most), so the median curve, and with it the early decision, exists from the start.
    seeds_at_once: bool = True
    # Seeds of a dimension that must finish for it to be decided; null: half of seeds.source,
    # rounded up (fewer and the search fails loudly instead of deciding on one lucky seed).
    min_seeds: Optional[int] = None


@dataclass
class Target:
    native_plus_mu: bool = True
    finetune: bool = True
    # Latent dims trained in p_M besides k~* (e.g. the paper's choice when the search picks
    # another); each gets a target_latent{d} experiment and is swept like the k~* agents.
    extra_latent_dims: List[int] = field(default_factory=list)
    # App. B's hindsight (SPEC section 10): every dim of K is trained in p_M too, with the same
    # seeds and budget as k~*, and the search measures every dim in M_source to the full latent
    # budget (search.mode exhaustive, search.early_stop false: load_config sets both, and refuses
    # a config that asks for anything else). The search's own pick is made as before, from the
    # same curves; `hindsight.json` and the report's hindsight section judge it.
    hindsight: bool = False


@dataclass
class Sweeps:
    points: int = 5  # evenly spaced values per randomized parameter
    episodes: int = 50


@dataclass
class Resources:
    cpus_per_trial: float = 1  # fractions pack several trials onto one CPU (e.g. 0.5: two per CPU)
    gpus_per_trial: float = 0  # fractions share a GPU
    # Ray memory reserved per trial, so concurrency is limited by memory as well as by CPUs:
    # a smoke-sized TD3 trial holds about 550 MB RSS here, plus its replay buffer (RT20 at
    # 1M transitions: 320 MB). 0: no reservation.
    memory_per_trial_mb: int = 1000
    max_concurrent_trials: Optional[int] = None
    # When a stage's trials (or sweep tasks) outnumber the cluster's CPUs, give each an even
    # fraction of them so all run at once (the search has search.seeds_at_once). Results are the
    # same either way; a project choice for wall time.
    share_cpus: bool = True
    # MKL's kernels for the CPU on any x86 vendor (salas_ray.mkl_kernels): torch's MKL runs generic
    # kernels on a CPU that is not Intel's (AMD EPYC here: half the matmul speed). On (the
    # default): a one-line LD_PRELOAD answers MKL's vendor check in every process that trains or
    # evaluates, on a local Ray `salas run` starts (its environment) and on one it does not (the
    # job's runtime_env). The kernels round differently, so the same seed learns another agent;
    # on by default since learning parity at 10 seeds showed no difference on RT4 and Pendulum
    # (docs/results/kernels_parity). false: MKL's generic kernels, as every result before
    # 2026-12-24 on such a CPU. Nothing changes on Intel; where the preload cannot be built (no
    # C compiler) a note says so and MKL keeps its generic kernels. Each trial records which ran.
    mkl_kernels: bool = True


@dataclass
class TD3:
    preset: Optional[str] = "auto"  # the authors' hyperparameters for the env family
    training: Dict[str, Any] = field(default_factory=dict)  # TD3Config.training(**...) overrides
    hiddens: Optional[List[int]] = None
    rollout_fragment_length: Optional[int] = None
    # The learner's hidden matmuls: "fp32" (the paper's numerics, SPEC section 8), or the opt-ins
    # "bf16" and "bf16-auto" (bf16 where the hardware has it natively, e.g. AMX CPUs).
    precision: str = "fp32"
    # The fused update's fp32 matmul kernels (salas_ray/td3/torch/fused_update.py): "mkl", the ones
    # autograd runs (MKL's sgemm: generic kernels on a CPU that is not Intel's unless
    # resources.mkl_kernels), or "onednn" (oneDNN's, picked by the instruction set, in every
    # process on every node, with nothing to preload). They round differently.
    kernels: str = "mkl"
    # Checkpoints hold the replay buffer and the envs mid-episode, so a restored trial continues
    # exactly (SPEC section 8); false saves disk at the price of a restart on an empty buffer.
    exact_resume: bool = True


@dataclass
class Tune:
    """`salas tune`'s hyperparameter search (pipeline.tune_space checks it; README "Tuning TD3")."""

    space: Dict[str, Any] = field(default_factory=dict)  # dotted config key -> {uniform|loguniform|randint|choice: ...}
    algorithm: str = "optuna"  # optuna, random or grid
    scheduler: str = "asha"  # asha (stops bad configs early) or none
    num_samples: int = 32  # configs to try (grid: ignored, the grid is tried once)
    seeds: int = 3  # seeds per config; its objective is the median over them
    budget: int = 50_000  # env steps per seed of each config
    objective: str = "median_final"  # or median_auc
    latent_dim: Optional[int] = None  # tune a latent agent (the experiment's latent_spaces.npz)


@dataclass
class MLflowTracking:
    """tracking.mlflow: one MLflow run per trial under one parent run per experiment (pipeline.tracking)."""

    # null: $MLFLOW_TRACKING_URI, else a SQLite store in the experiment folder
    # (sqlite:///<experiment>/mlflow.db); MLflow 3 refuses a bare folder (its file store), so a
    # local store is a sqlite:/// URI; a server is http(s)://.
    tracking_uri: Optional[str] = None
    experiment: Optional[str] = None  # the MLflow experiment's name; null: the config's name


@dataclass
class WandbTracking:
    """tracking.wandb: one W&B run per trial, grouped by experiment (pipeline.tracking)."""

    project: Optional[str] = None  # null: the config's name
    mode: str = "offline"  # offline (local files, `wandb sync` later), online or disabled


@dataclass
class Tracking:
    """Experiment tracking, off by default; not part of what the frozen config compares, so a
    resumed run may turn it on (or off)."""

    mlflow: Optional[MLflowTracking] = None  # {} turns it on with the defaults
    wandb: Optional[WandbTracking] = None


@dataclass
class ExperimentConfig:
    name: str
    env: str
    env_config: Dict[str, Any] = field(default_factory=dict)
    # Any MuJoCo env's target distribution: {name: {field, names, range, mode, default}}
    # (envs.physics_table); the SALAS envs have theirs built in (leave this empty for them).
    physics: Dict[str, Any] = field(default_factory=dict)
    storage_path: str = "~/salas_results"
    # The stages a run asks for (and the runner runs the ones upstream of them too); null: every
    # stage. The names are the stage table's (salas_ray.pipeline.stage_table), checked there.
    stages: Optional[List[str]] = None
    random_baseline_episodes: int = 100
    # A TD3 trial's checkpoint every this many training iterations (evaluations), and at its end
    # (Tune's checkpoint_frequency; the search checkpoints every evaluation). How much a killed
    # trial recomputes, against the disk time of its checkpoints; not the results, which a
    # restore continues exactly, so it is not compared on resume. A project choice.
    checkpoint_every: int = 10
    seed: int = 0
    evaluation: Evaluation = field(default_factory=Evaluation)
    seeds: Seeds = field(default_factory=Seeds)
    budgets: Budgets = field(default_factory=Budgets)
    latent: Latent = field(default_factory=Latent)
    search: Search = field(default_factory=Search)
    target: Target = field(default_factory=Target)
    sweeps: Sweeps = field(default_factory=Sweeps)
    resources: Resources = field(default_factory=Resources)
    td3: TD3 = field(default_factory=TD3)
    tune: Optional[Tune] = None  # only configs that `salas tune` reads have one
    tracking: Tracking = field(default_factory=Tracking)  # MLflow / W&B runs of the trials (off)

    @property
    def experiment_dir(self) -> str:
        return os.path.abspath(os.path.join(os.path.expanduser(self.storage_path), self.name))

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)

    def target_latent_dims(self, k_star: Optional[int] = None) -> List[int]:
        """The latent dims trained in p_M besides k~* (in K's order, then the extras'): every dim
        of K under target.hindsight, and target.extra_latent_dims."""
        dims = list(self.latent.dims) if self.target.hindsight else []
        dims += [d for d in self.target.extra_latent_dims if d not in dims]
        return [int(d) for d in dims if d != k_star]
