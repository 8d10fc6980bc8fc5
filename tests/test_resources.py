"""Fractional trials: resources.cpus_per_trial below 1 really packs more trials onto the CPUs."""

import os

import pytest

from tests.helpers import ROOT, overlap, trial_spans

from salas_ray.pipeline import ConfigError, load_config
from salas_ray.pipeline.trials import td3_config

SMOKE = os.path.join(ROOT, "tune_configs", "smoke.yaml")


def test_the_trial_bundle_is_the_configured_fraction():
    from salas_ray.td3 import TD3

    for cpus in (0.25, 0.5, 1, 2):
        exp = load_config(SMOKE, [f"resources.cpus_per_trial={cpus}"])
        bundles = TD3.default_resource_request(td3_config(exp)).bundles
        assert bundles == [{"CPU": float(cpus), "memory": 1000 * 1e6}], cpus  # memory: resources.memory_per_trial_mb


@pytest.mark.slow
def test_placements_ray_cannot_make_are_refused(ray_session):
    from salas_ray.pipeline.trials import check_placeable

    check_placeable(load_config(SMOKE, ["resources.cpus_per_trial=0.5"]))
    with pytest.raises(ConfigError, match=r"resources.cpus_per_trial=8.0: no node of this Ray cluster has 8.0 CPUs "
                                          r"\(the largest has 2.0\)"):
        check_placeable(load_config(SMOKE, ["resources.cpus_per_trial=8"]))
    with pytest.raises(ConfigError, match=r"resources.gpus_per_trial=0.25: this Ray cluster has no GPU"):
        check_placeable(load_config(SMOKE, ["resources.gpus_per_trial=0.25"]))


@pytest.mark.slow
def test_half_a_cpu_per_trial_runs_four_trials_at_once_on_two_cpus(tmp_path, ray_session):
    from salas_ray.pipeline.trials import run_seed_trials

    exp = load_config(SMOKE, [f"storage_path={tmp_path}", "resources.cpus_per_trial=0.5", "evaluation.every=200",
                              "td3.training.num_steps_sampled_before_learning_starts=100"])
    # 2,000 env steps (ten evaluations, several seconds a trial): enough that the first trials do
    # not finish before Ray has started the workers of the last ones (it starts two worker
    # processes at a time on two CPUs, each taking seconds on a busy machine).
    records = run_seed_trials(exp, "native_source", agent="native", seeds=[0, 1, 2, 3], timesteps=2000)
    assert len(records) == 4 and not any(r.error for r in records)
    # All four ran at the same time: the last to start started before the first to finish ended
    # (as Tune recorded each trial: when it went RUNNING, when its last result came in). At one
    # CPU per trial only two fit on the two CPUs, and the other two would start after them.
    spans = trial_spans(os.path.dirname(records[0].path))
    assert sorted(spans) == sorted(os.path.basename(r.path) for r in records)
    assert overlap(list(spans.values())), spans
