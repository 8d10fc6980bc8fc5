"""The checks an experiment config must pass before anything runs: names, budgets, K, env, TD3.

`validate` runs every check that needs no trial; a layer above the config adds its own
(`register_check`: the stage table checks stage names, the hyperparameter search its `tune:`
section), so the config layer imports nothing above it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Callable, Dict, Optional

from salas_ray.pipeline.config.schema import (
    LATENT_METHODS,
    PRECISIONS,
    TD3,
    TD3_FIELDS,
    WANDB_MODES,
    ConfigError,
    ExperimentConfig,
    did_you_mean,
)
from salas_ray.search.decision import validate_latent_dims, validate_seeds


def _fail(where: str, message: str) -> None:
    raise ConfigError(f"{where}: {message}")


#: Checks that a layer above the config adds (`register_check`): the hyperparameter search
#: checks its `tune:` section, so the config layer imports nothing above it.
SECTION_CHECKS: Dict[str, Callable[["ExperimentConfig"], None]] = {}


def register_check(name: str, check: Callable[["ExperimentConfig"], None]) -> None:
    """Run `check(config)` in every `validate` (it raises ConfigError); a later one of the same
    name replaces it."""
    SECTION_CHECKS[name] = check


def validate(config: ExperimentConfig) -> None:
    """Every check that needs no trial: names, budgets, K, resources."""
    if not config.name or "/" in config.name:
        _fail("name", f"must be a non-empty folder name, got {config.name!r}")
    for group in ("budgets", "seeds", "evaluation", "sweeps"):
        for f in dataclasses.fields(getattr(config, group)):
            value = getattr(getattr(config, group), f.name)
            if isinstance(value, int) and value < 1:
                _fail(f"{group}.{f.name}", f"must be >= 1, got {value}")
    from salas_ray.td3.td3 import LOCKSTEP_MODES

    if config.evaluation.lockstep not in LOCKSTEP_MODES:
        _fail("evaluation.lockstep", f"must be one of {', '.join(LOCKSTEP_MODES)}, got {config.evaluation.lockstep!r}")
    if config.sweeps.points < 2:
        _fail("sweeps.points", f"must be >= 2 (the values include both bounds), got {config.sweeps.points}")
    if "://" in config.storage_path:
        _fail("storage_path", f"{config.storage_path!r} is a URI; the pipeline's own artifacts need a file "
              "system path: use a folder on a file system every node mounts (e.g. NFS/EFS at the same path)")
    if config.checkpoint_every < 1:
        _fail("checkpoint_every", f"must be >= 1 (training iterations between checkpoints), "
                                  f"got {config.checkpoint_every}")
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
    from salas_ray.search.criteria import CRITERIA

    if config.search.criterion not in CRITERIA:
        _fail("search.criterion", f"{config.search.criterion!r}{did_you_mean(config.search.criterion, CRITERIA)}; "
              f"one of: {', '.join(CRITERIA)} (docs/selection_rules.md)")
    if not 0 < config.search.threshold_fraction <= 1:
        _fail("search.threshold_fraction", f"must be in (0, 1], got {config.search.threshold_fraction}")
    _checked("search.min_seeds", validate_seeds, config.seeds.source, config.search.min_seeds, "seeds.source")
    if config.resources.cpus_per_trial <= 0 or config.resources.gpus_per_trial < 0:
        _fail("resources", "cpus_per_trial must be > 0 and gpus_per_trial >= 0")
    if config.resources.memory_per_trial_mb < 0:
        _fail("resources.memory_per_trial_mb", f"must be >= 0, got {config.resources.memory_per_trial_mb}")
    validate_td3(config.td3)
    validate_tracking(config)
    for check in SECTION_CHECKS.values():
        check(config)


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


def validate_tracking(config: ExperimentConfig) -> None:
    """tracking: names that are non-empty strings, a tracking_uri MLflow can use, a known W&B mode
    (whether the libraries are installed is checked before Ray starts: pipeline.tracking)."""
    mlflow, wandb = config.tracking.mlflow, config.tracking.wandb
    if mlflow is not None:
        uri = mlflow.tracking_uri
        if uri is not None:
            if not uri.strip() or any(c.isspace() for c in uri):
                _fail("tracking.mlflow.tracking_uri", f"must be a URI without spaces, got {uri!r}")
            if ":" not in uri.split("/", 1)[0] and uri != "databricks":  # a bare folder: MLflow's file store, which MLflow 3 refuses
                where = os.path.abspath(os.path.expanduser(uri))
                _fail("tracking.mlflow.tracking_uri", f"{uri!r} is a folder (MLflow's file store, refused by MLflow 3); "
                      f"use a local SQLite store, e.g. sqlite:///{os.path.join(where, 'mlflow.db')}, a server "
                      "http(s)://HOST:PORT, or leave it null (a store inside the experiment folder)")
        if mlflow.experiment is not None and not mlflow.experiment.strip():
            _fail("tracking.mlflow.experiment", "must be a non-empty name, or null (the config's name)")
    if wandb is not None:
        if wandb.mode not in WANDB_MODES:
            _fail("tracking.wandb.mode", f"{wandb.mode!r}{did_you_mean(wandb.mode, WANDB_MODES)}; "
                  f"one of: {', '.join(WANDB_MODES)}")
        if wandb.project is not None and (not wandb.project.strip() or "/" in wandb.project):
            _fail("tracking.wandb.project", f"must be a project name without '/', got {wandb.project!r}")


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
    from salas_ray.td3.torch.fused_update import MATMUL_KERNELS

    if td3.kernels not in MATMUL_KERNELS:
        _fail("td3.kernels", f"must be one of {', '.join(MATMUL_KERNELS)}, got {td3.kernels!r}")

    if td3.preset not in (None, "auto", *PRESETS):
        _fail("td3.preset", f"unknown TD3 preset {td3.preset!r}{did_you_mean(str(td3.preset), list(PRESETS))}; "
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


def preset_name(env: str, preset: Optional[str]) -> Optional[str]:
    """td3.preset "auto" -> the SALAS env family's preset, or None (the reference TD3 defaults)
    for any other env; any other value as it is."""
    if preset != "auto":
        return preset
    from salas_ray.envs.registration import is_salas_env, preset_family

    return preset_family(env) if is_salas_env(env) else None


#: What target.hindsight sets in the search: every dim of K, each to the full latent budget.
HINDSIGHT_SEARCH = {"mode": "exhaustive", "early_stop": False}


def resolve_hindsight(config: ExperimentConfig, asked: Dict[str, Any]) -> ExperimentConfig:
    """`config` with target.hindsight's search settings (HINDSIGHT_SEARCH) filled in, so the frozen
    config shows what ran; a ConfigError where `asked` (the YAML and overrides, as a nested dict)
    sets one of them otherwise."""
    if not config.target.hindsight:
        return config
    search = asked.get("search") if isinstance(asked.get("search"), dict) else {}
    for key, value in HINDSIGHT_SEARCH.items():
        if key in search and search[key] != value:
            _fail(f"search.{key}", f"{search[key]!r} contradicts target.hindsight: true, which trains every dim of K "
                  f"to the full latent budget ({key}: {value!r}); drop search.{key}, or turn hindsight off")
        setattr(config.search, key, value)
    return config


def resolve_preset(config: ExperimentConfig) -> ExperimentConfig:
    """`config` with td3.preset resolved (`preset_name`), so the frozen config names the
    hyperparameters a run used."""
    config.td3.preset = preset_name(config.env, config.td3.preset)
    return config
