"""A node of a real two-node Ray cluster dies mid-stage: the run finishes with the undisturbed
run's answer, bit for bit (issue 28, section 1; docs/cluster.md says what a user gets).

The cluster (ray.cluster_utils.Cluster: a head and a second node, 1 CPU each, real raylets on
this machine) lives in a holder subprocess (the search before the loss runs a dim's two seeds at
once, so they must be placed on both nodes: that is checked too); `salas run --address` drives the experiment on it
from another. When the target stage has begun, the holder waits for a TD3 trial actor to run on
the second node and SIGKILLs that node's raylet and every worker it started, as a machine that
loses power would. Tune sees the trial's actor die, and retries it (FailureConfig) on the node
that is left, from its last checkpoint (or from its start where it had none yet): every SALAS
trial is exact from either. The target stage trains no native+mu baseline (NO_TARGET_BASELINES)
and no fine-tuning baselines (NO_FINETUNE; the node dies in its first trials, and the fine-tuning
runs' own path under a kill is the chaos test's): its trials train from scratch as the native's do.
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from tests.helpers import (BASELINE_FOLDERS, CONTINUED_SEARCH_CURVES, FINETUNE_FOLDERS, NO_FINETUNE, NO_TARGET_BASELINES, ROOT, SMOKE_UPSTREAM,
                           read_rows, run_in_repo, smoke_args, timing_free_curves, wait_for, without_baselines)

pytestmark = pytest.mark.slow  # a Ray cluster, a driver and a full smoke run downstream of the threshold

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]

HOLDER = textwrap.dedent("""
    import json, os, random, signal, sys, time
    import psutil
    from ray import _private
    from ray.cluster_utils import Cluster

    out, seed = sys.argv[1], int(sys.argv[2])

    def write(name, data):
        with open(os.path.join(out, name + ".tmp"), "w") as f:
            json.dump(data, f)
        os.replace(os.path.join(out, name + ".tmp"), os.path.join(out, name))

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    second = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    write("cluster.json", {"address": cluster.address, "second_node": second.node_id})
    while not os.path.exists(os.path.join(out, "arm")):
        time.sleep(0.2)
    raylet = psutil.Process(second.all_processes[_private.ray_constants.PROCESS_TYPE_RAYLET][0].process.pid)

    def trial_workers():
        found = []
        for child in raylet.children(recursive=True):
            try:
                title = " ".join(child.cmdline())
            except psutil.Error:
                continue
            if "TD3" in title:
                found.append((child, title))
        return found

    while not trial_workers():
        if os.path.exists(os.path.join(out, "done")):
            write("killed.json", {"error": "no TD3 trial ran on the second node"})
            sys.exit(1)
        time.sleep(0.05)
    time.sleep(random.Random(seed).uniform(0.5, 2.0))  # mid-trial, at a seeded moment
    workers = trial_workers()
    victims = [raylet] + [child for child in raylet.children(recursive=True)]
    for process in victims:
        try:
            process.send_signal(signal.SIGKILL)
        except psutil.Error:
            pass
    cluster.remove_node(second, allow_graceful=False)  # what is left of the node (its agents, log monitor)
    write("killed.json", {"trials": [title for _, title in workers], "pids": [p.pid for p in victims]})
    while not os.path.exists(os.path.join(out, "done")):
        time.sleep(0.2)
    cluster.shutdown()
""")


def test_a_node_that_dies_mid_target_stage_costs_nothing_of_the_answer(tmp_path, smoke_experiment,
                                                                         forced_search_path):
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    holder_dir = tmp_path / "holder"
    holder_dir.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(holder_dir), "28"], cwd=ROOT, env=env,
                              stdout=open(tmp_path / "holder.log", "w"), stderr=subprocess.STDOUT)
    exp = os.path.join(str(tmp_path), "smoke")
    try:
        cluster = wait_for(lambda: os.path.isfile(holder_dir / "cluster.json") and
                           json.load(open(holder_dir / "cluster.json")), 180, "the cluster to start", holder)
        address = ["--address", cluster["address"]]
        # The natives, baseline, dataset and latent spaces are the reference run's (--from: the
        # same config), the threshold is made here, then forced like the reference's: in this
        # process, on the session's Ray, as none of it trains.
        assert run_in_repo(smoke_args(tmp_path, *NO_TARGET_BASELINES, *NO_FINETUNE, *SMOKE_UPSTREAM, "--from",
                                      smoke_experiment)) == 0
        forced_search_path.apply(exp)

        log_path = tmp_path / "run.log"
        with open(log_path, "w") as log:
            driver = subprocess.Popen(SALAS + smoke_args(tmp_path, *NO_TARGET_BASELINES, *NO_FINETUNE, *address), cwd=ROOT, env=env, stdout=log,
                                      stderr=subprocess.STDOUT)
        try:
            wait_for(lambda: os.path.isdir(os.path.join(exp, "target_native")), 600, "the target stage", driver)
            (holder_dir / "arm").write_text("")
            killed = wait_for(lambda: os.path.isfile(holder_dir / "killed.json") and
                              json.load(open(holder_dir / "killed.json")), 300, "the second node to be killed",
                              driver)
            assert killed.get("trials"), killed
            assert driver.wait(timeout=900) == 0, log_path.read_text()[-4000:]
        finally:
            if driver.poll() is None:
                driver.kill()
    finally:
        (holder_dir / "done").write_text("")
        try:
            holder.wait(timeout=120)
        except subprocess.TimeoutExpired:
            holder.kill()

    # The node really died under a running trial, and Tune retried it: one of the target
    # stage's trials failed once (its error.txt is left behind) and still finished.
    from salas_ray.tune_io.trial_folders import trial_states

    failures = {}
    for folder in os.listdir(exp):
        if folder.startswith(("target_", "finetune_", "latent_source_full")):
            for name, state in trial_states(os.path.join(exp, folder)).items():
                assert state["status"] == "TERMINATED", (folder, name, state)
                failures[f"{folder}/{name}"] = state["num_failures"]
    assert sum(failures.values()) >= 1, failures

    # The answer is the undisturbed run's: beta, t per dim, k~*, the search path ...
    for artifact, keys in (("threshold.json", ("beta", "t_native")), ("search.json", ("k_star", "t", "status"))):
        reference = json.load(open(os.path.join(smoke_experiment, artifact)))
        got = json.load(open(os.path.join(exp, artifact)))
        assert {k: got[k] for k in keys} == {k: reference[k] for k in keys}, artifact
    steps = [r for r in read_rows(os.path.join(exp, "search", "search_log.jsonl")) if r.get("event") == "step"]
    assert [(r["dim"], r["decision"]) for r in steps] == forced_search_path.path
    # The search ran its two seeds of a dim at once, one on each node (1 CPU each): placed on both.
    search_nodes = {name: {row["node_id"] for row in read_rows(os.path.join(exp, "search", name, "result.json"),
                                                               torn_last_line_ok=True)}
                    for name in os.listdir(os.path.join(exp, "search")) if "_seed" in name}
    assert len(set().union(*search_nodes.values())) == 2 and all(len(n) == 1 for n in search_nodes.values()), \
        search_nodes
    # ... every non-search trial's eval curve, bit for bit, each trial once ...
    reference_curves = without_baselines(timing_free_curves(smoke_experiment),
                                         BASELINE_FOLDERS + FINETUNE_FOLDERS + CONTINUED_SEARCH_CURVES)
    all_curves = timing_free_curves(exp)
    assert not any(name.startswith(FINETUNE_FOLDERS) for name in all_curves)  # no fine-tuning trial ran
    curves = without_baselines(all_curves, CONTINUED_SEARCH_CURVES)
    assert sorted(curves) == sorted(reference_curves)
    for name, curve in reference_curves.items():
        assert curves[name] == curve, name
    # ... and the sweeps of the target agents.
    assert open(os.path.join(exp, "sweeps.csv")).read() == open(os.path.join(smoke_experiment, "sweeps.csv")).read()
    shutil.rmtree(exp, ignore_errors=True)
