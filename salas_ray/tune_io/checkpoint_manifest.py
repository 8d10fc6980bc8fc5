"""Whether a checkpoint folder on storage is whole: the manifest its trial wrote beside its files.

Tune persists a checkpoint by copying the trial's local folder to storage file by file; a copy
that a full disk (or a kill) cut short leaves a folder that looks like a checkpoint, with files
missing, empty or short. So every SALAS trainable (through `kill_safe.KillSafeRestore`) writes
`MANIFEST` last into its local checkpoint, naming each file and its size, and readers take a
checkpoint for whole only when its files match it (`is_whole`), never the newest folder blindly.
The manifest also keeps the trial's last result (its numbers, flattened): what the checkpoint
holds, even where the result.json line of it was lost to the same full disk.
"""

from __future__ import annotations

import json
import os
import math
from typing import Any, Dict, Optional

MANIFEST = ".salas_manifest.json"


def write_manifest(checkpoint_dir: str, result: Optional[Dict[str, Any]] = None) -> None:
    """Name every file of a local checkpoint folder and its size, in MANIFEST (written last),
    with the numbers of the trial's last `result` (nested dicts flattened with "/")."""
    files: Dict[str, int] = {}
    for root, _, names in os.walk(checkpoint_dir):
        for name in names:
            path = os.path.join(root, name)
            if name != MANIFEST:
                files[os.path.relpath(path, checkpoint_dir)] = os.path.getsize(path)
    tmp = os.path.join(checkpoint_dir, MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump({"files": files, "result": _numbers(result or {})}, f, sort_keys=True)
    os.replace(tmp, os.path.join(checkpoint_dir, MANIFEST))


def is_whole(checkpoint_dir: str) -> bool:
    """Whether a checkpoint folder holds every file its MANIFEST names, each of its size. A folder
    without a manifest (not written by a SALAS trainable) counts as whole unless a file in it is
    empty, the mark of a copy cut short."""
    path = os.path.join(checkpoint_dir, MANIFEST)
    if not os.path.isfile(path):
        for root, _, names in os.walk(checkpoint_dir):
            if any(os.path.getsize(os.path.join(root, name)) == 0 for name in names):
                return False
        return os.path.isdir(checkpoint_dir)
    try:
        with open(path) as f:
            files = json.load(f)["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    for name, size in files.items():
        file = os.path.join(checkpoint_dir, name)
        if not os.path.isfile(file) or os.path.getsize(file) != size:
            return False
    return True


def checkpoint_result(checkpoint_dir: str) -> Dict[str, float]:
    """The numbers of the result the trial had reported when it saved this checkpoint ({} for a
    checkpoint without a manifest)."""
    try:
        with open(os.path.join(checkpoint_dir, MANIFEST)) as f:
            return dict(json.load(f).get("result") or {})
    except (OSError, ValueError, AttributeError):
        return {}


def _numbers(result: Dict[str, Any], prefix: str = "") -> Dict[str, float]:
    out: Dict[str, float] = {}
    for key, value in result.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_numbers(value, name + "/"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            out[name] = value
    return out
