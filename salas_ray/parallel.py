"""Seeded work spread over Ray workers: each task gets a contiguous chunk of the seeds.

Results come back in seed order, and each seed's work depends only on its seed, so the
outcome is the same whatever the number of workers.
"""

from __future__ import annotations

from typing import Any, Callable, List, Optional, Sequence

import numpy as np


def map_seed_chunks(fn: Callable[..., Any], seeds: Sequence[int], *args: Any,
                    num_workers: Optional[int] = None) -> List[Any]:
    """[fn(*args, chunk) for each chunk of `seeds`], run as 1-CPU Ray tasks in parallel."""
    import ray

    if not ray.is_initialized():
        ray.init()
    workers = num_workers or int(ray.available_resources().get("CPU", 1))
    chunks = np.array_split(np.asarray(list(seeds)), max(1, min(workers, len(seeds))))
    task = ray.remote(num_cpus=1)(fn)
    return ray.get([task.remote(*args, chunk.tolist()) for chunk in chunks])
