"""Shared fixtures for the test suite (the helpers they use are in tests/helpers.py)."""

import os
import shutil
import tempfile

import pytest

from tests.helpers import FORCED_SEARCH_PATH, SMOKE_UPSTREAM, ForcedSearchPath, run_in_repo, smoke_args

#: The suite runs in two xdist workers (pyproject's addopts: `-n auto`, capped below): the Ray-free
#: tests and one experiment's waits fill the cores another experiment leaves idle. Each worker keeps
#: its Ray sessions in a temp folder of its own, and with them Ray's "current cluster" file, which a
#: plain ray.init() joins: no worker's Ray or `salas run` finds another worker's cluster (the node-loss
#: test's Cluster writes that file) or its Tune staging copies (tune_io.state_repair).
XDIST_WORKERS = 2
_WORKER_RAY_TMPDIR = None
if os.environ.get("PYTEST_XDIST_WORKER"):
    _WORKER_RAY_TMPDIR = os.environ["RAY_TMPDIR"] = tempfile.mkdtemp(
        prefix=f"ray-{os.environ['PYTEST_XDIST_WORKER']}-")


def pytest_xdist_auto_num_workers(config) -> int:
    """`-n auto`: XDIST_WORKERS, or fewer on a machine with fewer CPUs (each worker builds its own
    smoke experiment, so more would repeat that more often)."""
    return max(1, min(XDIST_WORKERS, len(os.sched_getaffinity(0))))


def pytest_unconfigure(config) -> None:
    if _WORKER_RAY_TMPDIR is not None:  # the worker's Ray sessions, shut down by now
        shutil.rmtree(_WORKER_RAY_TMPDIR, ignore_errors=True)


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


@pytest.fixture(scope="session")
def forced_search_path() -> ForcedSearchPath:
    """The search path the smoke experiment is forced down (tests.helpers.ForcedSearchPath):
    a made-up threshold every latent dim reaches at its first evaluation, so the real search
    over K = [1, 2, 4] goes left twice (dim 2, then dim 1) and finds k~* = 1, each step decided
    early. `smoke_experiment` applies it between the threshold and the search stages; the
    tests of the search's outcome compare with its `k_star`, `path` and `t`."""
    return FORCED_SEARCH_PATH


@pytest.fixture(scope="session")
def smoke_experiment(tmp_path_factory, ray_session, forced_search_path) -> str:
    """A finished experiment folder of the smoke config (every stage, tiny budgets, real Ray),
    its search forced down `forced_search_path` (the measured threshold is kept beside it as
    threshold.measured.json)."""
    storage = tmp_path_factory.mktemp("results")
    exp = os.path.join(str(storage), "smoke")
    assert run_in_repo([*smoke_args(storage), *SMOKE_UPSTREAM]) == 0
    forced_search_path.apply(exp)
    assert run_in_repo(smoke_args(storage)) == 0
    return exp
