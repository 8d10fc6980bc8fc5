"""The search's cost accounting (minimum vs spent) and its all-seeds-at-once CPU share."""

import os

import pytest

from tests.helpers import ROOT

from salas_ray.pipeline import load_config
from salas_ray.pipeline.trials import search_share
from salas_ray.search.cost import search_cost


def test_minimum_is_seeds_times_the_step_each_decision_needed():
    log = [
        {"event": "step", "dim": 2, "t": 1500.0, "t_native": 2000.0, "beats_native": True},  # decided at t_beta
        {"event": "step", "dim": 1, "t": None, "t_native": 2000.0, "beats_native": False},  # lost: known at t_native
        {"event": "done", "timesteps_spent": {"1": 12_000, "2": 9_000, "3": 500}},  # dim 3: speculative, undecided
    ]
    cost = search_cost(log, num_seeds=5, budget=4000)
    assert cost["per_dim"] == {"1": {"minimum": 10_000, "spent": 12_000}, "2": {"minimum": 7_500, "spent": 9_000},
                               "3": {"minimum": 0, "spent": 500}}
    assert (cost["minimum"], cost["spent"]) == (17_500, 21_500)
    assert cost["ratio"] == pytest.approx(21_500 / 17_500)
    # native never reached beta: a losing dim is only known at the budget.
    never = search_cost([{"event": "step", "dim": 1, "t": None, "t_native": None, "beats_native": False},
                         {"event": "done", "timesteps_spent": {"1": 8000}}], num_seeds=2, budget=4000)
    assert never["minimum"] == 8000 and never["ratio"] == 1.0


@pytest.mark.slow
def test_seeds_outnumbering_the_cpus_share_them(ray_session):
    smoke = os.path.join(ROOT, "tune_configs", "smoke.yaml")
    assert search_share(load_config(smoke, ["seeds.source=5"])).resources.cpus_per_trial == 0.4  # 2 CPUs / 5
    assert search_share(load_config(smoke, ["seeds.source=5", "search.speculative=true"])
                        ).resources.cpus_per_trial == pytest.approx(0.1333)
    assert search_share(load_config(smoke, ["seeds.source=2"])).resources.cpus_per_trial == 1  # they fit
    assert search_share(load_config(smoke, ["seeds.source=5", "search.seeds_at_once=false"])
                        ).resources.cpus_per_trial == 1
