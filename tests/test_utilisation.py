"""A stage's CPU utilisation (issue 29, section 3) and the CPU share that keeps every CPU busy."""

import json
import os

import pytest

from salas_ray.pipeline.utilisation import stage_utilisation, trial_cpu_seconds


def _trial(stage_dir, name, rows):
    os.makedirs(os.path.join(stage_dir, name))
    with open(os.path.join(stage_dir, name, "result.json"), "w") as f:
        f.writelines(json.dumps(row) + "\n" for row in rows)


def test_a_stage_counts_its_own_trials_results_reported_while_it_ran(tmp_path):
    exp = str(tmp_path)
    _trial(os.path.join(exp, "native_source"), "native_seed0",
           [{"timestamp": 100, "cpu_s_this_iter": 5.0}, {"timestamp": 150, "cpu_s_this_iter": 7.5},
            {"timestamp": 400, "cpu_s_this_iter": 100.0}])  # a later run's
    _trial(os.path.join(exp, "native_source"), "native_seed1", [{"timestamp": 120, "cpu_s_this_iter": 2.5}, {"timestamp": 130}])
    _trial(os.path.join(exp, "target_native"), "native_seed1000", [{"timestamp": 120, "cpu_s_this_iter": 50.0}])
    assert trial_cpu_seconds(exp, "native-source", 100, 200) == 15.0
    assert trial_cpu_seconds(exp, "target", 100, 200) == 50.0
    assert trial_cpu_seconds(exp, "search", 100, 200) == 0.0


def test_utilisation_is_cpu_seconds_over_wall_times_cpus(tmp_path, monkeypatch):
    from salas_ray.pipeline import utilisation

    exp = str(tmp_path)
    _trial(os.path.join(exp, "native_source"), "native_seed0", [{"timestamp": 105, "cpu_s_this_iter": 30.0}])
    monkeypatch.setattr(utilisation, "cluster_cpus", lambda: 2.0)
    used = stage_utilisation(exp, "native-source", 100, 120, task_cpu_s=4.0)
    assert used == {"cpu_s": 34.0, "cpus": 2.0, "cpu_utilisation": 0.85, "startup_s": None,
                    "cpu_utilisation_after_startup": None}  # no first result, no task start: no start-up known
    assert stage_utilisation(exp, "native-source", 100, 100.5, 0.0)["cpu_utilisation"] is None  # too short to say
    monkeypatch.setattr(utilisation, "cluster_cpus", lambda: None)
    assert stage_utilisation(exp, "native-source", 100, 120, 0.0)["cpu_utilisation"] is None


def test_a_stage_in_the_driver_counts_the_drivers_cpu_in_cpus(tmp_path, monkeypatch):
    from salas_ray.pipeline import stage_table, utilisation

    monkeypatch.setattr(utilisation, "cluster_cpus", lambda: 2.0)
    used = stage_utilisation(str(tmp_path), "latent-spaces", 100, 104, task_cpu_s=0.0, driver_cpu_s=3.6)
    assert used["driver_cpu_utilisation"] == 0.9 and used["cpu_utilisation"] is None and used["cpu_s"] == 3.6
    assert stage_utilisation(str(tmp_path), "threshold", 100, 100.2, 0.0, driver_cpu_s=0.1)[
        "driver_cpu_utilisation"] is None  # too short to say
    assert {s.name for s in stage_table.STAGES if s.in_driver} == {"latent-spaces", "threshold", "report"}
    assert "driver_cpu_utilisation" not in stage_utilisation(str(tmp_path), "sweeps", 100, 110, task_cpu_s=15.0)


@pytest.mark.parametrize("cpus, trials, per_trial, share", [
    (2, 5, 1.0, 0.4),     # the RT4 reproduction's target agents: all five at once
    (2, 2, 1.0, 1.0),     # as many CPUs as trials: each its own
    (16, 5, 1.0, 1.0),    # more CPUs than trials: the configured share
    (2, 3, 1.0, 0.6666),  # floored to 1e-4, so the sum never exceeds the cluster
    (2, 5, 0.25, 0.25),   # a smaller configured share stays
])
def test_cpu_share_splits_the_cluster_evenly_when_trials_outnumber_it(monkeypatch, cpus, trials, per_trial, share):
    import ray

    from salas_ray.pipeline import trials as trial_module

    monkeypatch.setattr(ray, "is_initialized", lambda: True)
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": float(cpus)})
    assert trial_module.cpu_share(per_trial, trials) == share
    assert trial_module.cpu_share(per_trial, trials) * trials <= cpus + 1e-9 or share == per_trial


def test_stage_share_follows_the_switch_and_the_concurrency_cap(monkeypatch):
    import dataclasses

    import ray

    from salas_ray.pipeline import ExperimentConfig
    from salas_ray.pipeline.trials import stage_share

    monkeypatch.setattr(ray, "is_initialized", lambda: True)
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 2.0})
    exp = ExperimentConfig(name="x", env="salas/ReacherTracker4-v3")
    assert stage_share(exp, 5).resources.cpus_per_trial == 0.4
    off = dataclasses.replace(exp, resources=dataclasses.replace(exp.resources, share_cpus=False))
    assert stage_share(off, 5).resources.cpus_per_trial == 1
    capped = dataclasses.replace(exp, resources=dataclasses.replace(exp.resources, max_concurrent_trials=2))
    assert stage_share(capped, 5).resources.cpus_per_trial == 1


def test_start_up_is_the_wall_time_before_the_first_trial_or_task_began_its_work(tmp_path, monkeypatch):
    """A trial's first result says its start-up CPU and, with its iteration time, when its work
    began; a task says when it began. The figure after start-up leaves out both."""
    from salas_ray.pipeline import utilisation

    exp = str(tmp_path)
    monkeypatch.setattr(utilisation, "cluster_cpus", lambda: 2.0)
    # Two natives from t=100: built by 104 (4 CPU-s each), first iterations of 6 s reported at 110
    for seed in (0, 1):
        _trial(os.path.join(exp, "native_source"), f"native_seed{seed}",
               [{"timestamp": 110, "time_this_iter_s": 6.0, "cpu_s_this_iter": 4.0 + 6.0, "cpu_s_startup": 4.0},
                {"timestamp": 120, "time_this_iter_s": 10.0, "cpu_s_this_iter": 10.0}])
    from salas_ray.pipeline.utilisation import trial_startups

    assert trial_startups(exp, "native-source") == [(104.0, 4.0), (104.0, 4.0)]  # began at 110 - 6
    assert trial_startups(exp, "native-source", since=115) == []  # their first results came before
    used = stage_utilisation(exp, "native-source", 100, 120, task_cpu_s=0.0)
    assert used["cpu_utilisation"] == 1.0  # 40 CPU-s / (20 s x 2): start-up counted as busy
    assert used["startup_s"] == 4.0 and used["cpu_utilisation_after_startup"] == 1.0  # 32 / (16 x 2)
    # A later sub-experiment (the target stage runs several): its trial began at t=150 after 5
    # CPU-s of start-up, of which only the share up to t=104 falls in the stage's start-up
    _trial(os.path.join(exp, "target_native"), "native_seed1000",
           [{"timestamp": 160, "time_this_iter_s": 10.0, "cpu_s_this_iter": 15.0, "cpu_s_startup": 5.0}])
    _trial(os.path.join(exp, "target_latent"), "latent1_seed1000",
           [{"timestamp": 110, "time_this_iter_s": 6.0, "cpu_s_this_iter": 10.0, "cpu_s_startup": 4.0}])
    used = stage_utilisation(exp, "target", 100, 200, task_cpu_s=0.0)
    assert used["startup_s"] == 4.0
    assert used["cpu_utilisation_after_startup"] == round((25.0 - 4.0 - 5.0 * 4 / 50) / (96 * 2), 3)
    # Tasks in a 10 s stage on 2 CPUs: one worker ready at t=103, the other at t=104, so the
    # start-up ends at 104; of the first task's 3 CPU-s over 103-106, a third falls before it
    spans = [(104.0, 107.0, 3.0), (103.0, 106.0, 3.0), (106.0, 109.0, 3.0)]
    used = stage_utilisation(exp, "random-baseline", 100, 110, task_cpu_s=9.0, task_spans=spans)
    assert used["cpu_utilisation"] == 0.45 and used["startup_s"] == 4.0
    assert used["cpu_utilisation_after_startup"] == round((9.0 - 1.0) / (6.0 * 2), 3)
    # One task on 2 CPUs: ready when it began
    used = stage_utilisation(exp, "random-baseline", 100, 110, task_cpu_s=3.0, task_spans=[(103.0, 106.0, 3.0)])
    assert used["startup_s"] == 3.0 and used["cpu_utilisation_after_startup"] == round(3.0 / (7.0 * 2), 3)


def test_steal_is_the_share_of_the_machines_cpu_ticks_its_hypervisor_took(tmp_path):
    from salas_ray.pipeline.utilisation import machine_cpu_ticks, steal_share

    stat = tmp_path / "stat"
    #                user nice system idle iowait irq softirq steal guest guest_nice
    stat.write_text("cpu  100 200 50 600 10 0 20 20 7 0\ncpu0 1 2 3 4 5 6 7 8 9 0\n")
    before = machine_cpu_ticks(str(stat))
    assert before == (1000, 20)  # guest is already in user
    stat.write_text("cpu  150 600 60 650 10 0 30 200 9 0\n")
    after = machine_cpu_ticks(str(stat))
    assert steal_share(before, after) == round(180 / 700, 3)
    assert steal_share(before, before) is None and steal_share(None, after) is None
    assert machine_cpu_ticks(str(tmp_path / "absent")) is None
    stat.write_text("intr 1 2 3\n")
    assert machine_cpu_ticks(str(stat)) is None


def test_the_runners_words_give_the_figures_and_what_is_left_after_steal():
    from salas_ray.pipeline.utilisation import describe

    used = {"cpu_utilisation": 0.744, "cpus": 2.0, "cpu_utilisation_after_startup": 0.75, "startup_s": 14.5}
    assert describe(used) == " (CPU use 0.74 of 2 CPUs; 0.75 after its 14 s of start-up)"
    assert describe(used, 0.2).endswith("; its hypervisor took 20% of the machine's CPU time, 0.94 of the rest)")
    assert describe(used, 0.004) == describe(used)  # under 1%: not worth a word
    assert describe({**used, "cpu_utilisation_after_startup": None}, 0.2).endswith("0.93 of the rest)")
    assert describe({"cpu_utilisation": None, "cpus": 2.0}) == ""
    assert describe({"driver_cpu_utilisation": 0.96, "cpu_utilisation": None}) == " (in the driver: 0.96 CPUs busy)"
