"""A stage's CPU utilisation: the CPU seconds its trials and tasks spent, over wall x CPUs.

Trials report their process's CPU seconds with every result (`td3.CPU_S_THIS_ITER`, all
threads; the first result counts the process's start-up and the algorithm's build); Ray tasks
report theirs through `parallel.cpu_timed_call`. A stage's utilisation is

    (CPU seconds of its trials' results reported while it ran + its tasks') / (wall x CPUs),

with the wall time of this run of the stage (Ray's own start-up comes before the first stage
and is not in it) and the cluster's CPUs at its end. Near 1: every CPU was busy; a stage whose
last trials run alone on a cluster of idle CPUs shows it as a lower number.

Start-up excluded: before a stage's first trial or task begins its work, Ray places it, starts
its worker process and that process imports torch, MuJoCo and RLlib and builds or restores its
algorithm. For a stage of a few seconds that is most of its wall time. So each stage also gets

    (its CPU seconds less those spent in its start-up) / ((wall - startup) x CPUs),

with `startup` the wall time from the stage's start to its first trial's first iteration (the
result's `timestamp - time_this_iter_s`), or, for a stage of tasks, to when each CPU has begun
one (the CPUs-th earliest start in `parallel.TASK_SPANS`: Ray starts a worker process per CPU,
and they are not ready at once). The CPU spent in that window is left out: each trial process's
start-up CPU (what its first result says it spent before its first iteration,
`td3.CPU_S_STARTUP`) and each task's CPU, each taken as spread evenly over its span (a trial's
from the stage's start to its first iteration). Trials that start later in the stage (the target
stage's later sub-experiments) keep their start-up in the figure, wall time and CPU.

On a virtual machine the hypervisor can take CPU time from it (steal: Linux counts it in
/proc/stat), and then no process of the machine runs, busy or not. Each stage records the share
of its machine's CPU time stolen while it ran (`steal_share`, the driver's machine: where a local
Ray runs every trial), so its figures can also be read against the CPU time the machine had:
utilisation / (1 - steal_share).

A stage that starts no Ray work (latent-spaces, threshold, the report: `Stage.in_driver`) runs in
the driver alone: its figure is the driver's CPU seconds over its wall time, in CPUs
(`driver_cpu_utilisation`; about 1 for one busy thread), not a share of a cluster it never asked for.
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

from salas_ray import layout
from salas_ray.pipeline import stage_table


def _rows_in(experiment_dir: str, stage: str, since: float, until: float) -> List[Dict[str, Any]]:
    """The result rows the stage's trials reported in [since, until] (unix time)."""
    from salas_ray.tune_io.trial_folders import read_result_rows

    out: List[Dict[str, Any]] = []
    for folder in layout.trial_folders(experiment_dir):
        if stage_table.stage_of_folder(folder) != stage:
            continue
        stage_dir = os.path.join(experiment_dir, folder)
        for trial in sorted(os.listdir(stage_dir)):
            rows, _ = read_result_rows(os.path.join(stage_dir, trial, "result.json"))
            out += [row for row in rows if since - 1 <= float(row.get("timestamp", 0)) <= until + 1]  # whole seconds
    return out


def trial_cpu_seconds(experiment_dir: str, stage: str, since: float, until: float) -> float:
    """CPU seconds of the results the stage's trials reported in [since, until] (unix time)."""
    return _cpu_of(_rows_in(experiment_dir, stage, since, until))


def _cpu_of(rows: Sequence[Dict[str, Any]]) -> float:
    from salas_ray.td3.td3 import CPU_S_THIS_ITER

    return sum(float(row.get(CPU_S_THIS_ITER) or 0.0) for row in rows)


def _starts_of(rows: Sequence[Dict[str, Any]]) -> List[Tuple[float, float]]:
    """(when it began its first iteration, its start-up CPU seconds) of each trial process whose
    first result is among `rows`."""
    from salas_ray.td3.td3 import CPU_S_STARTUP

    return [(float(row["timestamp"]) - float(row.get("time_this_iter_s") or 0.0), float(row[CPU_S_STARTUP] or 0.0))
            for row in rows if CPU_S_STARTUP in row]


def trial_startups(experiment_dir: str, stage: str, since: float = float("-inf"),
                   until: float = float("inf")) -> List[Tuple[float, float]]:
    """(when it began its first iteration, its start-up CPU seconds) of each trial process of
    `stage` whose first result came in [since, until]: every process, restores included, by default."""
    return _starts_of(_rows_in(experiment_dir, stage, since, until))


def startup_cpu_before(starts: Sequence[Tuple[float, float]], since: float, until_s: float) -> float:
    """The CPU seconds trial processes spent on their start-up in [since, since + until_s]: each
    one's start-up CPU taken as spread evenly from the stage's start to its first iteration (so
    the first wave's falls wholly in the stage's start-up, a later sub-experiment's mostly not)."""
    total = 0.0
    for began, cpu in starts:
        span = began - since
        total += cpu if span <= until_s else cpu * until_s / span
    return total


def tasks_ready(spans: Sequence[Tuple[float, float, float]], cpus: float) -> Optional[float]:
    """When each CPU had begun one of the tasks (`parallel.TASK_SPANS`): the min(CPUs, tasks)-th
    earliest start; None without tasks."""
    starts = sorted(began for began, _, _ in spans)
    return starts[min(max(int(cpus), 1), len(starts)) - 1] if starts else None


def task_cpu_before(spans: Sequence[Tuple[float, float, float]], moment: float) -> float:
    """The tasks' CPU seconds before `moment`, each task's taken as spread evenly over its span."""
    total = 0.0
    for began, ended, cpu in spans:
        if began < moment:
            total += cpu if ended <= moment else cpu * (moment - began) / (ended - began)
    return total


def machine_cpu_ticks(stat: str = "/proc/stat") -> Optional[Tuple[int, int]]:
    """(all, stolen) CPU ticks of this machine since boot, over all its CPUs (Linux; None where
    there is no /proc/stat)."""
    try:
        with open(stat) as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal (guest is in user)
    return sum(ticks), ticks[7]


def steal_share(before: Optional[Tuple[int, int]], after: Optional[Tuple[int, int]]) -> Optional[float]:
    """The share of the machine's CPU time its hypervisor took between two `machine_cpu_ticks`."""
    if before is None or after is None or after[0] <= before[0]:
        return None
    return round((after[1] - before[1]) / (after[0] - before[0]), 3)


def cluster_cpus() -> Optional[float]:
    """The connected cluster's CPUs (None: no Ray here, or none)."""
    import ray

    if not ray.is_initialized():
        return None
    return float(ray.cluster_resources().get("CPU", 0.0)) or None


def stage_utilisation(experiment_dir: str, stage: str, since: float, until: float,
                      task_cpu_s: float, task_spans: Sequence[Tuple[float, float, float]] = (),
                      driver_cpu_s: Optional[float] = None) -> Dict[str, Any]:
    """{"cpu_s", "cpus", "cpu_utilisation", "startup_s", "cpu_utilisation_after_startup"} of
    one run of `stage` (the module docstring; a utilisation is None without a cluster to count
    CPUs of, or for a run too short to measure; the start-up's figures None when no trial or
    task began work in it). `task_spans`: its tasks' (began, ended, CPU s) (`parallel.TASK_SPANS`).
    `driver_cpu_s`: the driver's CPU seconds in a stage that runs in the driver alone; then the
    figure is "driver_cpu_utilisation" (in CPUs) and the cluster's is None."""
    wall = until - since
    if driver_cpu_s is not None:
        return {"cpu_s": round(driver_cpu_s, 1), "cpus": None, "cpu_utilisation": None, "startup_s": None,
                "cpu_utilisation_after_startup": None,
                "driver_cpu_utilisation": round(driver_cpu_s / wall, 3) if wall >= 1.0 else None}
    rows = _rows_in(experiment_dir, stage, since, until)  # every trial's result.json, read once
    cpu_s = _cpu_of(rows) + task_cpu_s
    cpus = cluster_cpus()
    share = round(cpu_s / (wall * cpus), 3) if cpus and wall >= 1.0 else None
    starts = _starts_of(rows)
    began = [t for t, _ in starts] + [t for t in [tasks_ready(task_spans, cpus or 1.0)] if t is not None]
    startup = min(max(min(began) - since, 0.0), wall) if began else None
    after = None
    if startup is not None and cpus and wall - startup >= 1.0:
        in_startup = startup_cpu_before(starts, since, startup) + task_cpu_before(task_spans, since + startup)
        after = round(max(cpu_s - in_startup, 0.0) / ((wall - startup) * cpus), 3)
    return {"cpu_s": round(cpu_s, 1), "cpus": cpus, "cpu_utilisation": share,
            "startup_s": None if startup is None else round(startup, 1), "cpu_utilisation_after_startup": after}


def describe(used: Dict[str, Any], stolen: Optional[float] = None) -> str:
    """`salas run`'s words on a stage's CPU use (`stage_utilisation`'s figures and the steal share),
    " (...)", or "" when there is nothing to say."""
    if used.get("driver_cpu_utilisation") is not None:
        return f" (in the driver: {used['driver_cpu_utilisation']:.2f} CPUs busy)"
    share, after = used.get("cpu_utilisation"), used.get("cpu_utilisation_after_startup")
    if not share:
        return ""
    words = f"CPU use {share:.2f} of {used['cpus']:g} CPUs"
    if after is not None:
        words += f"; {after:.2f} after its {used['startup_s']:.0f} s of start-up"
    if stolen is not None and 0.01 <= stolen < 1:
        words += (f"; its hypervisor took {stolen:.0%} of the machine's CPU time, "
                  f"{(after if after is not None else share) / (1 - stolen):.2f} of the rest")
    return f" ({words})"
