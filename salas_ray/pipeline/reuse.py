"""Start an experiment from another one's finished upstream stages (`salas run CONFIG --from DIR`).

Ablations change the search or the latent spaces, not the natives: retraining them would cost
most of the experiment again. Each upstream stage's outputs are taken from DIR when every config
field they depend on is the same in both configs, in pipeline order: once a stage differs, it
and every later stage run anew. The natives themselves must agree: a `--from` whose native-source
differs is refused. DIR is never changed: checkpoint files (written once, never rewritten) are hard
links where the file system allows, everything else (Tune's state files, which Tune rewrites) is
copied.
"""

from __future__ import annotations

import json
import os
import shutil
from typing import Any, Dict, List

import yaml

from salas_ray import layout
from salas_ray.atomic import write_atomically
from salas_ray.pipeline import integrity, stage_table
from salas_ray.pipeline.config import ConfigError, ExperimentConfig, config_from_dict, resolve_preset

def _get(tree: Dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree.get(part) if isinstance(tree, dict) else None
    return tree


def source_dir(path: str) -> str:
    """The --from folder as an absolute path (~ expanded)."""
    return os.path.abspath(os.path.expanduser(path))


def source_config(source: str) -> ExperimentConfig:
    path = os.path.join(source_dir(source), layout.CONFIG)
    if not os.path.isfile(path):
        raise ConfigError(f"--from {source}: not an experiment folder (no {layout.CONFIG}); pass a folder "
                          "`salas run` made, e.g. ~/salas_results/reacher_tracker4")
    with open(path) as f:
        return resolve_preset(config_from_dict(yaml.safe_load(f)))


def differences(a: ExperimentConfig, b: ExperimentConfig, fields) -> List[str]:
    da, db = a.to_dict(), b.to_dict()
    return [f for f in fields if _get(da, f) != _get(db, f)]


def reusable_stages(exp: ExperimentConfig, source: ExperimentConfig) -> List[str]:
    """The upstream stages whose outputs `exp` can take from `source`, in order."""
    taken = []
    for row in stage_table.reusable():
        stage, differ = row.name, differences(exp, source, row.reuse_fields)
        if differ and stage == "native-source":
            raise ConfigError(f"--from: the natives of the two experiments differ (in {', '.join(differ)}): they "
                              "would have to be retrained, which --from exists to avoid; make those fields equal")
        if differ:
            break
        taken.append(stage)
    return taken


def _link_or_copy(src: str, dst: str) -> None:
    if any(part.startswith("checkpoint_") for part in src.split(os.sep)):
        try:
            return os.link(src, dst)
        except OSError:  # another file system, or links not allowed
            pass
    shutil.copy2(src, dst)


def reuse_upstream(exp: ExperimentConfig, source: str) -> List[str]:
    """Bring `source`'s reusable upstream outputs into `exp`'s folder (those it lacks); returns
    the stages taken. A stage whose outputs are incomplete in the source is left to run."""
    source = source_dir(source)
    if source == exp.experiment_dir:
        raise ConfigError(f"--from {source}: that is this experiment's own folder")
    summary_path = os.path.join(source, layout.SUMMARY)
    if os.path.isfile(summary_path):  # its upstream files as their stages wrote them, or a clear refusal
        with open(summary_path) as f:
            integrity.check(json.load(f), source, where="--from: ")
    taken = []
    for stage in reusable_stages(exp, source_config(source)):
        outputs = [name.rstrip("/") for name in stage_table.stage(stage).outputs]
        if not os.path.exists(os.path.join(source, outputs[0])):
            break
        for name in outputs:
            src, dst = os.path.join(source, name), os.path.join(exp.experiment_dir, name)
            if not os.path.exists(src) or os.path.exists(dst):
                continue
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            if os.path.isdir(src):
                shutil.copytree(src, dst + ".partial", copy_function=_link_or_copy, dirs_exist_ok=True)
                os.replace(dst + ".partial", dst)  # whole or absent
            else:
                write_atomically(dst, lambda tmp, src=src: _link_or_copy(src, tmp))  # whole or absent
        taken.append(stage)
    return taken
