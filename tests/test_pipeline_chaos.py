"""Faults, many at once (issue 28, section 4): the smoke pipeline under a seeded schedule of
faults finishes with the undisturbed run's artifacts and curves, bit for bit, no trial twice.

The schedule: the driver SIGKILLed three times at spread-out moments (mid native-source once
Tune's saved state names a checkpoint, mid-search, mid-target), each followed by the same
command again; while the driver is down the first time, the native trial's checkpoints garbled
(its restore sees the damage and starts the trial again from its seed); and one TD3 trial worker
SIGKILLed mid-trial after the relaunch (Tune retries it from its checkpoint). Which trial, and
how long after each trigger, comes from the seed.

The target stage trains no native+mu baseline (NO_TARGET_BASELINES): its trials train from scratch
as the native's do, and the shared run, which trains it, is the reference for the rest.

Trials checkpoint every evaluation here (`checkpoint_every=1`; the reference keeps the default
10), so the kills land after checkpoints and the restores continue trials mid-run: a restore
that lost any piece of a trial's state (its replay buffer, an RNG, an env mid-episode) makes a
curve differ from the reference's. That checkpointing itself changes no result is part of what
this checks.
"""

import glob
import json
import os
import random
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.helpers import (NO_DASHBOARD, NO_TARGET_BASELINES, ROOT, SMOKE_UPSTREAM, timing_free_curves, read_rows, smoke_args,
                           wait_for, without_baselines)

pytestmark = pytest.mark.slow  # four driver restarts of a whole smoke run

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]
SEED = 28
# Credentials a user's shell may hold; none may end up in the experiment folder or a log.
SECRETS = {"AWS_SECRET_ACCESS_KEY": "salas-test-aws-secret-5f0c", "WANDB_API_KEY": "salas-test-wandb-key-91ab",
           "MLFLOW_TRACKING_PASSWORD": "salas-test-mlflow-pw-77de"}


class Driver:
    """`salas run` of the chaos experiment, as a killable subprocess with its own Ray."""

    def __init__(self, tmp_path, *extra):
        self.args = smoke_args(tmp_path, "checkpoint_every=1", *NO_TARGET_BASELINES, NO_DASHBOARD, *extra)
        self.env = {**{k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}, **SECRETS}
        self.log = tmp_path / "chaos.log"
        self.proc = None
        self.kills = 0

    def start(self):
        with open(self.log, "a") as log:
            log.write(f"\n==== launch {self.kills + 1}\n")
            self.proc = subprocess.Popen(SALAS + self.args, cwd=ROOT, env=self.env, stdout=log,
                                         stderr=subprocess.STDOUT, start_new_session=True)
        return self.proc

    def kill(self):
        os.killpg(self.proc.pid, signal.SIGKILL)  # the driver and the Ray it started: nothing cleans up
        self.proc.wait(timeout=60)
        self.kills += 1

    def finish(self, timeout=900):
        assert self.proc.wait(timeout=timeout) == 0, self.log.read_text()[-4000:]


def _checkpoints(trial_dir):
    if not os.path.isdir(trial_dir):
        return []
    return sorted(d for d in os.listdir(trial_dir) if d.startswith("checkpoint_"))


def _rows(path):
    return read_rows(path, torn_last_line_ok=True) if os.path.isfile(path) else []


def _tune_checkpoints(stage_path, trial):
    """The checkpoint folders of `trial` that Tune's newest saved experiment state names: only
    from one of these does a relaunch (or a retry) restore the trial (else Tune starts it afresh,
    and a garbled checkpoint is never read). Its checkpoint manager is saved cloudpickled, in hex."""
    files = sorted(glob.glob(os.path.join(stage_path, "experiment_state-*.json")))
    try:
        data = json.load(open(files[-1])) if files else {}
    except ValueError:  # mid-write
        return set()
    for trial_json, runtime_json in data.get("trial_data", []):
        if json.loads(trial_json).get("relative_logdir") == trial:
            manager = json.loads(runtime_json).get("checkpoint_manager") or {}
            names = re.findall(rf"{trial}/(checkpoint_\d+)".encode(), bytes.fromhex(manager.get("value", "")))
            return {name.decode() for name in names}
    return set()


def _tune_state_names_a_checkpoint(stage_path, trial):
    return bool(_tune_checkpoints(stage_path, trial))


def _written_since(folder, moment):
    """Whether a file of `folder` was written after `moment` (a time.time())."""
    return any(os.path.getmtime(os.path.join(root, name)) > moment
               for root, _, names in os.walk(folder) for name in names)


def _garble(checkpoint):
    """Flip one byte in the middle of the largest file of a checkpoint (its size unchanged)."""
    files = [os.path.join(root, name) for root, _, names in os.walk(checkpoint) for name in names
             if not name.startswith(".salas_manifest")]
    biggest = max(files, key=os.path.getsize)
    with open(biggest, "r+b") as f:
        f.seek(os.path.getsize(biggest) // 2)
        byte = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([byte[0] ^ 0xFF]))
    return biggest


def test_the_smoke_pipeline_under_a_schedule_of_faults_gives_the_undisturbed_answer(
        tmp_path, smoke_experiment, forced_search_path):
    rng = random.Random(SEED)
    exp = os.path.join(str(tmp_path), "smoke")
    natives = os.path.join(exp, "native_source")
    faults = []

    # ---- the stages up to the threshold: a driver kill after a native checkpoint, that checkpoint
    # garbled, a worker kill after the relaunch
    def steps(name):
        rows = _rows(os.path.join(natives, name, "result.json"))
        return rows[-1]["env_runners"]["num_env_steps_sampled_lifetime"] if rows else 0

    upstream = Driver(tmp_path, *SMOKE_UPSTREAM)
    upstream.env["TUNE_GLOBAL_CHECKPOINT_S"] = "1"  # Tune saves its state every second, not 10: the
    # kill can land while the victim is mid-run and that state already names its checkpoint
    upstream.start()
    victim = f"native_seed{rng.choice([0, 1])}"
    wait_for(lambda: 0 < steps(victim) < 1600 and _tune_state_names_a_checkpoint(natives, victim), 600,
             f"Tune's state to name a checkpoint of {victim} mid-run", upstream.proc, interval=0.05)
    upstream.kill()
    # Every checkpoint of it (Tune's saved state may name an older one than the newest)
    garbled = [_garble(os.path.join(natives, victim, c)) for c in _checkpoints(os.path.join(natives, victim))]
    faults.append(f"driver killed mid native-source at {steps(victim)} steps of {victim}; garbled {garbled}")

    relaunched_at = time.time()
    upstream.start()

    def restorable(name):
        """Whether a retry of `name` now would restore it from a checkpoint rather than start it
        afresh: Tune's state names one (a folder it has not registered yet is not restored from)
        that is sound. The victim's garbled checkpoints stay named until Tune registers the first
        one its fresh start writes; a retry before that starts it afresh a third time."""
        named = _tune_checkpoints(natives, name)
        if name == victim:
            return any(_written_since(os.path.join(natives, name, c), relaunched_at) for c in named)
        return bool(named)

    def kill_a_running_native_worker():
        for name in ("native_seed0", "native_seed1"):
            rows = _rows(os.path.join(natives, name, "result.json"))
            # A row of this launch (by its time: the relaunch may put back rows the killed launch
            # wrote, tune_io/state_repair.py), short of the budget, restorable from a checkpoint.
            if rows and rows[-1]["timestamp"] > relaunched_at and steps(name) < 1600 and restorable(name):
                try:
                    os.kill(rows[-1]["pid"], signal.SIGKILL)
                except ProcessLookupError:  # it ended since it wrote the row: wait for the next
                    continue
                return rows[-1]["pid"], name
        return None

    pid, worker_trial = wait_for(kill_a_running_native_worker, 600, "a relaunched native trial mid-run",
                                 upstream.proc, interval=0.05)
    faults.append(f"TD3 worker of {worker_trial} killed mid-trial (pid {pid})")
    upstream.finish()
    forced_search_path.apply(exp)

    # ---- the search and the target stage: driver kills mid-search and mid-target, a checkpoint
    # garbled while the driver is down
    rest = Driver(tmp_path)
    rest.start()
    wait_for(lambda: len(_rows(os.path.join(exp, "search", "search_log.jsonl"))) >= 2, 600, "the search to begin",
             rest.proc)
    time.sleep(rng.uniform(0.0, 2.0))
    rest.kill()
    faults.append("driver killed mid-search")

    rest.start()
    wait_for(lambda: os.path.isdir(os.path.join(exp, "target_native")), 600, "the target stage", rest.proc)
    time.sleep(rng.uniform(0.0, 3.0))
    rest.kill()
    faults.append("driver killed mid-target")

    rest.start()
    rest.finish()
    print("\n".join(faults))

    # ---- the same answer as the undisturbed run
    for artifact, keys in (("threshold.measured.json", ("beta", "t_native", "r_native", "r_random", "median_curve")),
                           ("threshold.json", ("beta", "t_native")), ("search.json", ("k_star", "t", "status")),
                           ("random_baseline.json", None)):
        reference = json.load(open(os.path.join(smoke_experiment, artifact)))
        got = json.load(open(os.path.join(exp, artifact)))
        keys = keys or list(reference)
        assert {k: got.get(k) for k in keys} == {k: reference.get(k) for k in keys}, artifact
    for artifact in ("action_dataset.npz", "latent_spaces.npz"):
        reference, got = np.load(os.path.join(smoke_experiment, artifact)), np.load(os.path.join(exp, artifact))
        assert sorted(got.files) == sorted(reference.files), artifact
        for key in reference.files:
            if key == "metadata":  # JSON that may name a checkpoint: in its own folder, and numbered by
                # how often its trial checkpointed (here every iteration; the reference every 10)
                def same(text, folder):
                    return json.loads(re.sub(r"checkpoint_\d+", "checkpoint_N", text.replace(folder, "EXP")))
                assert same(str(got[key]), exp) == same(str(reference[key]), smoke_experiment), artifact
            else:
                assert np.array_equal(got[key], reference[key]), (artifact, key)
    steps = [r for r in read_rows(os.path.join(exp, "search", "search_log.jsonl")) if r.get("event") == "step"]
    assert [(r["dim"], r["decision"]) for r in steps] == forced_search_path.path  # each step decided once
    reference_curves, curves = without_baselines(timing_free_curves(smoke_experiment)), timing_free_curves(exp)
    assert sorted(curves) == sorted(reference_curves)  # every trial, once
    for name, curve in reference_curves.items():
        assert curves[name] == curve, name
    search = sorted(d for d in os.listdir(os.path.join(exp, "search")) if "_seed" in d)
    assert search == sorted(d for d in os.listdir(os.path.join(smoke_experiment, "search")) if "_seed" in d)
    assert open(os.path.join(exp, "sweeps.csv")).read() == open(os.path.join(smoke_experiment, "sweeps.csv")).read()
    # No credential is written anywhere: not the shell's, not Ray's token (section 5).
    secrets = list(SECRETS.values())
    token_file = os.path.expanduser("~/.ray/auth_token")
    if os.path.isfile(token_file):
        secrets.append(open(token_file).read().strip())
    for root, _, names in os.walk(exp):
        for path in [os.path.join(root, name) for name in names] + [str(upstream.log)] * (root == exp):
            data = open(path, "rb").read()
            leaked = [secret[:12] for secret in secrets if secret and secret.encode() in data]
            assert not leaked, (path, leaked)
    # The faults happened where the schedule put them: kills left restores behind.
    assert upstream.kills == 1 and rest.kills == 2
    rows = {name: read_rows(os.path.join(natives, name, "result.json"), torn_last_line_ok=True)
            for name in ("native_seed0", "native_seed1")}
    # the garbled checkpoint was not restored from: its trial began again at iteration 1 ...
    assert [r["training_iteration"] for r in rows[victim]].count(1) == 2, faults
    # ... and the killed worker's trial went on from its checkpoint, mid-run
    assert any(r["iterations_since_restore"] == 1 and r["training_iteration"] > 1 for r in rows[worker_trial]), faults
