"""analysis.stats on data with known answers: curves, belts, time to threshold, IQM, bootstrap CIs."""

import math

import numpy as np
import pandas as pd
import pytest

from salas_ray.analysis import stats
from salas_ray.search import decision


def _frame(curves, agent="native", physics="source"):
    rows = [{"stage": "s", "agent": agent, "physics": physics, "trial": f"t{k}", "seed": k, "env_steps": step,
             "eval_return": value} for k, curve in curves.items() for step, value in curve.items()]
    return pd.DataFrame(rows)


def test_median_curve_of_a_known_set():
    curves = {0: {10: 1.0, 20: 5.0}, 1: {10: 2.0, 20: 3.0}, 2: {10: 9.0, 20: 4.0}}
    steps, med = stats.median_curve(curves)
    assert steps.tolist() == [10, 20] and med.tolist() == [2.0, 4.0]
    _, mean = stats.mean_curve(curves)
    assert mean == pytest.approx([4.0, 4.0])


def test_shared_grid_is_the_searchs_grid_exactly():
    """Irregular, offset eval steps: the median of shared_grid() is decision.median_curve, bit for bit."""
    rng = np.random.default_rng(3)
    curves = {}
    for k in range(7):
        steps = np.cumsum(rng.integers(50, 150, size=20)) + rng.integers(0, 100)
        curves[k] = dict(zip(steps.astype(float), rng.normal(size=20)))
    grid, values = stats.shared_grid(curves)
    ref_steps, ref_med = decision.median_curve(curves)
    np.testing.assert_array_equal(grid, ref_steps)
    np.testing.assert_array_equal(np.median(values, axis=0), ref_med)
    assert grid[0] == max(min(c) for c in curves.values()) and grid[-1] == min(max(c) for c in curves.values())


def test_time_to_threshold_on_a_hand_made_curve():
    steps, med = [100, 200, 300, 400], [-50.0, -20.0, -9.9, -5.0]
    assert stats.time_to_threshold(steps, med, -10.0) == 300
    assert stats.time_to_threshold(steps, med, -50.0) == 100  # >= counts
    assert stats.time_to_threshold(steps, med, 0.0) == math.inf
    # per group, from the long table: median of (0, 10, 20) at each step crosses 10 at step 200
    df = _frame({0: {100: 0.0, 200: 5.0}, 1: {100: 9.0, 200: 10.0}, 2: {100: 20.0, 200: 30.0}})
    t = stats.times_to_threshold(df, 10.0)
    assert t["t"].tolist() == [200.0] and t["n_seeds"].tolist() == [3]


def test_iqm_of_a_known_set():
    assert stats.iqm(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert stats.iqm([0, 0, 1, 1, 1, 1, 100, -100]) == pytest.approx(0.75)  # keeps 0, 1, 1, 1
    np.testing.assert_allclose(stats.iqm(np.array([[1, 2, 3, 4], [10, 20, 30, 40]]), axis=1), [2.5, 25.0])


@pytest.mark.parametrize("statistic,true", [("median", 0.0), ("mean", 0.0)])
def test_bootstrap_belts_cover_the_true_curve_about_90_percent(statistic, true):
    """Seeds drawn from N(0, 1) (+1 at the second step): ~90% of belts cover the true value."""
    rng = np.random.default_rng(1)
    reps, covered = 300, np.zeros(2)
    for r in range(reps):
        x = rng.normal(0.0, 1.0, 20)
        curves = {i: {100.0: x[i], 200.0: x[i] + 1.0} for i in range(20)}
        _, lo, hi = stats.bootstrap_belt(curves, statistic, level=0.9, n_boot=400, seed=r)
        covered += (lo <= [true, true + 1]) & ([true, true + 1] <= hi)
    assert 0.84 <= covered[0] / reps <= 0.96
    assert 0.84 <= covered[1] / reps <= 0.96


def test_belt_narrows_with_level_and_contains_the_curve():
    rng = np.random.default_rng(0)
    curves = {k: dict(zip([1.0, 2.0, 3.0], rng.normal(size=3))) for k in range(15)}
    _, med = stats.median_curve(curves)
    _, lo90, hi90 = stats.bootstrap_belt(curves, level=0.9, n_boot=1000, seed=0)
    _, lo50, hi50 = stats.bootstrap_belt(curves, level=0.5, n_boot=1000, seed=0)
    assert np.all(lo90 <= med) and np.all(med <= hi90)
    assert np.all(hi50 - lo50 <= hi90 - lo90)


def test_bootstraps_are_reproducible_given_a_seed():
    rng = np.random.default_rng(2)
    curves = {k: dict(zip([1.0, 2.0], rng.normal(size=2))) for k in range(10)}
    a = stats.bootstrap_belt(curves, seed=7)
    b = stats.bootstrap_belt(curves, seed=7)
    c = stats.bootstrap_belt(curves, seed=8)
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    x = rng.normal(size=30)
    assert stats.bootstrap_ci(x, seed=3) == stats.bootstrap_ci(x, seed=3)
    assert stats.stratified_bootstrap_ci({0: x}, seed=3) == stats.stratified_bootstrap_ci({0: x}, seed=3)
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    assert stats.bootstrap_ci(x, seed=g1) == stats.bootstrap_ci(x, seed=g2)  # a Generator works too


def test_stratified_bootstrap_resamples_within_each_task():
    """Task A all 0, task B all 10: every stratified resample keeps 5 of each, so the CI is exactly 5;
    a plain bootstrap of the pooled runs would mix the counts and spread."""
    scores = {"A": np.zeros(5), "B": np.full(5, 10.0)}
    point, lo, hi = stats.stratified_bootstrap_ci(scores, statistic=np.mean, n_boot=2000, seed=0)
    assert point == lo == hi == pytest.approx(5.0)
    _, plo, phi = stats.bootstrap_ci(np.r_[scores["A"], scores["B"]], "mean", n_boot=2000, seed=0)
    assert phi - plo > 2.0
    # rliable's (runs x tasks) matrix gives the same as the dict
    matrix = np.stack([scores["A"], scores["B"]], axis=1)
    assert stats.stratified_bootstrap_ci(matrix, statistic=np.mean, seed=0) == (point, lo, hi)


def test_iqm_ci_brackets_the_iqm_and_ignores_outliers():
    rng = np.random.default_rng(4)
    x = np.r_[rng.normal(10.0, 1.0, 40), [1e6, -1e6]]
    point, lo, hi = stats.stratified_bootstrap_ci({0: x}, level=0.9, n_boot=2000, seed=0)
    assert point == pytest.approx(stats.iqm(x)) and lo <= point <= hi
    assert 9.0 < lo and hi < 11.0


def test_final_performance_uses_each_trials_last_eval():
    df = pd.concat([
        _frame({0: {100: 0.0, 200: 1.0}, 1: {100: 0.0, 200: 3.0}}, agent="native"),
        _frame({0: {100: 0.0, 200: 7.0}, 1: {100: 0.0, 200: 7.0}}, agent="latent2"),
    ])
    df["trial"] = df["agent"] + df["trial"]
    perf = stats.final_performance(df, n_boot=500, seed=0).set_index("agent")
    assert perf.loc["native", "mean"] == 2.0 and perf.loc["native", "n"] == 2
    # Student t: sd sqrt(2), se 1, t(0.95, df=1) = 6.3138; the median needs n >= 5 at 90%.
    assert perf.loc["native", ["mean_lo", "mean_hi"]].tolist() == pytest.approx([2 - 6.3138, 2 + 6.3138], abs=1e-3)
    assert np.isnan(perf.loc["native", "median_lo"]) and np.isnan(perf.loc["native", "median_coverage"])
    assert perf.loc["latent2", ["mean", "mean_lo", "mean_hi", "iqm"]].tolist() == [7.0, 7.0, 7.0, 7.0]


def test_median_ci_is_the_order_statistic_interval_with_its_exact_coverage():
    # n = 5 at 90%: only (x_(1), x_(5)) covers >= 90%: 1 - 2 / 2^5 = 93.75%.
    assert stats.median_ci([5.0, 1.0, 4.0, 2.0, 3.0]) == (3.0, 1.0, 5.0, 0.9375)
    # n = 10: (x_(2), x_(9)), coverage 1 - 2 (1 + 10) / 2^10.
    med, lo, hi, cov = stats.median_ci(np.arange(10.0))
    assert (med, lo, hi) == (4.5, 1.0, 8.0) and cov == pytest.approx(1 - 22 / 1024)
    # Ties do not change which order statistics bound it, nor their coverage.
    assert stats.median_ci([1.0, 1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])[1:] == pytest.approx(
        (1.0, 7.0, 1 - 22 / 1024))
    # It never excludes its own point (SPEC section 9), whatever the values.
    rng = np.random.default_rng(2)
    for n in (5, 6, 9, 20):
        x = rng.standard_cauchy(n)
        med, lo, hi, cov = stats.median_ci(x)
        assert lo <= med <= hi and 0.9 <= cov < 1
    assert all(np.isnan(v) for v in stats.median_ci([1.0, 2.0, 3.0, 4.0])[1:])  # too few for 90%


def test_mean_ci_is_students_t():
    x = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    mean, lo, hi = stats.mean_ci(x, 0.9)
    half = 2.131847 * x.std(ddof=1) / np.sqrt(5)  # t(0.95, df=4)
    assert (mean, lo, hi) == pytest.approx((5.0, 5.0 - half, 5.0 + half), abs=1e-5)
    assert stats.mean_ci([3.0]) == (3.0, 3.0, 3.0)


def test_probability_of_improvement_against_a_hand_count():
    # Pairs (x, y) with x > y: 1>0; 2>0, 2=2 (half); 3>0, 3>2 -> (1 + 1.5 + 2) / 9 = 0.5.
    point, lo, hi = stats.probability_of_improvement([1.0, 2.0, 3.0], [0.0, 2.0, 5.0], n_boot=2000, seed=0)
    assert point == 0.5 and 0 <= lo <= point <= hi <= 1
    # X above every Y: 1 in every resample too; below: 0.
    assert stats.probability_of_improvement([5.0, 6.0, 7.0], [1.0, 2.0], n_boot=500) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement([1.0, 2.0], [5.0, 6.0, 7.0], n_boot=500) == (0.0, 0.0, 0.0)
    # The bootstrap statistic is the same count: a hand loop over a random pair of samples.
    rng = np.random.default_rng(0)
    x, y = rng.normal(1, 1, 7), rng.normal(0, 1, 5)
    hand = np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y])
    point, lo, hi = stats.probability_of_improvement(x, y, n_boot=2000, seed=1)
    assert point == pytest.approx(hand) and lo < point < hi


def test_belts_of_five_seeds_or_fewer_are_called_seed_range():
    assert stats.belt_label(5) == "seed range (min-max)" and stats.belt_label(2) == "seed range (min-max)"
    assert stats.belt_label(6) == "90% percentile bootstrap belt"
    assert stats.belt_label(5, statistic="mean") == "90% Student-t band"  # a mean's belt is no seed range
    assert stats.belt_caption([5, 5]) == "seed range (min-max)"
    assert "where n <= 5" in stats.belt_caption([5, 20])
    # ... and that is what the percentile belt of the median is with 5 seeds: the min-max range.
    rng = np.random.default_rng(3)
    curves = {i: {100.0: float(rng.normal()), 200.0: float(rng.normal())} for i in range(5)}
    steps, lo, hi = stats.bootstrap_belt(curves, "median", 0.9, 4000, seed=0)
    values = np.array([[c[s] for s in steps] for c in curves.values()])
    assert lo.tolist() == values.min(axis=0).tolist() and hi.tolist() == values.max(axis=0).tolist()


def test_curve_summary_is_tidy_and_matches_the_curves():
    curves = {0: {10: 1.0, 20: 5.0}, 1: {10: 2.0, 20: 3.0}, 2: {10: 9.0, 20: 4.0}}
    out = stats.curve_summary(_frame(curves), n_boot=200, seed=0)
    assert out[["physics", "agent"]].drop_duplicates().values.tolist() == [["source", "native"]]
    assert out["median"].tolist() == [2.0, 4.0] and out["n_seeds"].tolist() == [3, 3]
    assert (out["median_lo"] <= out["median"]).all() and (out["median"] <= out["median_hi"]).all()
    assert stats.curve_summary(_frame({}).reindex(columns=["physics", "agent", "trial"])).empty


def test_the_mean_curves_band_is_students_t_at_every_step():
    curves = {0: {100.0: 1.0, 200.0: 0.0}, 1: {100.0: 2.0, 200.0: 0.0}, 2: {100.0: 4.0, 200.0: 3.0}}
    steps, lo, hi = stats.t_band(curves, 0.9)
    x = np.array([1.0, 2.0, 4.0])
    half = 2.919986 * x.std(ddof=1) / np.sqrt(3)  # t(0.95, df=2)
    assert steps.tolist() == [100.0, 200.0]
    assert (lo[0], hi[0]) == pytest.approx((x.mean() - half, x.mean() + half), abs=1e-5)
    summary = stats.curve_summary(_frame(curves, agent="native"), by=("agent",), n_boot=200)
    assert summary["mean_lo"].tolist() == pytest.approx(lo.tolist()) and summary["mean_hi"].tolist() == pytest.approx(hi.tolist())
