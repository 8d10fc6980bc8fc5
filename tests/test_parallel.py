"""parallel.map_seed_chunks: how seeds are cut into Ray tasks, on a stand-in for Ray (no Ray
starts)."""

import sys
import types

import pytest

from salas_ray import parallel


class _FakeRay(types.ModuleType):
    """Ray's calls map_seed_chunks makes; tasks run at once. A cluster of 2 CPUs of which 1
    reads free, as right after a finished task."""

    def __init__(self):
        super().__init__("ray")
        self.calls = []

    def is_initialized(self):
        return True

    def cluster_resources(self):
        return {"CPU": 2.0}

    def available_resources(self):
        return {"CPU": 1.0}

    def remote(self, num_cpus):
        fake = self

        class _Task:
            def __init__(self, fn):
                self.fn = fn

            def remote(self, *args):
                fake.calls.append(args[-1])
                return self.fn(*args)

        return _Task

    def get(self, refs):
        return list(refs)


@pytest.fixture
def fake_ray(monkeypatch):
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(parallel, "TASK_CPU_SECONDS", [0.0])
    monkeypatch.setattr(parallel, "TASK_SPANS", [])
    return fake


def _squares(offset, seeds):
    return [offset + s * s for s in seeds]


def test_one_chunk_per_cluster_cpu_not_per_free_cpu(fake_ray):
    parts = parallel.map_seed_chunks(_squares, list(range(10)), 0)
    assert fake_ray.calls == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]]
    assert [v for part in parts for v in part] == [s * s for s in range(10)]
    assert len(parallel.TASK_SPANS) == 2
    assert all(began <= ended and cpu >= 0 for began, ended, cpu in parallel.TASK_SPANS)


def test_finer_chunks_keep_seed_order_and_values(fake_ray):
    parts = parallel.map_seed_chunks(_squares, list(range(10)), 1, chunks_per_worker=4)
    assert len(fake_ray.calls) == 8
    assert [s for chunk in fake_ray.calls for s in chunk] == list(range(10))
    assert [v for part in parts for v in part] == [1 + s * s for s in range(10)]


def test_never_more_chunks_than_seeds(fake_ray):
    parallel.map_seed_chunks(_squares, [3, 4, 5], 0, chunks_per_worker=4)
    assert fake_ray.calls == [[3], [4], [5]]


def test_num_workers_overrides_the_cluster(fake_ray):
    parallel.map_seed_chunks(_squares, list(range(6)), 0, num_workers=3)
    assert fake_ray.calls == [[0, 1], [2, 3], [4, 5]]
