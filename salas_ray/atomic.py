"""Atomic writes: a file appears complete under its final name, or not at all.

Every artifact of an experiment is written to a temporary file in the same folder and then
renamed (`os.replace` is atomic on POSIX), so a killed run never leaves half a file behind.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from typing import Any, Callable, Dict

import numpy as np


def write_atomically(path: str, write: Callable[[str], None], suffix: str = "") -> None:
    """Call `write(tmp_path)`, then rename the result to `path`; no temp file survives."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=directory)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text(path: str, text: str, suffix: str = "") -> None:
    """`text` into `path`, atomically (a table, a report)."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            f.write(text)

    write_atomically(path, write, suffix=suffix)


def save_npz(path: str, metadata: Dict[str, Any], **arrays: np.ndarray) -> None:
    """An .npz of `arrays` plus `metadata` as a JSON string (loadable with allow_pickle=False)."""
    write_atomically(path, lambda tmp: np.savez(tmp, metadata=np.array(json.dumps(metadata)), **arrays),
                     suffix=".npz")


def never_as_inf(t) -> float:
    """A time to threshold as stored (null: never reached) -> a number (inf: never reached)."""
    return math.inf if t is None else float(t)


def strict_json_value(value: Any) -> Any:
    """`value` with every non-finite float (inf, nan) replaced by None, numpy scalars as Python's.

    RFC 8259 has no Infinity or NaN. In SALAS's artifacts null means "never reached" for a
    time to threshold (t_native, t per dim) and "no evaluation" for a return.
    """
    if isinstance(value, dict):
        return {k: strict_json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json_value(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_json(path: str, data: Dict[str, Any]) -> None:
    """Strict JSON (no Infinity/NaN tokens: those become null), written atomically."""
    data = strict_json_value(data)

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, allow_nan=False)

    write_atomically(path, write, suffix=".json")


def write_dir_atomically(path: str, write: Callable[[str], None]) -> None:
    """Call `write(tmp_dir)`, then swap it in for `path`.

    An existing `path` is moved aside first and deleted only after the new folder is in
    place, so at every moment one complete folder (old or new) exists.
    """
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".tmp-", dir=parent)
    old = None
    try:
        write(tmp)
        if os.path.exists(path):
            old = tempfile.mkdtemp(prefix=".old-", dir=parent)
            os.rmdir(old)
            os.replace(path, old)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)
        if old is not None and os.path.exists(old):
            shutil.rmtree(old)
