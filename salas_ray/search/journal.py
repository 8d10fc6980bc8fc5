"""The search's journal: JSON-lines files that survive a crash at any instant.

The search log (`search_log.jsonl`, one line per event, read by `salas status` and the report)
and the evaluation records next to it (`.evals`, replayed on restore) are appended one line per
O_APPEND write with fsync, so a line is either whole or absent; a restore rewrites the log
atomically (temp file + rename). They are read back with `salas_ray.reporting.read_json_lines`
(warn=True: a line cut by a crash is skipped, with a warning).
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List

from salas_ray.atomic import write_atomically


def append_line(path: str, record: Dict[str, Any]) -> None:
    """Append one JSON line with a single O_APPEND write (never a torn or interleaved line). A
    file that does not end a line (garbage appended, a line cut short) gets a newline first, so
    the record never joins the broken line and is lost with it."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    data = ("" if _ends_a_line(path) else "\n") + json.dumps(record, sort_keys=True) + "\n"
    data = data.encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def rewrite_lines(path: str, records: List[Dict[str, Any]]) -> None:
    """Replace a JSON-lines file atomically (temp file + os.replace)."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            for r in records:
                f.write(json.dumps(r, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())

    write_atomically(path, write, suffix=".jsonl")



def _ends_a_line(path: str) -> bool:
    """Whether a file is empty, absent or ends with a newline."""
    try:
        with open(path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            return f.read(1) == b"\n"
    except OSError:  # absent, or empty (no byte to seek back to)
        return True
