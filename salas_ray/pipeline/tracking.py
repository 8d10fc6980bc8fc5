"""The experiment config's `tracking:` section: MLflow runs of an experiment's trials, and its parent run.

One parent run per experiment (named after it: k~*, beta, t per dim, and search.json,
threshold.json, the search log, report.md and figures/ as artifacts) and one nested run per
trial (named like its trial folder, `latent3_seed7`; tagged with stage, agent, latent dim, seed
and experiment; the trial's config as params; its eval curve as metrics, at env steps). The
resume-safe identity and step logic is tune_io.tracking's; this module says what SALAS puts
in it.

The experiment's id in the tracker is a random key kept in the folder (`layout.TRACKING_KEY`),
not its path: a moved folder keeps its runs, and a deleted and remade one gets new ones. After
each stage the runs are also brought up to date from the trial folders on disk (`stage_done`),
so tracking turned on when resuming a run covers the trials that ran before, too.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import uuid
from typing import Any, Callable, Dict, List, Optional

from salas_ray import layout
from salas_ray.atomic import write_json
from salas_ray.pipeline.config import ConfigError, ExperimentConfig
from salas_ray.reporting import EVAL_RETURN, EVAL_STEP

#: The eval curve as MLflow metrics: {metric name: result key}; the first is the one whose
#: history says which steps a run holds. Both are logged at the env step of the evaluation.
TRIAL_METRICS = {EVAL_RETURN: EVAL_RETURN, EVAL_STEP: EVAL_STEP}
EXTRAS = {"mlflow": ("mlflow", 'pip install -e ".[mlflow]"'), "wandb": ("wandb", 'pip install -e ".[wandb]"')}


def enabled(exp: ExperimentConfig) -> List[str]:
    """The trackers `exp` turns on ("mlflow", "wandb"), in that order."""
    return [name for name in EXTRAS if getattr(exp.tracking, name) is not None]


def installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def check_installed(exp: ExperimentConfig) -> None:
    """Refuse, before Ray starts, a tracker whose library is not installed (with the command
    that installs it)."""
    for name in enabled(exp):
        module, command = EXTRAS[name]
        if not installed(module):
            raise ConfigError(f"tracking.{name} needs the {module} package, which is not installed: run `{command}` "
                              f"(or remove tracking.{name} from the config)")


def preflight(exp: ExperimentConfig) -> None:
    """`check_installed`, then the MLflow store opened (its experiment made if missing), so a
    bad tracking_uri fails before Ray starts, in one line."""
    check_installed(exp)
    if exp.tracking.mlflow is not None and not mlflow_uri(exp).startswith("sqlite:///" + exp.experiment_dir + os.sep):
        _ledger(exp)  # (not the default store in the folder: nothing is written there before the lock)


def mlflow_uri(exp: ExperimentConfig) -> str:
    """tracking.mlflow.tracking_uri, else $MLFLOW_TRACKING_URI, else a SQLite store in the
    experiment folder (hidden, so no listing takes it for a stage folder)."""
    uri = exp.tracking.mlflow.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI")
    return uri or "sqlite:///" + os.path.join(exp.experiment_dir, layout.TRACKING_STORE, "mlflow.db")


def _artifact_location(uri: str) -> Optional[str]:
    """Artifacts beside a SQLite store (MLflow's default is ./mlruns of whatever the cwd is)."""
    if uri.startswith("sqlite:///"):
        return "file://" + os.path.join(os.path.dirname(os.path.abspath(uri[len("sqlite:///"):])), "artifacts")
    return None


#: The stage whose trials a stage folder holds (stage_table.stage_of_folder, which imports the
#: stages, which import this: registered by the pipeline package, as `register_check` is).
_STAGE_OF: List[Callable[[str], Optional[str]]] = [lambda folder: None]


def register_stage_names(stage_of: Callable[[str], Optional[str]]) -> None:
    _STAGE_OF[0] = stage_of


_LEDGERS: Dict[tuple, Any] = {}
_PARENTS: Dict[tuple, str] = {}


def _ledger(exp: ExperimentConfig):
    from salas_ray.tune_io.tracking import MLflowLedger

    uri = mlflow_uri(exp)
    name = exp.tracking.mlflow.experiment or exp.name
    if (uri, name) not in _LEDGERS:
        if uri.startswith("sqlite:///"):
            os.makedirs(os.path.dirname(os.path.abspath(uri[len("sqlite:///"):])), exist_ok=True)
        try:
            _LEDGERS[(uri, name)] = MLflowLedger.open(uri, name, _artifact_location(uri))
        except Exception as err:  # noqa: BLE001 (MLflow raises many kinds; all mean "cannot use this store")
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ConfigError(f"tracking.mlflow.tracking_uri {uri!r}: MLflow cannot open it ({first[:300]}); "
                              "a local store is sqlite:///PATH/mlflow.db, a server http(s)://HOST:PORT") from None
    return _LEDGERS[(uri, name)]


def experiment_key(exp: ExperimentConfig) -> str:
    """The experiment's id in trackers: made once, kept in the folder."""
    path = os.path.join(exp.experiment_dir, layout.TRACKING_KEY)
    if os.path.isfile(path):
        with open(path) as f:
            return str(json.load(f)["key"])
    key = uuid.uuid4().hex
    os.makedirs(exp.experiment_dir, exist_ok=True)
    write_json(path, {"key": key, "why": "this experiment's id in MLflow / W&B (salas_ray.pipeline.tracking)"})
    return key


def parent_run_id(exp: ExperimentConfig) -> str:
    """The experiment's parent run, found by its key or made."""
    ledger = _ledger(exp)
    key = experiment_key(exp)
    if (id(ledger), key) not in _PARENTS:
        run, _ = ledger.ensure_run(key, exp.name, {"experiment": exp.name, "kind": "experiment",
                                                   "experiment_dir": exp.experiment_dir})
        _PARENTS[(id(ledger), key)] = run.info.run_id
    return _PARENTS[(id(ledger), key)]


def trial_tags(exp: ExperimentConfig, folder: str, trial_name: str, config: Dict[str, Any]) -> Dict[str, str]:
    """A trial run's tags: experiment, stage (and its folder), agent, latent dim (latent agents
    only), seed, and the fine-tuning source where there is one."""
    parsed = layout.parse_trial_name(trial_name)
    agent = parsed.agent if parsed else layout.agent_of(config)
    seed = parsed.seed if parsed else config.get("seed")
    tags = {"experiment": exp.name, "stage": _STAGE_OF[0](folder) or folder, "stage_folder": folder,
            "agent": agent, "seed": str(seed), "kind": "trial"}
    dim = layout.agent_dim(agent)
    if dim is not None:
        tags["latent_dim"] = str(dim)
    if parsed and parsed.source is not None:
        tags["finetune_source"] = parsed.source
    return tags


def trial_callbacks(exp: ExperimentConfig, folder: str) -> List[Any]:
    """The Tune callbacks that track the trials of stage folder `folder` ([] with tracking off)."""
    from salas_ray.tune_io.tracking import resumable_mlflow_callback, resumable_wandb_callback, trial_folder_name

    def tags_for(trial) -> Dict[str, str]:
        return trial_tags(exp, folder, trial_folder_name(trial), trial.config)

    callbacks: List[Any] = []
    if exp.tracking.mlflow is not None:
        uri = mlflow_uri(exp)
        callbacks.append(resumable_mlflow_callback(
            uri, experiment_name=exp.tracking.mlflow.experiment or exp.name,
            key_prefix=f"{experiment_key(exp)}/{folder}", metrics=TRIAL_METRICS, step=EVAL_STEP, tags_for=tags_for,
            parent_run_id=parent_run_id(exp), artifact_location=_artifact_location(uri)))
    if exp.tracking.wandb is not None:  # no parent run in W&B: the experiment is the runs' group
        callbacks.append(resumable_wandb_callback(
            project=exp.tracking.wandb.project or exp.name, key_prefix=f"{experiment_key(exp)}/{folder}",
            metrics=TRIAL_METRICS, step=EVAL_STEP, group=exp.name, mode=exp.tracking.wandb.mode, tags_for=tags_for))
    return callbacks


def _points(record) -> List[tuple]:
    return [(int(s), {EVAL_RETURN: float(r), EVAL_STEP: float(s)}) for s, r in zip(record.steps, record.returns)]


def stage_done(exp: ExperimentConfig) -> None:
    """Bring the tracker up to date with the folder: every trial on disk has its run with its
    whole eval curve (what live logging missed, or what ran with tracking off), and the parent
    run has the headline numbers and artifacts written so far."""
    if exp.tracking.mlflow is None:
        return
    from salas_ray.tune_io.tracking import sync_run_from_points
    from salas_ray.tune_io.trial_folders import read_trials

    ledger, key, parent = _ledger(exp), experiment_key(exp), parent_run_id(exp)
    for folder in layout.trial_folders(exp.experiment_dir):
        if _STAGE_OF[0](folder) is None:
            continue
        for record in read_trials(os.path.join(exp.experiment_dir, folder)):
            if not len(record.steps):
                continue
            sync_run_from_points(ledger, f"{key}/{folder}/{record.name}", record.name, _points(record),
                                 tags=trial_tags(exp, folder, record.name, record.params), params=record.params,
                                 parent_run_id=parent, failed=record.error)
    _sync_parent(exp, ledger, parent)


def _sync_parent(exp: ExperimentConfig, ledger, run_id: str) -> None:
    """k~*, beta, t_native and t per dim (metrics, each logged once; an infinite t is left out
    and shows as null in the `t` tag), and the artifacts that exist now (re-logging one replaces it)."""
    from mlflow.entities import Metric, RunTag

    def read(name: str) -> Optional[Dict[str, Any]]:
        path = os.path.join(exp.experiment_dir, name)
        if not os.path.isfile(path):
            return None
        with open(path) as f:
            return json.load(f)

    metrics: Dict[str, float] = {}
    tags: Dict[str, str] = {}
    threshold, search = read(layout.THRESHOLD), read(layout.SEARCH)
    if threshold:
        for name in ("beta", "t_native"):
            if isinstance(threshold.get(name), (int, float)):
                metrics[name] = float(threshold[name])
    if search:
        if search.get("k_star") is not None:
            metrics["k_star"] = float(search["k_star"])
        for dim, t in (search.get("t") or {}).items():
            if isinstance(t, (int, float)) and math.isfinite(t):
                metrics[f"t/latent{dim}"] = float(t)
        tags.update({"k_star": json.dumps(search.get("k_star")), "search_status": str(search.get("status")),
                     "t": json.dumps(search.get("t"))})
    have = ledger.client.get_run(run_id).data.metrics
    new = [Metric(k, v, 0, 0) for k, v in metrics.items() if k not in have]
    tag_rows = [RunTag(k, v) for k, v in tags.items()]
    if new or tag_rows:
        ledger.client.log_batch(run_id, metrics=new, tags=tag_rows)
    for name in (layout.THRESHOLD, layout.SEARCH, layout.REPORT, layout.SUMMARY,
                 os.path.join(layout.SEARCH_TRIALS, layout.SEARCH_LOG)):
        path = os.path.join(exp.experiment_dir, name)
        if os.path.isfile(path):
            ledger.client.log_artifact(run_id, path, artifact_path=os.path.dirname(name) or None)
    figures = os.path.join(exp.experiment_dir, layout.FIGURES)
    if os.path.isdir(figures) and os.listdir(figures):
        ledger.client.log_artifacts(run_id, figures, artifact_path=layout.FIGURES)


def finish(exp: ExperimentConfig, failed: bool = False) -> None:
    """The parent run ended: FINISHED when every stage asked for is done, FAILED when one failed
    (a rerun marks it running again)."""
    if exp.tracking.mlflow is None:
        return
    _ledger(exp).finish(parent_run_id(exp), failed)


def start(exp: ExperimentConfig) -> None:
    """A run of the pipeline began: its parent run found again (marked running) or made."""
    if exp.tracking.mlflow is not None:
        _PARENTS.pop((id(_ledger(exp)), experiment_key(exp)), None)  # found (and reopened) anew
        parent_run_id(exp)
