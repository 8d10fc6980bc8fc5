"""Algorithm 1 apart from Tune: the pure decision functions, and the searcher + stopper driven by a
fake Tune loop on synthetic curves (early stop, speculation, failed seeds, save/restore)."""

import itertools
import json
import math
import random

import numpy as np
import pytest

from salas_ray.search.decision import ExhaustiveState, exhaustive_summary
from salas_ray.search import (
    BinarySearchState,
    SALASSearcher,
    SALASStopper,
    is_decided_early,
    median_curve,
    run_binary_search,
    speculative_candidates,
    time_to_threshold,
)
from salas_ray.reporting import EVAL_RETURN, EVAL_STEP
from ray.tune.search import Searcher

INF = math.inf
T_NATIVE = 500.0
BETA = 0.0


def spec_loop(K, t_of, t_native):
    """SPEC section 1 written out literally, as the reference."""
    lo, hi, evaluated = 0, len(K) - 1, {}
    while lo < hi:
        mid = (lo + hi) // 2
        evaluated[K[mid]] = t_of[K[mid]]
        if t_of[K[mid]] < t_native:
            hi = mid
        else:
            lo = mid + 1
    if K[hi] not in evaluated:
        evaluated[K[hi]] = t_of[K[hi]]
    return (K[hi] if evaluated[K[hi]] < t_native else None), list(evaluated)


def brute_force(K, t_of, t_native):
    """With a monotone predicate: the smallest k whose t beats native, else none."""
    return next((k for k in K if t_of[k] < t_native), None)


def monotone_cases():
    """Every |K| in 1..9 and every position of the true k~* (m = "none")."""
    for m in range(1, 10):
        K = tuple(sorted(random.Random(m).sample(range(1, 30), m)))
        for pos in range(m + 1):
            yield K, pos, {k: (100.0 + 40 * i if i >= pos else (INF if i % 2 else 800.0)) for i, k in enumerate(K)}


# ---- pure decision functions ---------------------------------------------------------

@pytest.mark.parametrize("K,pos,t_of", list(monotone_cases()))
def test_binary_search_matches_brute_force_and_spends_at_most_log2_plus_one(K, pos, t_of):
    result, state = run_binary_search(K, t_of, T_NATIVE)
    expected = None if pos == len(K) else K[pos]
    assert result == brute_force(K, t_of, T_NATIVE) == expected
    assert (result, [d for d, _ in state.evaluated]) == spec_loop(K, t_of, T_NATIVE)
    assert len(state.evaluated) <= math.ceil(math.log2(len(K))) + 1
    assert len({d for d, _ in state.evaluated}) == len(state.evaluated)  # no dim twice


def test_non_monotone_curves_follow_the_spec_loop_exactly():
    rng = random.Random(0)
    for _ in range(500):
        m = rng.randint(1, 9)
        K = tuple(range(1, m + 1))
        t_of = {k: rng.choice([50.0, 499.0, 500.0, 900.0, INF]) for k in K}
        result, state = run_binary_search(K, t_of, T_NATIVE)
        assert (result, [d for d, _ in state.evaluated]) == spec_loop(K, t_of, T_NATIVE)


def test_median_curve_on_the_shared_grid():
    steps, med = median_curve({0: {100: 1.0, 200: 3.0, 300: 5.0}, 1: {100: 2.0, 200: 4.0}, 2: {100: 0.0, 200: 9.0}})
    np.testing.assert_array_equal(steps, [100, 200])  # seed 1 has not reached 300 yet
    np.testing.assert_array_equal(med, [1.0, 4.0])
    # Misaligned grids: each seed contributes its latest eval at or before the grid step.
    steps, med = median_curve({0: {100: 0.0, 200: 10.0}, 1: {110: 2.0, 210: 4.0}})
    np.testing.assert_array_equal(steps, [110, 200])
    np.testing.assert_array_equal(med, [1.0, 6.0])  # (10 + 2) / 2: seed 1 still at its 110 eval
    assert median_curve({})[0].size == 0 and median_curve({0: {}})[0].size == 0


def test_time_to_threshold_and_early_decisions():
    assert time_to_threshold([100, 200, 300], [-1, 0.0, 2], 0.0) == 200
    assert time_to_threshold([100, 200], [-1, float("nan")], 0.0) == INF
    assert is_decided_early([100, 200], [-1, 1], 0.0, 500) == 200  # reached beta
    assert is_decided_early([100, 200], [-1, -1], 0.0, 500) is None  # undecided
    assert is_decided_early([100, 600], [-1, -1], 0.0, 500) == INF  # passed t_native: loses
    assert is_decided_early([], [], 0.0, 500) is None


def test_state_is_immutable_and_refuses_the_wrong_dim():
    s = BinarySearchState((1, 2, 4, 8), 500.0)
    assert s.next_dim() == 2 and speculative_candidates(s) == (1, 4)
    s2 = s.record(2, 100.0)
    assert (s.lo, s.hi, s2.lo, s2.hi) == (0, 3, 0, 1)
    with pytest.raises(ValueError, match="recorded dim 8 but the search asks for 1"):
        s2.record(8, 1.0)
    with pytest.raises(RuntimeError, match="not finished"):
        s2.result
    with pytest.raises(ValueError, match="NaN"):
        s2.record(1, float("nan"))
    # The last step's candidates include the final check of K[hi].
    s = BinarySearchState((3, 5), 500.0)
    assert s.next_dim() == 3 and speculative_candidates(s) == (5,)


# ---- bad input ---------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,message", [
    (dict(latent_dims=()), "latent_dims is empty"),
    (dict(latent_dims=(1, 3, 2)), "strictly increasing.*\\(1, 2, 3\\)"),
    (dict(latent_dims=(1, 1, 2)), "strictly increasing"),
    (dict(num_seeds=0), "num_seeds must be an int >= 1"),
    (dict(beta=float("nan")), "beta must be a number"),
    (dict(t_native=None), "t_native is missing"),
    (dict(t_native=0), "t_native must be a number > 0"),
    (dict(t_native=-5.0), "t_native must be a number > 0"),
    (dict(latent_dims=(1, 2, 5)), "latent dim 5 is above the env's native action dim 4: keep latent_dims within 1..4"),
    (dict(min_seeds=3), "min_seeds must be in 1..num_seeds"),
])
def test_bad_input_is_refused_before_any_trial(kwargs, message):
    args = dict(latent_dims=(1, 2, 3), num_seeds=2, beta=0.0, t_native=500.0, native_dim=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        SALASSearcher(**args)


# ---- the searcher and stopper under a fake Tune loop -------------------------------------

GRID = [100.0 * i for i in range(1, 11)]  # eval every 100 steps, budget 1000


def seed_curves(t, num_seeds):
    """Per-seed curves whose median first reaches BETA at step t (never if t is inf)."""
    out = {}
    for s in range(num_seeds):
        shift = (s - num_seeds // 2) * 100  # seeds cross before / at / after t
        cross = INF if math.isinf(t) else t + shift
        out[s] = [(step, (1.0 + s if step >= cross else -1.0 - s)) for step in GRID]
    return out


class FakeTune:
    """Just enough of Tune's loop: suggest while there is capacity, one result per running trial
    per tick, stopper first, then on_trial_result, then on_trial_complete when stopped/at budget."""

    def __init__(self, searcher, curves, capacity, fail=()):
        self.searcher, self.curves, self.capacity, self.fail = searcher, curves, capacity, set(fail)
        self.stopper = SALASStopper(searcher, max_env_steps=GRID[-1])
        self.running, self.finished, self.n, self.results = {}, False, 0, 0
        self.stopped_early = []

    def run(self, max_ticks=10_000):
        for _ in range(max_ticks):
            self.step()
            if self.finished and not self.running:
                return
        raise AssertionError("fake Tune loop did not finish")

    def step(self):
        while not self.finished and len(self.running) < self.capacity:
            tid = f"t{self.n:03d}"
            cfg = self.searcher.suggest(tid)
            if cfg == Searcher.FINISHED:
                self.finished = True
            elif cfg is None:
                break
            else:
                self.n += 1
                self.running[tid] = (cfg["action_map"]["dim"], cfg["seed"], iter(
                    self.curves[cfg["action_map"]["dim"]][cfg["seed"]]))
        for tid in list(self.running):
            dim, seed, it = self.running[tid]
            point = next(it, None)
            if (dim, seed) in self.fail and point is not None and point[0] >= 300:
                del self.running[tid]
                self.searcher.on_trial_complete(tid, error=True)
                continue
            step, ret = point
            result = {"evaluation": {"env_steps_sampled_lifetime_at_evaluation": step,
                                     "env_runners": {"episode_return_mean": ret}},
                      "num_env_steps_sampled_lifetime": step}
            self.results += 1
            if self.stopper(tid, result):
                if step < GRID[-1]:
                    self.stopped_early.append((dim, seed, step))
                del self.running[tid]
                self.searcher.on_trial_complete(tid, result={EVAL_STEP: step, EVAL_RETURN: ret,
                                                             "num_env_steps_sampled_lifetime": step})
            else:
                self.searcher.on_trial_result(tid, {EVAL_STEP: step, EVAL_RETURN: ret})


def fake_search(K, t_of, num_seeds=3, capacity=None, fail=(), tmp_path=None, **kw):
    curves = {k: seed_curves(t_of[k], num_seeds) for k in K}
    log = None if tmp_path is None else str(tmp_path / "search_log.jsonl")
    searcher = SALASSearcher(K, num_seeds, BETA, T_NATIVE, native_dim=max(K), log_path=log, **kw)
    fake = FakeTune(searcher, curves, capacity or num_seeds * (3 if kw.get("speculative") else 1), fail)
    fake.run()
    return searcher, fake


@pytest.mark.parametrize("K,pos,t_of", list(monotone_cases())[::3])
def test_searcher_early_stop_and_speculation_never_change_k_star(K, pos, t_of):
    t_of = {k: (INF if math.isinf(t) else float(int(t) // 100 * 100 + 100)) for k, t in t_of.items()}
    expected, state = run_binary_search(K, t_of, T_NATIVE)
    results = {}
    for early, spec in itertools.product((False, True), (False, True)):
        s, fake = fake_search(K, t_of, early_stop=early, speculative=spec)
        assert s.done and s.failure is None
        results[early, spec] = (s.result, tuple(d for d, _ in s.state.evaluated))
        if not early and not spec:
            assert fake.stopped_early == [] and s.state.evaluated == state.evaluated  # exact paper t's
        if not spec:  # without speculation only the evaluated dims were ever trained
            assert {r["dim"] for r in s.trials.values()} == {d for d, _ in state.evaluated}
    assert set(results.values()) == {(expected, tuple(d for d, _ in state.evaluated))}


def test_early_stop_stops_a_decided_dimension_and_saves_steps(tmp_path):
    K, t_of = (1, 2, 3, 4), {1: INF, 2: 200.0, 3: 200.0, 4: 100.0}
    paper, _ = fake_search(K, t_of, early_stop=False)
    early, fake = fake_search(K, t_of, early_stop=True, tmp_path=tmp_path)
    assert paper.result == early.result == 2
    assert sum(early.timesteps_spent().values()) < sum(paper.timesteps_spent().values())
    # Dim 2 is decided when its last seed reports 200 (median reaches beta), dim 1 when the grid
    # reaches t_native = 500 without it; the other seeds stop at their next result.
    last = {}
    for d, _, step in fake.stopped_early:
        last[d] = max(last.get(d, 0), step)
    # (dim 1's seeds start as dim 2's free their slots, one tick apart, so the last stops at 700.)
    assert last[2] == 300.0 and 500.0 <= last[1] <= 700.0
    steps = [json.loads(line) for line in open(tmp_path / "search_log.jsonl")]
    assert [(r["dim"], r["decision"], r["t"]) for r in steps if r["event"] == "step"] == [
        (2, "left", 200.0), (1, "right", None)]
    assert steps[-1]["event"] == "done" and steps[-1]["result"] == 2
    first = next(r for r in steps if r["event"] == "step")
    assert {"lo", "hi", "dim", "seeds_finished", "t", "t_native", "decision", "timesteps_spent"} <= set(first)


def test_speculation_cancels_the_losing_branch():
    K, t_of = tuple(range(1, 8)), {k: (100.0 if k >= 2 else INF) for k in range(1, 8)}
    t_of[4] = 100.0
    s, fake = fake_search(K, t_of, speculative=True, early_stop=True)
    assert s.result == 2
    # First step: dim 4, speculating dims 2 (if 4 wins) and 6 (if it loses); 4 wins -> 6 cancelled.
    assert 6 in s.cancelled and {r["dim"] for r in s.trials.values()} >= {2, 4, 6}
    assert all(dim in s.cancelled or dim in s.state.times for dim in {r["dim"] for r in s.trials.values()})
    assert any(d == 6 for d, _, _ in fake.stopped_early)


def test_a_failed_seed_is_reported_and_the_rest_decide(tmp_path):
    K, t_of = (1, 2, 3), {1: INF, 2: 200.0, 3: 200.0}
    s, _ = fake_search(K, t_of, fail=[(2, 0)], early_stop=False, tmp_path=tmp_path, min_seeds=2)
    assert s.result == 2
    log = [json.loads(line) for line in open(tmp_path / "search_log.jsonl")]
    assert any(r["event"] == "seed_failed" and r["dim"] == 2 and r["seed"] == 0 for r in log)
    assert [r["seeds_finished"] for r in log if r["event"] == "step"][0] == 2
    # Too few seeds left: the search ends, saying why, instead of deciding on noise.
    s, _ = fake_search(K, t_of, fail=[(2, 0), (2, 1)], early_stop=False, min_seeds=2)
    assert s.done and s.result is None and "only 1 of 3 seeds" in s.failure
    assert s.suggest("next") == Searcher.FINISHED


def test_save_restore_mid_search_gives_the_same_answer(tmp_path):
    K, t_of = (1, 2, 3, 4, 5), {1: INF, 2: INF, 3: 300.0, 4: 200.0, 5: 100.0}
    curves = {k: seed_curves(t_of[k], 2) for k in K}
    log = str(tmp_path / "search_log.jsonl")
    searcher = SALASSearcher(K, 2, BETA, T_NATIVE, native_dim=5, log_path=log)
    fake = FakeTune(searcher, curves, 2)
    while len(searcher.state.evaluated) < 1:
        fake.step()
    searcher.save(str(tmp_path / "ckpt.pkl"))
    fake.step()  # one more eval point after the snapshot: kept in the records file
    fresh = SALASSearcher(K, 2, BETA, T_NATIVE, native_dim=5, log_path=log)
    fresh.restore(str(tmp_path / "ckpt.pkl"))
    known = set(fresh.trials)
    assert known < set(searcher.trials)  # trials suggested after the snapshot are unknown, as to Tune
    assert {t: fresh.trials[t]["curve"] for t in known} == {t: searcher.trials[t]["curve"] for t in known}
    fake.running = {t: v for t, v in fake.running.items() if t in known}
    fake.searcher = fresh
    fake.stopper.searcher = fresh

    fake.run()
    assert fresh.result == run_binary_search(K, t_of, T_NATIVE)[0] == 3
    assert len({(r["dim"], r["seed"]) for r in fresh.trials.values()}) == len(fresh.trials)
    lines = [json.loads(line) for line in open(log)]
    assert [r["dim"] for r in lines if r["event"] == "step"] == [d for d, _ in fresh.state.evaluated]


def test_the_stopper_finds_the_live_searcher_after_unpickling():
    """Tune pickles the stopper with each experiment snapshot and restores that copy."""
    import pickle

    searcher = SALASSearcher((1, 2), 2, BETA, T_NATIVE, native_dim=2)
    stopper = SALASStopper(searcher, max_env_steps=1000)
    both = pickle.loads(pickle.dumps({"searcher": searcher, "stopper": stopper}))  # tuner.pkl
    assert both["stopper"].searcher is both["searcher"]
    snapshot = pickle.loads(pickle.dumps(stopper))  # experiment_state's copy of the stopper
    assert snapshot.searcher is both["searcher"]  # the latest unpickled searcher is the live one


# ---- search.mode exhaustive ---------------------------------------------------------------

def test_exhaustive_summary_compares_the_pick_with_the_argmin():
    # A non-monotone case: dim 1 never reaches, 2 beats native, 3 is the fastest, 4 loses.
    K, t_of = (1, 2, 3, 4), {1: INF, 2: 300.0, 3: 200.0, 4: 500.0}
    out = exhaustive_summary(K, t_of, 400.0)
    assert out == {"argmin": [3], "t_min": 200.0, "binary_pick": 2, "binary_path": [2, 1],
                   "pick_is_argmin": False, "beats_monotone": False, "t_unimodal": True}
    # Monotone, pick = argmin (ties listed); "none helps" agrees when no dim beats native.
    out = exhaustive_summary(K, {1: 300.0, 2: 200.0, 3: 200.0, 4: 250.0}, 400.0)
    assert out["argmin"] == [2, 3] and out["binary_pick"] == 1 and not out["pick_is_argmin"]
    out = exhaustive_summary(K, {1: INF, 2: 200.0, 3: 200.0, 4: 250.0}, 400.0)
    assert out["binary_pick"] == 2 and out["pick_is_argmin"] and out["beats_monotone"] and out["t_unimodal"]
    none = exhaustive_summary(K, {k: 900.0 for k in K}, 400.0)
    assert none["binary_pick"] is None and none["pick_is_argmin"] and none["argmin"] == [1, 2, 3, 4]
    assert not exhaustive_summary(K, {1: 100.0, 2: 300.0, 3: 200.0, 4: 400.0}, 500.0)["t_unimodal"]


def test_exhaustive_state_measures_every_dim_in_order():
    state = ExhaustiveState((1, 2, 4), 400.0)
    order = []
    while not state.done:
        order.append(state.next_dim())
        state = state.record(state.next_dim(), {1: INF, 2: 300.0, 4: 100.0}[state.next_dim()])
    assert order == [1, 2, 4] and state.result == 2 == run_binary_search((1, 2, 4), state.times, 400.0)[0]
    with pytest.raises(ValueError, match="asks for None"):
        state.record(1, 5.0)


@pytest.mark.parametrize("K,pos,t_of", list(monotone_cases())[::5])
def test_exhaustive_mode_trains_every_dim_and_picks_what_the_binary_search_picks(K, pos, t_of, tmp_path):
    t_of = {k: (INF if math.isinf(t) else float(int(t) // 100 * 100 + 100)) for k, t in t_of.items()}
    binary, _ = fake_search(K, t_of)
    exhaustive, fake = fake_search(K, t_of, search_mode="exhaustive", tmp_path=tmp_path)
    assert exhaustive.done and exhaustive.failure is None
    assert [d for d, _ in exhaustive.state.evaluated] == list(K)  # every dim, in K's order
    assert {r["dim"] for r in exhaustive.trials.values()} == set(K)
    assert exhaustive.result == binary.result  # the same seeds give the same t: the same pick
    assert {d: t for d, t in binary.state.evaluated} == {d: exhaustive.state.times[d] for d, _ in
                                                        binary.state.evaluated}
    done = [json.loads(line) for line in open(tmp_path / "search_log.jsonl")][-1]
    assert done["event"] == "done" and done["mode"] == "exhaustive"
    assert done["exhaustive"]["binary_pick"] == binary.result
    assert done["exhaustive"]["binary_path"] == [d for d, _ in binary.state.evaluated]


def test_an_unknown_search_mode_is_refused():
    with pytest.raises(ValueError, match="search_mode 'grid': must be one of binary, exhaustive"):
        SALASSearcher((1, 2), 2, BETA, T_NATIVE, native_dim=2, search_mode="grid")


def test_an_exhaustive_search_restored_mid_way_measures_the_rest(tmp_path):
    K, t_of = (1, 2, 3), {1: INF, 2: 300.0, 3: 100.0}
    curves = {k: seed_curves(t_of[k], 2) for k in K}
    log = str(tmp_path / "search_log.jsonl")
    searcher = SALASSearcher(K, 2, BETA, T_NATIVE, native_dim=3, log_path=log, search_mode="exhaustive")
    fake = FakeTune(searcher, curves, 2)
    while len(searcher.state.evaluated) < 1:
        fake.step()
    searcher.save(str(tmp_path / "ckpt.pkl"))
    fresh = SALASSearcher(K, 2, BETA, T_NATIVE, native_dim=3, log_path=log)  # Tune rebuilds, then restores
    fresh.restore(str(tmp_path / "ckpt.pkl"))
    assert fresh.search_mode == "exhaustive" and fresh.state.evaluated == searcher.state.evaluated
    fake.running = {t: v for t, v in fake.running.items() if t in fresh.trials}
    fake.searcher = fake.stopper.searcher = fresh
    fake.run()
    assert [d for d, _ in fresh.state.evaluated] == [1, 2, 3] and fresh.result == 2


def test_a_seed_the_full_disk_stopped_is_no_failed_seed_and_resumes_in_the_next_run(tmp_path):
    from salas_ray.search.searcher import RUNNING, STOPPED_BY_STORAGE

    log = str(tmp_path / "search_log.jsonl")
    searcher = SALASSearcher((1, 2, 3), 2, BETA, T_NATIVE, native_dim=3, log_path=log)
    stopper = SALASStopper(searcher)
    a, b = searcher.suggest("a"), searcher.suggest("b")  # the two seeds of dim 2
    assert a["action_map"]["dim"] == b["action_map"]["dim"] == 2
    for tid in ("a", "b"):
        stopper(tid, {EVAL_STEP: 100.0, EVAL_RETURN: -1.0})  # below beta: dim 2 undecided
    folder = tmp_path / f"latent2_seed{a['seed']}"  # where Tune writes the trial's error
    folder.mkdir()
    (folder / "error.txt").write_text("Failure # 1 (occurred at now)\nOSError: [Errno 28] No space left on device\n")
    searcher.on_trial_complete("a", error=True)
    assert searcher.trials["a"]["status"] == STOPPED_BY_STORAGE and searcher.storage_full
    assert searcher.suggest("c") is None  # nothing new onto a full disk
    assert not stopper.stop_all()  # seed b still runs
    stopper("b", {EVAL_STEP: 200.0, EVAL_RETURN: 1.0})
    searcher.on_trial_complete("b", result={EVAL_STEP: 200.0, EVAL_RETURN: 1.0})
    assert 2 not in searcher.state.times  # never decided without seed a
    assert stopper.stop_all()  # nothing runs any more: the run stops
    events = [json.loads(line)["event"] for line in open(log)]
    assert "seed_failed" not in events and "done" not in events
    searcher.save(str(tmp_path / "ckpt.pkl"))  # the next run: Tune resumes trial a
    fresh = SALASSearcher((1, 2, 3), 2, BETA, T_NATIVE, native_dim=3, log_path=log)
    fresh.restore(str(tmp_path / "ckpt.pkl"))
    assert fresh.trials["a"]["status"] == RUNNING and not fresh.storage_full
    fresh.on_trial_result("a", {EVAL_STEP: 200.0, EVAL_RETURN: 1.0})
    fresh.on_trial_complete("a", result={EVAL_STEP: 200.0, EVAL_RETURN: 1.0})
    assert fresh.state.times[2] == 200.0  # decided on both seeds, as an undisturbed run


def test_a_seed_that_failed_for_another_reason_is_a_failed_seed(tmp_path):
    log = str(tmp_path / "search_log.jsonl")
    searcher = SALASSearcher((1, 2, 3), 2, BETA, T_NATIVE, native_dim=3, log_path=log, min_seeds=1)
    a, _ = searcher.suggest("a"), searcher.suggest("b")
    folder = tmp_path / f"latent2_seed{a['seed']}"
    folder.mkdir()
    (folder / "error.txt").write_text("Failure # 1 (occurred at now)\nOSError: [Errno 28] No space left on device\n"
                                      "Failure # 2 (occurred at later)\nValueError: NaN in the critic loss\n")
    searcher.on_trial_complete("a", error=True)  # its last failure was not the disk
    assert searcher.trials["a"]["status"] == "failed" and not searcher.storage_full
