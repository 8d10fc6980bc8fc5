"""Seeded work spread over Ray workers: each task gets a contiguous chunk of the seeds.

Results come back in seed order, and each seed's work depends only on its seed, so the
outcome is the same whatever the number of workers. Each task also reports the CPU seconds it
spent and when it ran (`cpu_timed_call`), kept in `TASK_CPU_SECONDS` and `TASK_SPANS`: what a
stage's tasks kept the CPUs busy with, for its CPU utilisation.
"""

from __future__ import annotations

import time
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np


#: CPU seconds spent by the tasks this process ran through `cpu_timed_call` (ever; a stage's is the
#: difference around it).
TASK_CPU_SECONDS = [0.0]
#: (began, ended, CPU seconds) of each of those tasks (unix times): it began once Ray had started
#: its worker process and placed it. A stage's start-up ends when each CPU has begun one.
TASK_SPANS: List[Tuple[float, float, float]] = []


def cpu_timed_call(fn: Callable[..., Any], *args: Any) -> Tuple[Any, float, float, float]:
    """(fn(*args), the CPU seconds its worker spent on it, when it began, when it ended): run as
    the Ray task in place of `fn`."""
    started, start = time.time(), time.process_time()
    value = fn(*args)
    return value, time.process_time() - start, started, time.time()


def gather_cpu_timed(results: Sequence[Tuple[Any, float, float, float]]) -> List[Any]:
    """The values of finished `cpu_timed_call`s, their CPU seconds added to TASK_CPU_SECONDS and
    their spans to TASK_SPANS."""
    TASK_CPU_SECONDS[0] += sum(seconds for _, seconds, _, _ in results)
    TASK_SPANS.extend((began, ended, seconds) for _, seconds, began, ended in results)
    return [value for value, _, _, _ in results]


def map_seed_chunks(fn: Callable[..., Any], seeds: Sequence[int], *args: Any,
                    num_workers: Optional[int] = None, chunks_per_worker: int = 1) -> List[Any]:
    """[fn(*args, chunk) for each chunk of `seeds`], run as 1-CPU Ray tasks in parallel (one
    chunk per CPU of the cluster, so each is busy). `chunks_per_worker` > 1 cuts finer, so a
    worker that starts late takes fewer chunks (for work whose per-task set-up is cheap)."""
    import ray

    if not ray.is_initialized():
        ray.init()
    # The cluster's CPUs, not those free now: Ray frees a finished task's CPU a moment after its
    # result arrives, so a count of free CPUs taken right after other work can read 1 of 2.
    workers = num_workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    chunks = np.array_split(np.asarray(list(seeds)), max(1, min(workers * chunks_per_worker, len(seeds))))
    task = ray.remote(num_cpus=1)(cpu_timed_call)
    return gather_cpu_timed(ray.get([task.remote(fn, *args, chunk.tolist()) for chunk in chunks]))
