"""pipeline.dashboard: the per-trial and per-stage gauges a run exports (fake Ray metrics, no Ray)."""

import math

import pytest

from salas_ray import layout
from salas_ray.pipeline import dashboard
from salas_ray.pipeline.progress import Progress, StageProgress


class FakeGauge:
    """ray.util.metrics.Gauge's interface, recording every series' last value."""

    made = {}

    def __init__(self, name, description="", tag_keys=()):
        self.name, self.tag_keys, self.values, self.sets = name, tuple(tag_keys), {}, 0
        FakeGauge.made[name] = self

    def set(self, value, tags=None):
        assert set(tags or {}) == set(self.tag_keys), (self.name, tags)  # Ray refuses other tags
        self.values[tuple(sorted((tags or {}).items()))] = value
        self.sets += 1


@pytest.fixture
def fake_metrics(monkeypatch):
    import ray
    import ray.util.metrics

    from salas_ray import live_gauges

    FakeGauge.made = {}
    monkeypatch.setattr(ray.util.metrics, "Gauge", FakeGauge)
    monkeypatch.setattr(live_gauges, "_job", lambda: "job-1")
    monkeypatch.setattr(live_gauges, "_start_refresher", lambda: None)  # tests call refresh() themselves
    monkeypatch.setattr(live_gauges, "_JOB", None)
    return FakeGauge.made


class Trial:
    def __init__(self, config):
        self.config = config


def result(steps, ret=None):
    out = {"env_runners": {"num_env_steps_sampled_lifetime": steps}}
    if ret is not None:
        out["evaluation"] = {"env_steps_sampled_lifetime_at_evaluation": steps,
                             "env_runners": {"episode_return_mean": ret}}
    return out


def test_one_series_per_trial_with_what_it_is_and_its_last_evaluation(fake_metrics):
    gauges = dashboard.TrialGauges("smoke", "search")
    latent = Trial({"seed": 3, "action_map": layout.latent_action_map("x.npz", 2)})
    native = Trial({"seed": 0})
    gauges.on_trial_result(1, [], latent, result(500, -120.5))
    gauges.on_trial_result(2, [], latent, result(750))  # no evaluation this iteration: the last one stays
    gauges.on_trial_result(3, [], latent, result(1000, math.nan))  # Tune's NaN between evaluations
    gauges.on_trial_result(1, [], native, result(500, -300.0))
    steps, ret = fake_metrics["salas_trial_env_steps"], fake_metrics["salas_trial_eval_return"]
    key = tuple(sorted({"experiment": "smoke", "stage": "search", "agent": "latent2", "dim": "2", "seed": "3"}.items()))
    assert steps.values[key] == 1000.0 and ret.values[key] == -120.5
    assert len(steps.values) == 2  # one series per trial, none per evaluation
    native_key = tuple(sorted({"experiment": "smoke", "stage": "search", "agent": "native", "dim": "",
                               "seed": "0"}.items()))
    assert ret.values[native_key] == -300.0
    finetuned = Trial({"seed": 2000, "init_weights_from": "/x/native_seed0/checkpoint_000001"})
    dashboard.TrialGauges("smoke", "finetune_native").on_trial_result(1, [], finetuned, result(10))
    assert any(dict(k)["agent"] == "finetune-native" for k in steps.values)  # one gauge, made once


def test_stage_gauges_show_what_salas_status_computes(fake_metrics):
    rows = [StageProgress("native-source", "done", 6000, 6000, 6000, 0, 1, 1, 200.0, 0.0),
            StageProgress("search", "running", 3000, 4500, 1200, 0, 2, 1, 150.0, 12.0),
            StageProgress("target", "waiting", 14500, 14500, 0, 0, 3, 0, None, None)]
    p = Progress("/x", rows, rate=180.0, startup_s=5.0, eta_s=95.0, done=False, driver_alive=True)
    dashboard.StageGauges().show("smoke", p)
    tags = lambda stage: tuple(sorted({"experiment": "smoke", "stage": stage}.items()))  # noqa: E731
    assert fake_metrics["salas_stage_env_steps"].values[tags("search")] == 1200.0
    assert fake_metrics["salas_stage_env_steps_planned"].values[tags("target")] == 14500.0
    assert fake_metrics["salas_stage_eta_seconds"].values[tags("target")] == -1.0  # not known yet
    assert fake_metrics["salas_stage_state"].values[tags("search")] == dashboard.STATE_CODES["running"]
    assert fake_metrics["salas_experiment_eta_seconds"].values[(("experiment", "smoke"),)] == 95.0


def test_without_ray_nothing_is_exported_and_nothing_fails(monkeypatch):
    from salas_ray import live_gauges

    monkeypatch.setattr(live_gauges, "_job", lambda: None)  # no Ray (whatever other tests started)
    gauges = dashboard.TrialGauges("smoke", "search")
    gauges.on_trial_result(1, [], Trial({"seed": 0}), result(500, -1.0))
    assert gauges.handles() is None


def test_the_callback_pickles_and_its_gauges_outlive_their_trials(fake_metrics):
    """Ray drops a gauge series not set again within two export intervals: a finished trial's
    value is set again by live_gauges.refresh until the driver ends; a new Ray job starts afresh."""
    import pickle

    from salas_ray import live_gauges
    from salas_ray.search.gauges import SearchGauges

    gauges = pickle.loads(pickle.dumps(dashboard.TrialGauges("smoke", "target_native")))  # as Tune does
    gauges.on_trial_result(1, [], Trial({"seed": 1000}), result(500, -1.0))
    SearchGauges().show({"lo_dim": 1, "hi_dim": 4, "current_dim": -1, "steps_done": 2}, beta=-200.0,
                        t_native=float("inf"))
    steps = fake_metrics["salas_trial_env_steps"]
    assert steps.sets == 1 and fake_metrics["salas_search_t_native"].values[()] == -1.0
    assert live_gauges.refresh() == 2 + 6  # the trial's two series and the search's six
    assert steps.sets == 2 and list(steps.values.values()) == [500.0]
    live_gauges._job = lambda: "job-2"  # (monkeypatched back by the fixture)
    assert live_gauges.define("salas_trial_env_steps", "x", dashboard.TRIAL_TAGS)
    assert live_gauges.refresh() == 0  # the old job's values are not set in the new one


def test_a_trial_actor_says_which_trial_it_is():
    """The Actors page's Repr column (the actor's __repr__): stage folder, agent and seed."""
    from types import SimpleNamespace

    from salas_ray.trainables import KillSafeTD3, trial_words

    assert trial_words("search", "latent2_seed3") == "search latent2 seed3"
    assert trial_words("finetune_native", "finetune_native_from3_seed2000") == \
        "finetune_native finetune-native from 3 seed2000"
    assert trial_words("target_native_plus_mu", "native_plus_mu_seed1000") == "target_native_plus_mu native+mu seed1000"
    actor = KillSafeTD3.__new__(KillSafeTD3)
    actor._storage = SimpleNamespace(experiment_dir_name="target_latent1", trial_dir_name="latent1_seed1004")
    assert repr(actor) == "target_latent1 latent1 seed1004"


def test_the_shipped_grafana_dashboard_is_grafanas_dashboard_model():
    """Every field of grafana_dashboard.json survives a round trip through Grafana's own dashboard
    model (grafana-foundation-sdk, generated from Grafana's schema): no misspelt or unknown key,
    no value of the wrong kind; its queries use only the exported metric names."""
    sdk = pytest.importorskip("grafana_foundation_sdk.models.dashboard",
                              reason="grafana-foundation-sdk (Grafana's dashboard model) is not installed")
    import json
    import re

    from grafana_foundation_sdk.cog.encoder import JSONEncoder

    shipped = json.load(open(dashboard.GRAFANA_DASHBOARD))
    again = json.loads(json.dumps(sdk.Dashboard.from_json(shipped), cls=JSONEncoder))

    def kept(ours, theirs, where="dashboard"):
        if isinstance(ours, dict):
            assert isinstance(theirs, dict), where
            for key, value in ours.items():
                assert key in theirs, f"{where}.{key} is not in Grafana's dashboard model"
                kept(value, theirs[key], f"{where}.{key}")
        elif isinstance(ours, list):
            assert isinstance(theirs, list) and len(ours) == len(theirs), where
            for i, (a, b) in enumerate(zip(ours, theirs)):
                kept(a, b, f"{where}[{i}]")
        else:
            assert ours == theirs, f"{where}: {ours!r} became {theirs!r}"

    kept(shipped, again)
    exported = {f"ray_{spec[0]}" for family in (dashboard.TrialGauges, dashboard.StageGauges)
                for spec in family.SPECS.values()}
    from salas_ray.search.gauges import GAUGES

    exported |= {f"ray_{name}" for name, _ in GAUGES.values()}
    used = {m for panel in shipped["panels"] for t in panel["targets"] for m in re.findall(r"ray_salas_\w+", t["expr"])}
    assert used and used <= exported, used - exported
    assert {panel["id"] for panel in shipped["panels"]} == set(range(1, len(shipped["panels"]) + 1))


def test_salas_grafana_installs_the_dashboard_where_ray_provisions_grafana_from(tmp_path, monkeypatch, capsys):
    from salas_ray.cli import main

    assert main(["grafana"]) == 0 and capsys.readouterr().out.strip() == dashboard.GRAFANA_DASHBOARD
    assert main(["grafana", "--install", "--ray-temp-dir", str(tmp_path)]) == 2  # no Ray session there yet
    assert "start Ray first" in capsys.readouterr().err
    folder = tmp_path / "session_latest" / "metrics" / "grafana" / "dashboards"
    folder.mkdir(parents=True)
    assert main(["grafana", "--install", "--ray-temp-dir", str(tmp_path)]) == 0
    installed = folder / "salas_grafana_dashboard.json"
    assert installed.read_bytes() == open(dashboard.GRAFANA_DASHBOARD, "rb").read()
    monkeypatch.setenv("RAY_METRICS_GRAFANA_DASHBOARD_OUTPUT_DIR", str(tmp_path))  # Ray's own override
    assert dashboard.install_grafana_dashboard("/nonexistent") == str(tmp_path / "salas_grafana_dashboard.json")


def test_the_job_metadata_salas_run_prints_for_ray_job_submit_is_the_drivers(tmp_path, capsys):
    """`ray job submit --metadata-json "$(salas run CONFIG --job-metadata)"` gives a submitted run
    the metadata a driver started by `salas run` has: strings only (Ray's JobConfig wants them)."""
    import json

    from salas_ray.cli import main
    from salas_ray.pipeline import load_config

    assert main(["run", "smoke", "--storage-path", str(tmp_path), "--job-metadata", "budgets.target=500"]) == 0
    printed = json.loads(capsys.readouterr().out)
    exp = load_config("smoke", [f"storage_path={tmp_path}", "budgets.target=500"])
    assert printed == dashboard.job_metadata(exp) and printed["job_name"] == "salas run smoke"
    assert printed["salas_experiment_dir"] == str(tmp_path / "smoke") and all(isinstance(v, str) for v in printed.values())
    assert not (tmp_path / "smoke").exists()  # nothing ran, nothing was written
