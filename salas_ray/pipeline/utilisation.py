"""A stage's CPU utilisation: the CPU seconds its trials and tasks spent, over wall x CPUs.

Trials report their process's CPU seconds with every result (`td3.CPU_S_THIS_ITER`, all
threads; the first result counts the process's start-up and the algorithm's build); Ray tasks
report theirs through `parallel.cpu_timed_call`. A stage's utilisation is

    (CPU seconds of its trials' results reported while it ran + its tasks') / (wall x CPUs),

with the wall time of this run of the stage (Ray's own start-up comes before the first stage
and is not in it) and the cluster's CPUs at its end. Near 1: every CPU was busy; a stage whose
last trials run alone on a cluster of idle CPUs shows it as a lower number.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional

from salas_ray import layout
from salas_ray.pipeline import stage_table


def trial_cpu_seconds(experiment_dir: str, stage: str, since: float, until: float) -> float:
    """CPU seconds of the results the stage's trials reported in [since, until] (unix time)."""
    from salas_ray.td3.td3 import CPU_S_THIS_ITER
    from salas_ray.tune_io.trial_folders import read_result_rows

    total = 0.0
    for folder in layout.trial_folders(experiment_dir):
        if stage_table.stage_of_folder(folder) != stage:
            continue
        stage_dir = os.path.join(experiment_dir, folder)
        for trial in sorted(os.listdir(stage_dir)):
            rows, _ = read_result_rows(os.path.join(stage_dir, trial, "result.json"))
            total += sum(float(row.get(CPU_S_THIS_ITER) or 0.0) for row in rows
                         if since - 1 <= float(row.get("timestamp", 0)) <= until + 1)  # timestamps are whole seconds
    return total


def cluster_cpus() -> Optional[float]:
    """The connected cluster's CPUs (None: no Ray here, or none)."""
    import ray

    if not ray.is_initialized():
        return None
    return float(ray.cluster_resources().get("CPU", 0.0)) or None


def stage_utilisation(experiment_dir: str, stage: str, since: float, until: float,
                      task_cpu_s: float) -> Dict[str, Any]:
    """{"cpu_s", "cpus", "cpu_utilisation"} of one run of `stage` (utilisation None without
    a cluster to count CPUs of, or for a run too short to measure)."""
    cpu_s = trial_cpu_seconds(experiment_dir, stage, since, until) + task_cpu_s
    cpus = cluster_cpus()
    wall = until - since
    share = round(cpu_s / (wall * cpus), 3) if cpus and wall >= 1.0 else None
    return {"cpu_s": round(cpu_s, 1), "cpus": cpus, "cpu_utilisation": share}
