"""Seed trials as Tune experiments: the TD3 config of a stage, running or resuming it, curves.

Every trial of a stage is one Tune trial (`trial_dirname_creator` names it as
`layout.TrialName` says, e.g. `native_seed3`), in Tune's standard layout under the experiment folder, so
`tune.ExperimentAnalysis`, `Tuner.restore` and TensorBoard work on it unchanged.
"""

from __future__ import annotations

import math
import os
from typing import Any, Dict, List, Optional, Sequence


from salas_ray import layout
from salas_ray.pipeline.config import PRECISIONS, ExperimentConfig
from salas_ray.reporting import STEPS, progress_reporter
from salas_ray.tune_io.experiment import fit_experiment
from salas_ray.tune_io.trial_folders import TrialRecord, read_trials


def env_config(exp: ExperimentConfig, physics: Any = "source") -> Dict[str, Any]:
    """The env_config of `exp`'s env in physics mode `physics` (source, target, or fixed values).

    A SALAS env takes `physics` itself; any other env gets its `physics:` table through
    envs.physics_table.make_env (which RLlib uses too: `register_table_env`). An env without
    a table has only its source physics.
    """
    from salas_ray.envs.registration import is_salas_env

    if is_salas_env(exp.env):
        return {**exp.env_config, "physics": physics}
    if exp.physics:
        return {**exp.env_config, "physics": physics, "physics_table": exp.physics}
    if physics != "source":
        raise StageFailed(f"{exp.env} has no physics table, so it has no target distribution or sweeps: declare "
                          "one under `physics:` in the config (see `salas envs`), or run the source stages only "
                          "(stages=[native-source, random-baseline, action-dataset, latent-spaces, threshold, search])")
    return dict(exp.env_config)


def physics_params(exp: ExperimentConfig):
    """The randomized parameters (PhysicsParam rows) of `exp`'s env: its table, or () without one."""
    from salas_ray.envs.physics import PHYSICS_PARAMS
    from salas_ray.envs.physics_table import table_params
    from salas_ray.envs.registration import is_salas_env, physics_family

    if is_salas_env(exp.env):
        return PHYSICS_PARAMS[physics_family(exp.env)]
    return table_params(exp.physics, exp.env, exp.env_config) if exp.physics else ()


def td3_config(exp: ExperimentConfig, *, physics: Any = "source", latent: Optional[Dict[str, Any]] = None):
    """The TD3Config of one trial of `exp` (seed set per trial by the caller)."""
    from salas_ray.envs.registration import is_salas_env
    from salas_ray.pipeline.config import preset_name
    from salas_ray.td3 import TD3Config, apply_preset

    if not is_salas_env(exp.env):
        from salas_ray.envs.physics_table import register_table_env

        register_table_env(exp.env)  # RLlib builds it through make_env (physics tables)
    config = TD3Config().environment(exp.env, env_config=env_config(exp, physics))
    preset = preset_name(exp.env, exp.td3.preset)  # "auto" too, for a config built in code
    if preset:
        config = apply_preset(config, preset)
    if exp.td3.hiddens:
        config.rl_module(model_config={**config.model_config, "actor_hiddens": exp.td3.hiddens,
                                       "critic_hiddens": exp.td3.hiddens})
    if exp.td3.rollout_fragment_length:
        config.env_runners(rollout_fragment_length=exp.td3.rollout_fragment_length)
    config.training(bf16_matmul=PRECISIONS[exp.td3.precision], matmul_kernels=exp.td3.kernels,
                    store_buffer_in_checkpoints=exp.td3.exact_resume)
    config.training(**exp.td3.training)
    if latent is not None:
        config.training(action_map=layout.latent_action_map(**latent))
    config.reporting(min_sample_timesteps_per_iteration=exp.evaluation.every)
    config.evaluation(evaluation_interval=1, evaluation_duration=exp.evaluation.episodes,
                      evaluation_duration_unit="episodes", evaluation_lockstep=exp.evaluation.lockstep)
    # One process per trial (local learner, local env runner): its bundle is exactly these
    # (RLlib would otherwise add a whole CPU for the local learner).
    res = exp.resources
    config.learners(num_gpus_per_learner=res.gpus_per_trial, num_cpus_per_learner=res.cpus_per_trial)
    config.resources(num_cpus_for_main_process=res.cpus_per_trial,
                     custom_resources_for_main_process={"memory": res.memory_per_trial_mb * 1e6}
                     if res.memory_per_trial_mb else {})
    return config


def check_placeable(exp: ExperimentConfig) -> None:
    """Refuse, before anything runs, trial resources no node of the connected cluster can give
    (Tune would otherwise leave the trials pending forever)."""
    import ray

    from salas_ray.pipeline.config import ConfigError

    nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive", True)]
    res = exp.resources
    for key, need, label in (("CPU", res.cpus_per_trial, "cpus_per_trial"), ("GPU", res.gpus_per_trial, "gpus_per_trial"),
                             ("memory", res.memory_per_trial_mb * 1e6, "memory_per_trial_mb")):
        if not need:
            continue
        largest = max((n.get(key, 0.0) for n in nodes), default=0.0)
        shown = res.memory_per_trial_mb if key == "memory" else need
        if largest == 0.0 and key == "GPU":
            raise ConfigError(f"resources.{label}={shown}: this Ray cluster has no GPU; set it to 0 or add a GPU node")
        if largest < need:
            have = f"{largest / 1e6:.0f} MB" if key == "memory" else f"{largest}"
            raise ConfigError(f"resources.{label}={shown}: no node of this Ray cluster has {shown} "
                              f"{'MB of Ray memory' if key == 'memory' else key + 's'} (the largest has {have}); "
                              "lower it (fractions pack several trials per CPU) or add bigger nodes")


def cpu_share(per_item: float, concurrent: int) -> float:
    """The CPUs each of `concurrent` trials (or tasks) gets so that all run at once: `per_item`,
    or the cluster's CPUs split evenly when they are fewer (floored to 1e-4 CPU)."""
    import ray

    cpus = float(ray.cluster_resources().get("CPU", 0.0)) if ray.is_initialized() else 0.0
    if not cpus or concurrent < 1:
        return per_item
    share = math.floor(min(per_item, cpus / concurrent) * 1e4) / 1e4
    return share if share > 0 else per_item


def with_cpus_per_trial(exp: ExperimentConfig, cpus: float) -> ExperimentConfig:
    import dataclasses

    if cpus == exp.resources.cpus_per_trial:
        return exp
    return dataclasses.replace(exp, resources=dataclasses.replace(exp.resources, cpus_per_trial=cpus))


def stage_share(exp: ExperimentConfig, trials: int) -> ExperimentConfig:
    """`exp` with CPUs per trial a fraction when a stage's `trials` (capped by
    resources.max_concurrent_trials) outnumber the cluster's CPUs and `resources.share_cpus` is
    on: all of them run at once, none waits for a free CPU while another CPU idles. Results
    do not depend on it (each trial is its seed's); only when each finishes does."""
    if not exp.resources.share_cpus:
        return exp
    concurrent = min(trials, exp.resources.max_concurrent_trials or trials)
    return with_cpus_per_trial(exp, cpu_share(exp.resources.cpus_per_trial, concurrent))


def search_share(exp: ExperimentConfig) -> ExperimentConfig:
    """`exp` with the search's CPUs per trial: a fraction when its concurrent seeds (x3 when
    speculating) outnumber the cluster's CPUs and `search.seeds_at_once` is on."""
    if not exp.search.seeds_at_once:
        return exp
    concurrent = exp.seeds.source * (3 if exp.search.speculative else 1)
    return with_cpus_per_trial(exp, cpu_share(exp.resources.cpus_per_trial, concurrent))


#: Tune retries a failed trial this often (from its last checkpoint, exactly) before it errors.
TRIAL_RETRIES = 2


class StageFailed(RuntimeError):
    """A stage could not produce its outputs; the runner stops the pipeline with this message."""


def run_seed_trials(
    exp: ExperimentConfig,
    stage: str,
    *,
    agent: str,
    seeds: Sequence[int],
    timesteps: int,
    physics: Any = "source",
    latent: Optional[Dict[str, Any]] = None,
    init_from: Optional[Dict[str, str]] = None,
    continue_from: Optional[Dict[int, str]] = None,
) -> List[TrialRecord]:
    """Train one TD3 agent per seed as parallel Tune trials (resuming a stopped run).

    `latent` ({"path", "dim", "kind"}) makes `agent` act in that latent space.
    `init_from` ({label: checkpoint}) makes it a fine-tuning experiment: every seed is run
    from every checkpoint (trials `{agent}_from{label}_seed{s}`), starting from its networks,
    with the warm-up acting through that policy instead of uniformly.
    `continue_from` ({seed: checkpoint}) continues each seed's earlier run exactly from its
    checkpoint (TD3's restore_from) up to `timesteps`.
    """
    from ray import tune

    from salas_ray.trainables import KillSafeTD3

    labels = {os.path.abspath(path): label for label, path in (init_from or {}).items()}
    exp = stage_share(exp, len(seeds) * max(1, len(labels)))  # a restored experiment keeps its trials' own

    def trial_name(trial) -> str:
        source = trial.config.get("init_weights_from")
        return str(layout.TrialName(agent, trial.config["seed"], labels.get(source, "x") if source else None))

    def new_tuner():
        param_space = td3_config(exp, physics=physics, latent=latent).to_dict()
        param_space["seed"] = tune.grid_search(list(seeds))
        if init_from:
            param_space["init_weights_from"] = tune.grid_search(list(labels))
            param_space["warmup_actions"] = "policy"
        if continue_from:
            checkpoints = {int(s): os.path.abspath(c) for s, c in continue_from.items()}
            param_space["restore_from"] = tune.sample_from(lambda spec: checkpoints[int(spec.config.seed)])
        return tune.Tuner(
            KillSafeTD3,
            param_space=param_space,
            tune_config=tune.TuneConfig(
                trial_dirname_creator=trial_name,
                trial_name_creator=trial_name,
                max_concurrent_trials=exp.resources.max_concurrent_trials,
            ),
            run_config=tune.RunConfig(
                name=stage,
                storage_path=exp.experiment_dir,
                stop={STEPS: timesteps},
                checkpoint_config=tune.CheckpointConfig(checkpoint_at_end=True, num_to_keep=1,
                                                        checkpoint_frequency=exp.checkpoint_every),
                failure_config=tune.FailureConfig(max_failures=TRIAL_RETRIES),
                verbose=1,
                progress_reporter=progress_reporter(),
            ),
        )

    path = os.path.join(exp.experiment_dir, stage)
    fit_experiment(path, KillSafeTD3, new_tuner, callbacks=stage_callbacks(exp, stage))
    return require_finished(stage, read_trials(path), timesteps, len(seeds) * max(1, len(labels)))


def stage_callbacks(exp: ExperimentConfig, folder: str) -> List[Any]:
    """The Tune callbacks of stage folder `folder`'s trials: their dashboard gauges
    (pipeline.dashboard) and, where tracking is on, their MLflow / W&B runs."""
    from salas_ray.pipeline.dashboard import TrialGauges
    from salas_ray.pipeline.tracking import trial_callbacks

    return [TrialGauges(exp.name, folder)] + trial_callbacks(exp, folder)


def intact(checkpoint: str) -> str:
    """`checkpoint`, when every file in it is as its trial saved it (checkpoint_manifest.damage);
    else StageFailed naming the file. A finished trial keeps one checkpoint, so there is nothing
    to fall back to."""
    from salas_ray.tune_io.checkpoint_manifest import damage

    why = damage(checkpoint)
    if why:
        raise StageFailed(f"{checkpoint} is damaged: {why}. It is its trial's only checkpoint; restore it from a "
                          "copy, or run the experiment again under another --name")
    return checkpoint


def require_finished(stage: str, records: List[TrialRecord], timesteps: Optional[int] = None,
                     expected: Optional[int] = None) -> List[TrialRecord]:
    """`records`, unless a trial ended in an error after Tune's own retries, or Tune returned
    before every trial reached `timesteps` (Ctrl-C or SIGINT/SIGTERM: Tune saves its state,
    stops the trials and returns as if done): then the stage failed, and nothing downstream runs
    on half-trained agents."""
    damaged = [r for r in records if r.damage]
    if damaged:
        more = f" (and {len(damaged) - 1} more trials)" if len(damaged) > 1 else ""
        raise StageFailed(f"{stage}: {damaged[0].damage}{more}; its curve would be wrong. Restore the file from a "
                          "copy, or run the experiment again under another --name")
    errored = [r for r in records if r.error]
    if errored:
        raise StageFailed(
            f"{len(errored)} of {len(records)} trials of {stage} ended in an error after "
            f"{TRIAL_RETRIES} retries: {', '.join(r.name for r in errored)} (each trial folder's error.txt says why). "
            "Rerunning the same command retries them from their last checkpoint; finished trials are kept")
    if timesteps is not None:
        short = [r for r in records if not len(r.steps) or r.steps[-1] < timesteps]
        missing = max(0, (expected or 0) - len(records))
        if short or missing:
            names = ", ".join(f"{r.name} at {int(r.steps[-1]) if len(r.steps) else 0:,}" for r in short)
            raise StageFailed(
                f"{stage} was interrupted before its trials reached {timesteps:,} env steps "
                f"({names or f'{missing} trials not started'}); rerun the same command to resume them "
                "from their checkpoints")
    return records
