"""Content hashes of an experiment's upstream artifacts, so a replaced file is never read silently.

The frozen config.yaml and the outputs of the stages `--from` can take (random_baseline.json,
action_dataset.npz, latent_spaces.npz; not figures, which the report redraws) are written once. Their sha256 goes into
summary.json (`"artifacts"`) when they are made, and every run checks them before anything
else, as `--from` does for the folder it takes them from: a file edited by hand or swapped for
another one stops the run with one line naming it, instead of feeding the search, the target
agents or a reused ablation with something no stage produced. A missing file is not an error:
its stage makes it again.
"""

from __future__ import annotations

import hashlib
import os
from typing import Any, Dict, Iterable, List, Set

from salas_ray import layout
from salas_ray.pipeline.trials import StageFailed

ARTIFACTS = "artifacts"  # the summary.json key: {file: {"sha256", "bytes", "stage"}}


class ArtifactChanged(StageFailed):
    """An upstream artifact is not the file its stage wrote (edited, truncated or replaced)."""


def checked_outputs(outputs: Iterable[str]) -> List[str]:
    """The files of a stage's outputs whose content is checked: not Tune folders, and not figures
    (the report draws them again)."""
    return [o for o in outputs if not o.endswith("/") and not o.startswith(layout.FIGURES + "/")]


def digest(path: str) -> Dict[str, Any]:
    """{"sha256", "bytes"} of a file, read in 1 MiB blocks."""
    sha = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            sha.update(block)
    return {"sha256": sha.hexdigest(), "bytes": os.path.getsize(path)}


def record(summary: Dict[str, Any], experiment_dir: str, stage: str, names: Iterable[str]) -> None:
    """Note the digest of each of `stage`'s files `names` that exists (in summary, not yet on disk)."""
    recorded = summary.setdefault(ARTIFACTS, {})
    for name in names:
        path = os.path.join(experiment_dir, name)
        if os.path.isfile(path):
            recorded[name] = {**digest(path), "stage": stage}


def check(summary: Dict[str, Any], experiment_dir: str, *, where: str = "") -> Set[str]:
    """ArtifactChanged unless every recorded artifact that is present has its recorded content;
    returns the names found as recorded (a missing one is made again, and recorded then)."""
    verified = set()
    for name, want in sorted((summary.get(ARTIFACTS) or {}).items()):
        path = os.path.join(experiment_dir, name)
        if not os.path.isfile(path):
            continue
        have = digest(path)
        if have["sha256"] != want["sha256"]:
            made_by = "salas run (the frozen config)" if name == layout.CONFIG else f"the {want['stage']} stage"
            fix = ("put back the config the run began with (a different config belongs in a new --name)"
                   if name == layout.CONFIG else
                   f"put the original back, or delete {name} and the outputs of the stages after "
                   f"{want['stage']} so that they are made again")
            raise ArtifactChanged(
                f"{where}{path} is not the file {made_by} wrote ({have['bytes']:,} bytes with sha256 "
                f"{have['sha256'][:12]}..., summary.json recorded {want['bytes']:,} bytes with "
                f"{want['sha256'][:12]}...): it was edited or replaced; {fix}")
        verified.add(name)
    return verified
