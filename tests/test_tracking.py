"""Experiment tracking (`tracking:`): the config section, the resume-safe MLflow runs
(tune_io.tracking) without Ray, and, in the slow tier, the smoke pipeline tracked into a local
MLflow store across a driver SIGKILL and a rerun, read back with MLflow's own client."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.helpers import NO_DASHBOARD, ROOT, SMOKE_CONFIG, SMOKE_OVERRIDES, run_in_repo, wait_for

EVAL_RETURN = "evaluation/env_runners/episode_return_mean"
EVAL_STEP = "evaluation/env_steps_sampled_lifetime_at_evaluation"


# ---- the config section ------------------------------------------------------------------

def _load(*overrides):
    from salas_ray.pipeline import load_config

    return load_config(SMOKE_CONFIG, list(overrides))


def test_tracking_is_off_by_default_and_turned_on_by_a_mapping():
    assert _load().tracking.mlflow is None and _load().tracking.wandb is None
    exp = _load("tracking.mlflow={}", "tracking.wandb.project=p")
    assert exp.tracking.mlflow.tracking_uri is None and exp.tracking.mlflow.experiment is None
    assert exp.tracking.wandb.project == "p" and exp.tracking.wandb.mode == "offline"
    exp = _load("tracking.mlflow.tracking_uri=sqlite:////tmp/x/mlflow.db", "tracking.mlflow.experiment=e")
    assert exp.tracking.mlflow.tracking_uri == "sqlite:////tmp/x/mlflow.db"
    assert exp.to_dict()["tracking"]["mlflow"]["experiment"] == "e"


@pytest.mark.parametrize("override, message", [
    ("tracking.mlflow.tracking_uri=./mlruns", "is a folder (MLflow's file store"),
    ("tracking.mlflow.tracking_uri=/abs/mlruns", "sqlite:////abs/mlruns/mlflow.db"),
    ("tracking.mlflow.tracking_uri='sqlite:///a b.db'", "without spaces"),
    ("tracking.mlflow.experiment=' '", "tracking.mlflow.experiment: must be a non-empty name"),
    ("tracking.mlflow=3", "tracking.mlflow: expected a mapping"),
    ("tracking.mlfow={}", "did you mean 'mlflow'"),
    ("tracking.mlflow.uri=x", "tracking.mlflow.uri: unknown key"),
    ("tracking.wandb.mode=offlne", "did you mean 'offline'"),
    ("tracking.wandb.project=a/b", "tracking.wandb.project: must be a project name"),
])
def test_bad_tracking_values_fail_with_the_key_and_the_fix(override, message):
    from salas_ray.pipeline import ConfigError

    with pytest.raises(ConfigError) as err:
        _load(override)
    assert message in str(err.value)


def test_a_resumed_run_may_turn_tracking_on_but_nothing_else_changes(tmp_path):
    from salas_ray.pipeline import ConfigError
    from salas_ray.pipeline.runner import freeze_config

    freeze_config(_load(f"storage_path={tmp_path}"))
    freeze_config(_load(f"storage_path={tmp_path}", "tracking.mlflow={}"))  # no error: tracking is not compared
    with pytest.raises(ConfigError, match="differs in: seed"):
        freeze_config(_load(f"storage_path={tmp_path}", "tracking.mlflow={}", "seed=3"))


def test_a_missing_extra_says_which_pip_install_before_ray_starts(tmp_path, monkeypatch, capsys):
    import ray

    from salas_ray.pipeline import tracking

    monkeypatch.setattr(tracking, "installed", lambda module: False)
    started = ray.is_initialized()
    assert run_in_repo(["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "tracking.mlflow={}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['salas: tracking.mlflow needs the mlflow package, which is not installed: run '
                   '`pip install -e ".[mlflow]"` (or remove tracking.mlflow from the config)']
    assert ray.is_initialized() == started and not os.path.exists(os.path.join(tmp_path, "smoke"))
    assert run_in_repo(["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path),
                        "tracking.wandb.project=p"]) == 2
    assert 'pip install -e ".[wandb]"' in capsys.readouterr().err


def test_a_store_mlflow_cannot_open_fails_in_one_line_before_ray_starts(tmp_path, capsys):
    pytest.importorskip("mlflow")
    import ray

    started = ray.is_initialized()
    assert run_in_repo(["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path),
                        "tracking.mlflow.tracking_uri=nosuch://host/x"]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("salas: tracking.mlflow.tracking_uri 'nosuch://host/x': MLflow cannot open it")
    assert ray.is_initialized() == started and not os.path.exists(os.path.join(tmp_path, "smoke"))


# ---- the resume-safe runs, without Ray -----------------------------------------------------

@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """One SQLite MLflow store for this module (making one costs ~8 s of schema migrations)."""
    pytest.importorskip("mlflow")
    return "sqlite:///" + str(tmp_path_factory.mktemp("mlflow") / "mlflow.db")


class FakeTrial:
    """What the callback reads of a Tune trial; a new object per driver, as after a restore."""

    def __init__(self, folder: str, config=None):
        self.custom_dirname = folder
        self.local_path = f"/nowhere/{folder}"
        self.config = config or {"seed": 7, "lr": 1e-3, "nested": {"a": 1, "b": [1, 2]}}


def _row(step, ret, iteration):
    return {"training_iteration": iteration, "evaluation": {"env_steps_sampled_lifetime_at_evaluation": step,
                                                            "env_runners": {"episode_return_mean": ret}}}


def _callback(store, name, prefix="exp1/search", parent=None):
    from salas_ray.tune_io.tracking import resumable_mlflow_callback

    cb = resumable_mlflow_callback(store, experiment_name=name, key_prefix=prefix,
                                   metrics={EVAL_RETURN: EVAL_RETURN, EVAL_STEP: EVAL_STEP}, step=EVAL_STEP,
                                   tags_for=lambda trial: {"seed": str(trial.config["seed"])}, parent_run_id=parent)
    cb.setup()
    return cb


def _runs(store, name):
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=store)
    experiment = client.get_experiment_by_name(name)
    return client, client.search_runs([experiment.experiment_id])


def test_a_restored_trial_continues_its_run_and_logs_each_step_once(store):
    """Driver 1 logs steps 100-400 and is killed (no trial end); driver 2, a new callback and a new
    Trial object, replays from the checkpoint at 200 with other values and goes on to 600: one
    run, every step once, each the first value seen, which is what reporting.eval_points reads
    from the same rows."""
    from salas_ray.reporting import eval_points

    first = [_row(100, -5.0, 1), _row(200, -4.0, 2), _row(300, -3.0, 3), _row(400, float("nan"), 4)]
    replay = [_row(300, -99.0, 3), _row(400, -98.0, 4), _row(500, -2.0, 5), {"training_iteration": 6},
              _row(500, -97.0, 6), _row(600, -1.0, 7)]
    cb = _callback(store, "restore")
    trial = FakeTrial("latent3_seed7")
    cb.log_trial_start(trial)
    for row in first:
        cb.log_trial_result(row["training_iteration"], trial, row)
    cb2 = _callback(store, "restore")  # the rerun's driver
    trial2 = FakeTrial("latent3_seed7", {"seed": 7, "lr": 1e-3, "nested": {"a": 2}})  # a changed param is kept
    cb2.log_trial_start(trial2)
    for row in replay:
        cb2.log_trial_result(row["training_iteration"], trial2, row)
    cb2.log_trial_end(trial2)

    client, runs = _runs(store, "restore")
    assert len(runs) == 1
    run = runs[0]
    assert run.info.run_name == "latent3_seed7" and run.info.status == "FINISHED"
    assert run.data.tags["seed"] == "7" and run.data.tags["tune_io.run_key"] == "exp1/search/latent3_seed7"
    assert run.data.params["lr"] == "0.001" and run.data.params["nested/a"] == "1"
    history = [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, EVAL_RETURN)]
    expected = [(s, r) for s, r, _, _ in eval_points(first + replay)]
    assert [s for s, _ in history] == [s for s, _ in expected] == [100, 200, 300, 400, 500, 600]
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for (_, a), (_, b) in zip(history, expected))
    steps = [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, EVAL_STEP)]
    assert steps == [(s, float(s)) for s in (100, 200, 300, 400, 500, 600)]


def test_runs_are_keyed_by_prefix_and_folder_and_nested_under_a_parent(store):
    from salas_ray.tune_io.tracking import MLflowLedger

    ledger = MLflowLedger.open(store, "keys")
    parent, made = ledger.ensure_run("exp1", "smoke", {"kind": "experiment"})
    assert made and ledger.ensure_run("exp1", "smoke", {"kind": "experiment"})[1] is False
    for prefix in ("exp1/search", "exp1/latent_source_full", "exp2/search"):
        cb = _callback(store, "keys", prefix, parent=parent.info.run_id)
        trial = FakeTrial("latent1_seed0")
        cb.log_trial_start(trial)
        cb.log_trial_result(1, trial, _row(400, -1.0, 1))
        cb.log_trial_start(trial)  # a worker restart in the same driver: the same run
    _, runs = _runs(store, "keys")
    trials = [r for r in runs if r.data.tags.get("kind") != "experiment"]
    assert sorted(r.data.tags["tune_io.run_key"] for r in trials) == [
        "exp1/latent_source_full/latent1_seed0", "exp1/search/latent1_seed0", "exp2/search/latent1_seed0"]
    assert {r.data.tags["mlflow.parentRunId"] for r in trials} == {parent.info.run_id}


def test_backfill_from_disk_adds_only_what_is_missing(store):
    """sync_run_from_points (tracking turned on mid-experiment, or a stage's catch-up): a run made
    from a trial's curve is finished; a second sync, or one after live logging, adds nothing."""
    from salas_ray.tune_io.tracking import MLflowLedger, sync_run_from_points

    ledger = MLflowLedger.open(store, "backfill")
    points = [(s, {EVAL_RETURN: -s / 100, EVAL_STEP: float(s)}) for s in (400, 800, 1200)]
    cb = _callback(store, "backfill", "exp/native_source")
    trial = FakeTrial("native_seed0")
    cb.log_trial_start(trial)
    cb.log_trial_result(1, trial, _row(400, -4.0, 1))  # live, then killed
    for _ in range(2):
        sync_run_from_points(ledger, "exp/native_source/native_seed0", "native_seed0", points,
                             tags={"seed": "0"}, params={"seed": 0})
        sync_run_from_points(ledger, "exp/native_source/native_seed1", "native_seed1", points,
                             tags={"seed": "1"}, params={"seed": 1}, failed=True)
    client, runs = _runs(store, "backfill")
    assert len(runs) == 2
    by_name = {r.info.run_name: r for r in runs}
    assert by_name["native_seed1"].info.status == "FAILED" and by_name["native_seed0"].info.status == "RUNNING"
    history = [(m.step, m.value) for m in client.get_metric_history(by_name["native_seed0"].info.run_id, EVAL_RETURN)]
    assert history == [(400, -4.0), (800, -8.0), (1200, -12.0)]  # the live value at 400 stays


def test_wandb_runs_keep_their_id_across_drivers_and_log_each_step_once(tmp_path):
    """W&B (offline): the run id is the run key's hash, resumed with resume="allow"; the steps a
    killed driver's W&B writer kept (its offline files in the trial folder, here written by
    wandb itself, then torn at the end) are not logged again, and a repeated step counts once.
    Tune's logging actor (a Ray actor) is replaced by a list."""
    wandb = pytest.importorskip("wandb")
    from salas_ray.tune_io.tracking import resumable_wandb_callback, stable_run_id, wandb_offline_steps

    trial_dir = tmp_path / "latent3_seed7"
    trial_dir.mkdir()
    run_id = stable_run_id("exp1/search/latent3_seed7")
    run = wandb.init(project="p", id=run_id, mode="offline", dir=str(trial_dir), settings=wandb.Settings(silent=True))
    for step, ret in ((100, -5.0), (200, -4.0), (300, -3.0)):
        run.log({EVAL_RETURN: ret}, step=step)
    run.finish()
    wandb.teardown()  # waits for wandb-core, which writes the offline file after finish() returns
    [run_file] = [os.path.join(d, f) for d, _, files in os.walk(trial_dir) for f in files if f.endswith(".wandb")]
    with open(run_file, "ab") as f:
        f.write(b"\x01\x02\x03\x04\xff\x7f\x01partial")  # a record a kill cut short
    assert wandb_offline_steps(str(trial_dir), run_id) == [100, 200, 300]
    started = []

    class Queue(list):
        put = list.append

    def driver():
        cb = resumable_wandb_callback(project="p", key_prefix="exp1/search", metrics={EVAL_RETURN: EVAL_RETURN},
                                      step=EVAL_STEP, group="smoke", mode="offline",
                                      tags_for=lambda trial: {"seed": "7", "agent": "latent3"})
        cb.setup()

        def start(trial, exclude, **init):
            started.append(init)
            cb._trial_logging_actors[trial], cb._trial_queues[trial] = object(), Queue()

        cb._start_logging_actor = start
        return cb

    cb, trial = driver(), FakeTrial("latent3_seed7")
    trial.local_path = str(trial_dir)
    cb.log_trial_start(trial)
    for row in [_row(200, -99.0, 2), _row(300, -98.0, 3), _row(400, -2.0, 4), {"training_iteration": 5},
                _row(400, -97.0, 5), _row(500, -1.0, 6)]:
        cb.log_trial_result(row["training_iteration"], trial, row)
    assert [item for _, item in cb._trial_queues[trial]] == [{"training_iteration": 400, EVAL_RETURN: -2.0},
                                                              {"training_iteration": 500, EVAL_RETURN: -1.0}]
    driver().log_trial_start(FakeTrial("latent3_seed7"))  # another driver, another Trial object
    first, again = started
    assert first["id"] == again["id"] == run_id
    assert (first["resume"], first["name"], first["group"], first["mode"]) == ("allow", "latent3_seed7", "smoke", "offline")
    assert sorted(first["tags"]) == ["agent:latent3", "seed:7"] and first["config"]["tag/seed"] == "7"


def test_trial_tags_name_stage_agent_dim_and_seed():
    from salas_ray.pipeline.tracking import trial_tags

    exp = _load()
    assert trial_tags(exp, "search", "latent3_seed7", {}) == {
        "experiment": "smoke", "stage": "search", "stage_folder": "search", "agent": "latent3", "seed": "7",
        "kind": "trial", "latent_dim": "3"}
    tags = trial_tags(exp, "finetune_latent", "finetune_latent2_from0_seed2000", {})
    assert (tags["stage"], tags["agent"], tags["latent_dim"], tags["finetune_source"]) == (
        "target", "finetune-latent2", "2", "0")
    assert "latent_dim" not in trial_tags(exp, "native_source", "native_seed0", {})


# ---- end to end: the smoke pipeline, a driver SIGKILL mid-search, a rerun --------------------

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]
# Up to the search, then the report (its figures are the parent run's artifacts): the target and
# sweeps stages add trials of the same kind and minutes of time.
E2E_STAGES = ("stages=[native-source, random-baseline, action-dataset, latent-spaces, threshold, search, report]")


def _search_trial_logged(exp_dir: str) -> bool:
    """A search trial has an evaluation in its result.json: the kill lands mid-search."""
    folder = os.path.join(exp_dir, "search")
    if not os.path.isdir(folder):
        return False
    for name in os.listdir(folder):
        path = os.path.join(folder, name, "result.json")
        if os.path.isfile(path) and any(EVAL_STEP.split("/")[1] in line for line in open(path)):
            return True
    return False


@pytest.mark.slow
def test_mlflow_runs_survive_a_driver_sigkill_and_a_rerun(tmp_path, smoke_experiment):
    """`salas run` of the smoke pipeline with tracking.mlflow into a local SQLite store, its natives,
    baseline, dataset and latent spaces the shared run's (--from: tracking catches up with their
    trials); the driver is SIGKILLed mid-search and the same command run again. MLflowClient then finds one run per
    trial folder plus one parent, with their tags, each trial's metric history exactly its
    result.json's eval curve (every step once), and the parent's numbers and artifacts."""
    pytest.importorskip("mlflow")
    from mlflow import MlflowClient

    from salas_ray import layout
    from salas_ray.tune_io.trial_folders import read_trials

    store = "sqlite:///" + str(tmp_path / "store" / "mlflow.db")
    (tmp_path / "store").mkdir()
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), E2E_STAGES, *SMOKE_OVERRIDES,
            f"tracking.mlflow.tracking_uri={store}", "tracking.mlflow.experiment=smoke-e2e", "--from", smoke_experiment,
            NO_DASHBOARD]
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI")}
    exp_dir = os.path.join(str(tmp_path), "smoke")
    start = time.monotonic()
    with open(tmp_path / "first.log", "w") as log:
        proc = subprocess.Popen(SALAS + args, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        wait_for(lambda: _search_trial_logged(exp_dir), 300, "a search trial's first evaluation", proc)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the group is gone if the driver ended by itself
            os.killpg(proc.pid, signal.SIGKILL)  # the driver (and nothing it could clean up)
        proc.wait(timeout=60)
    assert not os.path.isfile(os.path.join(exp_dir, "search.json"))  # it died mid-search
    client = MlflowClient(tracking_uri=store)
    experiment = client.get_experiment_by_name("smoke-e2e")
    live = [r for r in client.search_runs([experiment.experiment_id]) if r.data.tags.get("stage") == "search"
            and client.get_metric_history(r.info.run_id, EVAL_RETURN)]
    assert live, "no search trial's evaluations were logged while the search ran"
    killed_at = time.monotonic() - start

    second = subprocess.run(SALAS + args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]

    runs = client.search_runs([experiment.experiment_id], max_results=1000)
    parents = [r for r in runs if r.data.tags.get("kind") == "experiment"]
    trials = [r for r in runs if r.data.tags.get("kind") == "trial"]
    assert len(parents) == 1 and parents[0].info.run_name == "smoke" and parents[0].info.status == "FINISHED"
    parent = parents[0]
    on_disk = {(folder, r.name): r for folder in ("native_source", "search")
               for r in read_trials(os.path.join(exp_dir, folder)) if len(r.steps)}
    assert len(runs) == len(on_disk) + 1
    assert sorted((r.data.tags["stage_folder"], r.info.run_name) for r in trials) == sorted(on_disk)
    for run in trials:
        folder, name = run.data.tags["stage_folder"], run.info.run_name
        record = on_disk[(folder, name)]
        tags = run.data.tags
        assert tags["mlflow.parentRunId"] == parent.info.run_id and tags["experiment"] == "smoke"
        assert tags["seed"] == str(record.seed) and tags["stage"] == {"native_source": "native-source"}.get(folder, folder)
        assert tags["agent"] == layout.agent_of(record.params)  # read from the trial's config, not its name
        assert ("latent_dim" in tags) == (folder == "search")
        assert run.data.params["seed"] == str(record.seed)
        history = client.get_metric_history(run.info.run_id, EVAL_RETURN)
        steps, disk = [m.step for m in history], [int(s) for s in record.steps]
        assert len(set(steps)) == len(steps) and steps[:len(disk)] == disk, (folder, name)  # every step once
        # A known limit: an evaluation the killed launch logged after the trial's last checkpoint,
        # which the restored trial never reached again because the search stopped it first (seen
        # once, on a slow day). MLflow cannot take a logged point back.
        extra = steps[len(disk):]
        assert not extra or (folder == "search" and disk[-1] < 800 and min(extra) > disk[-1]), (folder, name, steps)
        assert all(m.value == r or (math.isnan(m.value) and math.isnan(r))
                   for m, r in zip(history, record.returns.tolist())), (folder, name)
    search = json.load(open(os.path.join(exp_dir, "search.json")))
    threshold = json.load(open(os.path.join(exp_dir, "threshold.json")))
    if search["k_star"] is not None:
        assert parent.data.metrics["k_star"] == search["k_star"]
    assert parent.data.metrics["beta"] == pytest.approx(threshold["beta"])
    for dim, t in search["t"].items():
        assert parent.data.metrics.get(f"t/latent{dim}") == (t if t is not None else None)
    artifacts = {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert {"search.json", "threshold.json", "report.md", "figures", "search"} <= artifacts
    assert any(a.path.endswith(".png") for a in client.list_artifacts(parent.info.run_id, "figures"))
    print(f"[timing] killed after {killed_at:.0f} s; total {time.monotonic() - start:.0f} s; "
          f"{len(trials)} trial runs")


@pytest.mark.slow
def test_native_trials_replayed_after_a_kill_log_each_step_once_in_mlflow_and_wandb(tmp_path):
    """Both trackers (W&B offline) on the native-source stage; the driver is SIGKILLed after the
    first evaluation, before any checkpoint, so the rerun replays each trial from its start:
    each trial still has one MLflow run and one W&B run id whose histories (across the W&B
    offline run folders of both drivers) are exactly its result.json's eval curve."""
    pytest.importorskip("mlflow")
    pytest.importorskip("wandb")
    from mlflow import MlflowClient

    from salas_ray.tune_io.tracking import wandb_offline_records
    from salas_ray.tune_io.trial_folders import read_trials

    store = "sqlite:///" + str(tmp_path / "mlflow.db")
    args = ["run", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path), "--stage", "native-source",
            *SMOKE_OVERRIDES, f"tracking.mlflow.tracking_uri={store}", "tracking.wandb.project=salas-e2e", NO_DASHBOARD]
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "WANDB_MODE")}
    stage = os.path.join(str(tmp_path), "smoke", "native_source")

    def first_eval():
        return any(r.steps.size for r in read_trials(stage)) if os.path.isdir(stage) else False

    with open(tmp_path / "first.log", "w") as log:
        proc = subprocess.Popen(SALAS + args, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        wait_for(first_eval, 300, "a native trial's first evaluation", proc)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    # No checkpoint yet (native_source saves every 10 iterations; these trials have 4), and steps
    # logged: the rerun must replay them from the trial's start.
    client = MlflowClient(tracking_uri=store)
    assert not [d for r in read_trials(stage) for d in os.listdir(r.path) if d.startswith("checkpoint_")], \
        "a native trial checkpointed before the kill (checkpoint_every < 4?): the rerun would not replay from its start"
    logged = {r.info.run_name: [m.step for m in client.get_metric_history(r.info.run_id, EVAL_RETURN)]
              for r in client.search_runs([client.get_experiment_by_name("smoke").experiment_id])}
    assert any(logged.values()), logged
    second = subprocess.run(SALAS + args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]

    records = read_trials(stage)
    runs = client.search_runs([client.get_experiment_by_name("smoke").experiment_id])
    trial_runs = {r.info.run_name: r for r in runs if r.data.tags.get("kind") == "trial"}
    assert len(runs) == len(records) + 1 and sorted(trial_runs) == sorted(r.name for r in records)
    for record in records:
        history = client.get_metric_history(trial_runs[record.name].info.run_id, EVAL_RETURN)
        assert [(m.step, m.value) for m in history] == list(zip(record.steps.tolist(), record.returns.tolist()))
        folders = sorted(os.listdir(os.path.join(record.path, "wandb")))
        run_files = [os.path.join(record.path, "wandb", d, f) for d in folders if d.startswith("offline-run-")
                     for f in os.listdir(os.path.join(record.path, "wandb", d)) if f.endswith(".wandb")]
        # One id; a folder per driver (the first may have been killed before its W&B run began).
        assert 1 <= len(run_files) <= 2 and len({os.path.basename(f) for f in run_files}) == 1
        steps = []
        for run_file in run_files:
            for rec in wandb_offline_records(run_file):
                if rec.WhichOneof("record_type") == "run":
                    assert rec.run.display_name == record.name and rec.run.run_group == "smoke"
                if rec.WhichOneof("record_type") == "history":
                    items = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in rec.history.item}
                    steps.append((items["_step"], items[EVAL_RETURN]))
        assert steps == list(zip(record.steps.tolist(), record.returns.tolist())), record.name
