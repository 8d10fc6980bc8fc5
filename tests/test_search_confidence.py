"""search.confidence: the bootstrap share of resamples that agree with a search decision, at a
fixed beta and with beta resampled from the native seeds; the bootstrap interval of t_beta."""

import math

import numpy as np
import pytest

from salas_ray.search.confidence import decision_confidence, search_confidence, time_interval


def fixed(*args, **kwargs):
    return decision_confidence(*args, **kwargs)["fixed_beta"]

STEPS = [100.0 * i for i in range(1, 11)]  # evaluations every 100 steps, budget 1000


def rising(reach_at: float, top: float = 0.0, start: float = -100.0):
    """A curve that crosses -10 (beta below) at `reach_at` and ends at `top`."""
    return {s: (top if s >= reach_at else start) for s in STEPS}


NATIVES = {i: rising(600.0) for i in range(5)}  # every native reaches beta at 600; finals 0
BETA_ARGS = dict(beta=-10.0, budget=1000.0)


def test_unanimous_seeds_give_certainty():
    fast = {i: rising(200.0) for i in range(5)}
    assert fixed(fast, NATIVES, beats=True, **BETA_ARGS)["agree"] == 1.0
    assert fixed(fast, NATIVES, beats=False, **BETA_ARGS)["agree"] == 0.0
    slow = {i: rising(900.0) for i in range(5)}
    out = decision_confidence(slow, NATIVES, beats=False, **BETA_ARGS)
    assert out == {"fixed_beta": {"agree": 1.0, "unsettled": 0.0, "resamples": 2000}}


def test_split_seeds_are_a_coin_flip():
    # 2 fast and 2 slow seeds and a fifth right at native's time: the median decides by a hair.
    split = {0: rising(200.0), 1: rising(200.0), 2: rising(900.0), 3: rising(900.0), 4: rising(600.0)}
    agree = fixed(split, NATIVES, beats=False, **BETA_ARGS)["agree"]
    assert 0.2 < agree < 0.8


def test_a_curve_early_stop_cut_short_is_unsettled_where_it_matters():
    # The dim's trials stopped at 500 without reaching beta, and natives vary around 400..800:
    # resamples whose t_native falls past 500 cannot be settled from these curves.
    cut = {i: {s: -100.0 for s in STEPS if s <= 500} for i in range(5)}
    natives = {i: rising(t) for i, t in enumerate([400.0, 400.0, 800.0, 800.0, 800.0])}
    out = fixed(cut, natives, beats=False, **BETA_ARGS)
    assert 0 < out["unsettled"] < 1 and out["agree"] + out["unsettled"] == pytest.approx(1.0)
    full = {i: {s: -100.0 for s in STEPS} for i in range(5)}  # ran the whole budget: never is never
    assert fixed(full, natives, beats=False, **BETA_ARGS)["unsettled"] == 0.0


def test_reproducible_and_per_step():
    rng = np.random.default_rng(0)
    noisy = {i: {s: float(rng.normal(-20, 15)) for s in STEPS} for i in range(6)}
    a = decision_confidence(noisy, NATIVES, beats=True, seed=3, **BETA_ARGS)
    assert a == decision_confidence(noisy, NATIVES, beats=True, seed=3, **BETA_ARGS)
    steps = [{"event": "step", "dim": 2, "t": 200.0, "t_native": 600.0},
             {"event": "step", "dim": 1, "t": None, "t_native": 600.0}]
    curves = {2: {i: rising(200.0) for i in range(3)}, 1: {i: rising(1e9) for i in range(3)}}
    out = search_confidence(steps, curves, NATIVES, **BETA_ARGS)
    assert out["2"]["fixed_beta"]["agree"] == 1.0 and out["1"]["fixed_beta"]["agree"] == 1.0  # dim 1: loses
    with pytest.raises(ValueError, match="at least one curve"):
        decision_confidence({}, NATIVES, beats=True, **BETA_ARGS)


def test_resampling_beta_moves_the_threshold_with_the_native_seeds():
    """A hand-computed case. Natives reach their final returns at 600: three end at 0, two at 50.
    r_random = -100, fraction 0.9: beta = -10 at r_native = 0. The dim plateaus at -5 from 200
    on, so at a fixed beta it always beats native. A resample whose native median is 50 (at
    least 3 of 5 draws from the two 50s: P = sum_k>=3 C(5,k) .4^k .6^(5-k) = 0.31744) has
    beta = -100 + 0.9 * 150 = 35, which the dim never reaches within the budget while native
    does at 600: it loses. So the beta-resampled agreement is 1 - 0.31744 = 0.68256."""
    natives = {i: {s: (final if s >= 600.0 else -100.0) for s in STEPS}
               for i, final in enumerate([0.0, 0.0, 0.0, 50.0, 50.0])}
    plateau = {i: {s: (-5.0 if s >= 200.0 else -100.0) for s in STEPS} for i in range(5)}
    out = decision_confidence(plateau, natives, beta=-10.0, beats=True, budget=1000.0, beta_rule=(-100.0, 0.9),
                              resamples=4000, seed=1)
    assert out["fixed_beta"]["agree"] == 1.0
    assert out["beta_resampled"]["unsettled"] == 0.0
    assert out["beta_resampled"]["agree"] == pytest.approx(1 - 0.31744, abs=0.025)
    # The same draws feed both figures: with natives that all end alike, they are identical.
    same = {i: rising(600.0) for i in range(5)}
    both = decision_confidence(plateau, same, beta=-10.0, beats=True, budget=1000.0, beta_rule=(-100.0, 0.9))
    assert both["fixed_beta"] == both["beta_resampled"]


def test_time_interval_of_t_over_seeds():
    # Seeds crossing at 200, 200, 300, 300, 900: the median crosses at 300. A resample's median
    # crosses at 900 when 3 of its 5 draws are the last seed: P = 0.0579 > 5%, so the 95th
    # percentile is 900; at 200 when 3 draws are the first two: P = 0.317, so the 5th is 200.
    curves = {i: rising(t) for i, t in enumerate([200.0, 200.0, 300.0, 300.0, 900.0])}
    iv = time_interval(curves, -10.0, 1000.0)
    assert (iv["lo"], iv["hi"], iv["n_seeds"], iv["censored"]) == (200.0, 900.0, 5, 0.0)
    # With the last seed at 600 instead of 900, nothing changes but that bound.
    curves[4] = rising(600.0)
    assert (time_interval(curves, -10.0, 1000.0)["lo"], time_interval(curves, -10.0, 1000.0)["hi"]) == (200.0, 600.0)
    # Early stop ended every curve at 500: a resample whose median has not crossed by then is
    # beyond the curves' end, and the upper bound says so (null) instead of inventing a value.
    cut = {i: {s: v for s, v in c.items() if s <= 500.0} for i, c in
           enumerate([rising(t) for t in (200.0, 300.0, 900.0, 900.0, 900.0)])}
    iv = time_interval(cut, -10.0, 1000.0)
    assert iv["hi"] is None and iv["curves_end"] == 500.0 and 0 < iv["censored"] < 1 and iv["lo"] == 200.0
    assert not math.isinf(iv["budget"])
