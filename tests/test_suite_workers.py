"""The suite's own xdist workers (tests/conftest.py): each worker's Ray lives in a temp folder of
its own, so a plain ray.init() in one worker never joins the cluster another worker started."""

import os

import pytest


@pytest.mark.slow
def test_each_workers_ray_keeps_to_its_own_temp_folder(ray_session):
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        pytest.skip("not run by an xdist worker (pytest -n 0): Ray's default temp folder is used")
    own = os.environ["RAY_TMPDIR"]
    assert os.path.basename(own).startswith(f"ray-{worker}-") and os.path.isdir(own)
    from ray._private import worker as ray_worker

    session = ray_worker._global_node.get_session_dir_path()
    assert os.path.commonpath([own, session]) == own, session
