"""Failures are loud (SPEC section 8): a failed stage stops the run; artifacts are strict JSON."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from tests.helpers import ROOT

from salas_ray.atomic import write_json
from salas_ray.pipeline import load_config
from salas_ray.pipeline import stage_table
from salas_ray.pipeline import stages as stage_module
from salas_ray.pipeline.runner import run_experiment
from salas_ray.pipeline.trials import StageFailed, TrialRecord, require_finished
from salas_ray.search import run as search_run


def _strict_load(path):
    def refuse(token):
        raise ValueError(f"non-strict JSON token {token}")

    with open(path) as f:
        return json.load(f, parse_constant=refuse)


TH = {"beta": -500.0, "r_random": -900.0, "r_native": -300.0, "t_native": 1000.0, "fraction": 0.9}
SPACES = "/x/latent_spaces.npz"


def _stub_stage(monkeypatch, name, run):
    """The stage table's row `name` with another function (the runner looks rows up by name)."""
    monkeypatch.setitem(stage_table.BY_NAME, name, dataclasses.replace(stage_table.BY_NAME[name], run=run))


@pytest.fixture
def exp(tmp_path, monkeypatch):
    config = load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"),
                         [f"storage_path={tmp_path}", "stages=[search, target]"])
    upstream = {"native-source": [], "random-baseline": {"median_return": TH["r_random"]},
                "action-dataset": "/x/action_dataset.npz", "latent-spaces": SPACES, "threshold": TH}
    for name, value in upstream.items():  # finished upstream stages, as the search reads them
        _stub_stage(monkeypatch, name, lambda exp, value=value, **_: value)
    return config


def _result(status, k_star=None, times=None, failure=None, path="/x"):
    return search_run.SearchResult(k_star, status, times or {}, os.path.join(path, "search_log.jsonl"), path, [],
                                   failure)


def test_a_failed_search_stops_the_run_before_the_target_stage(exp, monkeypatch):
    calls = []
    monkeypatch.setattr(search_run, "run_search",
                        lambda *a, **k: _result("failed", failure="dim 2: 0 of 2 seeds finished (min_seeds=1)"))
    _stub_stage(monkeypatch, "target", lambda exp, **_: calls.append("target"))
    with pytest.raises(StageFailed) as err:
        run_experiment(exp, echo=lambda *_: None)
    message = str(err.value)
    assert message.startswith("stage search failed: the search could not decide (dim 2: 0 of 2 seeds finished")
    assert "move that folder aside and rerun the same command" in message and "Not run: target" in message
    assert calls == []  # the target stage never ran as if "none helps"
    assert not os.path.exists(os.path.join(exp.experiment_dir, "search.json"))
    summary = _strict_load(os.path.join(exp.experiment_dir, "summary.json"))
    assert summary["stages"]["search"]["done"] is False and "could not decide" in summary["stages"]["search"]["failed"]


def test_search_json_is_strict_with_null_for_never_reached(exp, monkeypatch):
    monkeypatch.setattr(search_run, "run_search",
                        lambda *a, **k: _result("found", k_star=2, times={4: 800.0, 1: math.inf, 2: 600.0},
                                                path=exp.experiment_dir))
    found = stage_module.search(exp, latent_spaces=SPACES, threshold=TH)
    on_disk = _strict_load(os.path.join(exp.experiment_dir, "search.json"))
    assert on_disk["t"] == {"4": 800.0, "1": None, "2": 600.0} and on_disk["k_star"] == 2
    assert found == on_disk


def test_write_json_writes_strict_json(tmp_path):
    import numpy as np

    path = str(tmp_path / "a.json")
    write_json(path, {"t": math.inf, "r": float("nan"), "ok": np.float32(1.5), "xs": [1.0, -math.inf],
                      "arr": np.array([2.0, np.inf])})
    assert _strict_load(path) == {"t": None, "r": None, "ok": 1.5, "xs": [1.0, None], "arr": [2.0, None]}
    assert stage_module.never_as_inf(None) == math.inf and stage_module.never_as_inf(3) == 3.0


def _record(name, error, steps=()):
    return TrialRecord(name=name, seed=0, path=f"/x/{name}", checkpoint=None, steps=np.array(steps, dtype=float),
                       returns=np.zeros(len(steps)), error=error)


def test_a_stage_with_errored_trials_fails():
    require_finished("target_native", [_record("native_seed0", False)])
    with pytest.raises(StageFailed, match=r"1 of 2 trials of target_native ended in an error after 2 retries: "
                                          r"native_seed1 .*Rerunning the same command retries them"):
        require_finished("target_native", [_record("native_seed0", False), _record("native_seed1", True)])


def test_a_stage_tune_returned_from_before_its_budget_is_not_done():
    """Tune returns from fit() after a SIGINT/SIGTERM as if done, its trials stopped mid-budget
    (seen: native-source 'done' at 75k of 200k, and the dataset, PCA and threshold made from
    half-trained natives). The stage must fail instead, saying how to resume."""
    done = [_record("native_seed0", False, [100, 200]), _record("native_seed1", False, [100, 200])]
    assert require_finished("native_source", done, 200, 2) == done
    short = [done[0], _record("native_seed1", False, [100])]
    with pytest.raises(StageFailed, match=r"native_source was interrupted before its trials reached 200 env steps "
                                          r"\(native_seed1 at 100\); rerun the same command to resume them"):
        require_finished("native_source", short, 200, 2)
    with pytest.raises(StageFailed, match=r"\(1 trials not started\)"):  # a trial Tune never started
        require_finished("native_source", done, 200, 3)
    with pytest.raises(StageFailed, match=r"native_seed1 at 0"):  # started, no evaluation yet
        require_finished("native_source", [done[0], _record("native_seed1", False)], 200, 2)
