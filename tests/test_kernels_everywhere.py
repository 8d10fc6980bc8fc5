"""The fast kernels reach every trial process on a Ray that salas did not start, reached with
`--address` (issue 36): oneDNN's (`td3.kernels`) are picked inside the trial's own process; MKL's
preload (`resources.mkl_kernels`) comes through the job's runtime_env, after the library is
written to every node. Each trial's result rows say which update ran and whether the preload
was in its process."""

import json
import os
import subprocess
import sys

import pytest

from salas_ray import mkl_kernels
from salas_ray.td3.torch.fused_update import onednn_available
from salas_ray.tune_io.trial_folders import read_trials
from tests.helpers import ROOT, smoke_args

pytestmark = pytest.mark.slow  # a native-source stage on a Ray of the test's own


def _natives_on(ray_session, tmp_path, *overrides):
    """`salas run ... --stage native-source --address` on the test's own Ray: each trial's rows."""
    address = ray_session.get_runtime_context().gcs_address  # started by the test, not by salas
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "LD_PRELOAD")}
    # The config's own kernels (the test helpers pin MKL's generic ones for the shared experiment)
    args = [a for a in smoke_args(tmp_path) if a != "resources.mkl_kernels=false"]
    args += [*overrides, "--stage", "native-source", "--address", address]
    done = subprocess.run([sys.executable, "-m", "salas_ray.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    records = read_trials(os.path.join(str(tmp_path), "smoke", "native_source"))
    assert len(records) == 2
    rows = {r.name: [json.loads(line) for line in open(os.path.join(r.path, "result.json"))] for r in records}
    for trial_rows in rows.values():
        assert {row["node_id"] for row in trial_rows} <= {n["NodeID"] for n in ray_session.nodes()}  # on this Ray
    return rows, done.stdout


@pytest.mark.skipif(not onednn_available(), reason="this torch has no oneDNN")
def test_a_trial_on_a_ray_salas_did_not_start_runs_the_configured_kernels(tmp_path, ray_session):
    rows, _ = _natives_on(ray_session, tmp_path, "td3.kernels=onednn", "resources.mkl_kernels=false")
    for name, trial_rows in rows.items():
        assert {row["update_kernels"] for row in trial_rows} == {"fused onednn"}, name
        assert {row["mkl_preload"] for row in trial_rows} == {False}, name  # switched off: none


def test_a_trial_on_a_ray_salas_did_not_start_runs_the_default_kernels(tmp_path, ray_session):
    """No override: MKL's own kernels for the CPU. On a CPU that is not Intel's that takes the
    preload, through the job's runtime_env (the test's Ray was started without it); on Intel MKL
    picks them itself and nothing is preloaded."""
    if mkl_kernels.needed():
        try:
            mkl_kernels.library()
        except mkl_kernels.KernelsUnavailable as err:
            pytest.skip(str(err))
    rows, out = _natives_on(ray_session, tmp_path)
    assert "run without its preload" not in out, out  # the driver's probe found it in the workers
    for name, trial_rows in rows.items():
        assert {row["mkl_preload"] for row in trial_rows} == {mkl_kernels.needed()}, name
        assert {row["update_kernels"] for row in trial_rows} == {"fused mkl"}, name
