"""What a TD3 trial reports that SALAS reads, and the console table that shows it."""

from __future__ import annotations

import json
import logging
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

logger = logging.getLogger(__name__)

EVAL_STEP = "evaluation/env_steps_sampled_lifetime_at_evaluation"
EVAL_RETURN = "evaluation/env_runners/episode_return_mean"
STEPS = "env_runners/num_env_steps_sampled_lifetime"


def progress_reporter(extra_metrics: Optional[Dict[str, str]] = None):
    """Tune's console table with the columns a SALAS user watches (trial names carry the agent
    and latent dim, e.g. latent3_seed7): seed, env steps, eval return, time.

    Shown when Tune's classic output is on (`salas run` sets RAY_AIR_NEW_OUTPUT=0).
    """
    from ray import tune

    return tune.CLIReporter(
        parameter_columns={"seed": "seed"},
        metric_columns={STEPS: "env steps", EVAL_RETURN: "eval return", **(extra_metrics or {}),
                        "time_total_s": "time (s)"},
        max_report_frequency=30,
    )


def read_json_lines(path: Optional[str], *, warn: bool = False) -> List[Dict[str, Any]]:
    """Every complete JSON object line of a file (result.json, search logs); a line cut short by
    a running writer or a crash is skipped (and logged when `warn`)."""
    rows: List[Dict[str, Any]] = []
    if not path or not os.path.isfile(path):
        return rows
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                if warn:
                    logger.warning("skipping a corrupt line in %s", path)
                continue
            if isinstance(row, dict):
                rows.append(row)
    return rows


def nested(row: Dict[str, Any], flat_key: str):
    """``row["a"]["b"]`` for ``"a/b"`` (Tune nests result dicts; SALAS names the keys flat)."""
    value: Any = row
    for part in flat_key.split("/"):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value


def eval_points(rows: Sequence[Dict[str, Any]]) -> List[Tuple[int, float, Optional[int], Optional[float]]]:
    """(env step, eval return, iteration, time) of every evaluation in a trial's result rows.

    A restored trial repeats iterations after its checkpoint: each step counts the first time
    it appears (steps must increase).
    """
    points: List[Tuple[int, float, Optional[int], Optional[float]]] = []
    for row in rows:
        step, value = nested(row, EVAL_STEP), nested(row, EVAL_RETURN)
        if step is None or value is None or (points and not step > points[-1][0]):
            continue
        points.append((int(step), float(value), row.get("training_iteration"), row.get("time_total_s")))
    return points
