"""An experiment folder as tidy pandas tables, read from Tune's own files and the stages' JSON.

Every Tune stage folder under the experiment (``native_source``, ``search``, ``target_*``,
``finetune_*``, ...) holds one folder per trial with ``params.json`` and ``result.json`` (one
JSON line per training iteration). The experiment may still be running: a result.json may end in
a half-written line, a trial may have no evaluation or no checkpoint yet, and any of the stage
artifacts may be missing (their loaders then return None).

The evaluation points are read exactly as ``salas_ray.pipeline.trials.read_trials`` reads them
(the same keys, the same rule: a point counts only if its env step is past the previous one), so
the curves here are the curves the threshold stage and the search decided on. It is not called
directly because it raises on a torn last line, which a live experiment can have.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterator, Sequence
from typing import Any

import pandas as pd
import yaml

from salas_ray.pipeline.trials import latest_checkpoint, trial_errored, trial_states
from salas_ray.reporting import eval_points, read_json_lines  # noqa: F401 (part of this module's API)

# One row per (trial, evaluation point).
COLUMNS = ["stage", "env", "agent", "latent_dim", "seed", "trial", "source_trial", "physics",
           "env_steps", "eval_return", "iteration", "time_s"]
# One row per trial.
TRIAL_COLUMNS = ["stage", "env", "agent", "latent_dim", "seed", "trial", "source_trial", "physics",
                 "n_evals", "last_step", "final_return", "checkpoint", "error", "init_weights_from", "path"]

NOT_STAGES = {"figures"}  # folders of an experiment that never hold trials
# Stage folders whose trials continue another stage's trials of the same name (the pipeline's
# latent-k~* search agents trained on to their full budget): their points join those curves.
CONTINUES = {"latent_source_full": "search"}

_NAME = re.compile(
    r"^(?P<kind>finetune_native|finetune_latent(?P<fdim>\d+)|native_plus_mu|native|latent(?P<dim>\d+))"
    r"(?:_from(?P<src>.+?))?_seed(?P<seed>-?\d+)(?:_.*)?$"
)


# ---- agents ------------------------------------------------------------------------------

def normalize_agent(name: str) -> str:
    """One spelling per agent: ``native_plus_mu`` -> ``native+mu``, ``finetune_latent3`` -> ``finetune-latent3``."""
    name = str(name)
    if name in ("native_plus_mu", "native+mu", "native-plus-mu"):
        return "native+mu"
    for prefix in ("finetune_", "finetune-"):
        if name.startswith(prefix):
            return "finetune-" + name[len(prefix):]
    return name


def agent_dim(agent: str) -> int | None:
    """The latent dim in an agent's name (``latent3``, ``finetune-latent3``), None for native agents."""
    match = re.search(r"latent(\d+)$", agent)
    return int(match.group(1)) if match else None


def agent_order(agents: Sequence[str]) -> list[str]:
    """native, latent dims ascending, native+mu, fine-tuned: the order of legends and tables."""

    def key(agent: str):
        dim = agent_dim(agent)
        rank = {"native": 0, "native+mu": 2, "finetune-native": 3}.get(agent)
        if rank is None:
            rank = 4 if agent.startswith("finetune-") else (1 if dim is not None else 5)
        return rank, dim or 0, agent

    return sorted(set(agents), key=key)


def describe_trial(name: str, params: dict[str, Any] | None, stage: str) -> dict[str, Any]:
    """agent, latent_dim, seed, source_trial, physics, env of a trial: from params.json, else its name."""
    params = params or {}
    parsed = _NAME.match(name)
    latent = params.get("latent_action_space")
    init_from = params.get("init_weights_from")
    finetune = bool(init_from) or stage.startswith("finetune") or (parsed and parsed["kind"].startswith("finetune"))
    if isinstance(latent, dict) and latent.get("kind") == "native_plus_mu":
        agent, dim = "native+mu", None
    elif isinstance(latent, dict) and latent.get("dim") is not None:
        dim = int(latent["dim"])
        agent = f"latent{dim}"
    elif params:
        agent, dim = "native", None
    elif parsed:  # no params.json yet: the folder name says what it is
        agent = normalize_agent(parsed["kind"]).removeprefix("finetune-")
        dim = agent_dim(agent)
    else:
        agent, dim = "unknown", None
    if finetune and not agent.startswith("finetune-"):
        agent = "finetune-" + agent
    seed = params.get("seed")
    if seed is None and parsed:
        seed = int(parsed["seed"])
    # the source agent's trial folder (native_seed3); the name only has its label (the seed)
    source = _trial_of_checkpoint(str(init_from)) if init_from else None
    if source is None and parsed and parsed["src"]:
        source = parsed["src"]
    physics = (params.get("env_config") or {}).get("physics")
    if isinstance(physics, dict):
        physics = "fixed"
    if physics is None:
        physics = "target" if stage.startswith(("target", "finetune")) else "source"
    return {"agent": agent, "latent_dim": dim, "seed": None if seed is None else int(seed),
            "source_trial": source, "physics": str(physics), "env": params.get("env"),
            "init_weights_from": init_from}


def _trial_of_checkpoint(path: str) -> str:
    """``.../native_source/native_seed3/checkpoint_000001`` -> ``native_seed3``."""
    parts = [p for p in os.path.normpath(path).split(os.sep) if p]
    for part in reversed(parts):
        if not part.startswith("checkpoint_"):
            return part
    return path


# ---- Tune files --------------------------------------------------------------------------

def trial_folders(experiment_dir: str) -> Iterator[tuple[str, str, str]]:
    """(stage, trial, path) of every trial folder of every Tune stage folder, in name order."""
    if not os.path.isdir(experiment_dir):
        return
    for stage in sorted(os.listdir(experiment_dir)):
        stage_dir = os.path.join(experiment_dir, stage)
        if stage in NOT_STAGES or stage.startswith(".") or not os.path.isdir(stage_dir):
            continue
        for trial in sorted(os.listdir(stage_dir)):
            path = os.path.join(stage_dir, trial)
            if os.path.isdir(path) and (os.path.isfile(os.path.join(path, "params.json"))
                                        or os.path.isfile(os.path.join(path, "result.json"))):
                yield stage, trial, path


def _read_params(trial_dir: str) -> dict[str, Any] | None:
    try:
        with open(os.path.join(trial_dir, "params.json")) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):  # not written yet, or being written
        return None


def _read_trial(stage: str, trial: str, path: str, default_env: str | None):
    rows = read_json_lines(os.path.join(path, "result.json"))
    params = _read_params(path)
    if params is None and rows:
        params = rows[-1].get("config") or None  # Tune copies the trial config into every result row
    info = describe_trial(trial, params, stage)
    if info["seed"] is None:
        seeds = [r.get("config", {}).get("seed") for r in rows if isinstance(r.get("config"), dict)]
        info["seed"] = next((int(s) for s in reversed(seeds) if s is not None), None)
    info["env"] = info["env"] or default_env
    return info, eval_points(rows)


def _experiment_env(experiment_dir: str) -> str | None:
    config = load_config(experiment_dir)
    return config.get("env") if config else None


def _frame(records: list[dict[str, Any]], columns: list[str]) -> pd.DataFrame:
    frame = pd.DataFrame.from_records(records, columns=columns)
    frame["latent_dim"] = frame["latent_dim"].astype("Int64")
    frame["seed"] = frame["seed"].astype("Int64")
    for column in ("stage", "env", "agent", "trial", "source_trial", "physics", "checkpoint", "init_weights_from"):
        if column in frame:  # object columns: None where absent (pandas would say NaN)
            frame[column] = frame[column].astype("object").where(frame[column].notna(), None)
    return frame


def load(experiment_dir: str, stages: Sequence[str] | None = None) -> pd.DataFrame:
    """The long table: one row per (trial, evaluation point) of every stage (columns: COLUMNS).

    agent is native, latent{k}, native+mu, finetune-native or finetune-latent{k}; latent_dim is k
    for the latent agents and NA otherwise (native+mu is W = I, not a PCA space); physics is the
    trial's env_config mode (source, target, or fixed); source_trial names the source agent a
    fine-tuned trial started from. Trials without an evaluation yet have no row here;
    ``load_trials`` lists them. A continued trial's points (``CONTINUES``) are rows of the stage
    and trial it continues, so a search agent's curve runs to its full budget.
    """
    default_env = _experiment_env(experiment_dir)
    records = []
    for stage, trial, path in trial_folders(experiment_dir):
        if stages is not None and CONTINUES.get(stage, stage) not in stages:
            continue
        info, points = _read_trial(stage, trial, path, default_env)
        for step, value, iteration, time_s in points:
            records.append({"stage": CONTINUES.get(stage, stage), "env": info["env"], "agent": info["agent"],
                            "latent_dim": info["latent_dim"], "seed": info["seed"], "trial": trial,
                            "source_trial": info["source_trial"], "physics": info["physics"],
                            "env_steps": step, "eval_return": value, "iteration": iteration, "time_s": time_s})
    frame = _frame(records, COLUMNS)
    frame["env_steps"] = frame["env_steps"].astype("int64")
    frame["eval_return"] = frame["eval_return"].astype(float)
    frame["iteration"] = frame["iteration"].astype("Int64")
    frame["time_s"] = frame["time_s"].astype(float)
    return frame


def load_trials(experiment_dir: str, stages: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per trial (columns: TRIAL_COLUMNS), with or without evaluations and checkpoints."""
    default_env = _experiment_env(experiment_dir)
    records = []
    states: dict = {}
    for stage, trial, path in trial_folders(experiment_dir):
        if stages is not None and stage not in stages:
            continue
        info, points = _read_trial(stage, trial, path, default_env)
        stage_dir = os.path.dirname(path)
        if stage_dir not in states:
            states[stage_dir] = trial_states(stage_dir)
        records.append({**info, "stage": stage, "trial": trial, "n_evals": len(points),
                        "last_step": points[-1][0] if points else None,
                        "final_return": points[-1][1] if points else math.nan,
                        "checkpoint": latest_checkpoint(path),
                        "error": trial_errored(path, states[stage_dir]), "path": path})
    frame = _frame(records, TRIAL_COLUMNS)
    frame["n_evals"] = frame["n_evals"].astype(int)
    frame["last_step"] = frame["last_step"].astype("Int64")
    frame["final_return"] = frame["final_return"].astype(float)
    frame["error"] = frame["error"].astype(bool)
    return frame


# ---- stage artifacts ---------------------------------------------------------------------

def _json(path: str) -> dict[str, Any] | None:
    """A JSON artifact (strict JSON; older ones with Infinity also read), or None while absent."""
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def load_config(experiment_dir: str) -> dict[str, Any] | None:
    """The frozen, resolved ExperimentConfig (config.yaml) as a dict."""
    path = os.path.join(experiment_dir, "config.yaml")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return yaml.safe_load(f)


def load_summary(experiment_dir: str) -> dict[str, Any] | None:
    """summary.json: {"stages": {stage: {"done", "wall_s_total", "last_run_wall_s"}}}."""
    return _json(os.path.join(experiment_dir, "summary.json"))


def load_random_baseline(experiment_dir: str) -> dict[str, Any] | None:
    return _json(os.path.join(experiment_dir, "random_baseline.json"))


def load_threshold(experiment_dir: str) -> dict[str, Any] | None:
    """threshold.json: beta, r_random, r_native, t_native (null in the file, i.e. never reached,
    becomes inf), the median curve."""
    th = _json(os.path.join(experiment_dir, "threshold.json"))
    if th is not None and th.get("t_native", 0) is None:
        th["t_native"] = math.inf
    return th


def load_search(experiment_dir: str) -> dict[str, Any] | None:
    """search.json with t as {int dim: float} (None in the file, i.e. never reached, becomes inf)."""
    search = _json(os.path.join(experiment_dir, "search.json"))
    if search is not None:
        search["t"] = {int(d): (math.inf if t is None else float(t)) for d, t in (search.get("t") or {}).items()}
    return search


def load_search_log(experiment_dir: str) -> list[dict[str, Any]] | None:
    """The searcher's JSON-lines log (events suggested, step, done, ...); None if absent."""
    search = _json(os.path.join(experiment_dir, "search.json")) or {}
    path = os.path.join(experiment_dir, search.get("search_log") or os.path.join("search", "search_log.jsonl"))
    if not os.path.isfile(path):
        return None
    return read_json_lines(path)


def search_steps(log: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """The decided steps of a search log, in order: step, lo, hi, dim, t (inf: never), decision, seeds."""
    steps: dict[Any, dict[str, Any]] = {}
    for row in log or ():
        if row.get("event") != "step":
            continue
        t = row.get("t")
        # keyed by step number: a step re-decided after a restore replaces the earlier line
        steps[row.get("step")] = {
            "step": row.get("step"), "lo": row.get("lo"), "hi": row.get("hi"), "dim": row.get("dim"),
            "t": math.inf if t is None else float(t), "decision": row.get("decision"),
            "decided_early": row.get("decided_early"), "seeds_finished": _count(row.get("seeds_finished")),
            "seeds_failed": _count(row.get("seeds_failed"))}
    frame = pd.DataFrame.from_records(list(steps.values()), columns=[
        "step", "lo", "hi", "dim", "t", "decision", "decided_early", "seeds_finished", "seeds_failed"])
    return frame.astype({"t": float})


def _count(value) -> int | None:
    if value is None:
        return None
    return len(value) if isinstance(value, (list, tuple, dict)) else int(value)


def load_target(experiment_dir: str) -> dict[str, Any] | None:
    """target.json: {"k_star", "experiments": {stage: {"agent", "trials", "final_returns", "errored"}}}."""
    target = _json(os.path.join(experiment_dir, "target.json"))
    if target is not None:
        for info in (target.get("experiments") or {}).values():
            if "agent" in info:
                info["agent"] = normalize_agent(info["agent"])
    return target


def load_sweeps_meta(experiment_dir: str) -> dict[str, Any] | None:
    """sweeps.json: {"params": {name: {"values", "low", "high", "default"}}, "episodes", "agents"}."""
    return _json(os.path.join(experiment_dir, "sweeps.json"))


def load_sweeps(experiment_dir: str) -> pd.DataFrame | None:
    """sweeps.csv, one row per evaluated episode (stage, agent, trial, seed, param, value, episode,
    return, physics.<name>...); agents spelt as in ``load``. None while the sweeps have not run."""
    path = os.path.join(experiment_dir, "sweeps.csv")
    if not os.path.isfile(path):
        return None
    frame = pd.read_csv(path)
    if "agent" in frame:
        frame["agent"] = frame["agent"].map(normalize_agent)
    if "return" in frame:
        frame["return"] = frame["return"].astype(float)
    return frame
