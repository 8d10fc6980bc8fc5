"""Whether a checkpoint folder on storage is whole: the manifest its trial wrote beside its files.

Tune persists a checkpoint by copying the trial's local folder to storage file by file; a copy
that a full disk (or a kill) cut short leaves a folder that looks like a checkpoint, with files
missing, empty or short. So every SALAS trainable (through `kill_safe.KillSafeRestore`) writes
`MANIFEST` last into its local checkpoint, naming each file and its size, and readers take a
checkpoint for whole only when its files match it (`is_whole`), never the newest folder blindly.
The manifest also keeps the trial's last result (its numbers, flattened): what the checkpoint
holds, even where the result.json line of it was lost to the same full disk.

A file can also keep its size and lose its bytes (a bad sector, a stray write): the manifest
holds each file's CRC-32 too, which `damage` checks before a restore. CRC-32, not a
cryptographic hash: it guards against accident, not an adversary, and at ~5 GB/s (vs ~1.8 for
SHA-256, measured here) it costs a paper-sized checkpoint (a 10^6-transition replay buffer,
hundreds of MB) about a tenth of a second.
"""

from __future__ import annotations

import json
import math
import os
import zlib
from typing import Any, Dict, Optional

MANIFEST = ".salas_manifest.json"


def write_manifest(checkpoint_dir: str, result: Optional[Dict[str, Any]] = None) -> None:
    """Name every file of a local checkpoint folder and its size, in MANIFEST (written last),
    with the numbers of the trial's last `result` (nested dicts flattened with "/")."""
    files: Dict[str, int] = {}
    crc32: Dict[str, int] = {}
    for root, _, names in os.walk(checkpoint_dir):
        for name in names:
            path = os.path.join(root, name)
            if not name.startswith(MANIFEST):
                relative = os.path.relpath(path, checkpoint_dir)
                files[relative], crc32[relative] = os.path.getsize(path), file_crc32(path)
    tmp = os.path.join(checkpoint_dir, MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump({"files": files, "crc32": crc32, "result": _numbers(result or {})}, f, sort_keys=True)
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


def damage(checkpoint_dir: str) -> Optional[str]:
    """Why a checkpoint folder cannot be restored from (a file missing, short, or with other
    bytes than when it was saved: its CRC-32 differs from the manifest's), or None when every
    file is as saved. Reads every file; `is_whole` is the cheap check (sizes only). A folder
    without a manifest has nothing to check against: None."""
    path = os.path.join(checkpoint_dir, MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as f:
            manifest = json.load(f)
        files, crc32 = dict(manifest["files"]), dict(manifest.get("crc32") or {})
    except (OSError, ValueError, KeyError, TypeError):
        return f"its manifest {MANIFEST} is unreadable"
    for name, size in sorted(files.items()):
        file = os.path.join(checkpoint_dir, name)
        if not os.path.isfile(file):
            return f"{name} is missing"
        if os.path.getsize(file) != size:
            return f"{name} has {os.path.getsize(file):,} bytes, not the {size:,} it was saved with"
        if name in crc32 and file_crc32(file) != crc32[name]:
            return f"{name} has other bytes than it was saved with (its CRC-32 differs)"
    return None


def file_crc32(path: str, chunk: int = 1 << 24) -> int:
    """The CRC-32 of a file's bytes, read in 16 MiB chunks."""
    crc = 0
    with open(path, "rb") as f:
        while block := f.read(chunk):
            crc = zlib.crc32(block, crc)
    return crc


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
