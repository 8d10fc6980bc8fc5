"""A config's objective from the eval curves of its seeds: the median over seeds, never one seed.

`returns` is a (seeds, evaluations) array of mean deterministic eval returns, taken at the same
env steps `steps` for every seed (the seeds are stepped in lockstep).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from salas_ray.hyperparams.space import OBJECTIVES


def area(steps: Sequence[float], values: Sequence[float]) -> float:
    """Area under a curve per env step (trapezoids over the steps), i.e. its average height, so
    it is in return units and comparable between configs at the same step (ASHA's rungs)."""
    steps, values = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    if len(values) == 0:
        return float("nan")
    if len(values) == 1 or steps[-1] == steps[0]:
        return float(values[-1])
    return float(np.sum((values[1:] + values[:-1]) / 2 * np.diff(steps)) / (steps[-1] - steps[0]))


def objective(name: str, steps: Sequence[float], returns) -> float:
    """The objective of one config: median_final (median over seeds of the last evaluation) or
    median_auc (the area under the median curve)."""
    median = np.median(np.asarray(returns, dtype=float), axis=0)
    if name == "median_final":
        return float(median[-1])
    if name == "median_auc":
        return area(steps, median)
    raise ValueError(f"unknown objective {name!r}; objectives: {', '.join(OBJECTIVES)}")


def seed_objectives(name: str, steps: Sequence[float], returns) -> list:
    """The same measure on each seed's own curve (reported beside the config's objective)."""
    returns = np.asarray(returns, dtype=float)
    if name == "median_final":
        return [float(row[-1]) for row in returns]
    return [area(steps, row) for row in returns]
