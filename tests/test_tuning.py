"""`salas tune`: the tune: section's checks, the objective, the outputs, and one real tune end to end."""

import json
import os
import sys
import time
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import yaml

from salas_ray.pipeline.config import ConfigError, load_config
from salas_ray.hyperparams.objective import area, objective, seed_objectives
from salas_ray.hyperparams.outputs import BEST, RESULTS, HYPERPARAMS_DIR, best_config, best_row, results_table, write_best
from salas_ray.hyperparams.space import parse_space
from salas_ray.hyperparams.trainable import tuning_seeds

from tests.helpers import ROOT, run_in_repo

SMOKE = os.path.join(ROOT, "tune_configs", "tune_smoke.yaml")


def tune_config(tmp_path, space=None, **tune):
    """The tune_smoke config with its tune: section replaced (space) or changed (settings)."""
    data = yaml.safe_load(open(SMOKE))
    if space is not None:
        data["tune"]["space"] = space
    data["tune"].update(tune)
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def fails(tmp_path, *fragments, space=None, **tune):
    with pytest.raises(ConfigError) as err:
        load_config(tune_config(tmp_path, space, **tune))
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)
    return str(err.value)


# ---- the tune: section ---------------------------------------------------------------------

def test_configs_without_a_tune_section_are_unaffected():
    exp = load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"))
    assert exp.tune is None and exp.to_dict()["tune"] is None


def test_the_example_configs_load():
    exp = load_config(SMOKE)
    assert exp.tune.seeds == 2 and exp.tune.algorithm == "optuna"
    rt4 = load_config(os.path.join(ROOT, "tune_configs", "tune_reacher_tracker4.yaml"))
    assert rt4.tune.num_samples == 32 and rt4.tune.budget == 50000
    assert [p.key for p in parse_space(rt4.tune.space)][0] == "td3.training.actor_lr"


def test_space_parses_into_tune_domains(tmp_path):
    from ray.tune.search.sample import Categorical, Float, Integer

    space = {"td3.training.actor_lr": {"loguniform": ["1e-4", 3.0e-3]},  # YAML 1.1's string 1e-4 too
             "td3.training.policy_delay": {"randint": [1, 3]},
             "td3.hiddens": {"choice": [[64, 64], [32, 32]]}}
    params = {p.key: p for p in parse_space(load_config(tune_config(tmp_path, space)).tune.space)}
    lr, delay, hiddens = (params[k].domain() for k in space)
    assert isinstance(lr, Float) and (lr.lower, lr.upper) == (1e-4, 3e-3)
    assert isinstance(delay, Integer) and (delay.lower, delay.upper) == (1, 4)  # hi inclusive, as written
    assert isinstance(hiddens, Categorical)
    assert [params["td3.hiddens"].decode(c) for c in hiddens.categories] == [[64, 64], [32, 32]]


def test_a_nested_space_override_reads_as_dotted_keys():
    exp = load_config(SMOKE, ["tune.space.td3.training.gamma={choice: [0.95, 0.99]}"])
    assert "td3.training.gamma" in [p.key for p in parse_space(exp.tune.space)]


@pytest.mark.parametrize("key, fragments", [
    ("td3.training.actor_rl", ["tune.space.td3.training.actor_rl", "not a TD3Config.training() argument",
                               "did you mean 'actor_lr'"]),
    ("tdd3.training.actor_lr", ["unknown key", "'tdd3' is not a field of the experiment config", "'td3'"]),
    ("td3.hidens", ["td3 has no field 'hidens'", "did you mean 'hiddens'"]),
    ("evaluation.every", ["does not change how a tuned agent learns", "search td3.* keys"]),
    ("td3.training.bf16_matmul", ["is set by td3.precision"]),
])
def test_unknown_or_untunable_keys_are_refused(tmp_path, key, fragments):
    fails(tmp_path, *fragments, space={key: {"choice": [1, 2]}})


@pytest.mark.parametrize("spec, fragments", [
    ({"uniform": [0.02, 0.001]}, ["tune.space.td3.training.tau", "[0.02, 0.001] has lo >= hi", "lo < hi"]),
    ({"uniform": [0.01, 0.01]}, ["has lo >= hi"]),
    ({"loguniform": [0.0, 0.01]}, ["loguniform needs lo > 0", "use a positive lower bound"]),
    ({"loguniform": [-1.0, 0.01]}, ["loguniform needs lo > 0"]),
    ({"choice": [0.005]}, ["a choice needs at least two values", "set it in the config"]),
    ({"choice": [0.005, 0.005]}, ["repeat a value"]),
    ({"normal": [0, 1]}, ["expected one of {uniform: [lo, hi]}"]),
    ({"uniform": [0.001]}, ["uniform expects [lo, hi] (two numbers)"]),
])
def test_bad_ranges_are_refused(tmp_path, spec, fragments):
    fails(tmp_path, *fragments, space={"td3.training.tau": spec})


def test_values_must_fit_the_key(tmp_path):
    fails(tmp_path, "train_batch_size_per_learner takes integers", "randint",
          space={"td3.training.train_batch_size_per_learner": {"uniform": [32, 256]}})
    fails(tmp_path, "exploration_noise is not a number", "choice",
          space={"td3.training.exploration_noise": {"uniform": [0.1, 0.2]}})
    fails(tmp_path, "tune.space.td3.hiddens", "the value 64 gives an invalid config", "expected a list",
          space={"td3.hiddens": {"choice": [64, 128]}})
    fails(tmp_path, "randint expects integer bounds", space={"td3.training.policy_delay": {"randint": [1, 2.5]}})


def test_a_budget_at_or_below_the_warmup_is_refused(tmp_path):
    message = fails(tmp_path, "tune.budget", "300 env steps is not above the warm-up of 300", budget=300)
    assert "num_steps_sampled_before_learning_starts" in message
    # A searched warm-up counts at its largest value.
    fails(tmp_path, "not above the warm-up of 800", budget=700,
          space={"td3.training.num_steps_sampled_before_learning_starts": {"choice": [100, 800]}})
    fails(tmp_path, "tune.budget: 400 env steps is below one evaluation interval (evaluation.every=500)",
          budget=400)
    fails(tmp_path, "tune.budget: 1200 env steps is not a multiple of evaluation.every (500)", "it would train 1500",
          "make it 1500 or 1000", budget=1200)
    load_config(tune_config(tmp_path, budget=500))
    load_config(tune_config(tmp_path, budget=1500))


@pytest.mark.parametrize("setting, value, fragments", [
    ("algorithm", "hyperopt", ["tune.algorithm: unknown algorithm 'hyperopt'", "optuna, random, grid"]),
    ("scheduler", "pbt", ["tune.scheduler: unknown scheduler 'pbt'", "asha, none"]),
    ("objective", "mean_final", ["tune.objective: unknown objective 'mean_final'", "did you mean 'median_final'"]),
    ("seeds", 0, ["tune.seeds: must be >= 1"]),
    ("num_samples", 0, ["tune.num_samples: must be >= 1"]),
    ("latent_dim", 9, ["tune.latent_dim: 9 is not in 1..4"]),
])
def test_bad_settings_are_refused(tmp_path, setting, value, fragments):
    fails(tmp_path, *fragments, **{setting: value})


def test_grid_takes_choices_only(tmp_path):
    fails(tmp_path, "grid tries listed values only", "td3.training.actor_lr, td3.training.tau are ranges",
          algorithm="grid")
    load_config(tune_config(tmp_path, {"td3.training.tau": {"choice": [0.005, 0.01]}}, algorithm="grid"))


def test_missing_optuna_and_latent_spaces_fail_before_ray(tmp_path, monkeypatch):
    from salas_ray.hyperparams.run import latent_space, preflight

    exp = load_config(SMOKE, [f"storage_path={tmp_path}"])
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    with pytest.raises(ConfigError, match=r'pip install -e "\.\[tune\]"'):
        preflight(exp)
    preflight(load_config(SMOKE, ["tune.algorithm=random"]))  # random needs no optuna
    latent = load_config(SMOKE, [f"storage_path={tmp_path}", "tune.algorithm=random", "tune.latent_dim=2"])
    with pytest.raises(ConfigError, match="latent_spaces.npz does not exist.*--stage latent-spaces"):
        preflight(latent)
    os.makedirs(latent.experiment_dir)
    open(os.path.join(latent.experiment_dir, "latent_spaces.npz"), "w").close()
    preflight(latent)
    assert latent_space(latent) == {"path": os.path.join(latent.experiment_dir, "latent_spaces.npz"), "dim": 2,
                                    "kind": "latent"}
    assert latent_space(exp) is None  # latent_dim null: the native agent


def test_a_second_driver_on_the_experiment_is_refused(tmp_path, capsys):
    import subprocess

    from salas_ray.pipeline.lock import LOCK_FILE

    folder = tmp_path / "tune_smoke"
    folder.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from filelock import FileLock; "
                               f"lock = FileLock({str(folder / LOCK_FILE)!r}); lock.acquire(); print('held', flush=True); "
                               "time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert run_in_repo(["tune", "tune_configs/tune_smoke.yaml", "--storage-path", str(tmp_path)]) == 2
        assert "is in use by another" in capsys.readouterr().err
    finally:
        holder.kill()
        holder.wait()


def test_cli_refuses_bad_input_before_anything_starts(tmp_path, capsys):
    assert run_in_repo(["tune", "tune_configs/smoke.yaml", "--storage-path", str(tmp_path)]) == 2
    assert "no `tune:` section" in capsys.readouterr().err
    assert run_in_repo(["tune", "tune_configs/tune_smoke.yaml", "--storage-path", str(tmp_path),
                        "tune.space.td3.training.tau={uniform: [0.5, 0.1]}"]) == 2
    assert "has lo >= hi" in capsys.readouterr().err
    assert not os.listdir(tmp_path)  # nothing was written


# ---- objective -----------------------------------------------------------------------------

def test_the_objective_is_the_median_over_seeds():
    steps = [100, 200]
    returns = [[0.0, 1.0], [0.0, 2.0], [0.0, 9.0]]  # mean final 4, median final 2
    assert objective("median_final", steps, returns) == 2.0
    assert seed_objectives("median_final", steps, returns) == [1.0, 2.0, 9.0]


def test_median_auc_is_the_area_under_the_median_curve():
    steps = [0, 1, 2]
    returns = [[0.0, 10.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 10.0]]
    assert objective("median_auc", steps, returns) == 0.0  # the median curve is 0 everywhere
    assert seed_objectives("median_auc", steps, returns) == [5.0, 2.5, 2.5]  # (not their median)
    assert area([0, 10, 30], [0.0, 2.0, 2.0]) == pytest.approx((10 * 1 + 20 * 2) / 30)
    assert area([500], [-3.0]) == -3.0


def test_tuning_seeds_are_deterministic_and_apart_from_the_stages():
    assert tuning_seeds(0, 3) == tuning_seeds(0, 3) == [5000, 5001, 5002]
    assert tuning_seeds(7, 2) == [5007, 5008]


# ---- outputs -------------------------------------------------------------------------------

def _fake_results(exp, rows):
    """What a ResultGrid yields, per config: (params, env steps, per-seed objectives, error)."""
    out = []
    for i, (params, steps, per_seed, error) in enumerate(rows):
        metrics = {"env_steps": steps, "objective": float(np.median(per_seed)) if per_seed else None}
        metrics.update({f"objective_seed{j}": v for j, v in enumerate(per_seed)})
        out.append(SimpleNamespace(metrics=metrics if per_seed else {}, config=params, error=error,
                                   path=f"/x/config_{i}"))
    return out


def test_results_table_has_one_row_per_config_and_its_columns(tmp_path):
    exp = load_config(SMOKE)
    p = lambda lr, tau, b: {"td3.training.actor_lr": lr, "td3.training.tau": tau,  # noqa: E731
                            "td3.training.train_batch_size_per_learner": b}
    table = results_table(exp, _fake_results(exp, [
        (p(1e-3, 0.005, 32), 1500, [-5.0, -3.0], None),
        (p(2e-3, 0.01, 64), 500, [-9.0, -7.0], None),  # stopped by ASHA at its first rung
        (p(3e-3, 0.02, 64), None, [], RuntimeError("boom")),
    ]))
    assert list(table.columns) == ["config", "order", "td3.training.actor_lr", "td3.training.tau",
                                   "td3.training.train_batch_size_per_learner", "env_steps", "stopped_early",
                                   "objective_seed0", "objective_seed1", "objective", "error"]
    assert list(table["config"]) == ["config_0", "config_1", "config_2"]
    assert list(table["stopped_early"]) == [False, True, False] and list(table["error"]) == [False, False, True]
    assert table["objective"].iloc[0] == -4.0 and pd.isna(table["objective"].iloc[2])
    assert best_row(table, 1500)["config"] == "config_0"  # the errored config is no candidate


def test_the_best_config_ran_the_whole_budget():
    table = pd.DataFrame({"config": ["a", "b", "c"], "env_steps": [1500, 500, 1500],
                          "objective": [-10.0, -1.0, -5.0], "error": [False, False, False]})
    assert best_row(table, 1500)["config"] == "c"  # b is better but was stopped early
    assert best_row(table.iloc[[1]], 1500)["config"] == "b"  # none finished: the best of the rest


def test_best_config_yaml_round_trips_through_load_config(tmp_path):
    exp = load_config(tune_config(tmp_path, {"td3.training.actor_lr": {"loguniform": [1e-4, 3e-3]},
                                             "td3.hiddens": {"choice": [[64, 64], [32, 32]]}}))
    row = pd.Series({"config": "config_3", "objective": -42.0, "td3.training.actor_lr": 0.00123,
                     "td3.hiddens": "[32, 32]"})
    path = str(tmp_path / BEST)
    write_best(path, exp, row, 6)
    text = open(path).read()
    assert text.startswith("# Best of 6 configs") and "objective -42" in text
    best = yaml.safe_load(text)
    assert best == best_config(exp, row)
    assert best["td3"]["hiddens"] == [32, 32]
    assert best["td3"]["training"] == {**exp.td3.training, "actor_lr": 0.00123}  # the whole block
    # Ready to paste: overriding the config's td3 block with it gives the tuned agent.
    data = yaml.safe_load(open(SMOKE))
    data["td3"].update(best["td3"])
    pasted = tmp_path / "pasted.yaml"
    pasted.write_text(yaml.safe_dump(data))
    tuned = load_config(str(pasted))
    assert tuned.td3.training["actor_lr"] == 0.00123 and tuned.td3.hiddens == [32, 32]
    assert tuned.td3.training["replay_buffer_config"] == {"capacity": 20000}


def test_report_has_no_tuning_section_without_a_tune(tmp_path):
    from salas_ray.analysis import hyperparams as report_side
    from salas_ray.hyperparams import outputs

    assert report_side.tuning_lines(str(tmp_path)) == []
    for name in ("HYPERPARAMS_DIR", "RESULTS", "BEST", "FIGURE_PARAMS", "FIGURE_HISTORY"):
        assert getattr(report_side, name) == getattr(outputs, name), name  # the report reads what tune writes


# ---- end to end ----------------------------------------------------------------------------

E2E = ["tune.num_samples=4", "tune.seeds=2", "tune.budget=600", "evaluation.every=300",
       "td3.training.num_steps_sampled_before_learning_starts=200", "tune.algorithm=optuna", "tune.scheduler=asha"]


def _result_lines(run_dir):
    return {d: len(open(os.path.join(run_dir, d, "result.json")).readlines())
            for d in sorted(os.listdir(run_dir)) if d.startswith("config_")}


@pytest.mark.slow
def test_a_tiny_tune_end_to_end_then_resumes(tmp_path, ray_session):
    args = ["tune", "tune_configs/tune_smoke.yaml", "--storage-path", str(tmp_path), *E2E]
    start = time.time()
    assert run_in_repo(args) == 0
    print(f"tune: {time.time() - start:.0f} s")
    folder = os.path.join(str(tmp_path), "tune_smoke", HYPERPARAMS_DIR)
    table = pd.read_csv(os.path.join(folder, RESULTS))
    assert len(table) == 4 and table["config"].is_unique and not table["error"].any()
    assert table["objective"].notna().all()
    seeds = table[["objective_seed0", "objective_seed1"]].to_numpy()
    assert np.allclose(table["objective"], np.median(seeds, axis=1))
    assert (seeds[:, 0] != seeds[:, 1]).all()  # two different seeds per config
    assert len(table.drop_duplicates(subset=[c for c in table.columns if c.startswith("td3.")])) == 4
    full = table[table["env_steps"] >= 600]
    best = yaml.safe_load(open(os.path.join(folder, BEST)))
    winner = full.loc[full["objective"].idxmax()]
    assert best["td3"]["training"]["actor_lr"] == pytest.approx(winner["td3.training.actor_lr"])
    for figure in ("figures/objective_vs_params.png", "figures/history.png"):
        assert os.path.getsize(os.path.join(folder, figure)) > 1000
    run_dir = os.path.join(folder, "run")
    trial = os.path.join(run_dir, winner["config"])
    checkpoint = sorted(d for d in os.listdir(trial) if d.startswith("checkpoint_"))[-1]
    assert {"seed0", "seed1", "curves.json"} <= set(os.listdir(os.path.join(trial, checkpoint)))
    steps = json.load(open(os.path.join(trial, checkpoint, "curves.json")))["steps"]
    assert steps == [300, 600]

    before = _result_lines(run_dir)
    assert len(before) == 4
    assert run_in_repo(args) == 0  # the same command again: resumes a finished tune, so nothing runs
    assert _result_lines(run_dir) == before
    assert len(pd.read_csv(os.path.join(folder, RESULTS))) == 4

    from salas_ray.analysis.report import write_report

    report = open(write_report(os.path.join(str(tmp_path), "tune_smoke"), n_boot=50)).read()
    assert "## Tuning" in report and "4 configs tried" in report and "tune/figures/history.png" in report
