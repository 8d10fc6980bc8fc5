"""The pipeline under failure: a killed trial worker, Ctrl-C, and a real multi-node Ray
cluster. (Driver kills, many faults at once: test_pipeline_chaos.py; a node lost:
test_pipeline_node_loss.py; the dashboard, metrics and Prometheus a user watches a run on:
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
import textwrap
import urllib.request

import pytest

from tests.helpers import ROOT, smoke_args, wait_for

pytestmark = pytest.mark.slow  # every test here runs real Ray drivers, trials or a cluster

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]


def _get(url: str, timeout: float = 10.0) -> str:
    """GET with Ray's auth token when token authentication is on (Ray 2.60's default)."""
    headers = {}
    token_file = os.path.expanduser("~/.ray/auth_token")
    if os.path.isfile(token_file):
        headers["Authorization"] = f"Bearer {open(token_file).read().strip()}"
    with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout) as response:
        return response.read().decode()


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


MULTI_NODE_SCRIPT = textwrap.dedent("""
    import json, os, sys
    import numpy as np
    import ray
    from ray.cluster_utils import Cluster

    from salas_ray.latent import fit_latent_spaces
    from salas_ray.pipeline import load_config
    from salas_ray.pipeline.trials import td3_config
    from salas_ray.search.run import run_search

    out = sys.argv[1]
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    ray.init(address=cluster.address, log_to_driver=False)
    nodes = sorted(n["NodeID"] for n in ray.nodes() if n["Alive"])
    exp = load_config("tune_configs/smoke.yaml", ["evaluation.every=100", "evaluation.episodes=1",
                                                   "td3.training.num_steps_sampled_before_learning_starts=50"])
    rng = np.random.default_rng(0)
    spaces = fit_latent_spaces(np.tanh(rng.normal(size=(500, 4)) @ rng.normal(size=(4, 4))))
    spaces.save(os.path.join(out, "latent_spaces.npz"))
    result = run_search(td3_config(exp), os.path.join(out, "latent_spaces.npz"), [1, 2, 4], 2,
                        beta=-1e9, t_native=1e9, max_env_steps=200, storage_path=out, name="search")
    trials = {}
    for name in sorted(os.listdir(os.path.join(out, "search"))):
        path = os.path.join(out, "search", name, "result.json")
        if os.path.isfile(path):
            rows = [json.loads(line) for line in open(path) if line.strip()]
            trials[name] = sorted({r["node_id"] for r in rows})
    json.dump({"nodes": nodes, "trials": trials, "k_star": result.k_star}, open(os.path.join(out, "nodes.json"), "w"))
    ray.shutdown()
    cluster.shutdown()
""")


def test_search_trials_land_on_different_nodes_of_a_cluster(tmp_path):
    """A two-node Ray cluster (ray.cluster_utils.Cluster, 1 CPU per node): the search runs
    its two seeds at once, so they must be placed on both nodes."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    done = subprocess.run([sys.executable, "-c", MULTI_NODE_SCRIPT, str(tmp_path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = json.load(open(tmp_path / "nodes.json"))
    assert len(report["nodes"]) == 2
    assert report["k_star"] == 1  # beta reached at once by every dim: the search goes all the way left
    used = {node for nodes in report["trials"].values() for node in nodes}
    assert used == set(report["nodes"]), report
    assert all(len(nodes) == 1 for nodes in report["trials"].values())


def test_an_interrupted_stage_is_not_taken_for_done(tmp_path):
    """Ctrl-C (SIGINT) mid native-source: Tune saves its state, stops the trials and returns from
    fit() as if done. The run must stop with one line saying how to resume, write nothing made
    from half-trained natives, and finish when the same command runs again."""
    stages = [a for s in ("native-source", "random-baseline", "action-dataset") for a in ("--stage", s)]
    # A budget the natives need about ten seconds for on an idle machine (the smoke natives run at
    # about 1,000 env steps/s), so the interrupt, sent at their first evaluation (400 steps),
    # lands mid-stage; a loaded machine only widens the margin.
    args = smoke_args(tmp_path, "budgets.native_source=10000", *stages)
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
                     r"reached 10,000 env steps \(native_seed\d at \d[\d,]*.*\); rerun the same command", out), out[-3000:]
    assert "action-dataset: running" not in out and not os.path.exists(os.path.join(exp, "action_dataset.npz"))
    summary = json.load(open(os.path.join(exp, "summary.json")))
    assert summary["stages"]["native-source"]["done"] is False

    second = subprocess.run(SALAS + args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    for trial in _trial_dirs(exp, "native_source"):
        rows = [json.loads(line) for line in open(os.path.join(exp, "native_source", trial, "result.json"))]
        assert max(r["num_env_steps_sampled_lifetime"] for r in rows) >= 10000
    assert os.path.isfile(os.path.join(exp, "action_dataset.npz"))
