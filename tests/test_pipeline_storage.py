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
from tests.helpers import ROOT

pytestmark = pytest.mark.slow

# search.min_seeds=2 (every seed): with smoke.yaml's 1, a dim is decided on whichever seed reports
# first, so k~* depends on timing, and the full disk changes the timing.
SMOKE = ["run", "tune_configs/smoke.yaml", "search.min_seeds=2"]


@pytest.fixture
def small_disk(tmp_path):
    """An 8 MB tmpfs (the finished smoke experiment takes about 23 MB); skipped where this user
    may not mount one."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip()}); run as root to test a full disk")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def _salas(*args, timeout=1200):
    return subprocess.run([sys.executable, "-m", "salas_ray.cli", *args], cwd=ROOT, capture_output=True, text=True,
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


def _answer(experiment):
    with open(os.path.join(experiment, layout.SEARCH)) as f:
        search = json.load(f)
    with open(os.path.join(experiment, layout.THRESHOLD)) as f:
        threshold = json.load(f)
    curves = {}
    for folder in layout.trial_folders(experiment):
        if folder in (layout.SEARCH_TRIALS, layout.CONTINUED_SEARCH):  # early stop's ends are timing-dependent
            continue
        for record in read_trials(os.path.join(experiment, folder)):
            curves[f"{folder}/{record.name}"] = (record.steps.tolist(), record.returns.tolist())
    return {"k_star": search["k_star"], "t": search["t"], "beta": threshold["beta"],
            "t_native": threshold["t_native"], "curves": curves}


def test_a_full_disk_stops_with_one_line_and_the_grown_rerun_gives_the_undisturbed_answer(small_disk, tmp_path):
    done = _salas(*SMOKE, "--storage-path", str(small_disk))
    assert done.returncode == 1, done.stderr[-3000:]
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f"salas: storage full at {small_disk}") and last.endswith(
        "free); free space and rerun the same command"), last
    assert "Traceback" not in done.stderr + done.stdout
    experiment = os.path.join(small_disk, "smoke")
    _no_half_written_artifacts(experiment)

    grown = subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], capture_output=True)
    assert grown.returncode == 0, grown.stderr
    done = _salas(*SMOKE, "--storage-path", str(small_disk))
    assert done.returncode == 0, done.stderr[-3000:]
    _no_half_written_artifacts(experiment)

    undisturbed = tmp_path / "undisturbed"
    done = _salas(*SMOKE, "--storage-path", str(undisturbed))
    assert done.returncode == 0, done.stderr[-3000:]
    answer, reference = _answer(experiment), _answer(os.path.join(undisturbed, "smoke"))
    assert answer == reference
