"""What the benchmarks share besides the timing harness: the repo's paths, the JSON and table
outputs of their command lines, and a quiet one-CPU local Ray.

Every benchmark prints its results and, with `--json PATH` (or, for those that write a markdown
table, `--out FILE.md`: the table and FILE.json), writes them as strict JSON
(`salas_ray.atomic.write_json`: atomic, no NaN or Infinity tokens).
"""

from __future__ import annotations

import argparse
import os
from typing import Any, Iterable, Optional

#: The repository root (the folder holding benchmarks/ and tune_configs/).
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def tune_config(name: str) -> str:
    """The path of `tune_configs/<name>`."""
    return os.path.join(REPO, "tune_configs", name)


def add_json_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the results here, as strict JSON")


def write_results(path: Optional[str], data: Any) -> None:
    """`data` as strict JSON into `path` (atomically); nothing without a path."""
    if not path:
        return
    from salas_ray.atomic import write_json

    write_json(path, data)
    print(f"wrote {path}")


def add_out_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None, metavar="FILE.md",
                        help="also write the table (markdown) and FILE.json here")


def write_table(out: Optional[str], text: str, data: Any) -> None:
    """The markdown `text` into `out` and `data` as strict JSON beside it (FILE.json), atomically."""
    if not out:
        return
    from salas_ray.atomic import write_json, write_text

    write_text(out, text, suffix=".md")
    write_json(os.path.splitext(out)[0] + ".json", data)


def local_ray(num_cpus: int = 1, away_from_cpus: Optional[Iterable[int]] = None) -> None:
    """A new local Ray of `num_cpus` CPUs (never a cluster already running on the machine), with no
    dashboard and no worker logs on the console.

    `away_from_cpus`: the CPUs a benchmark pinned itself to. Ray's own processes (GCS, raylet, its
    agents) and the threads `ray.init` starts in this process inherit the CPU mask they start
    with, and together keep several percent of a core busy: they start on the machine's other
    CPUs instead (where it has any), so they do not share the timed core."""
    import ray

    mine = os.sched_getaffinity(0)
    others = set(range(os.cpu_count() or 1)) - set(away_from_cpus or ())
    if away_from_cpus and others:
        try:
            os.sched_setaffinity(0, others)
        except OSError:  # none of them allowed to this process (a cpuset): share the core
            pass
    try:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                 logging_level="ERROR")
    finally:
        os.sched_setaffinity(0, mine)
