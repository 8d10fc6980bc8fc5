"""Shared fixtures for the test suite."""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The smoke config with budgets cut further, so the whole pipeline fits in a test (minutes).
SMOKE_OVERRIDES = [
    # Native agents need ~1.5k steps to beat a random policy (a half-trained saturating policy
    # pays more action cost than uniform noise), so the search has a finite t_native to beat.
    "budgets.native_source=1600", "budgets.latent_source=800", "evaluation.every=400",
    "td3.training.num_steps_sampled_before_learning_starts=200", "latent.dims=[1, 2, 4]",
    "random_baseline_episodes=4", "latent.dataset_episodes=2", "budgets.target=200", "budgets.finetune=200",
    "sweeps.points=2", "sweeps.episodes=1",
]
SMOKE_UPSTREAM = [arg for stage in ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold")
                  for arg in ("--stage", stage)]
SMOKE_STAGES = ("stages=[native-source, random-baseline, action-dataset, latent-spaces, threshold, search, "
                "target, sweeps, report]")
# A threshold every latent dim reaches at its first evaluation, far before the natives' t: the
# binary search over K = [1, 2, 4] must then go left twice, K[1] = 2 then K[0] = 1 (k~* = 1),
# each decided early at the first eval, so a fixed path checks the real search end to end.
KNOWN_THRESHOLD = {"beta": -1e9, "t_native": 1e9}
KNOWN_SEARCH = {"k_star": 1, "path": [(2, "left"), (1, "left")], "t": {"2": 400.0, "1": 400.0}}


@pytest.fixture(scope="session")
def ray_session():
    """One local Ray instance for every test that builds an Algorithm (starting Ray is slow)."""
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    if started:
        ray.shutdown()


def run_in_repo(args):
    """`salas ...` from the repository root, where tune_configs/ lives."""
    from salas_ray.cli import main

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        return main(args)
    finally:
        os.chdir(cwd)


def smoke_args(storage, *extra):
    return ["run", "tune_configs/smoke.yaml", "--storage-path", str(storage), SMOKE_STAGES, *SMOKE_OVERRIDES, *extra]


@pytest.fixture(scope="session")
def smoke_experiment(tmp_path_factory, ray_session) -> str:
    """A finished experiment folder of the smoke config (every stage, tiny budgets, real Ray)."""
    import json

    storage = tmp_path_factory.mktemp("results")
    exp = os.path.join(str(storage), "smoke")
    assert run_in_repo([*smoke_args(storage), *SMOKE_UPSTREAM]) == 0
    path = os.path.join(exp, "threshold.json")
    with open(path) as f:
        measured = json.load(f)
    with open(os.path.join(exp, "threshold.measured.json"), "w") as f:
        json.dump(measured, f)  # what the threshold stage computed, for its own test
    with open(path, "w") as f:
        json.dump({**measured, **KNOWN_THRESHOLD}, f)
    assert run_in_repo(smoke_args(storage)) == 0
    return exp
