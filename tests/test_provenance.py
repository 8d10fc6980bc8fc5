"""What computed an experiment (salas_ray.provenance): the code, the libraries and the CPU of each
launch in summary.json, which stages each launch computed, and a note when they change."""

import copy
import dataclasses
import json
import os
import subprocess
from importlib import metadata

import torch

from salas_ray import provenance
from salas_ray.pipeline import stage_table
from salas_ray.pipeline.runner import run_experiment
from salas_ray.pipeline.trials import StageFailed
from tests.helpers import ROOT


def test_the_environment_names_this_process_s_libraries_cpu_and_commit():
    env = provenance.environment()
    assert env["packages"]["torch"] == metadata.version("torch") and env["packages"]["mujoco"] == metadata.version("mujoco")
    assert env["cpu"]["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    assert env["cpu"]["model"] and env["cpu"]["cpus"] == os.cpu_count()
    json.dumps(env, allow_nan=False)  # strict JSON, as summary.json is
    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # a checkout (CI's clean clone is one); environment() is this process's,
        # computed once, and HEAD may have moved since, so ask again for the sha now
        now = provenance.source_commit(os.path.join(ROOT, "salas_ray"))
        assert now["sha"] == head.stdout.strip() and isinstance(now["dirty"], bool)
        assert len(env["commit"]["sha"]) == 40 and isinstance(env["commit"]["dirty"], bool)


def test_a_folder_outside_any_checkout_has_no_commit(tmp_path):
    assert provenance.source_commit(str(tmp_path)) is None


def test_differences_name_what_can_change_a_result_and_not_what_changes_speed():
    a = provenance.environment()
    b = copy.deepcopy(a)
    b["cpu"].update(cpus=a["cpu"]["cpus"] + 6, torch_threads=3)
    assert provenance.differences(a, b) == {}
    b["cpu"]["torch_capability"] = "AVX2" if a["cpu"]["torch_capability"] != "AVX2" else "AVX512"
    b["packages"]["numpy"] = "0.0"
    assert provenance.differences(a, b) == {
        "cpu.torch_capability": (a["cpu"]["torch_capability"], b["cpu"]["torch_capability"]),
        "packages.numpy": (a["packages"]["numpy"], "0.0")}


def _stub_stages(monkeypatch, fail=()):
    def stub(name):
        def run(exp, **inputs):
            if name in fail:
                raise StageFailed("stubbed")
            return name
        return run

    for row in stage_table.STAGES:
        monkeypatch.setitem(stage_table.BY_NAME, row.name, dataclasses.replace(row, run=stub(row.name)))


def test_each_launch_is_recorded_with_the_stages_it_computed_and_a_change_of_cpu_is_said(tmp_path, monkeypatch):
    from salas_ray.pipeline import load_config

    exp = load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"), [f"storage_path={tmp_path}"])
    from salas_ray import mkl_kernels

    monkeypatch.setattr(mkl_kernels, "workers_active", lambda: None)  # as without Ray (another test's may be up)
    _stub_stages(monkeypatch, fail=("search",))
    lines = []
    try:
        run_experiment(exp, ["search"], echo=lines.append)
    except StageFailed:
        pass
    summary = json.load(open(os.path.join(exp.experiment_dir, "summary.json")))
    launched = copy.deepcopy(provenance.environment())
    launched["mkl"]["workers_preload"] = None
    assert len(summary["runs"]) == 1 and summary["runs"][0]["environment"] == launched
    assert summary["runs"][0]["stages"] == stage_table.with_upstream(["search"])
    assert {name: info["runs"] for name, info in summary["stages"].items()} == {
        name: [0] for name in stage_table.with_upstream(["search"])}
    assert not any("note:" in line for line in lines)

    # Another launch on another CPU kind finishes the search: only that stage is its work
    other = copy.deepcopy(provenance.environment())
    other["cpu"]["torch_capability"] = "AMX" + other["cpu"]["torch_capability"]
    monkeypatch.setattr(provenance, "environment", lambda: other)
    _stub_stages(monkeypatch)
    lines = []
    summary = run_experiment(exp, ["search"], echo=lines.append)
    assert summary["runs"][1]["environment"] == {**other, "mkl": {**other["mkl"], "workers_preload": None}}
    assert summary["stages"]["search"]["runs"] == [0, 1] and summary["stages"]["threshold"]["runs"] == [0]
    [note] = [line for line in lines if "note:" in line]
    assert "cpu.torch_capability" in note and "may differ in the last bits" in note


def test_two_commits_with_the_same_code_are_not_a_difference(tmp_path, monkeypatch):
    """A launch after a docs-only commit runs the same code: no note. Checked on a git repo of
    its own (a CI clone may hold one commit)."""
    import subprocess

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True,
                              text=True).stdout.strip()

    git("init", "-q")
    git("config", "user.email", "t@example.com")
    git("config", "user.name", "t")
    (tmp_path / "salas_ray").mkdir()
    (tmp_path / "salas_ray" / "m.py").write_text("x = 1\n")
    git("add", "-A")
    git("commit", "-qm", "code")
    code = git("rev-parse", "HEAD")
    (tmp_path / "README.md").write_text("docs\n")
    git("add", "-A")
    git("commit", "-qm", "docs")
    docs = git("rev-parse", "HEAD")
    (tmp_path / "salas_ray" / "m.py").write_text("x = 2\n")
    git("commit", "-qam", "more code")
    more = git("rev-parse", "HEAD")
    assert provenance.same_code(code, docs, str(tmp_path))
    assert not provenance.same_code(docs, more, str(tmp_path))
    assert not provenance.same_code(code, "0" * 40, str(tmp_path))  # not in this checkout: cannot say
    real = provenance.same_code
    monkeypatch.setattr(provenance, "same_code", lambda a, b: real(a, b, str(tmp_path)))
    a = provenance.environment()
    a["commit"] = {"sha": code, "dirty": False}
    b = copy.deepcopy(a)
    b["commit"]["sha"] = docs
    assert provenance.differences(a, b) == {}
    b["commit"]["sha"] = more
    assert provenance.differences(a, b) == {"commit.sha": (code, more)}
