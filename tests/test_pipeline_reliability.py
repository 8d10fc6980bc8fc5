"""The pipeline under failure: a killed trial worker, Ctrl-C. (Driver kills, many faults at once:
test_pipeline_chaos.py; a node lost, and the search's seeds placed on both nodes of a real
two-node cluster: test_pipeline_node_loss.py; the dashboard, metrics and Prometheus a user watches a run on:
test_watching.py.)

These start their own Ray instances in subprocesses (a driver must be killable, a cluster
needs a fresh Ray), next to the test session's instance.
"""

import json
import os
import re
import signal
import subprocess
import sys

import pytest

from tests.helpers import NO_DASHBOARD, ROOT, smoke_args, wait_for

pytestmark = pytest.mark.slow  # every test here runs real Ray drivers, trials or a cluster

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]


def _trial_dirs(exp: str, stage: str):
    path = os.path.join(exp, stage)
    return sorted(d for d in os.listdir(path) if os.path.isdir(os.path.join(path, d)) and "_seed" in d)


def test_a_killed_trial_worker_is_retried_from_its_checkpoint(tmp_path, ray_session):
    """FailureConfig: SIGKILL a trial's worker process after its first checkpoint; Tune
    restarts the trial from that checkpoint (not from scratch) and it finishes its budget."""
    from salas_ray.pipeline import load_config
    from salas_ray.pipeline.trials import run_seed_trials
    from salas_ray.tune_io.trial_folders import read_trials

    exp = load_config(os.path.join(ROOT, "tune_configs/smoke.yaml"), [
        f"storage_path={tmp_path}", "evaluation.every=100", "evaluation.episodes=1",
        "td3.training.num_steps_sampled_before_learning_starts=100",
    ])
    trial_dir = os.path.join(exp.experiment_dir, "native_source", "native_seed0")
    killed, problems = [], []

    def kill_after_first_checkpoint():
        # Only this trial's own worker process (its pid is in its results): other Ray
        # instances on the machine are left alone.
        # A checkpoint Tune has copied whole (its manifest last) and a result row naming the
        # worker; either may not be there yet, or be mid-write, at any look.
        from salas_ray.tune_io.checkpoint_manifest import MANIFEST

        try:
            if not any(d.startswith("checkpoint_") and os.path.isfile(os.path.join(trial_dir, d, MANIFEST))
                       for d in os.listdir(trial_dir)):
                return False
            with open(os.path.join(trial_dir, "result.json")) as f:
                pid = [json.loads(line) for line in f if line.strip()][-1]["pid"]
        except (OSError, ValueError, IndexError, KeyError):
            return False
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)
        return True

    def watch():
        try:
            wait_for(kill_after_first_checkpoint, 300, "a checkpoint")
        except BaseException as err:  # noqa: BLE001 (reported by the assertion below)
            problems.append(repr(err))

    import threading

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    # 6000 steps at 100 per iteration: 60 iterations, a checkpoint every 10. (With 1500 the trial
    # could end, on an idle machine, before the watcher's next look: the kill then found no one.)
    [record] = run_seed_trials(exp, "native_source", agent="native", seeds=[0], timesteps=6000)
    watcher.join(timeout=5)
    assert killed, f"the trial finished before it could be killed {problems}"
    assert not record.error and record.checkpoint and record.steps[-1] >= 6000
    rows = [json.loads(line) for line in open(os.path.join(trial_dir, "result.json")) if line.strip()]
    restarts = [r for r in rows[1:] if r["iterations_since_restore"] == 1]
    assert restarts and restarts[0]["training_iteration"] > 10  # resumed after checkpoint 10, not iteration 1
    assert read_trials(os.path.dirname(trial_dir))[0].name == "native_seed0"


def test_an_interrupted_stage_is_not_taken_for_done(tmp_path):
    """Ctrl-C (SIGINT) mid native-source: Tune saves its state, stops the trials and returns from
    fit() as if done. The run must stop with one line saying how to resume, write nothing made
    from half-trained natives, and finish when the same command runs again."""
    stages = [a for s in ("native-source", "random-baseline", "action-dataset") for a in ("--stage", s)]
    # A budget the natives need about six seconds for on an idle machine (the smoke natives run at
    # about 1,000 env steps/s), so the interrupt, sent at their first evaluation (400 steps),
    # lands mid-stage (Tune acts on it within a training iteration, 400 steps); a loaded machine
    # only widens the margin.
    args = smoke_args(tmp_path, "budgets.native_source=6000", *stages, NO_DASHBOARD)
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    exp = os.path.join(str(tmp_path), "smoke")
    log_path = tmp_path / "first.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(SALAS + args, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        def evaluated():
            path = os.path.join(exp, "native_source", "native_seed0", "result.json")
            return os.path.isfile(path) and os.path.getsize(path) > 0
        wait_for(evaluated, 400, "a native trial's first evaluation", proc)
        proc.send_signal(signal.SIGINT)  # what Ctrl-C sends the driver
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=60)
    out = log_path.read_text()
    assert proc.returncode == 1, out[-3000:]
    assert re.search(r"salas: stage native-source failed: native_source was interrupted before its trials "
                     r"reached 6,000 env steps \(native_seed\d at \d[\d,]*.*\); rerun the same command", out), out[-3000:]
    assert "action-dataset: running" not in out and not os.path.exists(os.path.join(exp, "action_dataset.npz"))
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert summary["stages"]["native-source"]["done"] is False

    second = subprocess.run(SALAS + args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    for trial in _trial_dirs(exp, "native_source"):
        rows = [json.loads(line) for line in open(os.path.join(exp, "native_source", trial, "result.json"))]
        assert max(r["num_env_steps_sampled_lifetime"] for r in rows) >= 6000
    assert os.path.isfile(os.path.join(exp, "action_dataset.npz"))
