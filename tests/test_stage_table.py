"""The stage table: one declaration per stage, read by the runner, --from, status and the report."""

import dataclasses
import inspect
import os

import pytest

from salas_ray.pipeline import stage_table
from salas_ray.pipeline.runner import run_experiment

from tests.helpers import ROOT


def test_every_stage_takes_exactly_its_upstream_stages_values():
    for row in stage_table.STAGES:
        params = list(inspect.signature(row.run).parameters)
        assert params[0] == "exp"
        assert params[1:] == [stage_table.stage(up).argument for up in row.upstream], row.name
        assert all(stage_table.NAMES.index(up) < stage_table.NAMES.index(row.name) for up in row.upstream)


def test_folders_belong_to_the_stage_whose_trials_they_hold():
    for folder, stage in [("native_source", "native-source"), ("search", "search"), ("latent_source_full", "target"),
                          ("target_latent12", "target"), ("finetune_native", "target"), ("figures", None),
                          ("tune", None)]:
        assert stage_table.stage_of_folder(folder) == stage


def test_upstream_stages_run_first_in_pipeline_order():
    assert stage_table.with_upstream(["search"]) == ["native-source", "random-baseline", "action-dataset",
                                                     "latent-spaces", "threshold", "search"]
    assert stage_table.with_upstream(["report"]) == ["report"]
    assert stage_table.with_upstream(["sweeps", "random-baseline"])[-3:] == ["search", "target", "sweeps"]
    with pytest.raises(KeyError, match="unknown stage 'serch'; stages: native-source"):
        stage_table.with_upstream(["serch"])


def test_only_the_source_stages_are_taken_with_from():
    assert [row.name for row in stage_table.reusable()] == ["native-source", "random-baseline", "action-dataset",
                                                           "latent-spaces"]


def test_a_misspelt_stage_in_a_config_fails_at_load(tmp_path):
    from salas_ray.pipeline import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"stages: unknown stage 'serch' \(did you mean 'search'\?\)"):
        load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"), ["stages=[serch]"])


def test_the_runner_hands_each_stage_its_upstream_values_and_runs_each_once(tmp_path, monkeypatch):
    from salas_ray.pipeline import load_config

    calls = []

    def stub(name):
        def run(exp, **inputs):
            calls.append((name, sorted(inputs)))
            return f"value of {name}"
        return run

    for row in stage_table.STAGES:
        monkeypatch.setitem(stage_table.BY_NAME, row.name, dataclasses.replace(row, run=stub(row.name)))
    exp = load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"), [f"storage_path={tmp_path}"])
    lines = []
    summary = run_experiment(exp, ["target", "threshold"], echo=lines.append)
    assert [name for name, _ in calls] == ["native-source", "random-baseline", "action-dataset", "latent-spaces",
                                           "threshold", "search", "target"]
    assert dict(calls)["target"] == ["latent_spaces", "native_source", "search"]
    assert "[salas] search: running (upstream of target)" in lines
    assert "[salas] action-dataset: running (upstream of target)" in lines  # upstream of it through latent-spaces
    assert "[salas] threshold: running" in lines  # asked for, and upstream of search: no "upstream of"
    assert all(summary["stages"][name]["done"] for name, _ in calls)
