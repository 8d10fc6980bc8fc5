"""Experiment configs: YAML in `tune_configs/`, dotted overrides, and checks before anything runs.

A config is a tree of dataclasses (below). YAML keys starting with "_" are ignored, so shared
defaults can live under e.g. `_reacher_defaults: &reacher` and be merged with `<<: *reacher`.
Unknown keys, wrong types and impossible values fail here with one message that names the
key, the problem and the fix (with a did-you-mean for misspelt keys).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import yaml

from salas_ray.search.decision import validate_latent_dims, validate_seeds

@dataclass
class Evaluation:
    every: int = 10_000  # env steps between evaluations
    episodes: int = 100  # deterministic episodes per evaluation


@dataclass
class Seeds:
    source: int = 10  # native and latent agents in M_source
    target: int = 20  # agents of each kind in the target distribution
    finetune_per_agent: int = 5  # fine-tuning runs per source agent


@dataclass
class Budgets:
    """Env steps per trial, by stage."""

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


@dataclass
class TD3:
    preset: Optional[str] = "auto"  # the authors' hyperparameters for the env family
    training: Dict[str, Any] = field(default_factory=dict)  # TD3Config.training(**...) overrides
    hiddens: Optional[List[int]] = None
    rollout_fragment_length: Optional[int] = None
    # The learner's hidden matmuls: "fp32" (the paper's numerics, SPEC section 8), or the opt-ins
    # "bf16" and "bf16-auto" (bf16 where the hardware has it natively, e.g. AMX CPUs).
    precision: str = "fp32"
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

    @property
    def experiment_dir(self) -> str:
        return os.path.abspath(os.path.join(os.path.expanduser(self.storage_path), self.name))

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)


class ConfigError(ValueError):
    """A config problem, phrased for the person who wrote the YAML."""


def _fail(where: str, message: str) -> None:
    raise ConfigError(f"{where}: {message}")


def did_you_mean(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Check `value` against a type annotation, converting YAML's ints to floats where asked."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Union:
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], where)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            _fail(where, f"expected a mapping of {', '.join(f.name for f in dataclasses.fields(annotation))}, got {value!r}")
        return _build(annotation, value, where)
    if origin in (list, List):
        if not isinstance(value, (list, tuple)):
            _fail(where, f"expected a list, got {value!r}")
        return [_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, Dict):
        if not isinstance(value, dict):
            _fail(where, f"expected a mapping, got {value!r}")
        return dict(value)
    if annotation is bool:
        if not isinstance(value, bool):
            _fail(where, f"expected true or false, got {value!r}")
        return value
    if annotation in (int, float) and isinstance(value, str):
        try:  # YAML 1.1 reads 5e4 (no dot) as a string; budgets are often written so
            value = float(value)
        except ValueError:
            pass
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)  # 2e6 in YAML is a float
            _fail(where, f"expected an integer, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(where, f"expected a number, got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            _fail(where, f"expected a string, got {value!r}")
        return value
    return value


def _build(cls, data: Dict[str, Any], where: str):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        if isinstance(key, str) and key.startswith("_"):
            continue  # anchor holders for shared defaults
        path = f"{where}.{key}" if where else str(key)
        if key not in fields:
            _fail(path, f"unknown key{did_you_mean(str(key), list(fields))}; allowed here: {', '.join(fields)}")
        kwargs[key] = _coerce(value, hints[key], path)
    missing = [n for n, f in fields.items() if n not in kwargs and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        _fail(where or "config", f"missing required key(s): {', '.join(missing)}")
    return cls(**kwargs)


def set_dotted(tree: Dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {part!r} is not a mapping")
    node[parts[-1]] = value


def parse_overrides(items: Sequence[str]) -> Dict[str, Any]:
    """["search.early_stop=false", "budgets.target=5e4"] -> a nested dict (values parsed as YAML)."""
    tree: Dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected key=value, e.g. budgets.target=50000")
        set_dotted(tree, key.strip(), yaml.safe_load(text))
    return tree


def _merge(base: Dict[str, Any], update: Dict[str, Any]) -> Dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(path: str, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Read a YAML experiment config, apply dotted overrides, validate everything."""
    if not os.path.isfile(path):
        raise ConfigError(f"config file {path!r} does not exist (see tune_configs/ for examples)")
    with open(path) as f:
        try:
            data = yaml.safe_load(f) or {}
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    config = config_from_dict(_merge(data, parse_overrides(overrides)))
    validate(config)
    return resolve_preset(config)


def preset_name(env: str, preset: Optional[str]) -> Optional[str]:
    """td3.preset "auto" -> the SALAS env family's preset, or None (the reference TD3 defaults)
    for any other env; any other value as it is."""
    if preset != "auto":
        return preset
    from salas_ray.envs.registration import is_salas_env, preset_family

    return preset_family(env) if is_salas_env(env) else None


def resolve_preset(config: ExperimentConfig) -> ExperimentConfig:
    """`config` with td3.preset resolved (`preset_name`), so the frozen config names the
    hyperparameters a run used."""
    config.td3.preset = preset_name(config.env, config.td3.preset)
    return config


def config_from_dict(data: Dict[str, Any]) -> ExperimentConfig:
    """An ExperimentConfig from its dict form (type-checked; missing fields get their defaults)."""
    return _build(ExperimentConfig, data, "")


def native_action_dim(env: str, env_config: Dict[str, Any]) -> int:
    import gymnasium as gym

    from salas_ray.envs.registration import check_env

    try:
        check_env(env)
    except ValueError as err:
        raise ConfigError(f"env: {err}") from None
    try:
        instance = gym.make(env, **env_config)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env_config: {env!r} rejects {env_config!r}: {err}") from None
    try:
        return int(math.prod(instance.action_space.shape))
    finally:
        instance.close()


def validate(config: ExperimentConfig) -> None:
    """Every check that needs no trial: names, budgets, K, resources."""
    if not config.name or "/" in config.name:
        _fail("name", f"must be a non-empty folder name, got {config.name!r}")
    for group in ("budgets", "seeds", "evaluation", "sweeps"):
        for f in dataclasses.fields(getattr(config, group)):
            value = getattr(getattr(config, group), f.name)
            if value < 1:
                _fail(f"{group}.{f.name}", f"must be >= 1, got {value}")
    if config.sweeps.points < 2:
        _fail("sweeps.points", f"must be >= 2 (the values include both bounds), got {config.sweeps.points}")
    if "://" in config.storage_path:
        _fail("storage_path", f"{config.storage_path!r} is a URI; the pipeline's own artifacts need a file "
              "system path: use a folder on a file system every node mounts (e.g. NFS/EFS at the same path)")
    if config.random_baseline_episodes < 1:
        _fail("random_baseline_episodes", f"must be >= 1, got {config.random_baseline_episodes}")
    _validate_seed_streams(config)
    k = native_action_dim(config.env, config.env_config)
    _validate_physics(config)
    _validate_latent(config, k)
    from salas_ray.search.decision import SEARCH_MODES

    if config.search.mode not in SEARCH_MODES:
        _fail("search.mode", f"{config.search.mode!r}{did_you_mean(config.search.mode, SEARCH_MODES)}; "
              f"one of: {', '.join(SEARCH_MODES)}")
    if not 0 < config.search.threshold_fraction <= 1:
        _fail("search.threshold_fraction", f"must be in (0, 1], got {config.search.threshold_fraction}")
    _checked("search.min_seeds", validate_seeds, config.seeds.source, config.search.min_seeds, "seeds.source")
    if config.resources.cpus_per_trial <= 0 or config.resources.gpus_per_trial < 0:
        _fail("resources", "cpus_per_trial must be > 0 and gpus_per_trial >= 0")
    if config.resources.memory_per_trial_mb < 0:
        _fail("resources.memory_per_trial_mb", f"must be >= 0, got {config.resources.memory_per_trial_mb}")
    validate_td3(config.td3)
    for check in SECTION_CHECKS.values():
        check(config)


#: Checks that a layer above the config adds (`register_check`): the hyperparameter search
#: checks its `tune:` section, so the config layer imports nothing above it.
SECTION_CHECKS: Dict[str, Callable[["ExperimentConfig"], None]] = {}


def register_check(name: str, check: Callable[["ExperimentConfig"], None]) -> None:
    """Run `check(config)` in every `validate` (it raises ConfigError); a later one of the same
    name replaces it."""
    SECTION_CHECKS[name] = check


def _checked(where: str, check, *args) -> Any:
    """check(*args), its ValueError as a ConfigError about `where`."""
    try:
        return check(*args)
    except ValueError as err:
        raise ConfigError(f"{where}: {err}") from None


def _validate_seed_streams(config: ExperimentConfig) -> None:
    from salas_ray import layout

    for stream, where in layout.SEED_COUNTS.items():
        group, _, name = where.rpartition(".")
        owner = getattr(config, group, None) if group else config
        if owner is not None and hasattr(owner, name):  # e.g. no tune: section, or a flag
            _checked(where, layout.seeds, config.seed, stream, getattr(owner, name))


def _validate_latent(config: ExperimentConfig, native_dim: int) -> None:
    from salas_ray.latent.spaces import SCALES, unsquash

    _checked("latent.dims", validate_latent_dims, config.latent.dims, native_dim, "K")
    for d in config.target.extra_latent_dims:
        _checked("target.extra_latent_dims", validate_latent_dims, [d], native_dim, "each of them")
    if config.latent.scale not in SCALES:
        _fail("latent.scale", f"must be one of {', '.join(SCALES)}, got {config.latent.scale!r}")
    if config.latent.method not in LATENT_METHODS:
        _fail("latent.method", f"must be one of {', '.join(LATENT_METHODS)}, got {config.latent.method!r}"
              f"{did_you_mean(config.latent.method, LATENT_METHODS)}")
    ae = config.latent.autoencoder
    if config.latent.method == "autoencoder":
        if config.latent.scale != "unit":
            _fail("latent.scale", f"{config.latent.scale!r} stretches PCA axes; an autoencoder's codes are "
                  "tanh-bounded to the unit box already: leave latent.scale at unit")
        if not ae.hidden or any(h < 1 for h in ae.hidden):
            _fail("latent.autoencoder.hidden", f"must be a non-empty list of layer widths >= 1, got {ae.hidden}")
        for name in ("steps", "batch_size"):
            if getattr(ae, name) < 1:
                _fail(f"latent.autoencoder.{name}", f"must be >= 1, got {getattr(ae, name)}")
        if not ae.lr > 0:
            _fail("latent.autoencoder.lr", f"must be > 0, got {ae.lr}")
    _checked("latent.eps", unsquash, [0.0], config.latent.eps)


LATENT_METHODS = ("pca", "autoencoder")
#: td3.precision -> TD3Config.training(bf16_matmul=...).
PRECISIONS = {"fp32": False, "bf16": True, "bf16-auto": "auto"}
#: TD3Config.training() arguments that have a field of their own in the experiment config.
TD3_FIELDS = {"bf16_matmul": "td3.precision", "store_buffer_in_checkpoints": "td3.exact_resume",
              "action_map": "latent / the search", "init_weights_from": "target.finetune"}


def _validate_physics(config: ExperimentConfig) -> None:
    if not config.physics:
        return
    from salas_ray.envs.registration import is_salas_env

    if is_salas_env(config.env):
        _fail("physics", f"{config.env} has its own physics table (`salas envs` lists it); a `physics:` table is "
                         "for other MuJoCo envs: leave it out")
    from salas_ray.envs.physics_table import PhysicsTableError, table_params

    try:
        table_params(config.physics, config.env, config.env_config)
    except PhysicsTableError as err:
        raise ConfigError(str(err)) from None


def training_arguments() -> set:
    """Every TD3Config.training() argument (TD3's own and AlgorithmConfig's)."""
    import inspect

    from salas_ray.td3 import TD3Config

    allowed = set()
    for cls in TD3Config.__mro__:
        training = cls.__dict__.get("training")
        if training is not None:
            allowed |= {p for p in inspect.signature(training).parameters if p not in ("self", "kwargs")}
    return allowed


def validate_td3(td3: TD3) -> None:
    from salas_ray.td3 import PRESETS

    if td3.precision not in PRECISIONS:
        _fail("td3.precision", f"must be one of {', '.join(PRECISIONS)}, got {td3.precision!r}")

    if td3.preset not in (None, "auto", *PRESETS):
        _fail("td3.preset", f"unknown preset {td3.preset!r}{did_you_mean(str(td3.preset), list(PRESETS))}; "
                            f"allowed: auto, null, {', '.join(PRESETS)}")
    allowed = training_arguments()
    for key in td3.training:
        if key in TD3_FIELDS:
            _fail(f"td3.training.{key}", f"is set by {TD3_FIELDS[key]} (one place for each choice, "
                                         "recorded in the frozen config)")
        if key not in allowed:
            _fail(f"td3.training.{key}", f"not a TD3Config.training() argument{did_you_mean(key, sorted(allowed))}")
    if td3.hiddens is not None and (not td3.hiddens or min(td3.hiddens) < 1):
        _fail("td3.hiddens", f"must be a non-empty list of positive layer sizes, got {td3.hiddens}")
    if td3.rollout_fragment_length is not None and td3.rollout_fragment_length < 1:
        _fail("td3.rollout_fragment_length", f"must be >= 1, got {td3.rollout_fragment_length}")
