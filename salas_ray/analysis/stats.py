"""Statistics over seeds: median and mean curves with bootstrap belts, time to threshold, final
performance and IQM with (stratified) bootstrap confidence intervals.

Curves live on the search's *shared evaluation grid* and the median curve and t are computed by
``salas_ray.search.decision`` itself, so a t printed by the analysis is the t the search used.
Bootstraps are ``scipy.stats.bootstrap`` (vectorized over resamples and grid steps), at ``level``
(the paper's 90% by default); each takes a seed (or a numpy Generator) and is reproducible.
Curve belts are percentile intervals: with n <= 5 seeds the 90% percentile belt of the median is
exactly the seeds' min-max range, and is labelled so (``belt_label``). Final performance gets a
distribution-free order-statistic CI for the median (its exact coverage stated, >= the level) and
a Student-t CI for the mean: at 5 seeds BCa intervals of a median are erratic and bootstrap
intervals undercover (benchmarks/experiments/ci_coverage.py measures all of them). Comparisons of two agents
add rliable's probability of improvement with a bootstrap interval.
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
    "belt_caption",
    "belt_label",
    "t_band",
    "bootstrap_belt",
    "bootstrap_ci",
    "curve_summary",
    "final_performance",
    "final_returns",
    "iqm",
    "mean_ci",
    "mean_curve",
    "median_ci",
    "probability_of_improvement",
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


#: Up to this many seeds a 90% percentile bootstrap belt of the median is the seeds' min-max range.
SEED_RANGE_MAX_N = 5


def belt_label(n_seeds: int, level: float = 0.9, statistic: str = "median") -> str:
    """What a curve belt over `n_seeds` seeds is, in words for a figure or a table (SPEC section 9).

    Median belts are percentile bootstraps (the seeds' min-max range at n <= 5); mean belts are
    pointwise Student-t bands, like the final mean's CI (a bootstrap of a 5-seed mean undercovers:
    benchmarks/experiments/ci_coverage.py)."""
    if statistic == "mean":
        return f"{int(round(level * 100))}% Student-t band"
    if n_seeds <= SEED_RANGE_MAX_N:
        return "seed range (min-max)"
    return f"{int(round(level * 100))}% percentile bootstrap belt"


def belt_caption(seed_counts: Sequence[int], level: float = 0.9, statistic: str = "median") -> str:
    """The belts of curves over these seed counts, in one phrase."""
    kinds = {belt_label(int(n), level, statistic) for n in seed_counts}
    if len(kinds) == 1:
        return kinds.pop()
    return (f"{belt_label(SEED_RANGE_MAX_N, level)} where n <= {SEED_RANGE_MAX_N}, "
            f"else {belt_label(SEED_RANGE_MAX_N + 1, level)}")


def t_band(curves: Curves, level: float = 0.9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, lo, hi): the pointwise Student-t interval of the mean curve over seeds."""
    grid, values = shared_grid(curves)
    if grid.size == 0:
        return grid, np.zeros(0), np.zeros(0)
    mean = values.mean(axis=0)
    n = values.shape[0]
    if n == 1:
        return grid, mean.copy(), mean.copy()
    half = _scipy_stats.t.ppf((1 + level) / 2, n - 1) * values.std(axis=0, ddof=1) / math.sqrt(n)
    return grid, mean - half, mean + half


def curve_summary(df: pd.DataFrame, by: Sequence[str] = ("physics", "agent"), level: float = 0.9,
                  n_boot: int = 2000, seed: RandomState = 0) -> pd.DataFrame:
    """Tidy curves: one row per (group, grid step) with median, mean, their belts (percentile
    bootstrap of the median, Student-t band of the mean) and n_seeds."""
    rng = _rng(seed)
    frames = []
    for key, group in df.groupby(list(by), sort=True):
        curves = seed_curves(group)
        grid, med = median_curve(curves)
        if grid.size == 0:
            continue
        _, mean = mean_curve(curves)
        _, med_lo, med_hi = bootstrap_belt(curves, "median", level, n_boot, rng)
        _, mean_lo, mean_hi = t_band(curves, level)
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


def median_ci(values: Sequence[float], level: float = 0.9) -> tuple[float, float, float, float]:
    """(median, lo, hi, coverage): the distribution-free CI of the median from order statistics
    (``scipy.stats.quantile_test``), whose exact coverage under any continuous distribution is
    `coverage` >= `level` (n = 5 at 90%: the min-max range, 93.75%). NaN bounds when n is too
    small for the level (n < 5 at 90%); NaNs in `values` are dropped."""
    x = np.asarray(values, dtype=float)
    x = np.sort(x[~np.isnan(x)])
    if x.size == 0:
        return math.nan, math.nan, math.nan, math.nan
    med = float(np.median(x))
    ci = _scipy_stats.quantile_test(x, q=med, p=0.5).confidence_interval(confidence_level=level)
    lo, hi = float(ci.low), float(ci.high)
    if math.isnan(lo) or math.isnan(hi):
        return med, math.nan, math.nan, math.nan
    # lo = x_(j), hi = x_(n+1-j) with j the largest order whose coverage reaches `level`: covered
    # unless fewer than j of the n draws fall on either side of the median. A function of n and
    # the level alone (read off the values, ties would name the wrong j).
    coverage = min(c for c in (1.0 - 2.0 * float(_scipy_stats.binom.cdf(j - 1, x.size, 0.5))
                               for j in range(1, x.size // 2 + 1)) if c >= level)
    return med, lo, hi, coverage


def mean_ci(values: Sequence[float], level: float = 0.9) -> tuple[float, float, float]:
    """(mean, lo, hi): the Student-t CI of the mean (exact for normal returns; see ci_coverage.py
    for skewed and bimodal ones); NaNs dropped; one value: a zero-width interval."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if x.size == 1 or np.all(x == x[0]):
        return mean, mean, mean
    ci = _scipy_stats.ttest_1samp(x, popmean=0.0).confidence_interval(confidence_level=level)
    return mean, float(ci.low), float(ci.high)


def probability_of_improvement(x: Sequence[float], y: Sequence[float], level: float = 0.9,
                               n_boot: int = 10_000, seed: RandomState = 0) -> tuple[float, float, float]:
    """(P(X > Y), lo, hi): rliable's probability of improvement of X's runs over Y's (one task:
    the Mann-Whitney U of X > Y over |X||Y|, ties counting half), with a percentile bootstrap
    interval that resamples X's and Y's runs independently (rliable's stratified bootstrap for
    one task; rliable.library's own needs arch < 8, which does not import beside pandas 3)."""
    from rliable.metrics import probability_of_improvement as rliable_poi

    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    point = float(rliable_poi(a[:, None], b[:, None]))
    if a.size == 1 and b.size == 1:
        return point, point, point

    def statistic(xs, ys, axis=-1):  # vectorized: the same pairwise count as rliable's U statistic
        diff = np.moveaxis(xs, axis, -1)[..., :, None] - np.moveaxis(ys, axis, -1)[..., None, :]
        return ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(-2, -1))

    lo, hi = _bootstrap((a, b), statistic, level, n_boot, _rng(seed))
    return point, float(lo), float(hi)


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
    """Final eval return per group: n, mean (Student-t CI), median (order-statistic CI, with its
    exact coverage in `median_coverage`) and IQM (percentile bootstrap CI, as rliable's)."""
    rng = _rng(seed)
    finals = final_returns(df)
    records = []
    for key, group in finals.groupby(list(by), sort=True):
        x = group["eval_return"].to_numpy(float)
        record = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        record["n"] = int(x.size)
        record["final_step"] = float(group["env_steps"].median())
        record["mean"], record["mean_lo"], record["mean_hi"] = mean_ci(x, level)
        record["median"], record["median_lo"], record["median_hi"], record["median_coverage"] = median_ci(x, level)
        record["iqm"], record["iqm_lo"], record["iqm_hi"] = bootstrap_ci(x, iqm, level, n_boot, rng, "percentile")
        records.append(record)
    columns = list(by) + ["n", "final_step", "mean", "mean_lo", "mean_hi", "median", "median_lo", "median_hi",
                          "median_coverage", "iqm", "iqm_lo", "iqm_hi"]
    return pd.DataFrame.from_records(records, columns=columns)
