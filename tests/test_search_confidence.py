"""search.confidence: the bootstrap share of resamples that agree with a search decision."""

import numpy as np
import pytest

from salas_ray.search.confidence import decision_confidence, search_confidence

STEPS = [100.0 * i for i in range(1, 11)]  # evaluations every 100 steps, budget 1000


def rising(reach_at: float, top: float = 0.0, start: float = -100.0):
    """A curve that crosses -10 (beta below) at `reach_at` and ends at `top`."""
    return {s: (top if s >= reach_at else start) for s in STEPS}


NATIVES = {i: rising(600.0) for i in range(5)}  # every native reaches beta at 600; finals 0
BETA_ARGS = dict(beta=-10.0, budget=1000.0)


def test_unanimous_seeds_give_certainty():
    fast = {i: rising(200.0) for i in range(5)}
    assert decision_confidence(fast, NATIVES, beats=True, **BETA_ARGS)["agree"] == 1.0
    assert decision_confidence(fast, NATIVES, beats=False, **BETA_ARGS)["agree"] == 0.0
    slow = {i: rising(900.0) for i in range(5)}
    out = decision_confidence(slow, NATIVES, beats=False, **BETA_ARGS)
    assert out == {"agree": 1.0, "unsettled": 0.0, "resamples": 2000}


def test_split_seeds_are_a_coin_flip():
    # 2 fast and 2 slow seeds and a fifth right at native's time: the median decides by a hair.
    split = {0: rising(200.0), 1: rising(200.0), 2: rising(900.0), 3: rising(900.0), 4: rising(600.0)}
    agree = decision_confidence(split, NATIVES, beats=False, **BETA_ARGS)["agree"]
    assert 0.2 < agree < 0.8


def test_a_curve_early_stop_cut_short_is_unsettled_where_it_matters():
    # The dim's trials stopped at 500 without reaching beta, and natives vary around 400..800:
    # resamples whose t_native falls past 500 cannot be settled from these curves.
    cut = {i: {s: -100.0 for s in STEPS if s <= 500} for i in range(5)}
    natives = {i: rising(t) for i, t in enumerate([400.0, 400.0, 800.0, 800.0, 800.0])}
    out = decision_confidence(cut, natives, beats=False, **BETA_ARGS)
    assert 0 < out["unsettled"] < 1 and out["agree"] + out["unsettled"] == pytest.approx(1.0)
    full = {i: {s: -100.0 for s in STEPS} for i in range(5)}  # ran the whole budget: never is never
    assert decision_confidence(full, natives, beats=False, **BETA_ARGS)["unsettled"] == 0.0


def test_reproducible_and_per_step():
    rng = np.random.default_rng(0)
    noisy = {i: {s: float(rng.normal(-20, 15)) for s in STEPS} for i in range(6)}
    a = decision_confidence(noisy, NATIVES, beats=True, seed=3, **BETA_ARGS)
    assert a == decision_confidence(noisy, NATIVES, beats=True, seed=3, **BETA_ARGS)
    steps = [{"event": "step", "dim": 2, "t": 200.0, "t_native": 600.0},
             {"event": "step", "dim": 1, "t": None, "t_native": 600.0}]
    curves = {2: {i: rising(200.0) for i in range(3)}, 1: {i: rising(1e9) for i in range(3)}}
    out = search_confidence(steps, curves, NATIVES, **BETA_ARGS)
    assert out["2"]["agree"] == 1.0 and out["1"]["agree"] == 1.0  # dim 1: loses, as decided
    with pytest.raises(ValueError, match="at least one curve"):
        decision_confidence({}, NATIVES, beats=True, **BETA_ARGS)
