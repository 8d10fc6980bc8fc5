"""`td3.kernels` reaches every trial process, on any Ray (issue 36): oneDNN's kernels are picked
inside the trial's own process, so a Ray that salas did not start, reached with `--address`,
runs them as a local one does. Each trial's result rows say which update its learner ran."""

import json
import os
import subprocess
import sys

import pytest

from salas_ray.td3.torch.fused_update import onednn_available
from salas_ray.tune_io.trial_folders import read_trials
from tests.helpers import ROOT, smoke_args

pytestmark = pytest.mark.slow  # a native-source stage on a Ray of the test's own


@pytest.mark.skipif(not onednn_available(), reason="this torch has no oneDNN")
def test_a_trial_on_a_ray_salas_did_not_start_runs_the_configured_kernels(tmp_path, ray_session):
    address = ray_session.get_runtime_context().gcs_address  # started by the test, not by salas
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "LD_PRELOAD")}
    args = [*smoke_args(tmp_path, "td3.kernels=onednn"), "--stage", "native-source", "--address", address]
    done = subprocess.run([sys.executable, "-m", "salas_ray.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    stage = os.path.join(str(tmp_path), "smoke", "native_source")
    records = read_trials(stage)
    assert len(records) == 2
    for record in records:
        rows = [json.loads(line) for line in open(os.path.join(record.path, "result.json"))]
        assert {row["update_kernels"] for row in rows} == {"fused onednn"}, record.name
        assert {row["node_id"] for row in rows} <= {n["NodeID"] for n in ray_session.nodes()}  # on this Ray
