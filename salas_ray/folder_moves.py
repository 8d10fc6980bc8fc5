"""Experiment folders that move between a kill and a resume.

Tune itself resumes a moved experiment (it re-roots its trials' storage on restore), but what
SALAS puts in a trial's config are absolute paths: the latent spaces a latent agent acts
through, the checkpoint a fine-tuning run starts from or a continued run restores. A trial that
was pending or paused when its driver died would, after the folder moved, look for them where
they were. `FolderMoves`, a Tune callback every SALAS Tune run carries, remembers where its
experiment has been; after a restore in a new place it re-roots those paths in the configs of
the trials still to run, before any of them starts.

A path is re-rooted only where the moved file exists, so inputs outside the experiment folder
(a shared latent_spaces.npz elsewhere) are left as they are.
"""

from __future__ import annotations

import os
from pathlib import PurePath
from typing import Any, Dict, List, Optional, Tuple

from ray import tune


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


def relocate_tree(value: Any, moves: List[Tuple[str, str]]) -> Tuple[Any, bool]:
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


class FolderMoves(tune.Callback):
    """Re-roots the paths in unfinished trials' configs once Tune resumes the experiment from a
    new folder. `experiment_dir`: the Tune experiment's folder when the run starts."""

    def __init__(self, experiment_dir: str):
        self.places: List[str] = [os.path.abspath(experiment_dir)]  # every folder it was run from
        self.moves: List[Tuple[str, str]] = []  # (old root, new root) of the last move

    def get_state(self) -> Optional[Dict]:
        return {"places": list(self.places)}

    def set_state(self, state: Dict) -> None:
        self.places = list(state.get("places") or self.places)

    def on_step_begin(self, iteration: int, trials: List, **info) -> None:
        if not trials:
            return
        here = os.path.abspath(trials[0].storage.experiment_fs_path)
        if here == self.places[-1]:
            return
        # Tune may hand back configs from any earlier place (its unresolved copy), so map them all.
        self.moves = [moved_roots(place, here) for place in self.places if place != here]
        self.places = [p for p in self.places if p != here] + [here]
        for trial in trials:
            if trial.status in (trial.PENDING, trial.PAUSED):
                config, changed = relocate_tree(trial.config, self.moves)
                if changed:
                    trial.set_config(config)
