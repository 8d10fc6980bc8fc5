"""`salas run` end to end on the smoke config (tiny budgets, real Ray, real TD3, a real env)."""

import json
import os

import numpy as np
import pytest
import yaml

from salas_ray.cli import main
from salas_ray.layout import latent_of

from tests.helpers import ROOT, run_in_repo, smoke_args

_run_in_repo = run_in_repo
_args = smoke_args


@pytest.fixture(scope="module")
def experiment(smoke_experiment):
    return os.path.dirname(smoke_experiment), smoke_experiment


@pytest.mark.slow
def test_every_stage_leaves_its_artifacts(experiment, forced_search_path):
    _, exp = experiment
    for name in ("config.yaml", "summary.json", "random_baseline.json", "action_dataset.npz",
                 "latent_spaces.npz", "threshold.json", "search.json", "figures/explained_variance.png",
                 "target.json", "sweeps.csv", "sweeps.json", "report.md"):
        assert os.path.exists(os.path.join(exp, name)), name
    assert {"native_seed0", "native_seed1"} <= set(os.listdir(os.path.join(exp, "native_source")))
    frozen = yaml.safe_load(open(os.path.join(exp, "config.yaml")))
    assert frozen["budgets"]["native_source"] == 1600 and frozen["latent"]["dims"] == [1, 2, 4]
    # The paper's choices, visible in the frozen config (SPEC section 8).
    assert frozen["latent"]["scale"] == "unit" and frozen["td3"]["precision"] == "fp32"
    assert frozen["td3"]["exact_resume"] is True
    threshold = json.load(open(os.path.join(exp, forced_search_path.MEASURED)))  # before the path was forced
    assert threshold["beta"] == pytest.approx(threshold["r_random"] + 0.9 * (threshold["r_native"] - threshold["r_random"]))
    natives = [json.loads(line) for line in open(os.path.join(exp, "native_source", "native_seed0", "result.json"))]
    assert threshold["native_seeds"] == [0, 1] and len(threshold["median_curve"]["steps"]) == len(
        [r for r in natives if r.get("evaluation")]) == 1600 // 400
    data = np.load(os.path.join(exp, "action_dataset.npz"))
    assert data["actions"].shape == (2 * 100, 4)  # 2 episodes of the smoke env's 100 steps
    search = json.load(open(os.path.join(exp, "search.json")))
    assert (search["status"], search["k_star"], search["t"]) == ("found", forced_search_path.k_star,
                                                                  forced_search_path.t)
    log = [json.loads(line) for line in open(os.path.join(exp, "search", "search_log.jsonl"))]
    steps = [r for r in log if r["event"] == "step"]
    assert [(r["dim"], r["decision"]) for r in steps] == forced_search_path.path
    assert all(r["decided_early"] and r["seeds_finished"] == 2 for r in steps)
    assert log[-1]["event"] == "done" and log[-1]["result"] == 1
    assert {"latent1_seed0", "latent1_seed1", "latent2_seed0", "latent2_seed1"} <= set(
        os.listdir(os.path.join(exp, "search")))
    assert search["cost"]["minimum"] == 2 * 2 * 400  # 2 dims x 2 seeds x their first evaluation
    # The decision confidence resamples the curves themselves: at this beta the native curves
    # reach it at their first evaluation too (forced_search_path made t_native up), so no resample
    # has a latent dim beat native, and every one of them says so.
    unsure = {"agree": 0.0, "unsettled": 0.0, "resamples": 2000}
    assert {d: c["fixed_beta"] for d, c in search["confidence"].items()} == {"2": unsure, "1": unsure}
    # Beta resampled remakes beta from the measured r_random and the drawn natives' finals (forced
    # search path made beta up), in the same draws: a share of each kind, summing to at most 1.
    for c in search["confidence"].values():
        shares = c["beta_resampled"]
        assert shares["resamples"] == 2000 and 0 <= shares["agree"] + shares["unsettled"] <= 1
    target = json.load(open(os.path.join(exp, "target.json")))
    expected = {"target_native", "target_native_plus_mu", "target_latent"}
    assert set(target["experiments"]) == expected | {"finetune_native", "finetune_latent"}
    assert target["experiments"]["target_latent"]["agent"] == "latent1"
    for stage in expected:
        trials = target["experiments"][stage]["trials"]
        assert len(trials) == 2 and not target["experiments"][stage]["errored"]
        params = json.load(open(os.path.join(exp, stage, trials[0], "params.json")))
        assert params["env_config"]["physics"] == "target"
    mu_params = json.load(open(os.path.join(exp, "target_native_plus_mu",
                                            target["experiments"]["target_native_plus_mu"]["trials"][0], "params.json")))
    assert latent_of(mu_params)["kind"] == "native_plus_mu"
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert all(summary["stages"][s]["done"] for s in ("native-source", "threshold", "search", "target", "sweeps"))
    assert summary["k_star"] == search["k_star"] and summary["t"] == search["t"]
    assert summary["timesteps"]["native-source"] >= 2 * 1600 and summary["timesteps"]["target"] >= 2 * 200
    # What computed it: two launches (the upstream stages, then the rest once the search path was
    # forced), both on this process's code, libraries and CPU; each stage computed by one of them
    from salas_ray import provenance

    launched = {**provenance.environment(), "mkl": {**provenance.environment()["mkl"], "workers_preload": False}}
    assert [run["environment"] for run in summary["runs"]] == [launched] * 2  # resources.mkl_kernels=false
    assert {s: info["runs"] for s, info in summary["stages"].items() if info["runs"] != [1]} == {
        s: [0] for s in ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold")}
    # Each stage's CPU use: its trials' and tasks' CPU seconds over wall x CPUs (2 here). The
    # smoke's rollout stages last a few seconds, mostly Ray starting their workers. The suite's
    # other xdist workers (tests/conftest.py) share the machine's cores with this experiment's
    # trials, so the floor of the training stages is shared among them too (0.37 seen with two).
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    for stage in ("native-source", "random-baseline", "action-dataset", "search", "target", "sweeps"):
        info = summary["stages"][stage]
        floor = 0.3 / workers if stage in ("native-source", "search", "target") else 0.0
        assert info["cpus"] == 2 and floor < info["cpu_utilisation"] <= 1.1, (stage, info)
        assert info["cpu_s"] == pytest.approx(info["cpu_utilisation"] * info["cpu_wall_s"] * 2, rel=0.05, abs=0.2)
        # ... and after its start-up (Ray starting its workers, their imports, building the algorithms)
        assert 0 <= info["startup_s"] <= info["cpu_wall_s"], (stage, info)
        if info["cpu_utilisation_after_startup"] is None:  # the smoke's random baseline: its work took < 1 s
            assert info["cpu_wall_s"] - info["startup_s"] < 1.1, (stage, info)  # (both rounded to 0.1 s)
        else:
            assert 0 < info["cpu_utilisation_after_startup"] <= 1.1, (stage, info)
    # The stages that start no Ray work: the driver's own CPU, where the stage lasted a second or more
    for stage in ("latent-spaces", "threshold", "report"):
        info = summary["stages"][stage]
        assert info.get("cpu_utilisation") is None, (stage, info)
        if info.get("driver_cpu_utilisation") is not None:
            assert 0 < info["driver_cpu_utilisation"] <= 2.2 and info["cpu_wall_s"] >= 1.0, (stage, info)


@pytest.mark.slow
def test_finetuning_continues_every_source_agent_in_the_target_distribution(experiment):
    _, exp = experiment
    target = json.load(open(os.path.join(exp, "target.json")))
    native = target["experiments"]["finetune_native"]
    # 2 native source agents x 1 fine-tuning seed each, named after the agent they start from.
    assert sorted(native["trials"]) == ["finetune_native_from0_seed2000", "finetune_native_from1_seed2000"]
    assert not native["errored"]
    for trial in native["trials"]:
        params = json.load(open(os.path.join(exp, "finetune_native", trial, "params.json")))
        source_seed = trial.split("_from")[1].split("_")[0]
        assert os.path.dirname(params["init_weights_from"]) == os.path.join(exp, "native_source", f"native_seed{source_seed}")
        assert params["warmup_actions"] == "policy" and params["env_config"]["physics"] == "target"
        assert latent_of(params) is None
    latent = target["experiments"]["finetune_latent"]
    assert latent["agent"] == "finetune-latent1" and latent["trials"]
    budget = yaml.safe_load(open(os.path.join(exp, "config.yaml")))["budgets"]["latent_source"]
    for trial in latent["trials"]:
        params = json.load(open(os.path.join(exp, "finetune_latent", trial, "params.json")))
        assert latent_of(params)["dim"] == 1
        # A search agent that early stop ended is continued exactly to its budget first.
        source = os.path.dirname(params["init_weights_from"])
        assert os.path.basename(source).startswith("latent1_seed")
        assert os.path.basename(os.path.dirname(source)) in ("search", "latent_source_full")
        # The paper fine-tunes fully trained agents: the source ran its whole latent budget.
        rows = [json.loads(line) for line in open(os.path.join(source, "result.json"))]
        assert rows[-1]["num_env_steps_sampled_lifetime"] >= budget


@pytest.mark.slow
def test_sweeps_evaluate_every_target_agent_at_fixed_physics(experiment):
    import pandas as pd

    _, exp = experiment
    table = pd.read_csv(os.path.join(exp, "sweeps.csv"))
    meta = json.load(open(os.path.join(exp, "sweeps.json")))
    assert meta["params"]["mass"]["values"] == [0.5, 2.0] and meta["params"]["damping"]["values"] == [1.0, 10.0]
    target = json.load(open(os.path.join(exp, "target.json")))
    swept = [f"{s}/{t}" for s in ("target_native", "target_latent") for t in target["experiments"].get(s, {}).get("trials", [])]
    assert sorted(meta["agents"]) == sorted(swept)
    # agents x 2 params x 2 values x 1 episode, each at exactly the physics it claims.
    assert len(table) == len(swept) * 2 * 2 * 1
    # Each agent's points ran as tasks of their own; its rows come back in the points' order
    points = [(name, v) for name, spec in meta["params"].items() for v in spec["values"]]
    for trial, rows in table.groupby("trial", sort=False):
        assert list(zip(rows.param, rows.value)) == points, trial
    mass = table[table.param == "mass"]
    assert np.allclose(mass["physics.mass"], mass["value"]) and np.allclose(mass["physics.damping"], 1.0)
    damping = table[table.param == "damping"]
    assert np.allclose(damping["physics.damping"], damping["value"]) and np.allclose(damping["physics.mass"], 1.0)
    assert np.isfinite(table["return"]).all() and (table["return"] < 0).all()  # RT rewards are negative


@pytest.mark.slow
def test_rerun_resumes_without_duplicating_trials(experiment):
    storage, exp = experiment
    dirs = ("native_source", "search", "target_native", "finetune_native")
    before = {d: sorted(os.listdir(os.path.join(exp, d))) for d in dirs}
    assert _run_in_repo(_args(storage)) == 0
    after = {d: sorted(os.listdir(os.path.join(exp, d))) for d in dirs}
    trials = lambda names: [n for n in names if n.startswith(("native", "latent", "finetune"))]  # noqa: E731
    for d in dirs:
        assert trials(after[d]) == trials(before[d]), d


@pytest.mark.slow
def test_a_different_config_never_overwrites_an_experiment(experiment, capsys):
    storage, exp = experiment
    before = open(os.path.join(exp, "config.yaml")).read()
    assert _run_in_repo(_args(storage, "seeds.source=3")) == 2
    assert "different config (differs in: seeds: seeds.source (folder 2, now 3))" in capsys.readouterr().err
    assert open(os.path.join(exp, "config.yaml")).read() == before


def test_cli_errors_before_anything_starts(tmp_path, capsys):
    assert main(["run", "tune_configs/nope.yaml"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                 "latent.dims=[1, 9]"]) == 2
    assert "above the env's native action dim" in capsys.readouterr().err
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                 "--stage", "serach"]) == 2
    assert "unknown stage" in capsys.readouterr().err
    assert not os.listdir(tmp_path)  # nothing was written
