"""Restoring a Tune trial past a checkpoint that Tune deleted just before the driver was killed.

Tune deletes a trial's older checkpoint (num_to_keep) when the trial reports a newer one, but
writes its experiment state only every few seconds: a driver killed in between leaves a state
that names a checkpoint that is gone. `KillSafeRestore` (mixed into every trainable SALAS hands
to Tune: `salas_ray.trainables.KillSafeTD3`, `hyperparams.trainable.MultiSeedTD3`) puts the checkpoint that replaced it in its place and restores from
that: every SALAS checkpoint is an exact-resume point, so the trial goes on exactly as it
would have from the one named.
"""

from __future__ import annotations

import logging
import os
import re
from typing import Iterable, List, Optional

logger = logging.getLogger(__name__)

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
    restores from the successor where it lies.

    Every checkpoint it saves ends with a manifest of its files (`checkpoint_manifest`), so a
    copy to storage that a full disk cut short is never taken for a checkpoint. A restore first
    checks the checkpoint against its manifest: a damaged one (a file missing, short or with
    other bytes) is not loaded. Tune keeps one checkpoint per trial (num_to_keep=1), so there
    is no earlier copy to fall back to; the trial starts again from its seed instead, which
    recomputes the same results exactly (every trial is reproducible from its seed), and says
    so in one log line."""

    def save_checkpoint(self, checkpoint_dir):
        from salas_ray.tune_io.checkpoint_manifest import write_manifest

        out = super().save_checkpoint(checkpoint_dir)
        write_manifest(checkpoint_dir, getattr(self, "_last_result", None))
        return out

    def restore(self, checkpoint_path):
        from ray.train._internal.session import _TrainingResult

        storage = getattr(self, "_storage", None)
        if isinstance(checkpoint_path, _TrainingResult) and storage is not None:
            folder = os.path.dirname(checkpoint_path.checkpoint.path.rstrip("/"))
            if folder == storage.trial_fs_path.rstrip("/"):  # not, say, a restore_path elsewhere
                checkpoint_path = self._mend_trial_checkpoints(checkpoint_path, folder, storage)
                if self._damaged(checkpoint_path.checkpoint):
                    return None  # a fresh trial: setup() has seeded it, as on its first start
        return super().restore(checkpoint_path)

    @staticmethod
    def _damaged(checkpoint) -> bool:
        """Whether the trial's own `checkpoint` is damaged (logged, with what is done instead)."""
        import pyarrow.fs

        from salas_ray.tune_io.checkpoint_manifest import damage

        if not isinstance(checkpoint.filesystem, pyarrow.fs.LocalFileSystem):
            return False  # read in place only on a local or network file system
        why = damage(checkpoint.path)
        if why:
            logger.warning("%s is damaged (%s) and is not restored from; no earlier checkpoint is kept, so the "
                           "trial starts again from its seed and recomputes the same results", checkpoint.path, why)
        return why is not None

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

