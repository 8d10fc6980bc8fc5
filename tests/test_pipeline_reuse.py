"""`salas run --from DIR`: an ablation takes another experiment's natives instead of retraining them."""

import json
import os

import numpy as np
import pytest

from salas_ray.pipeline import ConfigError, load_config
from salas_ray.pipeline.reuse import reusable_stages

from tests.helpers import ROOT, SMOKE_OVERRIDES, run_in_repo

SMOKE = os.path.join(ROOT, "tune_configs", "smoke.yaml")


def _exp(*overrides):
    return load_config(SMOKE, [*SMOKE_OVERRIDES, *overrides])


@pytest.mark.parametrize("overrides, taken", [
    ((), ["native-source", "random-baseline", "action-dataset", "latent-spaces"]),
    (("search.early_stop=false", "latent.dims=[1, 4]", "budgets.target=800"),
     ["native-source", "random-baseline", "action-dataset", "latent-spaces"]),
    (("latent.scale=box",), ["native-source", "random-baseline", "action-dataset"]),
    (("latent.dataset_episodes=3",), ["native-source", "random-baseline"]),
])
def test_the_stages_taken_are_those_whose_inputs_agree(overrides, taken):
    assert reusable_stages(_exp(*overrides), _exp()) == taken


@pytest.mark.parametrize("override, field", [("td3.training.tau=0.01", "td3"), ("seeds.source=3", "seeds.source"),
                                             ("evaluation.episodes=5", "evaluation")])
def test_other_natives_are_refused(override, field):
    with pytest.raises(ConfigError, match=rf"natives of the two experiments differ \(in {field}\)"):
        reusable_stages(_exp(override), _exp())


def _snapshot(root):
    return {os.path.relpath(os.path.join(d, f), root): os.stat(os.path.join(d, f)).st_mtime_ns
            for d, _, files in os.walk(root) for f in files}


@pytest.mark.slow
def test_an_ablation_reuses_the_natives_and_leaves_the_source_alone(smoke_experiment, forced_search_path, tmp_path,
                                                                    capsys):
    before = _snapshot(smoke_experiment)
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "--name", "box", *SMOKE_OVERRIDES,
            "latent.scale=box", "--from", smoke_experiment,
            *[a for s in ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold")
              for a in ("--stage", s)]]
    assert run_in_repo(args) == 0
    assert "taken from" in capsys.readouterr().out
    exp = os.path.join(str(tmp_path), "box")
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert summary["reused_from"]["stages"] == ["action-dataset", "native-source", "random-baseline"]
    for trial in ("native_seed0", "native_seed1"):  # the very same natives, not retrained
        ours = open(os.path.join(exp, "native_source", trial, "result.json")).read()
        assert ours == open(os.path.join(smoke_experiment, "native_source", trial, "result.json")).read()
    mine = np.load(os.path.join(exp, "latent_spaces.npz"))
    theirs = np.load(os.path.join(smoke_experiment, "latent_spaces.npz"))
    assert not np.allclose(mine["scale"], 1.0) and np.allclose(theirs["scale"], 1.0)  # box refit, unit kept
    np.testing.assert_array_equal(mine["W"], theirs["W"])  # the same dataset, the same PCA
    measured = json.load(open(os.path.join(smoke_experiment, forced_search_path.MEASURED)))  # remade, not forced
    assert json.load(open(os.path.join(exp, "threshold.json")))["beta"] == pytest.approx(measured["beta"])
    assert _snapshot(smoke_experiment) == before  # the source folder is untouched


def test_from_a_folder_that_is_no_experiment(tmp_path, capsys):
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "--from", str(tmp_path / "nope")]
    assert run_in_repo(args) == 2
    assert "not an experiment folder" in capsys.readouterr().err


@pytest.mark.slow
def test_an_autoencoder_ablation_searches_through_the_decoder(smoke_experiment, tmp_path):
    """latent.method=autoencoder as one more dotted override, on the same natives: the latent
    spaces are refit as a nested autoencoder, the search's agents act through its decoder, and
    the report says which method it was and how well it fits."""
    from salas_ray.latent import AutoencoderSpaces, load_latent_spaces

    stages = ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold", "search", "report")
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "--name", "ae", *SMOKE_OVERRIDES,
            "latent.method=autoencoder", "latent.autoencoder.hidden=[32]", "latent.autoencoder.steps=1000",
            "--from", smoke_experiment, *[a for s in stages for a in ("--stage", s)]]
    assert run_in_repo(args) == 0
    exp = os.path.join(str(tmp_path), "ae")
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert summary["reused_from"]["stages"] == ["action-dataset", "native-source", "random-baseline"]
    spaces = load_latent_spaces(os.path.join(exp, "latent_spaces.npz"))
    assert isinstance(spaces, AutoencoderSpaces) and spaces.metadata["hidden"] == [32]
    search = json.load(open(os.path.join(exp, "search.json")))
    assert search["status"] in ("found", "none") and search["t"]
    trials = [d for d in os.listdir(os.path.join(exp, "search")) if d.startswith("latent")]
    assert trials
    for trial in trials:
        params = json.load(open(os.path.join(exp, "search", trial, "params.json")))
        assert params["action_map"]["path"] == os.path.join(exp, "latent_spaces.npz")
    report = open(os.path.join(exp, "report.md")).read()
    assert "Method: **autoencoder**" in report and "| k~ | R^2 autoencoder | R^2 PCA |" in report
    assert os.path.isfile(os.path.join(exp, "figures", "explained_variance.png"))


@pytest.mark.slow
def test_an_exhaustive_search_measures_every_dim_on_the_same_natives(smoke_experiment, tmp_path):
    """search.mode=exhaustive (issue 26) with --from: every dim of K gets its seeds and the
    search's stopping rule; search.json holds t per dim with its interval, the argmin, the binary
    search's pick on the same times (the result), both confidence figures; the report shows them."""
    stages = ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold", "search", "report")
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "--name", "every", *SMOKE_OVERRIDES,
            "search.mode=exhaustive", "--from", smoke_experiment, *[a for s in stages for a in ("--stage", s)]]
    assert run_in_repo(args) == 0
    exp = os.path.join(str(tmp_path), "every")
    search = json.load(open(os.path.join(exp, "search.json")))
    assert search["mode"] == "exhaustive" and sorted(search["t"]) == ["1", "2", "4"]
    ex = search["exhaustive"]
    times = {int(d): (float("inf") if t is None else t) for d, t in search["t"].items()}
    t_native = json.load(open(os.path.join(exp, "threshold.json")))["t_native"]
    from salas_ray.search.decision import exhaustive_summary, run_binary_search

    t_native = float("inf") if t_native is None else t_native
    assert search["k_star"] == ex["binary_pick"] == run_binary_search((1, 2, 4), times, t_native)[0]
    assert {k: v for k, v in ex.items() if k != "t_interval"} == {
        **exhaustive_summary((1, 2, 4), times, t_native), "t_min": ex["t_min"]}
    trials = {d.split("_")[0] for d in os.listdir(os.path.join(exp, "search")) if d.startswith("latent")}
    assert trials == {"latent1", "latent2", "latent4"}  # every dim trained, not just a path
    assert set(ex["t_interval"]) == {"1", "2", "4"}
    for iv in ex["t_interval"].values():
        assert iv["n_seeds"] == 2 and (iv["lo"] is None or iv["hi"] is None or iv["lo"] <= iv["hi"])
    assert all(set(c) == {"fixed_beta", "beta_resampled"} for c in search["confidence"].values())
    report = open(os.path.join(exp, "report.md")).read()
    assert "## Every dim (search.mode exhaustive)" in report and "argmin of t" in report
    assert "confidence, beta resampled" in report
