"""The SALAS stages (SPEC section 1), declared once: name, function, outputs, upstream, config fields.

The runner (`runner.py`) owns the order: before a stage runs, each of its upstream stages runs
(a complete one returns its outputs at once), and the stage gets their values as keyword
arguments named after them (`threshold(exp, native_source=..., random_baseline=...)`). No stage
function calls another. `--from` (`reuse.py`), `salas status`, `salas plan` and the report read
this same table; adding a stage means adding its function to `stages.py` and one row here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Tuple

from salas_ray import layout
from salas_ray.pipeline import stages


def report(exp) -> str:
    """Figures and report.md from whatever the earlier stages left on disk, with each stage's
    state (analysis.report). Here, not in stages.py, since it reads this table."""
    from salas_ray.analysis.report import write_report

    return write_report(exp.experiment_dir, stages=stage_files())


#: Config fields the native agents' results depend on (every stage after native-source reads them).
NATIVE_FIELDS = ("env", "env_config", "physics", "seed", "seeds.source", "budgets.native_source", "evaluation",
                 "td3")
_DATASET_FIELDS = NATIVE_FIELDS + ("latent.dataset_episodes", "latent.dataset_seed")


@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline.

    `run(exp, **upstream values)` returns the stage's value (what a downstream stage takes) and
    does no work whose outputs are complete. `outputs` are its artifacts in the experiment folder,
    the first one showing that it is complete (a trailing "/" is a Tune folder: complete only
    when summary.json marks the stage done); `started` shows that it has begun.
    `trial_folders` are the Tune folders its trials go in (a trailing "_" is a prefix).
    `reuse_fields`: the config fields its outputs depend on, so `--from` can take them from an
    experiment where they are equal; None: the stage is never taken from another experiment.
    `in_driver`: it starts no Ray work, so its CPU use is the driver's (`utilisation`).
    `budgets`: the `budgets` fields its trials train to (`check_budgets`).
    """

    name: str
    run: Callable[..., Any]
    outputs: Tuple[str, ...]
    started: Optional[str] = None
    upstream: Tuple[str, ...] = ()
    trial_folders: Tuple[str, ...] = ()
    reuse_fields: Optional[Tuple[str, ...]] = None
    in_driver: bool = False
    budgets: Tuple[str, ...] = ()

    @property
    def argument(self) -> str:
        """The keyword a downstream stage's function takes this stage's value as."""
        return self.name.replace("-", "_")


STAGES: Tuple[Stage, ...] = (
    Stage("native-source", stages.native_source, (layout.NATIVE_SOURCE + "/",), layout.NATIVE_SOURCE + "/",
          trial_folders=(layout.NATIVE_SOURCE,), reuse_fields=NATIVE_FIELDS, budgets=("native_source",)),
    Stage("random-baseline", stages.random_baseline, (layout.RANDOM_BASELINE,),
          reuse_fields=("env", "env_config", "seed", "random_baseline_episodes")),
    Stage("action-dataset", stages.action_dataset, (layout.ACTION_DATASET,), upstream=("native-source",),
          reuse_fields=_DATASET_FIELDS),
    Stage("latent-spaces", stages.latent_spaces,
          (layout.LATENT_SPACES, os.path.join(layout.FIGURES, "explained_variance.png"),
           os.path.join(layout.FIGURES, "explained_variance.pdf")),
          upstream=("action-dataset",),
          reuse_fields=_DATASET_FIELDS + ("latent.eps", "latent.scale", "latent.method", "latent.autoencoder"),
          in_driver=True),
    Stage("threshold", stages.threshold, (layout.THRESHOLD,), upstream=("native-source", "random-baseline"),
          in_driver=True),
    Stage("search", stages.search, (layout.SEARCH,), os.path.join(layout.SEARCH_TRIALS, layout.SEARCH_LOG),
          upstream=("latent-spaces", "threshold"), trial_folders=(layout.SEARCH_TRIALS,), budgets=("latent_source",)),
    Stage("target", stages.target, (layout.TARGET,), layout.TARGET_NATIVE + "/",
          upstream=("native-source", "latent-spaces", "search"),
          trial_folders=(layout.CONTINUED_SEARCH, "target_", "finetune_"), budgets=("target", "finetune")),
    Stage("sweeps", stages.sweeps, (layout.SWEEPS_CSV, layout.SWEEPS_JSON), upstream=("target",)),
    Stage("report", report, (layout.REPORT,), in_driver=True),
)

BY_NAME: Dict[str, Stage] = {stage.name: stage for stage in STAGES}
NAMES: Tuple[str, ...] = tuple(BY_NAME)


def stage(name: str) -> Stage:
    """The stage called `name` (KeyError naming the stages if there is none)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown stage {name!r}; stages: {', '.join(NAMES)}") from None


def with_upstream(names) -> List[str]:
    """`names` and every stage upstream of them, in pipeline order (the order runs go in)."""
    wanted = set()

    def add(name: str) -> None:
        if name not in wanted:
            wanted.add(name)
            for up in stage(name).upstream:
                add(up)

    for name in names:
        add(name)
    return [name for name in NAMES if name in wanted]


def stage_of_folder(folder: str) -> Optional[str]:
    """The stage whose trials a Tune folder of the experiment holds (None: not a trial folder)."""
    for row in STAGES:
        for pattern in row.trial_folders:
            if folder == pattern or (pattern.endswith("_") and folder.startswith(pattern)):
                return row.name
    return None


def reusable() -> List[Stage]:
    """The stages `--from` can take from another experiment, in pipeline order."""
    return [row for row in STAGES if row.reuse_fields is not None]


def stage_files() -> List[Tuple[str, str, Optional[str]]]:
    """(stage, what shows it complete, what shows it started) for each stage, in order: the
    report's and `salas status`'s view of the table."""
    return [(row.name, row.outputs[0], row.started) for row in STAGES]


def check_budgets(config, asked=None) -> None:
    """ConfigError unless each budget that the stages `asked` (default: the config's, else every
    stage) and those upstream of them train with is a multiple of evaluation.every.

    A TD3 trial's iteration is `every` env steps ending in an evaluation, and Tune stops the trial
    at the first evaluation at or past its budget: any other budget trains on to the next multiple,
    unasked and unplanned. Checked for the stages that run (`salas tune` runs none of them, and a
    budget of fine-tuning matters only where fine-tuning runs)."""
    from salas_ray.pipeline.config import ConfigError

    every = config.evaluation.every
    for name in with_upstream(asked or config.stages or NAMES):
        for field in stage(name).budgets:
            if field == "finetune" and not config.target.finetune:
                continue
            budget = getattr(config.budgets, field)
            if budget % every:
                below, above = budget // every * every, (budget // every + 1) * every
                raise ConfigError(
                    f"budgets.{field}: {budget:,} is not a multiple of evaluation.every ({every:,}): a trial "
                    f"evaluates every {every:,} env steps and stops at the first evaluation at or past its budget, so "
                    f"it would train {above:,}; make it {above:,}" + (f" or {below:,}" if below else "")
                    + " (or change evaluation.every)")


def check_stage_names(config) -> None:
    """ConfigError unless every stage `config.stages` names is in the table (a config check,
    registered by salas_ray.pipeline)."""
    from salas_ray.pipeline.config import ConfigError, did_you_mean

    for name in config.stages or ():
        if name not in BY_NAME:
            raise ConfigError(f"stages: unknown stage {name!r}{did_you_mean(str(name), NAMES)}; "
                              f"stages: {', '.join(NAMES)}")
