"""`salas tune`'s run: the Tuner (searcher, ASHA, resume) and its outputs beside the experiment.

Everything goes in `<experiment>/tune/`: Tune's own experiment folder `run/` (one trial per
sampled config; `Tuner.restore` resumes it), and `tune_results.csv`, `best_config.yaml` and
`figures/*.png`, rewritten (atomically) from Tune's results at the end of every run. One level
down, Tune's trial folders are not mistaken for a stage's by the experiment's readers.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Dict, List, Optional

from salas_ray import layout
from salas_ray.pipeline.config import ConfigError, ExperimentConfig
from salas_ray.hyperparams.space import Param, parse_space
from salas_ray.hyperparams.outputs import RUN, HYPERPARAMS_DIR, results_table, write_outputs
from salas_ray.hyperparams.trainable import OBJECTIVE, TIME, MultiSeedTD3, tuning_seeds
from salas_ray.tune_io.experiment import fit_experiment
from salas_ray.tune_io.storage import storage_full_at


class TuneFailed(RuntimeError):
    """Some configs ended in an error after Tune's retries (the outputs cover the others)."""


def latent_space(exp: ExperimentConfig) -> Optional[Dict[str, Any]]:
    """The latent action space a latent tune acts in (None: native), checked to exist."""
    if exp.tune.latent_dim is None:
        return None
    path = os.path.join(exp.experiment_dir, layout.LATENT_SPACES)
    if not os.path.isfile(path):
        raise ConfigError(f"tune.latent_dim={exp.tune.latent_dim}: {path} does not exist; make it first with "
                          "`salas run CONFIG --stage native-source --stage action-dataset --stage latent-spaces` "
                          "(same config and --storage-path), or set tune.latent_dim: null to tune the native agent")
    return {"path": path, "dim": exp.tune.latent_dim, "kind": "latent"}


def preflight(exp: ExperimentConfig) -> None:
    """What can only be checked at run time, still before Ray starts: Optuna, the latent spaces."""
    if exp.tune is None:
        raise ConfigError("tune: this config has no `tune:` section; add one (README, 'Tuning TD3'), e.g. "
                          "tune: {space: {td3.training.actor_lr: {loguniform: [1.0e-4, 3.0e-3]}}}")
    if exp.tune.algorithm == "optuna":
        try:
            import optuna  # noqa: F401
        except ImportError:
            raise ConfigError('tune.algorithm: optuna is not installed; install it with pip install -e ".[tune]" '
                              "(or pip install optuna), or use algorithm: random") from None
    latent_space(exp)


def _searcher(exp: ExperimentConfig):
    from ray.tune.search.basic_variant import BasicVariantGenerator

    if exp.tune.algorithm == "optuna":
        from ray.tune.search.optuna import OptunaSearch

        return OptunaSearch(seed=exp.seed)
    return BasicVariantGenerator(random_state=exp.seed)  # random and grid (seeded draws)


def _scheduler(exp: ExperimentConfig):
    """ASHA on the config's objective, rungs at about budget/9, budget/3 (env steps)."""
    if exp.tune.scheduler == "none":
        return None
    from ray.tune.schedulers import ASHAScheduler

    grace = max(exp.evaluation.every, exp.tune.budget // 9)
    return ASHAScheduler(time_attr=TIME, max_t=exp.tune.budget, grace_period=min(grace, exp.tune.budget),
                         reduction_factor=3)


def trainable(exp: ExperimentConfig, params: List[Param]):
    """MultiSeedTD3 with the experiment's constants and one trial's resources (all its seeds)."""
    from ray import tune

    res = exp.resources
    bound = tune.with_parameters(
        MultiSeedTD3, experiment=exp.to_dict(), params=params, seeds=tuning_seeds(exp.seed, exp.tune.seeds),
        budget=exp.tune.budget, objective_name=exp.tune.objective, latent=latent_space(exp))
    return tune.with_resources(bound, {"cpu": res.cpus_per_trial, "gpu": res.gpus_per_trial,
                                       "memory": res.memory_per_trial_mb * 1e6 * exp.tune.seeds})


def _trial_name(trial) -> str:
    return f"config_{trial.trial_id}"


def fit_tune(exp: ExperimentConfig):
    """Tune's ResultGrid of the search over `exp.tune.space`, run anew or, stopped, resumed."""
    params = parse_space(exp.tune.space)
    path = os.path.join(exp.experiment_dir, HYPERPARAMS_DIR, RUN)
    bound = trainable(exp, params)
    return fit_experiment(path, bound, lambda: new_tuner(exp, params, bound))


def new_tuner(exp: ExperimentConfig, params: List[Param], bound):
    """A new Tuner over `params` (the parsed `exp.tune.space`) of the trainable `bound`."""
    from ray import tune

    from salas_ray.pipeline.trials import TRIAL_RETRIES

    grid = exp.tune.algorithm == "grid"
    return tune.Tuner(
        bound,
        param_space={p.key: p.grid() if grid else p.domain() for p in params},
        tune_config=tune.TuneConfig(
            metric=OBJECTIVE, mode="max", search_alg=_searcher(exp), scheduler=_scheduler(exp),
            num_samples=1 if grid else exp.tune.num_samples, max_concurrent_trials=exp.resources.max_concurrent_trials,
            trial_dirname_creator=_trial_name, trial_name_creator=_trial_name),
        run_config=tune.RunConfig(
            name=RUN, storage_path=os.path.join(exp.experiment_dir, HYPERPARAMS_DIR),
            checkpoint_config=tune.CheckpointConfig(checkpoint_frequency=1, num_to_keep=1, checkpoint_at_end=True),
            failure_config=tune.FailureConfig(max_failures=TRIAL_RETRIES), verbose=1,
            progress_reporter=_reporter(params)),
    )


def _reporter(params: List[Param]):
    """Tune's console table with the searched parameters, env steps per seed and the objective."""
    from ray import tune

    return tune.CLIReporter(
        parameter_columns={p.key: p.key.split(".")[-1] for p in params},
        metric_columns={TIME: "env steps/seed", "median_return": "median return", OBJECTIVE: "objective",
                        "time_total_s": "time (s)"},
        max_report_frequency=30)


def run_tune(exp: ExperimentConfig) -> Dict[str, str]:
    """Run (or resume) the tune of `exp` under its lock; write and return its outputs' paths.

    Raises TuneFailed (after writing the outputs) when configs ended in an error.
    """
    from salas_ray.pipeline.lock import experiment_lock
    from salas_ray.pipeline.runner import freeze_config
    from salas_ray.pipeline.trials import check_placeable

    preflight(exp)
    with experiment_lock(exp.experiment_dir):
        share = dataclasses.replace(exp.resources, memory_per_trial_mb=exp.resources.memory_per_trial_mb * exp.tune.seeds)
        check_placeable(dataclasses.replace(exp, resources=share))
        freeze_config(exp)  # one config per experiment folder: a rerun resumes the same tune
        results = fit_tune(exp)
        table = results_table(exp, results)
        with storage_full_at(exp.experiment_dir):  # the outputs, each written atomically
            paths = write_outputs(exp, table)
    errored = int(table["error"].sum()) if len(table) else 0
    if errored:
        raise TuneFailed(f"{errored} of {len(table)} configs ended in an error after retries (their trial folders "
                         f"under {os.path.join(exp.experiment_dir, HYPERPARAMS_DIR, RUN)} hold error.txt); the outputs cover the "
                         "others. Rerunning the same command retries them from their last checkpoint")
    return paths
