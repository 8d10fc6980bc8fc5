"""Experiment folders that moved between a kill and a resume: re-rooting the paths they name.

Tune itself resumes a moved experiment (it re-roots its trials' storage on restore), but what
SALAS puts in a trial's config are absolute paths: the latent spaces a latent agent acts
through, the checkpoint a fine-tuning run starts from or a continued run restores. Tune checks
every restored trial's config (TD3Config.validate builds its action map) before anything of
ours could run, so the paths are re-rooted in Tune's saved state itself, before `Tuner.restore`
reads it: every SALAS Tune experiment records where it was made (`record_location`), and the
resuming driver calls `relocate_tune_experiment` first (`tune_io.experiment` does both). A path
is re-rooted only where the moved file exists, so inputs outside the experiment folder (a shared
latent_spaces.npz elsewhere) stay. One rule answers every form of the question "where is this
file now": `relocate_path`, given the roots that moved (`moved_roots`).
"""

from __future__ import annotations

import glob
import json
import logging
import os
from pathlib import PurePath
from typing import Any, List, Tuple

from salas_ray.atomic import write_atomically, write_json

logger = logging.getLogger(__name__)

#: In every SALAS Tune experiment folder: the folders it has been run from, oldest first.
LOCATION = ".salas_location.json"
Moves = List[Tuple[str, str]]


def moved_roots(old_dir: str, new_dir: str) -> Tuple[str, str]:
    """The outermost folders that moved when `old_dir` became `new_dir`: both without their
    common trailing names (/a/exp/search -> /b/exp/search: /a -> /b; a renamed experiment
    /a/exp/search -> /b/exp2/search: /a/exp -> /b/exp2)."""
    old, new = PurePath(os.path.abspath(old_dir)).parts, PurePath(os.path.abspath(new_dir)).parts
    common = 0
    while common < min(len(old), len(new)) - 1 and old[-1 - common] == new[-1 - common]:
        common += 1
    return str(PurePath(*old[:len(old) - common])), str(PurePath(*new[:len(new) - common]))


def relocate_path(path: str, old_root: str, new_root: str, must_exist: bool = True) -> str:
    """`path` re-rooted from `old_root` to `new_root` when it lies inside `old_root` (and, with
    `must_exist`, the re-rooted file exists); else `path` unchanged."""
    if not isinstance(path, str) or not os.path.isabs(path) or old_root == new_root:
        return path
    inside = os.path.relpath(path, old_root)
    if inside == os.pardir or inside.startswith(os.pardir + os.sep):
        return path
    moved = os.path.normpath(os.path.join(new_root, inside))
    return moved if not must_exist or os.path.exists(moved) else path


def relocate_tree(value: Any, moves: Moves) -> Tuple[Any, bool]:
    """`value` (a trial config: dicts, lists, strings; anything else kept as it is) with every
    path re-rooted by `moves`, and whether any was."""
    if isinstance(value, dict):
        items = [(k, *relocate_tree(v, moves)) for k, v in value.items()]
        return ({k: v for k, v, _ in items}, True) if any(c for _, _, c in items) else (value, False)
    if isinstance(value, list):
        items = [relocate_tree(v, moves) for v in value]
        return ([v for v, _ in items], True) if any(c for _, c in items) else (value, False)
    if isinstance(value, str):
        for old_root, new_root in moves:
            moved = relocate_path(value, old_root, new_root)
            if moved != value:
                return moved, True
    return value, False


def _write_tune_state(path: str, data: Any) -> None:
    """Tune's own JSON back as Tune wrote it (not strict: its values are left exactly as they were)."""
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f)

    write_atomically(path, write, suffix=".json")


def _places(tune_dir: str) -> List[str]:
    try:
        with open(os.path.join(tune_dir, LOCATION)) as f:
            return list(json.load(f)["places"])
    except (OSError, ValueError, KeyError):
        return []


def record_location(tune_dir: str) -> None:
    """Note where a new Tune experiment is made (its folder is created if need be)."""
    tune_dir = os.path.abspath(tune_dir)
    if not _places(tune_dir):
        os.makedirs(tune_dir, exist_ok=True)
        write_json(os.path.join(tune_dir, LOCATION), {"places": [tune_dir]})


def relocate_tune_experiment(tune_dir: str) -> Moves:
    """Before `Tuner.restore(tune_dir)`: if the experiment was made (or last run) elsewhere,
    re-root the paths in its saved trials (every experiment_state-*.json) and note the new place.
    Returns the (old root, new root) moves applied (none if it has not moved)."""
    here = os.path.abspath(tune_dir)
    places = _places(here)
    if not places or places[-1] == here:
        return []
    moves = [moved_roots(place, here) for place in places if place != here]
    for state_file in glob.glob(os.path.join(here, "experiment_state-*.json")):
        with open(state_file) as f:
            state = json.load(f)
        changed = False
        for entry in state.get("trial_data", []):
            trial, moved = relocate_tree(json.loads(entry[0]), moves)
            if moved:
                entry[0] = json.dumps(trial, indent=2)
                changed = True
        if changed:
            _write_tune_state(state_file, state)
    write_json(os.path.join(here, LOCATION), {"places": [p for p in places if p != here] + [here]})
    return moves




def relocated(path: str, checkpoint: str) -> str:
    """`path` (a file a trial config names inside its experiment folder, e.g. latent_spaces.npz)
    where it is now: unchanged if it exists, else re-rooted (`relocate_path`) from the folder it
    named to the experiment folder that holds `checkpoint`
    (<experiment>/<stage folder>/<trial>/checkpoint_*), so an experiment folder can be moved."""
    if os.path.exists(path):
        return path
    experiment = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(checkpoint))))
    return relocate_path(path, os.path.dirname(os.path.abspath(path)), experiment)
