"""`salas plan`: env steps per stage from the config alone, and core-hours from a throughput."""

import json
import os

import pytest

from salas_ray.cli import main
from salas_ray.pipeline import load_config
from salas_ray.pipeline.plan import plan, search_dims

from tests.helpers import ROOT

SMOKE = os.path.join(ROOT, "tune_configs", "smoke.yaml")


@pytest.mark.parametrize("dims, most", [([1], 1), ([1, 2], 2), ([1, 2, 4], 2), ([1, 2, 3, 4], 3),
                                        ([3, 6, 9, 12, 15, 18, 20], 3), (list(range(1, 9)), 4)])
def test_the_most_dims_the_binary_search_evaluates(dims, most):
    assert search_dims(dims) == most


def test_the_smoke_plan_by_hand():
    """smoke: 2 source seeds, 2 target seeds, 1 fine-tuning run per source agent, K = [1, 2, 4],
    budgets 3000 / 1500 / 1500 / 1000, evaluations of 2 episodes of 100 steps every 500 steps."""
    p = plan(load_config(SMOKE), {"train": 100.0, "rollout": 1000.0}, decide_at=0.5)
    stages = {s["stage"]: s for s in p["stages"]}
    assert stages["native-source"]["train_upper"] == 2 * 3000
    assert stages["native-source"]["rollout_steps"] == 2 * (3000 // 500) * 2 * 100
    assert (stages["search"]["train_upper"], stages["search"]["train_expected"]) == (2 * 2 * 1500, 2 * 2 * 750)
    # native, latent-k~*, native+mu in p_M; 2 sources x 1 fine-tuning run, for native and latent;
    # with early stop, the k~* search agents are trained on from 750 to 1500 first (expected), from
    # the first evaluation at 500 at most (upper).
    assert stages["target"]["train_upper"] == 3 * 2 * 1500 + 4 * 1000 + 2 * 1000
    assert stages["target"]["train_expected"] == 3 * 2 * 1500 + 4 * 1000 + 2 * 750
    assert stages["sweeps"]["rollout_steps"] == 2 * 2 * 2 * 2 * 2 * 100  # agents x params x values x episodes
    # The total counts the search and the continuation once: the search without early stop.
    assert p["total"]["train_upper"] == 25000 and p["total"]["rollout_steps"] == 14600
    assert p["total"]["core_hours_upper"] == pytest.approx((25000 / 100 + 14600 / 1000) / 3600)
    # Each trial process started pays the start-up CPU: 2 natives; 2 dims x 2 seeds; 3 agents x 2
    # seeds, 4 fine-tuning runs and the 2 continued k~* search agents.
    assert [s["trial_starts"] for s in p["stages"]] == [2, 0, 0, 4, 12, 0]
    with_startup = plan(load_config(SMOKE), {"train": 100.0, "rollout": 1000.0, "startup_cpu_s": 5.0}, 0.5)
    assert with_startup["total"]["core_hours_upper"] == pytest.approx((25000 / 100 + 14600 / 1000 + 18 * 5) / 3600)
    target = {s["stage"]: s for s in with_startup["stages"]}["target"]
    assert target["core_hours_expected"] == pytest.approx(stages["target"]["core_hours_expected"] + 12 * 5 / 3600)
    no_early = plan(load_config(SMOKE, ["search.early_stop=false"]), None)
    # By default decisions at DECIDE_AT (0.25) of the 1500-step latent budget, but never before the
    # first evaluation (500 steps).
    assert {s["stage"]: s for s in plan(load_config(SMOKE), None)["stages"]}["search"]["train_expected"] == 2 * 2 * 500
    assert no_early["total"]["train_expected"] == no_early["total"]["train_upper"] == 25000
    assert no_early["total"]["core_hours_upper"] is None  # no throughput, no hours


CONFIGS = sorted(os.path.join(ROOT, "tune_configs", f) for f in os.listdir(os.path.join(ROOT, "tune_configs"))
                 if f.endswith(".yaml") and not f.startswith("tune_"))


@pytest.mark.parametrize("path", CONFIGS, ids=os.path.basename)
@pytest.mark.parametrize("decide_at", [0.01, 0.5, 1.0])
def test_no_expected_figure_exceeds_its_upper_bound(path, decide_at):
    """RT20 once printed 330M expected against 320M upper in target: the continuation of the k~*
    search agents was in the expected figure only."""
    exp = load_config(path)
    for early_stop in (False,) if exp.target.hindsight else (True, False):  # hindsight refuses early stop
        p = plan(load_config(path, [f"search.early_stop={str(early_stop).lower()}"]), None, decide_at)
        for row in p["stages"] + [p["total"]]:
            assert row["train_expected"] <= row["train_upper"], (row, early_stop)
        if early_stop and exp.target.finetune and {"search", "target"} <= set(exp.stages or ("search", "target")):
            off = plan(load_config(path, ["search.early_stop=false"]), None)
            assert p["total"]["train_upper"] == off["total"]["train_upper"]  # early stop never costs more in all


def test_the_continuation_is_the_targets_own_when_the_search_is_not_planned():
    """With stages=[target] (the search done before, or taken elsewhere), the k~* agents' continuation
    is a real cost of its own: the total's upper bound keeps it."""
    p = plan(load_config(SMOKE, ["stages=[target]"]), None)
    assert p["total"]["train_upper"] == p["stages"][0]["train_upper"] == 3 * 2 * 1500 + 4 * 1000 + 2 * 1000
    no_finetune = plan(load_config(SMOKE, ["stages=[target]", "target.finetune=false"]), None)
    assert no_finetune["total"]["train_upper"] == no_finetune["total"]["train_expected"] == 3 * 2 * 1500


def test_the_plan_counts_only_the_configs_stages_and_every_dim_when_exhaustive():
    p = plan(load_config(SMOKE, ["stages=[native-source, random-baseline, search]"]), None)
    assert [s["stage"] for s in p["stages"]] == ["native-source", "random-baseline", "search"]
    assert p["total"]["train_upper"] == 2 * 3000 + 2 * 2 * 1500  # no target stage, no fine-tuning
    ex = plan(load_config(SMOKE, ["stages=[search]", "search.mode=exhaustive"]), None)
    assert ex["stages"][0]["train_upper"] == 3 * 2 * 1500  # all of K = [1, 2, 4], not the 2 of a path


@pytest.mark.slow
def test_plan_prints_a_table_or_json(capsys, ray_session, monkeypatch):
    given = ["--steps-per-second", "100", "--rollout-steps-per-second", "1000", "--startup-cpu-s", "5"]
    assert main(["plan", SMOKE, *given, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # decisions at DECIDE_AT: the first evaluation (500 of 1500); the k~* agents continued from there
    assert out["total"]["train_expected"] == 23500 - 2 * 2 * 250 + 2 * 250 and out["decide_at"] == 0.25
    assert main(["plan", SMOKE, *given, "--json", "--decide-at", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["total"]["train_expected"] == 23500
    assert main(["plan", SMOKE, "--measure-steps", "400", "budgets.target=3000"]) == 0  # measured here
    text = capsys.readouterr().out
    assert "throughput (env steps/s of one trial on one core): train" in text and "target" in text
    assert "a trial's start-up" in text  # measured in a fresh worker

    def fresh_worker(exp):
        raise AssertionError("a given --startup-cpu-s was measured again")
    monkeypatch.setattr("salas_ray.pipeline.plan.trial_startup_cpu_s", fresh_worker)
    assert main(["plan", SMOKE, "--measure-steps", "200", "--startup-cpu-s", "5", "--json"]) == 0  # not measured
    measured = json.loads(capsys.readouterr().out)
    assert measured["throughput"]["startup_cpu_s"] == 5 and measured["throughput"]["train"] > 0
    assert main(["plan", SMOKE, "--steps-per-second", "-1"]) == 2
    assert main(["plan", SMOKE, "--decide-at", "0"]) == 2
