"""A full disk (issue 28 section 2): one line and a non-zero exit, nothing half-written taken for
whole, and after the file system is grown the same command finishes with the undisturbed answer."""

import glob
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from salas_ray import layout
from salas_ray.tune_io.trial_folders import read_trials
from tests.helpers import NO_DASHBOARD, ROOT, SMOKE_UPSTREAM, run_in_repo, smoke_args

pytestmark = pytest.mark.slow


@pytest.fixture
def small_disk(tmp_path):
    """A 5 MB tmpfs: the smoke experiment's stages up to the threshold fit (3 MB at the test
    budgets), its search does not (5 MB more); skipped where this user may not mount one."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=5m", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip()}); run as root to test a full disk")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def _salas(*args, timeout=1200):
    return subprocess.run([sys.executable, "-m", "salas_ray.cli", *args, NO_DASHBOARD], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _no_half_written_artifacts(experiment):
    """Every artifact a reader takes for whole is whole: strict JSON parses, npz files load, and
    every trial's latest checkpoint matches its manifest."""
    for name in (layout.RANDOM_BASELINE, layout.THRESHOLD, layout.SEARCH, layout.TARGET, layout.SUMMARY):
        path = os.path.join(experiment, name)
        if os.path.exists(path):
            with open(path) as f:
                json.load(f)
    for name in (layout.ACTION_DATASET, layout.LATENT_SPACES):
        path = os.path.join(experiment, name)
        if os.path.exists(path):
            with np.load(path, allow_pickle=False) as data:
                list(data.items())
    assert not glob.glob(os.path.join(experiment, "**", ".tmp-*"), recursive=True)  # no temp file left behind
    from salas_ray.tune_io.checkpoint_manifest import is_whole

    for folder in layout.trial_folders(experiment):
        for record in read_trials(os.path.join(experiment, folder)):
            assert record.checkpoint is None or is_whole(record.checkpoint), record.checkpoint


def _answer(experiment, folders=None):
    """What the run found, less what timing shapes: the search's outcome, the measured threshold,
    and every curve but the search's (early stop's ends depend on timing), of `folders` (default
    every trial folder the run has)."""
    with open(os.path.join(experiment, layout.SEARCH)) as f:
        search = json.load(f)
    with open(os.path.join(experiment, "threshold.measured.json")) as f:
        threshold = json.load(f)
    curves = {}
    for folder in folders or layout.trial_folders(experiment):
        if folder in (layout.SEARCH_TRIALS, layout.CONTINUED_SEARCH):
            continue
        for record in read_trials(os.path.join(experiment, folder)):
            curves[f"{folder}/{record.name}"] = (record.steps.tolist(), record.returns.tolist())
    return {"k_star": search["k_star"], "t": search["t"], "beta": threshold["beta"],
            "t_native": threshold["t_native"], "curves": curves}


def _full_disk_line(done, disk):
    assert done.returncode == 1, done.stderr[-3000:]
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f"salas: storage full at {disk}") and last.endswith(
        "free); free space and rerun the same command"), last
    assert "Traceback" not in done.stderr + done.stdout


def test_a_full_disk_stops_with_one_line_and_the_grown_rerun_gives_the_undisturbed_answer(
        small_disk, smoke_experiment, forced_search_path):
    """The shared smoke experiment's config on a 5 MB disk: its stages up to the threshold fit
    (taken from the shared run, --from: copied, as the disk is another file system), the search
    path is forced as the shared one's was, and the search fills the disk. Grown, the
    same command finishes the search with the shared run's answer. (The stages after it write
    through the same atomic writes and the same storage check: their run adds time, not a fault.)"""
    # In this process, on the session's Ray: copying the upstream stages and computing the threshold
    # trains nothing, so it needs no driver (and Ray) of its own.
    assert run_in_repo([*smoke_args(small_disk), *SMOKE_UPSTREAM, "--from", smoke_experiment]) == 0
    experiment = os.path.join(small_disk, "smoke")
    forced_search_path.apply(experiment)

    search = [*smoke_args(small_disk), "--stage", "search"]
    done = _salas(*search)
    _full_disk_line(done, small_disk)
    _no_half_written_artifacts(experiment)
    assert not os.path.exists(os.path.join(experiment, layout.SEARCH))

    grown = subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], capture_output=True)
    assert grown.returncode == 0, grown.stderr
    done = _salas(*search)
    assert done.returncode == 0, done.stderr[-3000:]
    _no_half_written_artifacts(experiment)
    upstream_trials = (layout.NATIVE_SOURCE,)  # the search's own trials end where early stop ends them
    assert _answer(experiment, upstream_trials) == _answer(smoke_experiment, upstream_trials)
