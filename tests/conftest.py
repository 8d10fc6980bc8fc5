"""Shared fixtures for the test suite."""

import pytest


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
