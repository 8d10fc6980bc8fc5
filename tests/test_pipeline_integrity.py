"""Upstream artifacts are checked against the content hashes summary.json recorded when they were made."""

import dataclasses
import json
import os

import pytest

from salas_ray import layout
from salas_ray.pipeline import integrity, load_config, stage_table
from salas_ray.pipeline.runner import run_experiment
from salas_ray.pipeline.trials import StageFailed

from tests.helpers import ROOT

SOURCE_STAGES = ["native-source", "random-baseline", "action-dataset", "latent-spaces"]


def _stub_source_stages(monkeypatch):
    """The four source stages as stubs that write their files the way the real ones do (once)."""
    def writer(name):
        def run(exp, **_):
            for output in stage_table.stage(name).outputs:
                path = os.path.join(exp.experiment_dir, output.rstrip("/"))
                if output.endswith("/"):
                    os.makedirs(path, exist_ok=True)
                elif not os.path.exists(path):
                    os.makedirs(os.path.dirname(path), exist_ok=True)
                    with open(path, "w") as f:
                        f.write(f"{name} wrote this")
            return name
        return run

    for name in SOURCE_STAGES:
        monkeypatch.setitem(stage_table.BY_NAME, name,
                            dataclasses.replace(stage_table.BY_NAME[name], run=writer(name)))


def _exp(tmp_path, name="exp", *extra):
    return load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"),
                       [f"storage_path={tmp_path}", f"name={name}", *extra])


def test_digest_record_and_check(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"1234")
    summary = {}
    integrity.record(summary, str(tmp_path), "latent-spaces", ["a.npz", "missing.npz"])
    assert list(summary["artifacts"]) == ["a.npz"]  # what does not exist is not recorded
    assert summary["artifacts"]["a.npz"]["bytes"] == 4 and summary["artifacts"]["a.npz"]["stage"] == "latent-spaces"
    integrity.check(summary, str(tmp_path))  # unchanged: nothing to say
    os.remove(tmp_path / "a.npz")
    integrity.check(summary, str(tmp_path))  # missing: its stage makes it again
    (tmp_path / "a.npz").write_bytes(b"1235")
    with pytest.raises(integrity.ArtifactChanged, match=r"a.npz is not the file the latent-spaces stage wrote"):
        integrity.check(summary, str(tmp_path))


def test_a_replaced_latent_spaces_file_stops_the_resume_with_one_line(tmp_path, monkeypatch):
    _stub_source_stages(monkeypatch)
    exp = _exp(tmp_path)
    summary = run_experiment(exp, SOURCE_STAGES, echo=lambda *_: None)
    recorded = summary["artifacts"]
    assert set(recorded) >= {layout.CONFIG, layout.RANDOM_BASELINE, layout.ACTION_DATASET, layout.LATENT_SPACES}
    with open(os.path.join(exp.experiment_dir, layout.SUMMARY)) as f:
        assert json.load(f)["artifacts"] == recorded  # on disk too
    run_experiment(exp, SOURCE_STAGES, echo=lambda *_: None)  # untouched: resumes
    with open(os.path.join(exp.experiment_dir, layout.LATENT_SPACES), "w") as f:
        f.write("another experiment's latent spaces")
    with pytest.raises(StageFailed, match=r"latent_spaces.npz is not the file the latent-spaces stage wrote .*"
                                          r"delete latent_spaces.npz and the outputs of the stages after latent-spaces"):
        run_experiment(exp, ["search"], echo=lambda *_: None)


def test_a_hand_edited_frozen_config_is_refused(tmp_path, monkeypatch):
    _stub_source_stages(monkeypatch)
    exp = _exp(tmp_path)
    run_experiment(exp, ["random-baseline"], echo=lambda *_: None)
    path = os.path.join(exp.experiment_dir, layout.CONFIG)
    with open(path) as f:
        text = f.read()
    with open(path, "w") as f:  # same config, one comment added: the content differs all the same
        f.write(text + "# edited\n")
    with pytest.raises(StageFailed, match=r"config.yaml is not the file salas run \(the frozen config\) wrote"):
        run_experiment(exp, ["random-baseline"], echo=lambda *_: None)


def test_from_refuses_a_folder_whose_action_dataset_was_replaced(tmp_path, monkeypatch):
    _stub_source_stages(monkeypatch)
    source = _exp(tmp_path, "source")
    run_experiment(source, SOURCE_STAGES, echo=lambda *_: None)
    with open(os.path.join(source.experiment_dir, layout.ACTION_DATASET), "w") as f:
        f.write("a dataset of another agent")
    ablation = _exp(tmp_path, "ablation", "latent.scale=box")
    with pytest.raises(StageFailed, match=r"--from: .*action_dataset.npz is not the file the action-dataset stage"):
        run_experiment(ablation, SOURCE_STAGES, echo=lambda *_: None, reuse_from=source.experiment_dir)
    assert not os.path.exists(os.path.join(ablation.experiment_dir, layout.ACTION_DATASET))  # nothing taken


def test_a_deleted_artifact_is_made_again_and_its_new_content_recorded(tmp_path, monkeypatch):
    _stub_source_stages(monkeypatch)
    exp = _exp(tmp_path)
    first = run_experiment(exp, SOURCE_STAGES, echo=lambda *_: None)["artifacts"][layout.LATENT_SPACES]
    os.remove(os.path.join(exp.experiment_dir, layout.LATENT_SPACES))
    row = stage_table.BY_NAME["latent-spaces"]

    def remake(exp, **_):  # made again, with other bytes (an autoencoder fitted anew, say)
        with open(os.path.join(exp.experiment_dir, layout.LATENT_SPACES), "w") as f:
            f.write("made again")

    monkeypatch.setitem(stage_table.BY_NAME, "latent-spaces", dataclasses.replace(row, run=remake))
    again = run_experiment(exp, SOURCE_STAGES, echo=lambda *_: None)["artifacts"][layout.LATENT_SPACES]
    assert again["sha256"] != first["sha256"] and again["bytes"] == len("made again")
    run_experiment(exp, SOURCE_STAGES, echo=lambda *_: None)  # the new file is the recorded one: no refusal
