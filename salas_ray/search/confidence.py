"""How sure is each decision of the search? A bootstrap over seeds (beyond the paper).

A search step compares t_beta(dim) with t_native, both read off median curves of a handful of
seeds. One resample draws the native seeds and the dim's seeds with replacement, recomputes both
median curves, t_native and t_beta(dim) (at the threshold stage's beta), and asks whether the dim
still beats native. The fraction of resamples that agree with the decision
taken is its confidence: near 1, the seeds agree; near 0.5, the decision is a coin flip.

Curves are the ones the search saw: early stop ends a dim's trials once its outcome is known,
so a resample can need evaluations that were never run (its median reaches beta neither before
the curve ends nor before the resampled t_native). Such a resample is *unsettled*: it counts
against agreement, and its share is reported beside it.
"""

from __future__ import annotations

from typing import Dict, Mapping, Sequence

import numpy as np

from salas_ray.search.decision import INF, Curve, is_decided_early, median_curve, time_to_threshold

RESAMPLES = 2000


def decision_confidence(dim_curves: Mapping[object, Curve], native_curves: Mapping[object, Curve],
                        beta: float, beats: bool, budget: float, *,
                        resamples: int = RESAMPLES, seed: int = 0) -> Dict[str, float]:
    """{"agree", "unsettled", "resamples"}: the shares of resamples that reach the decision
    `beats` (dim beats native) and that the curves on disk cannot settle (a curve that ran to
    `budget` settles everything: never reaching beta by then is never)."""
    dims = [dict(c) for c in dim_curves.values() if c]
    natives = [dict(c) for c in native_curves.values() if c]
    if not dims or not natives:
        raise ValueError("decision_confidence needs at least one curve of the dim and one of native")
    rng = np.random.default_rng(seed)
    agree = unsettled = 0
    for _ in range(resamples):
        drawn_natives = rng.integers(0, len(natives), len(natives))
        drawn_dims = rng.integers(0, len(dims), len(dims))
        t_native = time_to_threshold(*median_curve({i: natives[j] for i, j in enumerate(drawn_natives)}), beta)
        steps, medians = median_curve({i: dims[j] for i, j in enumerate(drawn_dims)})
        t = is_decided_early(steps, medians, beta, t_native)
        if t is None and len(steps) and steps[-1] >= budget:
            t = INF
        if t is None:
            unsettled += 1
        elif (t < t_native) == beats:
            agree += 1
    return {"agree": agree / resamples, "unsettled": unsettled / resamples, "resamples": resamples}


def search_confidence(steps: Sequence[Dict], dim_curves: Mapping[int, Mapping[object, Curve]],
                      native_curves: Mapping[object, Curve], beta: float, budget: float,
                      *, resamples: int = RESAMPLES, seed: int = 0) -> Dict[str, Dict[str, float]]:
    """{dim: decision_confidence} for every decided step of a search log (`event == "step"`) whose
    dim has curves on disk."""
    out = {}
    for step in steps:
        dim = int(step["dim"])
        if not any(dim_curves.get(dim, {}).values()):
            continue
        t = INF if step.get("t") is None else float(step["t"])
        t_native = INF if step.get("t_native") is None else float(step["t_native"])
        out[str(dim)] = decision_confidence(dim_curves[dim], native_curves, beta, t < t_native,
                                            budget, resamples=resamples, seed=seed + dim)
    return out
