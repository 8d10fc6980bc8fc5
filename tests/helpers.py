"""Shared test helpers: the repository root, the smoke run's arguments, the search path the smoke
experiment is forced down, and waits on conditions (no fixed sleeps).

Imported as a package module (`from tests.helpers import ...`); tests/conftest.py holds only the
fixtures built on these.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE_CONFIG = os.path.join(ROOT, "tune_configs", "smoke.yaml")

# The smoke config with budgets cut further, so the whole pipeline fits in a test (minutes).
SMOKE_OVERRIDES = [
    # Native agents need ~1.5k steps to beat a random policy (a half-trained saturating policy
    # pays more action cost than uniform noise), so the search has a finite t_native to beat.
    "budgets.native_source=1600", "budgets.latent_source=800", "evaluation.every=400",
    "td3.training.num_steps_sampled_before_learning_starts=200", "latent.dims=[1, 2, 4]",
    "random_baseline_episodes=4", "latent.dataset_episodes=2", "budgets.target=400", "budgets.finetune=400",
    "sweeps.points=2", "sweeps.episodes=1",
    # MKL's generic kernels in every process: the shared smoke experiment runs in this process's
    # Ray (started without the preload), and the fault tests compare their subprocess runs with it
    # number for number. The default's kernels are tested in test_kernels_everywhere.py.
    "resources.mkl_kernels=false",
]
# The target stage's native+mu baseline off: for fault tests downstream of the search, whose faults
# are about trials, not about which agents train (the shared smoke experiment trains them all).
# Its trials are trained from scratch like the native's. The fine-tuning baselines stay: they need
# the k~* search agents continued (latent_source_full/), trials that start from another trial's
# checkpoint, a path of their own under a kill.
NO_TARGET_BASELINES = ["target.native_plus_mu=false"]
BASELINE_FOLDERS = ("target_native_plus_mu/",)
# The fine-tuning baselines off too: for a fault test whose fault lands before them (the node loss,
# in the target stage's first trials); their own path under a kill is the chaos test's. Without
# them the k~* search agents are not continued, so their curves end where the early stop (timing)
# ended them: timing_free_curves' `search+latent_source_full/` curves are left out as well.
NO_FINETUNE = ["target.finetune=false"]
FINETUNE_FOLDERS = ("finetune_native/", "finetune_latent/", "latent_source_full/")
CONTINUED_SEARCH_CURVES = ("search+latent_source_full/",)


def without_baselines(curves: Dict[str, Any], folders=BASELINE_FOLDERS) -> Dict[str, Any]:
    """`curves` (timing_free_curves) less the trials of `folders` (default: those NO_TARGET_BASELINES
    turns off)."""
    return {name: curve for name, curve in curves.items() if not name.startswith(tuple(folders))}


# For a fault test's own `salas run` subprocess on a local Ray it starts: no dashboard (about 4 CPU s
# and its idle load less per launch; the dashboard is what tests/test_watching.py, test_dashboard.py
# and test_ray_exposure.py test). Never with --address: a cluster's dashboard is the cluster's.
NO_DASHBOARD = "--no-dashboard"

# The stages up to the threshold, as --stage flags: what runs before the search path is forced.
SMOKE_UPSTREAM = [arg for stage in ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold")
                  for arg in ("--stage", stage)]
SMOKE_STAGES = ("stages=[native-source, random-baseline, action-dataset, latent-spaces, threshold, search, "
                "target, sweeps, report]")


def run_in_repo(args: List[str]) -> int:
    """`salas ...` from the repository root, where tune_configs/ lives."""
    from salas_ray.cli import main

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        return main(args)
    finally:
        os.chdir(cwd)


def smoke_args(storage, *extra: str) -> List[str]:
    """`salas run` of the smoke config into `storage`, every stage, the test budgets."""
    return ["run", "tune_configs/smoke.yaml", "--storage-path", str(storage), SMOKE_STAGES, *SMOKE_OVERRIDES, *extra]


# ---- the forced search path ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ForcedSearchPath:
    """A threshold that makes the smoke experiment's binary search take one known path.

    Why: with the smoke budgets the natives' measured beta and t_native are noise (1,600 env
    steps), so the search's path would differ from run to run and nothing exact could be said
    about it. What: `threshold` (beta far below any return, t_native far after any evaluation)
    replaces those two fields of threshold.json between the threshold and the search stages.
    Every latent dim then reaches beta at its first evaluation (400 env steps) and beats
    native, so the binary search over K = [1, 2, 4] goes left twice: K[1] = 2, then K[0] = 1,
    each decided early at that first evaluation; k~* = 1. That is `k_star`, `path` and `t`,
    what the real search (real Tune, real trials, real early stop) must report.

    The measured threshold.json is kept as threshold.measured.json, for the tests of the
    threshold stage itself and of reuse (`--from` remakes the threshold from the natives).
    """

    threshold: Dict[str, float]
    k_star: int
    path: List[Tuple[int, str]]  # (dim, decision) of each search step, in order
    t: Dict[str, float]  # search.json's t: env steps to beta per dim tried

    MEASURED = "threshold.measured.json"

    def apply(self, experiment_dir: str) -> Dict[str, Any]:
        """Rewrite `experiment_dir`/threshold.json with `threshold`; returns what was measured."""
        path = os.path.join(experiment_dir, "threshold.json")
        with open(path) as f:
            measured = json.load(f)
        with open(os.path.join(experiment_dir, self.MEASURED), "w") as f:
            json.dump(measured, f)
        with open(path, "w") as f:
            json.dump({**measured, **self.threshold}, f)
        return measured


FORCED_SEARCH_PATH = ForcedSearchPath(threshold={"beta": -1e9, "t_native": 1e9}, k_star=1,
                                      path=[(2, "left"), (1, "left")], t={"2": 400.0, "1": 400.0})


# ---- waiting on conditions -------------------------------------------------------------------

def wait_for(predicate: Callable[[], Any], timeout: float, what: str, proc=None, interval: float = 0.5):
    """Poll `predicate` until it returns something truthy (returned); fail the test, saying
    `what` it waited for, after `timeout` seconds, or at once when `proc` (a Popen) has ended."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended (exit {proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


def pids_alive(pids) -> List[int]:
    """The pids of `pids` that are still running processes."""
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        except PermissionError:
            pass
        alive.append(pid)
    return alive


def wait_for_ray_to_free(pids=(), timeout: float = 120.0) -> None:
    """After a driver was killed: wait until Ray has reaped its trial actors (`pids`, read from
    their result.json, are gone) and every CPU of the cluster is free again (their placement
    groups released), so that a resumed run can place its trials."""
    import ray

    def free():
        if pids_alive(pids):
            return False
        total = ray.cluster_resources().get("CPU", 0.0)
        return total > 0 and ray.available_resources().get("CPU", 0.0) >= total

    wait_for(free, timeout, "Ray to reap the dead driver's trial actors and free their CPUs")


def read_rows(path: str, torn_last_line_ok: bool = False) -> List[Dict[str, Any]]:
    """The JSON lines of a result.json or a search log. A last line cut short (a file still
    being written, or whose writer was killed) is left out when `torn_last_line_ok`."""
    with open(path) as f:
        lines = [line for line in f if line.strip()]
    rows = [json.loads(line) for line in lines[:-1]]
    try:
        rows += [json.loads(line) for line in lines[-1:]]
    except ValueError:
        if not torn_last_line_ok:
            raise
    return rows


def checkpoint_after_one_iteration(config, path: str) -> str:
    """Build `config`'s algorithm, train it one iteration, save it to `path` (stopped either way)."""
    algo = config.build_algo()
    try:
        algo.train()
        algo.save_to_path(path)
    finally:
        algo.stop()
    return path


def timing_free_curves(experiment_dir: str) -> Dict[str, Tuple[List[float], List[float]]]:
    """{stage folder/trial: (eval steps, eval returns)} of every curve the run's timing does not
    shape, each record undamaged.

    That is every non-search trial, with one exception: which latent-k~* search agents the
    early stop ends (and so which `latent_source_full/` continues) depends on which trial was
    further along when the dimension was decided. Each k~* seed's whole source curve does not:
    it is keyed `search+latent_source_full/<trial>`, the search trial's points then its
    continuation's. The other search curves end wherever the stop ended them, and are left out.
    """
    from salas_ray import layout
    from salas_ray.tune_io.trial_folders import read_trials

    def records(folder):
        found = read_trials(os.path.join(experiment_dir, folder))
        for record in found:
            assert record.damage is None, (folder, record.name, record.damage)
        return {record.name: record for record in found}

    curves = {}
    for folder in layout.trial_folders(experiment_dir):
        if folder not in (layout.SEARCH_TRIALS, layout.CONTINUED_SEARCH):
            for name, record in records(folder).items():
                curves[f"{folder}/{name}"] = (record.steps.tolist(), record.returns.tolist())
    with open(os.path.join(experiment_dir, "search.json")) as f:
        k_star = json.load(f)["k_star"]
    if k_star is not None:
        continued = records(layout.CONTINUED_SEARCH) if os.path.isdir(
            os.path.join(experiment_dir, layout.CONTINUED_SEARCH)) else {}
        assert set(continued) <= set(records(layout.SEARCH_TRIALS)), sorted(continued)
        for name, record in records(layout.SEARCH_TRIALS).items():
            parsed = layout.parse_trial_name(name)
            if parsed.agent == layout.latent_agent(k_star) and parsed.source is None:
                steps, returns = record.steps.tolist(), record.returns.tolist()
                if name in continued:
                    steps += continued[name].steps.tolist()
                    returns += continued[name].returns.tolist()
                curves[f"{layout.SEARCH_TRIALS}+{layout.CONTINUED_SEARCH}/{name}"] = (steps, returns)
    return curves


def latest_experiment_state(experiment_dir: str) -> Optional[Dict[str, Any]]:
    """Tune's newest experiment_state-*.json in `experiment_dir` (None while none is readable)."""
    states = sorted(p for p in os.listdir(experiment_dir) if p.startswith("experiment_state"))
    if not states:
        return None
    try:
        with open(os.path.join(experiment_dir, states[-1])) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None  # being rewritten


def trial_spans(experiment_dir: str) -> Dict[str, Tuple[float, float]]:
    """{trial folder name: (start, end)} of every trial that started, as Tune recorded it in
    its saved experiment state: when the trial started running (its actor up) and when its last result came in,
    both the driver's time.time() (result.json's `timestamp` is whole seconds, too coarse to
    order events a second apart)."""
    state = latest_experiment_state(experiment_dir)
    assert state is not None, f"no readable experiment_state-*.json in {experiment_dir}"
    spans = {}
    for trial_json, metadata_json in state["trial_data"]:
        trial, metadata = json.loads(trial_json), json.loads(metadata_json)
        if metadata.get("start_time") is None:
            continue  # never started
        name = trial.get("custom_dirname") or trial.get("custom_trial_name") or trial["trial_id"]
        spans[name] = (float(metadata["start_time"]), float(metadata["last_result_time"]))
    return spans


def overlap(spans: List[Tuple[float, float]]) -> bool:
    """True when every span was open at one moment: the last to start started before the first
    to end ended."""
    return max(start for start, _ in spans) < min(end for _, end in spans)
