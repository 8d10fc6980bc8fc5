"""Tune's trial folders, read back: what each trial reported, its checkpoint, whether it failed.

A light reader of Tune's standard layout (params.json, result.json, checkpoint_*, the
experiment state file) instead of `tune.ExperimentAnalysis`, which needs a running Ray
(`ray.init`) before it reads anything: measured on a 5-trial stage folder here, 0.03 s for
this reader vs 4.9 s for ray.init plus 5.1 s for ExperimentAnalysis. `salas status`, the
report and the notebooks read experiments without starting Ray. Works on a running stage too:
a half-written last line of result.json is skipped.
"""

from __future__ import annotations

import glob
import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

from salas_ray.reporting import eval_points, read_json_lines
from salas_ray.tune_io.checkpoint_manifest import is_whole

TRIAL_FILES = ("result.json", "params.json", "error.txt")


@dataclass
class TrialRecord:
    """One trial of a stage folder as it is on disk (finished, running or failed)."""

    name: str
    seed: int  # -1 when not known yet
    path: str
    checkpoint: Optional[str]
    steps: np.ndarray  # env steps at each evaluation
    returns: np.ndarray  # mean deterministic return at each evaluation
    error: bool
    params: Dict[str, Any] = field(default_factory=dict)  # the trial's config (params.json)
    iterations: List[Optional[int]] = field(default_factory=list)  # training iteration of each evaluation
    times: List[Optional[float]] = field(default_factory=list)  # wall seconds at each evaluation

    @property
    def final_return(self) -> float:
        return float(self.returns[-1]) if len(self.returns) else float("nan")

    @property
    def curve(self) -> Dict[float, float]:
        """{env step: eval return}, the form search.decision's median curves take."""
        return dict(zip(self.steps.tolist(), self.returns.tolist()))


def read_trials(stage_path: str) -> List[TrialRecord]:
    """Every trial of a stage folder, in name order."""
    if not os.path.isdir(stage_path):
        return []
    states = trial_states(stage_path)
    return [read_trial(os.path.join(stage_path, name), states) for name in sorted(os.listdir(stage_path))
            if any(os.path.isfile(os.path.join(stage_path, name, f)) for f in TRIAL_FILES)]


def read_trial(trial_dir: str, states: Dict[str, Dict[str, Any]]) -> TrialRecord:
    rows = read_json_lines(os.path.join(trial_dir, "result.json"))
    params = read_params(trial_dir)
    if not params and rows:  # params.json not written yet: Tune copies the config into every row
        params = rows[-1].get("config") or {}
    seeds = [row["config"].get("seed") for row in rows if isinstance(row.get("config"), dict)]
    seed = next((s for s in reversed(seeds) if s is not None), params.get("seed"))
    points = eval_points(rows)
    return TrialRecord(
        name=os.path.basename(trial_dir), seed=int(seed) if seed is not None else -1, path=trial_dir,
        checkpoint=latest_checkpoint(trial_dir), steps=np.asarray([p[0] for p in points]),
        returns=np.asarray([p[1] for p in points]), error=trial_errored(trial_dir, states), params=params,
        iterations=[p[2] for p in points], times=[p[3] for p in points])


def read_params(trial_dir: str) -> Dict[str, Any]:
    """A trial's params.json ({} while it is not written yet, or being written)."""
    try:
        with open(os.path.join(trial_dir, "params.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def trial_errored(trial_dir: str, states: Dict[str, Dict[str, Any]]) -> bool:
    """Whether a trial ended in error, given its stage's `trial_states`.

    Tune leaves error.txt behind after a failed attempt even when a retry (FailureConfig)
    then finishes the trial: its state file has the last word; error.txt only without one.
    """
    state = states.get(os.path.basename(trial_dir))
    if state is not None:
        return state["status"] == "ERROR"
    return os.path.isfile(os.path.join(trial_dir, "error.txt"))


def latest_checkpoint(trial_dir: str) -> Optional[str]:
    """A trial folder's newest whole checkpoint_* folder (`checkpoint_manifest.is_whole`: not one
    whose copy to storage was cut short), if any."""
    checkpoints = sorted(d for d in os.listdir(trial_dir) if d.startswith("checkpoint_"))
    whole = [d for d in checkpoints if is_whole(os.path.join(trial_dir, d))]
    return os.path.join(trial_dir, whole[-1]) if whole else None


def trial_states(stage_path: str) -> Dict[str, Dict[str, Any]]:
    """{trial folder: {"status", "num_failures"}} from Tune's newest experiment state file.

    Newest by the time in its name, as Tune picks it (`_find_newest_experiment_checkpoint`): a
    resumed experiment's folder also holds the earlier run's file, which Tune copies in again
    (newer by mtime) when it syncs its driver folder at the end."""
    files = sorted(glob.glob(os.path.join(stage_path, "experiment_state-*.json")))
    if not files:
        return {}
    try:
        with open(files[-1]) as f:
            data = json.load(f)
        states = {}
        for trial_json, runtime_json in data.get("trial_data", []):
            trial, runtime = json.loads(trial_json), json.loads(runtime_json)
            states[trial.get("relative_logdir")] = {"status": trial.get("status"),
                                                    "num_failures": int(runtime.get("num_failures", 0))}
        return states
    except (OSError, ValueError, TypeError):  # mid-write or another Tune version: fall back
        return {}
