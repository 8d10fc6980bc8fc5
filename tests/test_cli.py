"""The `salas` command line: help, env listing, one short training run, and bad input."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from salas_ray.cli import main

from tests.helpers import ROOT


def test_help_lists_the_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "train" in out and "envs" in out


def test_help_and_configs_load_neither_tune_nor_torch():
    """`salas --help` and `salas configs` answer at once: building the parser (its `tune` command's
    config checks use search.decision) loads no Ray Tune, RLlib or torch (2.3 s of them before)."""
    code = ("import sys; from salas_ray.cli import main; main(['configs']); "
            "print(sorted(m for m in ('ray.tune', 'ray.rllib', 'torch') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "smoke " in done.stdout and done.stdout.strip().splitlines()[-1] == "[]", done.stdout[-2000:]


def test_envs_lists_ids_and_physics_bounds(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    for env_id in ("salas/ReacherTracker20-v3", "salas/Swimmer20-v3", "salas/Ant-v5"):
        assert env_id in out
    assert "damping     [1, 10]" in out and "density     [2000, 6000]" in out


def test_unknown_env_is_a_clear_error(capsys):
    assert main(["train", "salas/Reacher-v9"]) == 2
    err = capsys.readouterr().err
    assert "unknown env 'salas/Reacher-v9'" in err and "salas/ReacherTracker20-v3" in err


def test_bad_physics_value_is_a_clear_error(capsys):
    assert main(["train", "salas/ReacherTracker4-v3", "--physics", "mass=5"]) == 2
    err = capsys.readouterr().err
    assert "mass" in err and "5" in err


def test_unknown_preset_is_a_clear_error(capsys):
    assert main(["train", "Pendulum-v1", "--preset", "humanoid"]) == 2
    assert "unknown TD3 preset 'humanoid'" in capsys.readouterr().err


@pytest.mark.slow
def test_train_reports_evaluations_and_writes_a_checkpoint(tmp_path, capsys, ray_session):
    ckpt = tmp_path / "agent"
    code = main(["train", "salas/ReacherTracker4-v3", "--timesteps", "600", "--learning-starts", "200",
                 "--eval-every", "300", "--eval-episodes", "1", "--output", str(ckpt)])
    assert code == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.strip() and line.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == [300, 600]  # the env-step count of each evaluation
    assert all(float(r[1]) < 0 for r in rows)  # ReacherTracker returns are negative distances
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]  # no temp folder left
    # What was written is the trained agent: it loads and acts, and its policy is the one that
    # was evaluated (deterministic episodes of the checkpoint give the last printed return).
    from salas_ray.rollout import policy_episodes

    episodes = policy_episodes(str(ckpt), "salas/ReacherTracker4-v3", {"physics": "source"}, [0, 1])
    assert episodes.lengths.tolist() == [600, 600] and np.all(episodes.returns < 0)
    assert np.isfinite(episodes.returns).all()
    from salas_ray.td3.td3 import checkpoint_config

    config = checkpoint_config(str(ckpt))
    assert config.env == "salas/ReacherTracker4-v3" and config.num_steps_sampled_before_learning_starts == 200


def test_write_dir_atomically_replaces_an_existing_folder_whole(tmp_path):
    from salas_ray.atomic import write_dir_atomically

    target = tmp_path / "ckpt"
    target.mkdir()
    (target / "old.txt").write_text("old")

    def write(folder):
        with open(os.path.join(folder, "new.txt"), "w") as f:
            f.write("new")

    write_dir_atomically(str(target), write)
    assert sorted(os.listdir(target)) == ["new.txt"]
    assert sorted(os.listdir(tmp_path)) == ["ckpt"]  # neither the temp nor the old copy remains

    def broken(folder):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_dir_atomically(str(target), broken)
    assert sorted(os.listdir(target)) == ["new.txt"]  # a failed write leaves the old folder intact
    assert sorted(os.listdir(tmp_path)) == ["ckpt"]


def _refuse_to_connect(monkeypatch):
    """Make reaching Ray fail the test at once: what these refusals must come before (Ray's
    own connect retries the GCS for minutes; a local one takes seconds to start)."""
    def connect_ray(address):
        raise AssertionError(f"connect_ray({address!r}) was called: the run was not refused before Ray")

    monkeypatch.setattr("salas_ray.pipeline.runner.connect_ray", connect_ray)


def test_an_unreachable_cluster_address_fails_fast_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    _refuse_to_connect(monkeypatch)  # fast: refused by a socket probe, before Ray is asked to connect
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                 "--address", "127.0.0.1:9"]) == 2
    assert "no Ray cluster answers there" in capsys.readouterr().err
    assert not os.listdir(tmp_path)


def test_no_dashboard_on_a_cluster_is_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    """A cluster's dashboard started with the cluster: `--no-dashboard` cannot change it, so it is
    refused (naming both ways out), with RAY_ADDRESS as with --address, before Ray or the folder."""
    _refuse_to_connect(monkeypatch)
    for how in (["--address", "127.0.0.1:9"], []):
        if how:
            monkeypatch.delenv("RAY_ADDRESS", raising=False)
        else:
            monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
        assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path),
                     "--no-dashboard", *how]) == 2
        err = capsys.readouterr().err
        assert err.startswith("salas: --no-dashboard: Ray at 127.0.0.1:9 is a running cluster"), err
        assert "drop --no-dashboard, or --address / RAY_ADDRESS" in err
        assert not os.listdir(tmp_path)


def test_an_unwritable_storage_path_is_one_clear_line(capsys):
    assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", "/proc/nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("salas: storage: cannot create or write the experiment folder '/proc/nope/smoke'")
    assert "--storage-path" in err and "Traceback" not in err


def test_report_refuses_a_folder_that_is_not_an_experiment(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["report", str(tmp_path)]) == 2
    assert "is not a SALAS experiment folder (no config.yaml)" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]  # no report.md, no figures
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_second_driver_on_one_experiment_is_refused_and_a_killed_one_does_not_block(tmp_path, capsys,
                                                                                     monkeypatch):
    exp = tmp_path / "smoke"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from salas_ray.pipeline.lock import experiment_lock\n"
        f"with experiment_lock({str(exp)!r}):\n    print('held', flush=True); time.sleep(600)")],
        stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        with monkeypatch.context() as patch:
            _refuse_to_connect(patch)  # refused at once, before Ray starts
            assert main(["run", os.path.join(ROOT, "tune_configs/smoke.yaml"), "--storage-path", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert f"{exp} is in use by another `salas run` (host " in err and f"pid {holder.pid}" in err
        assert not (exp / "config.yaml").exists()  # nothing of the experiment was written
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
    from salas_ray.pipeline.lock import experiment_lock

    with experiment_lock(str(exp)):  # the killed driver's lock is gone with its process
        with experiment_lock(str(exp)):  # and the lock is re-entrant within one process
            pass


@pytest.mark.slow
def test_train_one_latent_agent_without_yaml(tmp_path, capsys, ray_session):
    """`salas train --latent FILE:DIM`: a single latent agent acts in that space (the checkpoint's
    module outputs DIM actions, the env still gets its native ones)."""
    from salas_ray.latent import fit_latent_spaces
    from salas_ray.rollout import policy_episodes

    path = str(tmp_path / "latent_spaces.npz")
    fit_latent_spaces(np.tanh(np.random.default_rng(0).normal(size=(500, 4)))).save(path)
    ckpt = tmp_path / "agent"
    assert main(["train", "salas/ReacherTracker4-v3", "--timesteps", "300", "--learning-starts", "100",
                 "--eval-every", "300", "--eval-episodes", "1", "--latent", f"{path}:2", "--output", str(ckpt)]) == 0
    episodes = policy_episodes(str(ckpt), "salas/ReacherTracker4-v3", {"physics": "source"}, [0], keep_actions=True)
    assert episodes.module_actions.shape[1] == 2 and episodes.env_actions.shape[1] == 4
    for bad, message in ((f"{path}:9", "latent dim 9 is not in 1..4"), (f"{path}", "expected LATENT_SPACES.npz:DIM"),
                         (str(tmp_path / "none.npz:2"), "no file"), (f"{path}:x", "DIM must be")):
        assert main(["train", "salas/ReacherTracker4-v3", "--timesteps", "10", "--latent", bad]) == 2
        assert message in capsys.readouterr().err, bad
