"""How sure is each decision of the search? A bootstrap over seeds (beyond the paper).

A search step compares t_beta(dim) with t_native, both read off median curves of a handful of
seeds, at a beta that itself comes from the native seeds' final returns. One resample draws the
native seeds and the dim's seeds with replacement and asks whether the dim still beats native.
Two figures come from the same draws (SPEC section 9):

- fixed beta: both median curves recomputed, t_native and t_beta(dim) read at the threshold
  stage's beta (the seed noise of the curves alone);
- beta resampled: r_native is recomputed from the drawn native seeds' final returns, then
  beta = r_random + fraction (r_native - r_random), t_native and t_beta(dim) at that beta
  (everything the decision depends on; r_random, a median over >= 100 episodes, stays fixed).

The fraction of resamples that agree with the decision taken is its confidence: near 1, the
seeds agree; near 0.5, the decision is a coin flip. Curves are the ones the search saw: early
stop ends a dim's trials once its outcome is known, so a resample can need evaluations that
were never run (its median reaches beta neither before the curve ends nor before the resampled
t_native). Such a resample is *unsettled*: it counts against agreement, and its share is
reported beside it.
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from salas_ray.search.decision import INF, Curve, is_decided_early, median_curve, shared_grid, time_to_threshold

RESAMPLES = 2000

#: (r_random, fraction): what a resample needs to remake beta from its native seeds.
BetaRule = Tuple[float, float]


def final_return(curve: Curve) -> float:
    """A seed's final eval return: the value at its last eval step (as the threshold stage reads it)."""
    return float(curve[max(curve)])


def _settled_t(steps, medians, beta: float, t_native: float, budget: float) -> Optional[float]:
    """t_beta of a median curve, INF when it loses, None when the curves on disk cannot tell (a
    curve that ran to `budget` settles everything: never reaching beta is never)."""
    t = is_decided_early(steps, medians, beta, t_native)
    if t is None and len(steps) and steps[-1] >= budget:
        t = INF
    return t


def decision_confidence(dim_curves: Mapping[object, Curve], native_curves: Mapping[object, Curve],
                        beta: float, beats: bool, budget: float, *, beta_rule: Optional[BetaRule] = None,
                        resamples: int = RESAMPLES, seed: int = 0) -> Dict[str, Dict[str, float]]:
    """{"fixed_beta": {...}, "beta_resampled": {...}} (the second only with `beta_rule`), each
    {"agree", "unsettled", "resamples"}: the shares of resamples that reach the decision `beats`
    (dim beats native) and that the curves on disk cannot settle."""
    dims = [dict(c) for c in dim_curves.values() if c]
    natives = [dict(c) for c in native_curves.values() if c]
    if not dims or not natives:
        raise ValueError("decision_confidence needs at least one curve of the dim and one of native")
    finals = np.array([final_return(c) for c in natives])
    rng = np.random.default_rng(seed)
    figures = ("fixed_beta",) + (("beta_resampled",) if beta_rule is not None else ())
    agree = dict.fromkeys(figures, 0)
    unsettled = dict.fromkeys(figures, 0)
    for _ in range(resamples):
        drawn_natives = rng.integers(0, len(natives), len(natives))
        drawn_dims = rng.integers(0, len(dims), len(dims))
        # One draw, one pair of median curves; each figure reads them at its own beta.
        native_curve = median_curve({i: natives[j] for i, j in enumerate(drawn_natives)})
        dim_curve = median_curve({i: dims[j] for i, j in enumerate(drawn_dims)})
        for figure in figures:
            b = beta
            if figure == "beta_resampled":
                r_random, fraction = beta_rule
                b = r_random + fraction * (float(np.median(finals[drawn_natives])) - r_random)
            t_native = time_to_threshold(*native_curve, b)
            t = _settled_t(*dim_curve, b, t_native, budget)
            if t is None:
                unsettled[figure] += 1
            elif (t < t_native) == beats:
                agree[figure] += 1
    return {f: {"agree": agree[f] / resamples, "unsettled": unsettled[f] / resamples, "resamples": resamples}
            for f in figures}


def search_confidence(steps: Sequence[Dict], dim_curves: Mapping[int, Mapping[object, Curve]],
                      native_curves: Mapping[object, Curve], beta: float, budget: float,
                      *, beta_rule: Optional[BetaRule] = None, resamples: int = RESAMPLES,
                      seed: int = 0) -> Dict[str, Dict[str, Dict[str, float]]]:
    """{dim: decision_confidence} for every decided step of a search log (`event == "step"`) whose
    dim has curves on disk."""
    out = {}
    for step in steps:
        dim = int(step["dim"])
        if not any(dim_curves.get(dim, {}).values()):
            continue
        t = INF if step.get("t") is None else float(step["t"])
        t_native = INF if step.get("t_native") is None else float(step["t_native"])
        out[str(dim)] = decision_confidence(dim_curves[dim], native_curves, beta, t < t_native, budget,
                                            beta_rule=beta_rule, resamples=resamples, seed=seed + dim)
    return out


def time_interval(dim_curves: Mapping[object, Curve], beta: float, budget: float, *, level: float = 0.9,
                  resamples: int = RESAMPLES, seed: int = 0) -> Dict[str, object]:
    """A percentile bootstrap interval of t_beta(dim) over the dim's seeds, at a fixed beta.

    {"lo", "hi", "level", "n_seeds", "resamples", "censored", "curves_end"}: a resample whose
    median curve does not reach beta within the curves on disk has t beyond "curves_end", the
    last step all of them cover (early stop ended them there; when it is >= `budget`, never);
    "censored" is their share. A bound that falls among them is null: the honest statement is
    "t > curves_end".
    """
    dims = [dict(c) for c in dim_curves.values() if c]
    if not dims:
        raise ValueError("time_interval needs at least one curve of the dim")
    rng = np.random.default_rng(seed)
    ts = np.empty(resamples)
    last = float(shared_grid({i: c for i, c in enumerate(dims)})[0][-1])
    for n in range(resamples):
        steps, medians = median_curve({i: dims[j] for i, j in enumerate(rng.integers(0, len(dims), len(dims)))})
        ts[n] = time_to_threshold(steps, medians, beta)
    # inverted_cdf: an order statistic of the resamples (no interpolation, which infinity would break)
    lo, hi = (float(np.quantile(ts, q, method="inverted_cdf")) for q in ((1 - level) / 2, (1 + level) / 2))
    return {"lo": lo if lo < INF else None, "hi": hi if hi < INF else None, "level": level,
            "n_seeds": len(dims), "resamples": resamples, "censored": float(np.mean(np.isinf(ts))),
            "curves_end": last, "budget": float(budget)}
