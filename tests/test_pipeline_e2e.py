"""`salas run` end to end on the smoke config (tiny budgets, real Ray, real TD3, a real env)."""

import json
import os

import numpy as np
import pytest
import yaml

from salas_ray.cli import main

STAGES_SO_FAR = "stages=[native-source, random-baseline, action-dataset, latent-spaces, threshold, search, target]"


def _args(storage, *extra):
    return ["run", "tune_configs/smoke.yaml", "--storage-path", str(storage), STAGES_SO_FAR,
            "budgets.native_source=400", "budgets.latent_source=400", "evaluation.every=200",
            "td3.training.num_steps_sampled_before_learning_starts=100", "latent.dims=[1, 2, 4]",
            "random_baseline_episodes=4", "latent.dataset_episodes=2", "budgets.target=200", *extra]


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run_in_repo(args):
    """`salas run ...` from the repository root, where tune_configs/ lives."""
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        return main(args)
    finally:
        os.chdir(cwd)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory, ray_session):
    storage = tmp_path_factory.mktemp("results")
    assert _run_in_repo(_args(storage)) == 0
    return storage, os.path.join(str(storage), "smoke")


def test_every_stage_leaves_its_artifacts(experiment):
    _, exp = experiment
    for name in ("config.yaml", "summary.json", "random_baseline.json", "action_dataset.npz",
                 "latent_spaces.npz", "threshold.json", "search.json", "figures/explained_variance.png"):
        assert os.path.exists(os.path.join(exp, name)), name
    assert {"native_seed0", "native_seed1"} <= set(os.listdir(os.path.join(exp, "native_source")))
    frozen = yaml.safe_load(open(os.path.join(exp, "config.yaml")))
    assert frozen["budgets"]["native_source"] == 400 and frozen["latent"]["dims"] == [1, 2, 4]
    threshold = json.load(open(os.path.join(exp, "threshold.json")))
    assert threshold["beta"] == pytest.approx(threshold["r_random"] + 0.9 * (threshold["r_native"] - threshold["r_random"]))
    data = np.load(os.path.join(exp, "action_dataset.npz"))
    assert data["actions"].shape == (2 * 100, 4)  # 2 episodes of the smoke env's 100 steps
    search = json.load(open(os.path.join(exp, "search.json")))
    assert search["status"] in ("found", "none") and search["k_star"] in (None, 1, 2, 4)
    log = [json.loads(line) for line in open(os.path.join(exp, "search", "search_log.jsonl"))]
    assert log[-1]["event"] == "done" and log[-1]["result"] == search["k_star"]
    target = json.load(open(os.path.join(exp, "target.json")))
    expected = {"target_native", "target_native_plus_mu"} | ({"target_latent"} if search["k_star"] else set())
    assert set(target["experiments"]) == expected
    for stage in expected:
        trials = target["experiments"][stage]["trials"]
        assert len(trials) == 2 and not target["experiments"][stage]["errored"]
        params = json.load(open(os.path.join(exp, stage, trials[0], "params.json")))
        assert params["env_config"]["physics"] == "target"
    mu_params = json.load(open(os.path.join(exp, "target_native_plus_mu",
                                            target["experiments"]["target_native_plus_mu"]["trials"][0], "params.json")))
    assert mu_params["latent_action_space"]["kind"] == "native_plus_mu"
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert all(summary["stages"][s]["done"] for s in ("native-source", "threshold", "search", "target"))


def test_rerun_resumes_without_duplicating_trials(experiment):
    storage, exp = experiment
    dirs = ("native_source", "search", "target_native")
    before = {d: sorted(os.listdir(os.path.join(exp, d))) for d in dirs}
    assert _run_in_repo(_args(storage)) == 0
    after = {d: sorted(os.listdir(os.path.join(exp, d))) for d in dirs}
    trials = lambda names: [n for n in names if n.startswith(("native", "latent"))]  # noqa: E731
    for d in dirs:
        assert trials(after[d]) == trials(before[d]), d


def test_a_different_config_never_overwrites_an_experiment(experiment, capsys):
    storage, exp = experiment
    before = open(os.path.join(exp, "config.yaml")).read()
    assert _run_in_repo(_args(storage, "seeds.source=3")) == 2
    assert "different config (differs in: seeds)" in capsys.readouterr().err
    assert open(os.path.join(exp, "config.yaml")).read() == before


def test_cli_errors_before_anything_starts(tmp_path, capsys):
    assert main(["run", "tune_configs/nope.yaml"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                 "latent.dims=[1, 9]"]) == 2
    assert "above the native action dimension" in capsys.readouterr().err
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                 "--stage", "serach"]) == 2
    assert "unknown stage" in capsys.readouterr().err
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path)]) == 2
    assert "not in this version of salas-ray yet" in capsys.readouterr().err
    assert not os.listdir(tmp_path)  # nothing was written
