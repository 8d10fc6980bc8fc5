"""Experiment folders between a kill and a resume: moved folders, a half-copied Tune state.

Tune itself resumes a moved experiment (it re-roots its trials' storage on restore), but what
SALAS puts in a trial's config are absolute paths: the latent spaces a latent agent acts
through, the checkpoint a fine-tuning run starts from or a continued run restores. Tune checks
every restored trial's config (TD3Config.validate builds its action map) before anything of
ours could run, so the paths are re-rooted in Tune's saved state itself, before `Tuner.restore`
reads it: every SALAS Tune experiment records where it was made (`record_location`), and the
resuming driver calls `relocate_tune_experiment` first. A path is re-rooted only where the moved
file exists, so inputs outside the experiment folder (a shared latent_spaces.npz elsewhere) stay.

Tune writes its experiment state into a staging folder in Ray's session folder and then copies
it into the experiment folder, in place: a driver killed during the copy leaves an empty or
truncated experiment_state-*.json, and Tune then "restarts" the experiment from nothing instead
of resuming it. `repair_experiment_state` (run by `relocate_tune_experiment`) puts the complete
staging copy back, or else sets the broken file aside so Tune resumes from an older one.

Tune deletes a trial's older checkpoint (num_to_keep) when the trial reports a newer one, but
writes its experiment state only every few seconds: a driver killed in between leaves a state
that names a checkpoint that is gone. `KillSafeRestore` (a mixin of our Tune trainables) puts
the checkpoint that replaced it in its place and restores from that: every SALAS checkpoint is
an exact-resume point, so the trial goes on exactly as it would have from the one named.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import re
import shutil
from pathlib import PurePath
from typing import Any, Iterable, List, Optional, Tuple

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


def _is_json(path: str) -> bool:
    try:
        with open(path) as f:
            json.load(f)
        return True
    except (OSError, ValueError):
        return False


def _ray_temp_roots() -> List[str]:
    """Where Ray keeps its session folders: this process's node's, and the default."""
    roots = []
    try:
        from ray._private import worker

        if worker._global_node is not None:
            roots.append(worker._global_node.get_temp_dir_path())
    except (ImportError, AttributeError):
        pass
    roots.append(os.environ.get("RAY_TMPDIR", "/tmp/ray"))
    return list(dict.fromkeys(os.path.abspath(r) for r in roots))


def _staging_copy(tune_dir: str, file_name: str) -> Optional[str]:
    """The complete copy Tune made `file_name` from: <ray temp>/session_*/artifacts/<time>/
    <experiment name>/driver_artifacts/<file_name> (newest first; None if gone or broken too)."""
    name = os.path.basename(os.path.abspath(tune_dir))
    found = [path for root in _ray_temp_roots()
             for path in glob.glob(os.path.join(root, "session_*", "artifacts", "*", name, "driver_artifacts",
                                                file_name))]
    for path in sorted(found, key=os.path.getmtime, reverse=True):
        if _is_json(path):
            return path
    return None


def repair_experiment_state(tune_dir: str) -> List[str]:
    """Before `Tuner.restore(tune_dir)`: mend experiment_state-*.json files a kill left broken.

    A broken file is replaced by its complete staging copy when Ray's session folder still has
    it, else set aside (renamed *.broken) so Tune restores from the newest complete one. Raises
    if no complete state is left (Tune could only start the experiment anew). Returns the
    files mended or set aside."""
    here = os.path.abspath(tune_dir)
    files = glob.glob(os.path.join(here, "experiment_state-*.json"))
    broken = [path for path in files if not _is_json(path)]
    for path in broken:
        copy = _staging_copy(here, os.path.basename(path))
        if copy is not None:
            write_atomically(path, lambda tmp, copy=copy: shutil.copyfile(copy, tmp), suffix=".json")
            logger.warning("%s was cut short (the driver was killed while Tune copied it); restored it from "
                           "Tune's staging copy %s", path, copy)
        else:
            os.replace(path, path + ".broken")
            logger.warning("%s was cut short (the driver was killed while Tune copied it) and no complete copy "
                           "is left: set aside as %s.broken; Tune resumes from the previous state file",
                           path, os.path.basename(path))
    if broken and not any(_is_json(path) for path in glob.glob(os.path.join(here, "experiment_state-*.json"))):
        raise RuntimeError(
            f"Tune's experiment state in {here} was cut short by a kill and no complete copy is left "
            f"(set aside: {', '.join(os.path.basename(p) + '.broken' for p in broken)}): Tune cannot resume "
            "this experiment. Start the stage anew (remove the folder, or rerun with a new name)")
    return broken


def relocate_tune_experiment(tune_dir: str) -> Moves:
    """Before `Tuner.restore(tune_dir)`: mend a state file a kill cut short
    (`repair_experiment_state`); if the experiment was made (or last run) elsewhere, re-root the
    paths in its saved trials (every experiment_state-*.json) and note the new place.
    Returns the (old root, new root) moves applied (none if it has not moved)."""
    here = os.path.abspath(tune_dir)
    repair_experiment_state(here)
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


_CHECKPOINT_DIR = re.compile(r"checkpoint_(\d+)$")


def checkpoint_index(path: str) -> Optional[int]:
    """The index of a Tune trial checkpoint folder (checkpoint_000012 -> 12), None if not one."""
    found = _CHECKPOINT_DIR.match(os.path.basename(path.rstrip("/")))
    return int(found.group(1)) if found else None


def later_checkpoints(names: Iterable[str], index: int) -> List[str]:
    """The checkpoint_* folders among `names` (a trial folder's listing) with an index above
    `index`, oldest first. When the checkpoint `index` is gone, the first of them replaced it:
    Tune deletes a checkpoint only once a later one is complete and reported, and only the newest
    can be half-written when the driver dies, so the oldest later one is always complete."""
    indexed = ((checkpoint_index(name), name) for name in names)
    return [name for i, name in sorted((i, name) for i, name in indexed if i is not None and i > index)]


class KillSafeRestore:
    """Mixin for a Tune trainable (before its base class): `restore` from a checkpoint of the
    trial's own folder first mends what a driver kill can leave there.

    - The checkpoint Tune's saved state names is gone (see the module docstring): the one that
      replaced it (the first of `later_checkpoints`) is renamed into its place, so Tune's bookkeeping
      (which deletes it when a newer one comes) stays true.
    - Checkpoints after the named one are unknown to Tune's saved state (half-written when the
      driver died, or never registered): they are deleted, since the restored trial computes
      them again exactly, and Tune would otherwise write its next checkpoints into them.

    Renaming is atomic on a local or network file system only; on other storage the trial
    restores from the successor where it lies."""

    def restore(self, checkpoint_path):
        from ray.train._internal.session import _TrainingResult

        storage = getattr(self, "_storage", None)
        if isinstance(checkpoint_path, _TrainingResult) and storage is not None:
            folder = os.path.dirname(checkpoint_path.checkpoint.path.rstrip("/"))
            if folder == storage.trial_fs_path.rstrip("/"):  # not, say, a restore_path elsewhere
                checkpoint_path = self._mend_trial_checkpoints(checkpoint_path, folder, storage)
        return super().restore(checkpoint_path)

    @staticmethod
    def _mend_trial_checkpoints(result, folder, storage):
        import pyarrow.fs
        from ray import tune
        from ray.train._internal.session import _TrainingResult
        from ray.train._internal.storage import _delete_fs_path, _exists_at_fs_path, _list_at_fs_path

        named, fs = result.checkpoint, result.checkpoint.filesystem
        index = checkpoint_index(named.path)
        if index is None:
            return result
        later = later_checkpoints(_list_at_fs_path(fs, folder), index)
        if not _exists_at_fs_path(fs, named.path):
            if not later:
                return result  # Tune's own error follows: nothing to restore from
            successor = os.path.join(folder, later.pop(0))
            if isinstance(fs, pyarrow.fs.LocalFileSystem):
                fs.move(successor, named.path)
                logger.warning("%s was deleted after the experiment state that names it was saved (the driver was "
                               "killed in between); the checkpoint that replaced it, %s, takes its place",
                               named.path, os.path.basename(successor))
            else:
                logger.warning("%s was deleted after the experiment state that names it was saved; restoring from "
                               "the checkpoint that replaced it, %s", named.path, successor)
                result = _TrainingResult(checkpoint=tune.Checkpoint(successor, fs), metrics=result.metrics)
                index = checkpoint_index(successor)
        for name in later:
            _delete_fs_path(fs, os.path.join(folder, name))
            logger.warning("deleted %s, a checkpoint after the one the trial restores from that Tune's saved state "
                           "does not know (cut short or never registered when the driver died)",
                           os.path.join(folder, name))
        storage.current_checkpoint_index = max(storage.current_checkpoint_index, index)
        return result
