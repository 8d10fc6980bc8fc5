"""Statistics over seeds: median and mean curves with bootstrap belts, time to threshold, final
performance and IQM with (stratified) bootstrap confidence intervals.

Curves live on the search's *shared evaluation grid* and the median curve and t are computed by
``salas_ray.search.decision`` itself, so a t printed by the analysis is the t the search used.
Bootstraps are ``scipy.stats.bootstrap`` (vectorized over resamples and grid steps), at ``level``
(the paper's 90% by default); each takes a seed (or a numpy Generator) and is reproducible.
Curve belts are percentile intervals; CIs of final performance are BCa (bias-corrected and
accelerated, better than percentile with the 5-20 seeds of a SALAS run), percentile where BCa is
undefined (all values equal).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy import stats as _scipy_stats

from salas_ray.search.decision import median_curve, shared_grid, time_to_threshold

Curves = Mapping[object, Mapping[float, float]]
RandomState = int | np.random.Generator | None

__all__ = [
    "bootstrap_belt",
    "bootstrap_ci",
    "curve_summary",
    "final_performance",
    "final_returns",
    "iqm",
    "mean_curve",
    "median_curve",
    "seed_curves",
    "shared_grid",
    "stratified_bootstrap_ci",
    "time_to_threshold",
    "times_to_threshold",
]


def _rng(seed: RandomState) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


# ---- curves ------------------------------------------------------------------------------

def seed_curves(df: pd.DataFrame, key: str = "trial") -> dict[object, dict[float, float]]:
    """{trial: {env step: eval return}} from rows of the long table (one agent, one physics).

    Keyed by trial rather than seed: two fine-tuned runs may share a seed but not a trial.
    """
    return {name: dict(zip(g["env_steps"].astype(float), g["eval_return"].astype(float)))
            for name, g in df.groupby(key, sort=True)}


def mean_curve(curves: Curves) -> tuple[np.ndarray, np.ndarray]:
    """(steps, means) over seeds on the same shared grid."""
    grid, values = shared_grid(curves)
    return grid, (values.mean(axis=0) if values.size else np.zeros(0))


def _stat(name: str | Callable) -> Callable:
    if callable(name):
        return name
    return {"median": np.median, "mean": np.mean}[name]


def _bootstrap(samples, statistic: Callable, level: float, n_boot: int, rng: np.random.Generator,
               method: str = "percentile"):
    """scipy.stats.bootstrap's interval (lo, hi) of a vectorized `statistic` over the samples
    (resampled independently, along axis 0); BCa falls back to percentile where undefined."""
    import warnings

    def run(how: str):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", _scipy_stats.DegenerateDataWarning)
            ci = _scipy_stats.bootstrap(samples, statistic, n_resamples=n_boot, confidence_level=level,
                                        method=how, rng=rng, vectorized=True, axis=0).confidence_interval
        return np.asarray(ci.low, dtype=float), np.asarray(ci.high, dtype=float)

    lo, hi = run(method)
    if method != "percentile" and np.isnan(lo).any():
        lo, hi = run("percentile")
    return lo, hi


def bootstrap_belt(curves: Curves, statistic: str | Callable = "median", level: float = 0.9,
                   n_boot: int = 2000, seed: RandomState = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, lo, hi): a pointwise percentile bootstrap belt of the curve, resampling seeds.

    One resample draws whole seeds (curves) with replacement, so the belt reflects seed-to-seed
    variation; the statistic is taken along seeds at every grid step.
    """
    grid, values = shared_grid(curves)
    if grid.size == 0:
        return grid, np.zeros(0), np.zeros(0)
    if values.shape[0] == 1:  # one seed: nothing to resample
        return grid, values[0].copy(), values[0].copy()
    lo, hi = _bootstrap((values,), _stat(statistic), level, n_boot, _rng(seed))
    return grid, lo, hi


def curve_summary(df: pd.DataFrame, by: Sequence[str] = ("physics", "agent"), level: float = 0.9,
                  n_boot: int = 2000, seed: RandomState = 0) -> pd.DataFrame:
    """Tidy curves: one row per (group, grid step) with median, mean, their belts and n_seeds."""
    rng = _rng(seed)
    frames = []
    for key, group in df.groupby(list(by), sort=True):
        curves = seed_curves(group)
        grid, med = median_curve(curves)
        if grid.size == 0:
            continue
        _, mean = mean_curve(curves)
        _, med_lo, med_hi = bootstrap_belt(curves, "median", level, n_boot, rng)
        _, mean_lo, mean_hi = bootstrap_belt(curves, "mean", level, n_boot, rng)
        frame = pd.DataFrame({"env_steps": grid, "median": med, "median_lo": med_lo, "median_hi": med_hi,
                              "mean": mean, "mean_lo": mean_lo, "mean_hi": mean_hi, "n_seeds": len(curves)})
        for name, value in zip(by, key if isinstance(key, tuple) else (key,)):
            frame.insert(0, name, value)
        frames.append(frame)
    columns = list(by) + ["env_steps", "median", "median_lo", "median_hi", "mean", "mean_lo", "mean_hi", "n_seeds"]
    return pd.concat(frames, ignore_index=True)[columns] if frames else pd.DataFrame(columns=columns)


def times_to_threshold(df: pd.DataFrame, beta: float, by: Sequence[str] = ("physics", "agent"),
                       statistic: str = "median") -> pd.DataFrame:
    """t_beta per group: the first grid step where the median (or mean) curve reaches beta (inf: never)."""
    records = []
    for key, group in df.groupby(list(by), sort=True):
        curves = seed_curves(group)
        steps, values = median_curve(curves) if statistic == "median" else mean_curve(curves)
        record = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        record.update({"t": time_to_threshold(steps, values, beta), "n_seeds": len(curves),
                       "last_step": float(steps[-1]) if len(steps) else math.nan})
        records.append(record)
    return pd.DataFrame.from_records(records, columns=list(by) + ["t", "n_seeds", "last_step"])


# ---- final performance -------------------------------------------------------------------

def final_returns(df: pd.DataFrame) -> pd.DataFrame:
    """The last evaluation of every trial: one row per trial of the long table."""
    if df.empty:
        return df.copy()
    last = df.sort_values("env_steps").groupby(["stage", "trial"], sort=True).tail(1)
    return last.sort_values(["stage", "trial"]).reset_index(drop=True)


def bootstrap_ci(values: Sequence[float], statistic: str | Callable = "mean", level: float = 0.9,
                 n_boot: int = 10_000, seed: RandomState = 0, method: str = "BCa") -> tuple[float, float, float]:
    """(point estimate, lo, hi): a bootstrap CI over the values (NaNs dropped); BCa by default."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    fn = _stat(statistic)
    if x.size == 1:
        return float(fn(x)), float(x[0]), float(x[0])
    lo, hi = _bootstrap((x,), fn, level, n_boot, _rng(seed), method)
    return float(fn(x)), float(lo), float(hi)


def iqm(scores, axis=None):
    """Interquartile mean: the mean of the middle 50% (rliable's aggregate_iqm, 25% cut each side)."""
    return _scipy_stats.trim_mean(np.asarray(scores, dtype=float), proportiontocut=0.25, axis=axis)


def stratified_bootstrap_ci(scores: Mapping[object, Sequence[float]] | np.ndarray,
                            statistic: Callable = iqm, level: float = 0.9, n_boot: int = 10_000,
                            seed: RandomState = 0) -> tuple[float, float, float]:
    """(point, lo, hi) of ``statistic`` over all runs of all tasks, bootstrapping runs within each task.

    ``scores`` is rliable's (runs x tasks) matrix or ``{task: runs}`` (tasks may have different run
    counts). Each resample draws, independently per task, as many runs as the task has, with
    replacement (scipy resamples each sample on its own); the statistic sees the pooled resampled
    runs. Percentile interval, like rliable's ``get_interval_estimates``.
    """
    if isinstance(scores, Mapping):
        tasks = [np.asarray(v, dtype=float) for v in scores.values()]
    else:
        matrix = np.asarray(scores, dtype=float)
        matrix = matrix[:, None] if matrix.ndim == 1 else matrix
        tasks = [matrix[:, j] for j in range(matrix.shape[1])]
    tasks = [t[~np.isnan(t)] for t in tasks]
    tasks = [t for t in tasks if t.size]
    if not tasks:
        return math.nan, math.nan, math.nan
    point = float(statistic(np.concatenate(tasks)))
    if all(t.size == 1 for t in tasks):
        return point, point, point

    def pooled(*samples, axis=-1):
        return statistic(np.concatenate(samples, axis=axis), axis=axis)

    lo, hi = _bootstrap(tuple(tasks), pooled, level, n_boot, _rng(seed))
    return point, float(lo), float(hi)


def final_performance(df: pd.DataFrame, by: Sequence[str] = ("physics", "agent"), level: float = 0.9,
                      n_boot: int = 10_000, seed: RandomState = 0) -> pd.DataFrame:
    """Final eval return per group: n, mean, median and IQM, each with a `level` bootstrap CI."""
    rng = _rng(seed)
    finals = final_returns(df)
    records = []
    for key, group in finals.groupby(list(by), sort=True):
        x = group["eval_return"].to_numpy(float)
        record = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        record["n"] = int(x.size)
        record["final_step"] = float(group["env_steps"].median())
        for name in ("mean", "median"):
            record[name], record[f"{name}_lo"], record[f"{name}_hi"] = bootstrap_ci(x, name, level, n_boot, rng)
        record["iqm"], record["iqm_lo"], record["iqm_hi"] = bootstrap_ci(x, iqm, level, n_boot, rng)
        records.append(record)
    columns = list(by) + ["n", "final_step", "mean", "mean_lo", "mean_hi", "median", "median_lo", "median_hi",
                          "iqm", "iqm_lo", "iqm_hi"]
    return pd.DataFrame.from_records(records, columns=columns)
