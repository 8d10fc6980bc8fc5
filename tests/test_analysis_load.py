"""analysis.load on synthetic Tune-like experiment folders (and on a real smoke experiment)."""

import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from salas_ray.analysis import load as L
from tests.synthetic import make_experiment
from salas_ray import layout
from salas_ray.tune_io.trial_folders import read_trials


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return make_experiment(str(tmp_path_factory.mktemp("syn")), torn_line=True, empty_trial=True)


def test_long_table_has_every_trial_and_the_columns(synthetic):
    df = L.load(synthetic)
    assert list(df.columns) == L.COLUMNS
    for column in ("stage", "env", "agent", "latent_dim", "seed", "trial", "env_steps", "eval_return", "physics"):
        assert df[column].notna().any(), column
    agents = df.groupby("stage")["agent"].unique().map(sorted).to_dict()
    assert agents == {"native_source": ["native"], "search": ["latent1", "latent2"], "target_native": ["native"],
                      "target_latent": ["latent2"], "target_native_plus_mu": ["native+mu"],
                      "finetune_native": ["finetune-native"], "finetune_latent": ["finetune-latent2"]}
    assert df["env"].unique().tolist() == ["salas/ReacherTracker4-v3"]
    by_physics = df.groupby("physics")["stage"].unique().map(set).to_dict()
    assert by_physics["source"] == {"native_source", "search"}
    assert df["latent_dim"].dtype == "Int64"
    assert df.loc[df["agent"].isin(["native", "native+mu", "finetune-native"]), "latent_dim"].isna().all()
    assert set(df.loc[df["agent"] == "latent1", "latent_dim"]) == {1}
    assert set(df.loc[df["stage"] == "target_native", "seed"]) == {1000, 1001, 1002, 1003}
    assert len(df[(df["stage"] == "native_source")]) == 4 * 12  # 4 seeds x 12 evals (torn line skipped)


def test_fine_tuned_trials_name_their_source_agent(synthetic):
    trials = L.load_trials(synthetic).set_index("trial")
    row = trials.loc["finetune_latent2_from1_seed2000"]
    assert row["agent"] == "finetune-latent2" and row["latent_dim"] == 2 and row["source_trial"] == "latent2_seed1"
    assert row["init_weights_from"].endswith(os.path.join("search", "latent2_seed1", "checkpoint_000000"))
    assert trials.loc["finetune_native_from0_seed2000", "source_trial"] == "native_seed0"


def test_a_half_written_result_line_is_skipped_not_fatal(synthetic):
    path = os.path.join(synthetic, "native_source", "native_seed3", "result.json")
    with open(path) as f:
        assert not f.read().endswith("\n")  # the fixture really has a torn last line
    df = L.load(synthetic, stages=["native_source"])
    assert (df["trial"] == "native_seed3").sum() == 12


def test_a_trial_without_evaluations_is_listed_but_has_no_rows(synthetic):
    trials = L.load_trials(synthetic)
    empty = trials[trials["trial"] == "latent4_seed99"].iloc[0]
    assert empty["n_evals"] == 0 and pd.isna(empty["last_step"]) and math.isnan(empty["final_return"])
    assert empty["checkpoint"] is None and not empty["error"] and empty["agent"] == "latent4"
    assert "latent4_seed99" not in set(L.load(synthetic)["trial"])


def test_curves_agree_with_read_trials(tmp_path):
    """Same steps and returns as the pipeline's reader, including a restored trial's repeated rows."""
    exp = make_experiment(str(tmp_path), stages=("native-source",))
    path = os.path.join(exp, "native_source", "native_seed0", "result.json")
    rows = L.read_json_lines(path)
    with open(path, "a") as f:  # a restore replays iterations 5..12: those steps must not count twice
        f.writelines(json.dumps({**row, "evaluation": {**row["evaluation"], "env_runners": {"episode_return_mean": 0.0}}})
                     + "\n" for row in rows[4:])
    df = L.load(exp)
    for record in read_trials(os.path.join(exp, "native_source")):
        mine = df[df["trial"] == record.name].sort_values("env_steps")
        np.testing.assert_array_equal(mine["env_steps"].to_numpy(), record.steps)
        np.testing.assert_array_equal(mine["eval_return"].to_numpy(), record.returns)
        assert mine["seed"].iloc[0] == record.seed


def test_a_trial_without_params_json_is_named_from_its_folder(tmp_path):
    exp = make_experiment(str(tmp_path), stages=("native-source",))
    src = os.path.join(exp, "native_source", "native_seed0")
    dst = os.path.join(exp, "target_native_plus_mu", "native_plus_mu_seed1007")
    os.makedirs(dst)
    rows = L.read_json_lines(os.path.join(src, "result.json"))
    with open(os.path.join(dst, "result.json"), "w") as f:
        f.writelines(json.dumps({k: v for k, v in r.items() if k != "config"}) + "\n" for r in rows[:3])
    row = L.load_trials(exp).set_index("trial").loc["native_plus_mu_seed1007"]
    assert (row["agent"], row["seed"], row["physics"], row["n_evals"]) == ("native+mu", 1007, "target", 3)
    assert row["env"] == "salas/ReacherTracker4-v3"  # from config.yaml


def test_stage_artifacts(synthetic):
    th = L.load_threshold(synthetic)
    assert th["beta"] == pytest.approx(th["r_random"] + 0.9 * (th["r_native"] - th["r_random"]))
    search = L.load_search(synthetic)
    assert search["k_star"] == 2 and search["t"][1] == math.inf and search["t"][2] < th["t_native"]
    steps = L.search_steps(L.load_search_log(synthetic))
    assert steps["dim"].tolist() == [2, 1] and steps["decision"].tolist() == ["left", "right"]
    assert steps["t"].iloc[1] == math.inf and steps["beats_native"].tolist() == [True, False]
    path = L.search_path(synthetic)  # the same steps, with search.json's confidence figures (none here)
    assert [(p["dim"], p["beats_native"], p["decision"], p["fixed_beta"]) for p in path] == [
        (2, True, "left", None), (1, False, "right", None)]
    target = L.load_target(synthetic)
    assert target["experiments"]["target_native_plus_mu"]["agent"] == "native+mu"
    assert L.load_config(synthetic)["latent"]["dims"] == [1, 2, 4]
    assert L.load_summary(synthetic)["stages"]["search"]["done"]


def test_sweeps_table(synthetic):
    sweeps, meta = L.load_sweeps(synthetic), L.load_sweeps_meta(synthetic)
    assert {"stage", "agent", "trial", "seed", "param", "value", "episode", "return",
            "physics.mass", "physics.damping"} <= set(sweeps.columns)
    assert set(sweeps["agent"]) == {"native", "latent2"} and set(sweeps["param"]) == set(meta["params"])
    swept = sweeps[sweeps["param"] == "damping"]
    assert (swept["physics.damping"] == swept["value"]).all() and (swept["physics.mass"] == 1.0).all()


def test_empty_and_missing_folders_give_empty_tables(tmp_path):
    for root in (str(tmp_path), str(tmp_path / "nope")):
        assert L.load(root).empty and list(L.load(root).columns) == L.COLUMNS
        assert L.load_trials(root).empty
        assert L.load_threshold(root) is None and L.load_search(root) is None and L.load_sweeps(root) is None
        assert L.load_search_log(root) is None and L.load_config(root) is None


@pytest.mark.parametrize("name,agent,dim", [
    ("native_seed3", "native", None), ("latent12_seed0", "latent12", 12),
    ("native_plus_mu_seed1001", "native+mu", None), ("finetune_native_from3_seed2000", "finetune-native", None),
    ("finetune_latent3_from0_seed2001", "finetune-latent3", 3), ("latent3_seed7_a1b2c", "latent3", 3),
])
def test_agent_names_from_folder_names(name, agent, dim):
    info = L.describe_trial(name, None, "x")
    assert (info["agent"], info["latent_dim"]) == (agent, dim)


@pytest.mark.slow
def test_on_a_real_smoke_experiment(request):
    """The real pipeline's folder (tests/conftest.py's smoke_experiment): every stage it ran is loaded."""
    try:
        exp = request.getfixturevalue("smoke_experiment")
    except pytest.FixtureLookupError:
        pytest.skip("tests/conftest.py has no smoke_experiment fixture")
    df, trials = L.load(exp), L.load_trials(exp)
    assert {"native_source", "search", "target_native"} <= set(df["stage"])
    assert set(df.loc[df["stage"] == "native_source", "physics"]) == {"source"}
    assert set(df.loc[df["stage"] == "target_native", "physics"]) == {"target"}
    expected = {}  # (stage in the table, trial) -> its points from every folder that holds them
    for stage in set(trials["stage"]):
        for record in read_trials(os.path.join(exp, stage)):
            steps, returns = expected.setdefault((layout.CONTINUES.get(stage, stage), record.name), ([], []))
            steps += record.steps.tolist()
            returns += record.returns.tolist()
    for (stage, trial), (steps, returns) in expected.items():
        mine = df[(df["stage"] == stage) & (df["trial"] == trial)].sort_values("env_steps")
        order = np.argsort(steps, kind="stable")
        np.testing.assert_array_equal(mine["env_steps"].to_numpy(), np.asarray(steps)[order])
        np.testing.assert_array_equal(mine["eval_return"].to_numpy(), np.asarray(returns)[order])


def test_the_search_path_carries_both_confidence_figures_of_each_dim(synthetic, tmp_path):
    import json
    import shutil

    exp = str(tmp_path / "copy")
    shutil.copytree(synthetic, exp)
    path = os.path.join(exp, "search.json")
    search = json.load(open(path))
    search["confidence"] = {"2": {"fixed_beta": {"agree": 0.9, "unsettled": 0.1, "resamples": 10},
                                  "beta_resampled": {"agree": 0.7, "unsettled": 0.2, "resamples": 10}}}
    json.dump(search, open(path, "w"))
    first, second = L.search_path(exp)
    assert (first["fixed_beta"]["agree"], first["beta_resampled"]["agree"]) == (0.9, 0.7)
    assert second["dim"] == 1 and second["fixed_beta"] is None and second["t"] == math.inf
    os.remove(path)
    assert L.search_path(exp) is None
