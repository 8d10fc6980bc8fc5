"""Tune's trial folders, read back: what each trial reported, its checkpoint, whether it failed.

A light reader of Tune's standard layout (params.json, result.json, checkpoint_*, the
experiment state file) instead of `tune.ExperimentAnalysis`, which needs a running Ray
(`ray.init`) before it reads anything: measured on a 5-trial stage folder here, 0.03 s for
this reader vs 4.9 s for ray.init plus 5.1 s for ExperimentAnalysis. `salas status`, the
report and the notebooks read experiments without starting Ray. Works on a running stage too:
a half-written last line of result.json is skipped.

A result.json line can also be lost for good (a full disk, a machine crash before the OS wrote
it): `read_trial` never turns that into a curve that silently lacks a point. A row that the
restored trial reported again is just skipped (one log line); a row the trial's newest
checkpoint holds (its manifest keeps the result it was saved with) is taken from there (one log
line); any other lost iteration makes the record `damage`d, which the pipeline refuses.
"""

from __future__ import annotations

import glob
import json
import logging
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Set, Tuple

import numpy as np

from salas_ray.reporting import eval_points
from salas_ray.tune_io.checkpoint_manifest import checkpoint_result, is_whole

logger = logging.getLogger(__name__)
_SAID: Set[Tuple[str, str]] = set()  # (file, what) already logged by this process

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
    damage: Optional[str] = None  # why its curve cannot be trusted (result.json rows lost for good)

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
    result_file = os.path.join(trial_dir, "result.json")
    rows, corrupt = read_result_rows(result_file)
    checkpoint = latest_checkpoint(trial_dir)
    params = read_params(trial_dir)
    if not params and rows:  # params.json not written yet: Tune copies the config into every row
        params = rows[-1].get("config") or {}
    # A trial starts at iteration 1, unless it continues another run's checkpoint (TD3's restore_from)
    first = None if params.get("restore_from") else 1
    rows, damage = _account_for_lost_rows(result_file, rows, corrupt, checkpoint, first)
    seeds = [row["config"].get("seed") for row in rows if isinstance(row.get("config"), dict)]
    seed = next((s for s in reversed(seeds) if s is not None), params.get("seed"))
    points = eval_points(rows)
    return TrialRecord(
        name=os.path.basename(trial_dir), seed=int(seed) if seed is not None else -1, path=trial_dir,
        checkpoint=checkpoint, steps=np.asarray([p[0] for p in points]),
        returns=np.asarray([p[1] for p in points]), error=trial_errored(trial_dir, states), params=params,
        iterations=[p[2] for p in points], times=[p[3] for p in points], damage=damage)


def read_result_rows(path: str) -> Tuple[List[Dict[str, Any]], List[int]]:
    """A result.json's rows, and the numbers (1-based) of its corrupt lines: lines that are not
    a JSON object, except a last line without its newline (a row still being written)."""
    rows: List[Dict[str, Any]] = []
    corrupt: List[int] = []
    if not os.path.isfile(path):
        return rows, corrupt
    with open(path, "rb") as f:
        lines = f.read().decode("utf-8", errors="replace").split("\n")
    for number, line in enumerate(lines, start=1):
        line = line.strip()
        if not line:
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if isinstance(row, dict):
            rows.append(row)
            continue
        if number < len(lines):  # the last piece has no newline after it: still being written
            corrupt.append(number)
            glued = _row_glued_after(line)
            if glued is not None:
                rows.append(glued)
    return rows, corrupt


def _row_glued_after(line: str) -> Optional[Dict[str, Any]]:
    """The whole row at the end of a corrupt line, if there is one: a writer killed mid-row
    leaves it without its newline, and Tune appends the restored trial's next row to it."""
    decoder = json.JSONDecoder()
    start = line.find("{", 1)
    while start != -1:
        try:
            row, end = decoder.raw_decode(line, start)
        except ValueError:
            row, end = None, -1
        if end == len(line) and isinstance(row, dict):
            return row
        start = line.find("{", start + 1)
    return None


def _account_for_lost_rows(path: str, rows: List[Dict[str, Any]], corrupt: List[int],
                           checkpoint: Optional[str], first: Optional[int] = 1) -> Tuple[List[Dict[str, Any]], Optional[str]]:
    """`rows` with the row of the newest checkpoint's iteration put back where result.json lost
    it, and why the rest cannot be trusted (None: every iteration from `first` on is there;
    `first=None`: from the first row's on, for a trial that continues another run). Each repair
    is logged once."""
    iterations = {row["training_iteration"] for row in rows if isinstance(row.get("training_iteration"), int)}
    held = _unflatten(checkpoint_result(checkpoint)) if checkpoint else {}
    held_iteration = held.get("training_iteration")
    if isinstance(held_iteration, (int, float)) and int(held_iteration) not in iterations:
        held["training_iteration"] = int(held_iteration)
        rows = sorted(rows + [held], key=lambda row: row.get("training_iteration") or 0)
        iterations.add(int(held_iteration))
        _say(path, f"the row of iteration {int(held_iteration)} is not in {path}; it is taken from the manifest "
                   f"of {os.path.basename(checkpoint)}, which holds the result it was saved with")
    lost = []
    if iterations:
        start = min(iterations) if first is None else min(first, min(iterations))
        lost = sorted(set(range(start, max(iterations) + 1)) - iterations)
    if corrupt and not lost:
        _say(path, f"skipped corrupt line(s) {_listed(corrupt)} of {path}: the trial reported those "
                   "iterations again after a restore")
    if not lost:
        return rows, None
    where = f" (corrupt line(s) {_listed(corrupt)})" if corrupt else ""
    return rows, (f"{path} lacks the results of iteration(s) {_listed(lost)}{where}, and neither a later row "
                  "nor a checkpoint holds them again")


def _listed(values: List[int]) -> str:
    return ", ".join(str(v) for v in values[:10]) + (f" and {len(values) - 10} more" if len(values) > 10 else "")


def _unflatten(flat: Dict[str, float]) -> Dict[str, Any]:
    """{"a/b": 1} -> {"a": {"b": 1}}: a manifest's result back in result.json's shape."""
    out: Dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split("/")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            node[leaf] = value
    return out


def _say(path: str, message: str) -> None:
    if (path, message) not in _SAID:
        _SAID.add((path, message))
        logger.warning("%s", message)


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
    """{trial folder: {"status", "num_failures", "trial_id"}} from Tune's newest experiment state file.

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
                                                    "num_failures": int(runtime.get("num_failures", 0)),
                                                    "trial_id": trial.get("trial_id")}
        return states
    except (OSError, ValueError, TypeError):  # mid-write or another Tune version: fall back
        return {}
