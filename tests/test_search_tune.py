"""The search with real Tune, real TD3 trials and a real env (tiny budgets, 2 seeds, 2 CPUs)."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from salas_ray.search import SALASSearcher, read_search_result, resume_search, run_search

from tests.helpers import latest_experiment_state, overlap, read_rows, trial_spans, wait_for, wait_for_ray_to_free

ENV = "salas/ReacherTracker4-v3"
K = (1, 2, 3, 4)

CONFIG_SRC = """
import salas_ray.envs  # noqa: F401  (registers the salas/ env ids: importing salas_ray.td3 registers none)
from salas_ray.td3 import TD3Config

def tiny_config():
    # 100-step episodes; one iteration = 200 env steps = one eval point; no updates before 200 steps.
    return (TD3Config().environment("salas/ReacherTracker4-v3", env_config={"max_episode_steps": 100})
            .training(num_steps_sampled_before_learning_starts=200, train_batch_size_per_learner=32,
                      replay_buffer_config={"capacity": 5000})
            .rl_module(model_config={"actor_hiddens": [32, 32], "critic_hiddens": [32, 32]})
            .reporting(min_sample_timesteps_per_iteration=200)
            .evaluation(evaluation_interval=1, evaluation_duration=1, evaluation_duration_unit="episodes"))
"""
_ns = {}
exec(CONFIG_SRC, _ns)
tiny_config = _ns["tiny_config"]


@pytest.fixture(scope="module")
def spaces_path(tmp_path_factory):
    from salas_ray.latent import fit_latent_spaces

    path = str(tmp_path_factory.mktemp("latent") / "latent_spaces.npz")
    fit_latent_spaces(np.tanh(np.random.default_rng(0).normal(size=(500, 4))), metadata={"env": ENV}).save(path)
    return path


def _results(trial_dir):
    return read_rows(os.path.join(trial_dir, "result.json"))


def _trial_dirs(exp):
    return sorted(d for d in os.listdir(exp) if d.startswith("latent"))


def test_pending_trial_limit_is_lifted_for_the_searcher():
    """Ray issue 63770: a bare custom searcher gets 1 pending trial; ours gets num_seeds."""
    from ray.tune.execution.tune_controller import _get_max_pending_trials
    from ray.tune.search import ConcurrencyLimiter, SearchGenerator

    s = SALASSearcher(K, 2, 0.0, 100.0, native_dim=4)
    assert _get_max_pending_trials(SearchGenerator(s)) == 1
    limited = ConcurrencyLimiter(s, max_concurrent=2)  # what TuneConfig(max_concurrent_trials=2) builds
    assert _get_max_pending_trials(SearchGenerator(limited)) == 2
    assert not limited._limit_concurrency  # the limiter passes every call through to the searcher


@pytest.mark.slow
def test_search_finds_the_smallest_dim_and_runs_seeds_concurrently(ray_session, spaces_path, tmp_path):
    # beta far below any return: every dim reaches it at its first eval (200 < t_native) -> go left.
    # The budget is far beyond that first eval, so a seed ends only by its dim's early stop, which
    # needs both seeds' first evaluation: a seed whose sibling's worker process starts late (a busy
    # machine) waits for it, rather than running its whole budget alone before the sibling starts.
    res = run_search(tiny_config(), spaces_path, K, num_seeds=2, beta=-1e9, t_native=1e6, max_env_steps=4000,
                     storage_path=str(tmp_path), name="low")
    assert (res.k_star, res.status) == (1, "found")
    assert res.times == {2: 200.0, 1: 200.0}
    exp = res.experiment_path
    assert _trial_dirs(exp) == ["latent1_seed0", "latent1_seed1", "latent2_seed0", "latent2_seed1"]
    # The seeds of the first dim were suggested together (one right after the other), before
    # either trial started, let alone produced a result; and the two trials ran at the same time:
    # each started (Tune's record of the trial going RUNNING) before the other's last result.
    suggested = [r for r in res.log if r["event"] == "suggested"]
    assert [(r["dim"], r["seed"]) for r in suggested] == [(2, 0), (2, 1), (1, 0), (1, 1)]
    first_two = res.log.index(suggested[0])
    assert res.log[first_two + 1] is suggested[1], res.log[:first_two + 2]
    spans = trial_spans(exp)
    dim2 = {s: spans[f"latent2_seed{s}"] for s in (0, 1)}
    assert max(suggested[0]["time"], suggested[1]["time"]) < min(start for start, _ in dim2.values()), (
        suggested[:2], dim2)
    assert overlap(list(dim2.values())), dim2
    first = {s: _results(os.path.join(exp, f"latent2_seed{s}")) for s in (0, 1)}
    # Early stop: once dim 2 is decided, each of its trials reports at most one more result.
    decided_at = next(r["time"] for r in res.log if r["event"] == "step" and r["dim"] == 2)
    assert next(r for r in res.log if r["event"] == "step")["decided_early"]
    assert all(sum(x["timestamp"] > decided_at + 1 for x in r) <= 1 for r in first.values())
    assert all(r[-1]["num_env_steps_sampled_lifetime"] < 4000 for r in first.values())  # stopped, not finished
    # Live Tune result fields written into every result.
    assert first[0][0]["salas_search"]["trial_dim"] == 2 and "lo_dim" in first[0][0]["salas_search"]
    step_lines = [r for r in res.log if r["event"] == "step"]
    assert [(r["dim"], r["decision"], r["seeds_finished"]) for r in step_lines] == [(2, "left", 2), (1, "left", 2)]


@pytest.mark.slow
def test_search_reports_none_when_no_dim_beats_native(ray_session, spaces_path, tmp_path):
    # beta unreachable and t_native below the first eval: every dim loses at its first eval.
    res = run_search(tiny_config(), spaces_path, (1, 2, 3), num_seeds=2, beta=1e9, t_native=150.0,
                     max_env_steps=600, storage_path=str(tmp_path), name="high")
    assert (res.k_star, res.status) == (None, "none")
    assert list(res.times) == [2, 3] and all(t == float("inf") for t in res.times.values())
    assert [r["decision"] for r in res.log if r["event"] == "step"] == ["right", "final: none helps"]


def test_bad_input_fails_before_any_trial(spaces_path, tmp_path):
    with pytest.raises(ValueError, match="latent dim 5 is above the env's native action dim 4"):
        run_search(tiny_config(), spaces_path, (1, 5), 2, 0.0, 100.0, max_env_steps=400, storage_path=str(tmp_path))
    with pytest.raises(ValueError, match="strictly increasing"):
        run_search(tiny_config(), spaces_path, (2, 1), 2, 0.0, 100.0, max_env_steps=400, storage_path=str(tmp_path))
    assert not os.path.exists(tmp_path / "search")


def _kill_driver_after_first_decision(spaces_path, storage, name):
    """Run a search in a driver process and SIGKILL it once dim 2 is decided, Tune has
    snapshotted the searcher after that and dim 1's trials are in Tune's saved state; then wait
    until Ray has reaped the dead driver's trial actors (a resume needs their CPUs)."""
    import ray

    script = os.path.join(storage, f"{name}_driver.py")
    with open(script, "w") as f:
        f.write(CONFIG_SRC + textwrap.dedent(f"""
        import ray
        from salas_ray.search import run_search
        ray.init(address={ray.get_runtime_context().gcs_address!r}, log_to_driver=False)
        run_search(tiny_config(), {spaces_path!r}, {K!r}, num_seeds=2, beta=-1e9, t_native=1e6,
                   max_env_steps=600, storage_path={storage!r}, name={name!r})
        """))
    exp = os.path.join(storage, name)
    log = os.path.join(exp, "search_log.jsonl")

    def decided_and_saved():
        rows = read_rows(log, torn_last_line_ok=True) if os.path.exists(log) else []
        decided = [r for r in rows if r["event"] == "step"]
        files = os.listdir(exp) if os.path.isdir(exp) else []
        snaps = [p for p in files if p.startswith("searcher-state")]
        if not (decided and snaps and os.path.getmtime(os.path.join(exp, snaps[0])) > decided[0]["time"]):
            return False
        state = latest_experiment_state(exp)
        return state is not None and len(state["trial_data"]) > 2  # dim 1's trials too: they resume, from their configs

    proc = subprocess.Popen([sys.executable, script], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        wait_for(decided_and_saved, 240, "dim 2 decided, the searcher snapshotted after it and dim 1's trials "
                 "in Tune's saved state (the driver must still be running then)", proc=proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    results = [os.path.join(exp, trial, "result.json") for trial in _trial_dirs(exp)]
    pids = {row["pid"] for path in results if os.path.isfile(path) for row in read_rows(path, torn_last_line_ok=True)}
    wait_for_ray_to_free(pids)
    return exp


def _check_resumed(exp, res):
    assert (res.k_star, res.status) == (1, "found")
    # No (dim, seed) ran twice: one trial record and one folder per pair.
    state_file = max(p for p in os.listdir(exp) if p.startswith("experiment_state"))
    with open(os.path.join(exp, state_file)) as f:
        trials = json.load(f)["trial_data"]
    assert len(trials) == 4
    assert _trial_dirs(exp) == ["latent1_seed0", "latent1_seed1", "latent2_seed0", "latent2_seed1"]
    assert any(r["event"] == "restored" for r in res.log)
    steps = [r for r in res.log if r["event"] == "step"]
    assert [r["dim"] for r in steps] == [2, 1]  # dim 2's decision was not lost nor redone


@pytest.mark.slow
def test_search_resumes_after_the_driver_is_killed(ray_session, spaces_path, tmp_path):
    exp = _kill_driver_after_first_decision(spaces_path, str(tmp_path), "crash")
    with pytest.raises(RuntimeError, match="not finished"):
        read_search_result(exp)
    _check_resumed(exp, resume_search(exp))


@pytest.mark.slow
def test_a_killed_search_resumes_in_a_moved_folder(ray_session, spaces_path, tmp_path):
    """Kill the driver, move the whole folder (latent spaces and search), resume there: the
    unfinished trials find the latent spaces in their new place and the log stays with the search."""
    import shutil

    old, new = tmp_path / "old", tmp_path / "elsewhere" / "new"
    old.mkdir()
    shutil.copyfile(spaces_path, old / "latent_spaces.npz")
    exp = _kill_driver_after_first_decision(str(old / "latent_spaces.npz"), str(old), "crash")
    new.parent.mkdir()
    shutil.move(str(old), str(new))
    res = resume_search(str(new / "crash"))
    _check_resumed(str(new / "crash"), res)
    assert not old.exists()  # nothing was written where the folder used to be
    assert res.log[-1]["event"] == "done" and not any(r["event"] in ("failed", "seed_failed") for r in res.log)
