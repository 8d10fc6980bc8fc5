"""The configs shipped in the package (`salas configs`, `salas run smoke` from any folder) and a
quiet console: env registration that warns only about what matters.

Fast (no Ray) but the last test, which runs `salas plan` as a user would.
"""

from __future__ import annotations

import glob
import importlib.resources
import os
import subprocess
import sys
import textwrap
import tomllib

import pytest
import setuptools

from salas_ray.cli import main
from salas_ray.pipeline.config import ConfigError, load_config, resolve_config, shipped_configs
from salas_ray.pipeline.config import shipped
from tests.helpers import ROOT

REPO_CONFIGS = sorted(os.path.splitext(os.path.basename(p))[0] for p in glob.glob(os.path.join(ROOT, "tune_configs", "*.yaml")))


def test_every_yaml_in_tune_configs_ships_by_its_name():
    configs = shipped_configs()
    assert list(configs) == REPO_CONFIGS and "smoke" in configs and "reacher_tracker4" in configs
    for name, path in configs.items():  # the same files, not copies that can drift
        with open(os.path.join(ROOT, "tune_configs", f"{name}.yaml")) as f:
            assert path.read_text() == f.read(), name


@pytest.mark.parametrize("name", REPO_CONFIGS)
def test_a_shipped_config_loads_by_name_from_any_folder(name, tmp_path, monkeypatch):
    """No shipped config may lean on the folder it is launched from (a relative path, another YAML)."""
    by_path = load_config(os.path.join(ROOT, "tune_configs", f"{name}.yaml")).to_dict()
    monkeypatch.chdir(tmp_path)
    assert load_config(name).to_dict() == by_path
    assert load_config(f"{name}.yaml").to_dict() == by_path


def test_an_existing_file_wins_over_a_shipped_name(tmp_path, monkeypatch):
    """A path works exactly as before names existed, even one that looks like a name."""
    smoke = open(os.path.join(ROOT, "tune_configs", "smoke.yaml")).read()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "smoke.yaml").write_text(smoke.replace("name: smoke", "name: mine"))
    (tmp_path / "smoke").write_text(smoke.replace("name: smoke", "name: bare"))
    assert load_config("smoke.yaml").name == "mine"
    assert load_config("smoke").name == "bare"
    assert load_config(str(tmp_path / "smoke.yaml")).name == "mine"
    os.remove("smoke")
    assert load_config("smoke").name == "smoke"  # no such file here: the shipped one


def test_an_unknown_name_names_the_known_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as err:
        resolve_config("smok")
    message = str(err.value)
    assert "'smok' is neither a config file nor a shipped config (did you mean 'smoke'?)" in message
    assert all(name in message for name in REPO_CONFIGS) and "salas configs" in message


def test_a_missing_path_says_it_does_not_exist(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where tune_configs/ is not
    with pytest.raises(ConfigError, match=r"config file 'tune_configs/smoke.yaml' does not exist; did you mean the "
                                          r"shipped config 'smoke'\? Give its name alone"):
        resolve_config("tune_configs/smoke.yaml")
    with pytest.raises(ConfigError, match=r"'elsewhere/mine.yaml' does not exist; give an existing YAML file"):
        resolve_config("elsewhere/mine.yaml")


@pytest.mark.parametrize("command", [["run", "smok"], ["plan", "smok", "--steps-per-second", "1",
                                                        "--rollout-steps-per-second", "1"], ["tune", "smok"]])
def test_every_config_command_refuses_an_unknown_name_in_one_line(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main([*command, "--storage-path", str(tmp_path)] if command[0] != "plan" else command) == 2
    err = capsys.readouterr().err
    assert err.startswith("salas: 'smok' is neither a config file nor a shipped config") and err.count("\n") == 1
    assert "reacher_tracker4" in err
    assert os.listdir(tmp_path) == []  # refused before anything was written


def test_every_config_command_takes_a_shipped_name(tmp_path, monkeypatch, capsys):
    """`plan` end to end by name (with given throughput, so nothing runs); `run` and `tune` share
    load_config, and `tune` refuses `smoke` for what it is (no tune: section), not as unknown."""
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "reacher_tracker4", "--steps-per-second", "100", "--rollout-steps-per-second", "1000",
                 "--startup-cpu-s", "5"]) == 0
    assert "plan of reacher_tracker4" in capsys.readouterr().out
    assert main(["tune", "smoke", "--storage-path", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "tune" in err and "neither a config file" not in err


def test_salas_configs_lists_each_name_with_its_opening_comment(capsys):
    assert main(["configs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split(None, 1)[1] for line in lines[:len(REPO_CONFIGS)]}
    assert list(rows) == REPO_CONFIGS
    assert rows["smoke"] == "The whole pipeline, every stage, on a real env with tiny budgets: minutes on a laptop."
    assert "salas run smoke" in lines[-1]


def test_summary_is_the_first_comment_line_only(tmp_path):
    (tmp_path / "a.yaml").write_text("# One line.\n# Two.\nname: a\n")
    (tmp_path / "b.yaml").write_text("name: b  # not a summary\n")
    assert shipped.summary(tmp_path / "a.yaml") == "One line."
    assert shipped.summary(tmp_path / "b.yaml") == ""


def test_a_bare_checkout_reads_its_own_tune_configs(monkeypatch):
    """Without any install (the checkout on sys.path) there is no salas_ray.tune_configs package."""
    real = importlib.resources.files

    def files(package):
        if package == shipped.PACKAGE:
            raise ModuleNotFoundError(package)
        return real(package)

    monkeypatch.setattr(importlib.resources, "files", files)
    assert os.path.samefile(shipped.shipped_dir(), os.path.join(ROOT, "tune_configs"))
    assert list(shipped_configs()) == REPO_CONFIGS


def test_pyproject_lists_every_package():
    """`packages` is a list (find cannot map tune_configs/ into salas_ray): a new subpackage must be on it,
    or the wheel ships without it."""
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        tool = tomllib.load(f)["tool"]["setuptools"]
    found = setuptools.find_packages(ROOT, include=["salas_ray", "salas_ray.*"])
    assert sorted(tool["packages"]) == sorted([*found, "salas_ray.tune_configs"])
    assert tool["package-dir"] == {"salas_ray.tune_configs": "tune_configs"}
    assert tool["package-data"] == {"salas_ray.tune_configs": ["*.yaml"], "salas_ray.pipeline": ["grafana_dashboard.json"]}


# ---- registration: idempotent, and RLlib's own re-registration is quiet ----------------------

REGISTER_TWICE = textwrap.dedent("""
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # what a user's console shows (once per place)
        import salas_ray.envs
        import salas_ray.envs.registration as registration
        import gymnasium as gym
        registration.register_envs()  # a second time: already registered
        registration.reacher_tracker_id(7); registration.reacher_tracker_id(7)
        for _ in range(3):  # what RLlib's SingleAgentEnvRunner.make_env does, once per env runner
            gym.register("rllib-single-agent-env-v0", entry_point=lambda: None)
        gym.register("Mine-v0", entry_point=lambda: None)
        gym.register("Mine-v0", entry_point=lambda: None)  # a real clash: must still warn
    for w in caught:
        print("WARNING", w.category.__name__, w.message)
""")


def test_registering_twice_warns_nothing_but_a_real_clash():
    out = subprocess.run([sys.executable, "-c", REGISTER_TWICE], capture_output=True, text=True, cwd=ROOT,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    warned = [line for line in out.stdout.splitlines() if line.startswith("WARNING")]
    assert len(warned) == 1 and "Overriding environment Mine-v0" in warned[0], out.stdout
    assert "Overriding" not in out.stderr, out.stderr


@pytest.mark.slow
def test_salas_plan_console_is_quiet(tmp_path):
    """`salas plan` builds TD3 env runners in the driver: the console shows SALAS's lines, not
    Gymnasium's override warning for RLlib's per-runner env id (nor Ray's start-up). A given
    start-up CPU is not measured again (test_plan.py measures it in a fresh worker)."""
    out = subprocess.run([sys.executable, "-m", "salas_ray.cli", "plan", "smoke", "--measure-steps", "200",
                          "--startup-cpu-s", "4"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stderr.splitlines()[0].startswith("[salas] measuring TD3 throughput"), out.stderr
    assert "Overriding environment" not in out.stderr + out.stdout, out.stderr
    assert out.stdout.startswith("plan of smoke"), out.stdout
    # Measured with the kernels the trials get: `salas plan` restarted itself with MKL's preload
    # on a CPU that is not Intel's (resources.mkl_kernels is on by default), and says so.
    from salas_ray import mkl_kernels

    assert ("MKL's preload in (" if mkl_kernels.needed() else "MKL's preload not in (") in out.stdout, out.stdout
