"""Experiment configs: every shipped YAML loads; overrides; clear errors for bad input."""

import glob
import os

import pytest

from salas_ray.pipeline import ConfigError, load_config, parse_overrides

from tests.helpers import ROOT

CONFIGS = sorted(glob.glob(os.path.join(ROOT, "tune_configs", "*.yaml")))


def test_the_paper_configs_are_all_there():
    names = {os.path.basename(p) for p in CONFIGS}
    assert {"reacher_tracker20.yaml", "ant.yaml", "swimmer20.yaml", "reacher_tracker8.yaml",
            "reacher_tracker4.yaml", "smoke.yaml"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=os.path.basename)
def test_shipped_configs_load(path):
    config = load_config(path)
    assert config.name == os.path.splitext(os.path.basename(path))[0]


def test_defaults_are_the_papers(tmp_path):
    """SPEC section 8: unit latent box, fp32, exact resume, half the seeds to decide a dim."""
    config = load_config(_write(tmp_path, BASE))
    assert config.latent.scale == "unit"
    assert config.td3.precision == "fp32" and config.td3.exact_resume is True
    assert config.search.min_seeds is None  # the searcher's default: half the seeds, rounded up
    from salas_ray.pipeline.trials import td3_config

    td3 = td3_config(config)
    assert td3.bf16_matmul is False and td3.store_buffer_in_checkpoints is True
    assert td3_config(load_config(_write(tmp_path, BASE), ["td3.precision=bf16-auto"])).bf16_matmul == "auto"
    assert td3.matmul_kernels == "mkl"
    assert td3_config(load_config(_write(tmp_path, BASE), ["td3.kernels=onednn"])).matmul_kernels == "onednn"
    for path in CONFIGS:  # no shipped config opts out of the paper's numerics or latent box
        shipped = load_config(path)
        assert shipped.latent.scale == "unit" and shipped.td3.precision == "fp32", path


def test_paper_protocol_values():
    rt20 = load_config(os.path.join(ROOT, "tune_configs", "reacher_tracker20.yaml"))
    assert rt20.latent.dims == [3, 6, 9, 12, 15, 18, 20]
    assert (rt20.evaluation.every, rt20.evaluation.episodes) == (10_000, 100)
    assert (rt20.seeds.source, rt20.seeds.target) == (10, 20)
    assert rt20.budgets.native_source == 2_000_000 and isinstance(rt20.budgets.native_source, int)
    rt4 = load_config(os.path.join(ROOT, "tune_configs", "reacher_tracker4.yaml"))
    assert rt4.budgets.native_source == 200_000 and rt4.budgets.latent_source == 100_000
    swim = load_config(os.path.join(ROOT, "tune_configs", "swimmer20.yaml"))
    assert swim.latent.dims == [10, 12, 14, 16, 18] and swim.td3.preset == "swimmer"


def _write(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    return str(path)


BASE = "name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: [1, 2]}\n"


@pytest.mark.parametrize("overrides, stages, message", [
    (["budgets.target=25000"], None, r"^budgets.target: 25,000 is not a multiple of evaluation.every \(10,000\): .* so "
                                     r"it would train 30,000; make it 30,000 or 20,000 \(or change evaluation.every\)$"),
    (["evaluation.every=3000"], None, r"^budgets.native_source: 2,000,000 is not a multiple of evaluation.every \(3,000\)"),
    (["budgets.finetune=500"], ["target"], r"^budgets.finetune: 500 is not .* make it 10,000 \(or"),
    (["budgets.latent_source=15000"], ["search"], r"^budgets.latent_source: 15,000"),
])
def test_a_budget_off_the_evaluation_cadence_is_refused_before_its_stage_runs(tmp_path, overrides, stages, message):
    from salas_ray.pipeline import stage_table

    config = load_config(_write(tmp_path, BASE), overrides)  # a config `salas tune` may use as it is
    with pytest.raises(ConfigError, match=message):
        stage_table.check_budgets(config, stages)


def test_a_budget_is_checked_only_where_its_trials_run(tmp_path):
    from salas_ray.pipeline import stage_table

    config = load_config(_write(tmp_path, BASE), ["budgets.target=25000", "budgets.finetune=500"])
    stage_table.check_budgets(config, ["threshold"])  # no target trial: no complaint
    no_finetune = load_config(_write(tmp_path, BASE), ["target.finetune=false", "budgets.finetune=500"])
    stage_table.check_budgets(no_finetune, ["target"])


def test_salas_run_and_plan_refuse_such_a_budget_before_ray_starts(tmp_path, capsys):
    import ray

    from salas_ray.cli import main

    ray_was_up = ray.is_initialized()  # the suite's own Ray may be up already
    for command in (["run", "--storage-path", str(tmp_path)], ["plan", "--steps-per-second", "100",
                                                                 "--rollout-steps-per-second", "100",
                                                                 "--startup-cpu-s", "1"]):
        assert main([command[0], _write(tmp_path, BASE), *command[1:], "budgets.target=25000"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("salas: budgets.target: 25,000 is not a multiple") and err.count("\n") == 1, err
    assert ray.is_initialized() == ray_was_up and not (tmp_path / "t").exists()  # nothing started, nothing written


def test_dotted_overrides_are_parsed_as_yaml(tmp_path):
    config = load_config(_write(tmp_path, BASE),
                         ["search.early_stop=false", "budgets.target=5e4", "latent.dims=[1, 3]", "name=other"])
    assert config.search.early_stop is False
    assert config.budgets.target == 50_000
    assert config.latent.dims == [1, 3]
    assert config.name == "other"
    assert parse_overrides(["a.b.c=1"]) == {"a": {"b": {"c": 1}}}


@pytest.mark.parametrize("text, overrides, message", [
    (BASE + "serch: {early_stop: true}\n", [], r"serch: unknown key \(did you mean 'search'\?\)"),
    (BASE, ["search.erly_stop=false"], r"search.erly_stop: unknown key \(did you mean 'early_stop'\?\)"),
    ("name: t\nenv: salas/Reacher-v9\n", [], r"env: unknown env 'salas/Reacher-v9'.*salas/ReacherTracker4-v3"),
    ("name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: [2, 2, 3]}\n", [], "K must be strictly increasing"),
    ("name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: []}\n", [], "K is empty"),
    ("name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: [1, 5]}\n", [], "latent.dims: latent dim 5 is above the env's native action dim 4"),
    (BASE, ["budgets.target=-10"], r"budgets.target: must be >= 1, got -10"),
    (BASE, ["seeds.source=two"], r"seeds.source: expected an integer, got 'two'"),
    (BASE, ["td3.training.actor_learning_rate=0.1"], r"td3.training.actor_learning_rate: not a TD3Config.training\(\) argument"),
    (BASE, ["td3.preset=humanoid"], "unknown TD3 preset 'humanoid'"),
    (BASE, ["stages=[native-source, serach]"], r"unknown stage 'serach' \(did you mean 'search'\?\)"),
    ("env: salas/ReacherTracker4-v3\n", [], "missing required key"),
    (BASE, ["budgets.target"], "expected key=value"),
    (BASE, ["storage_path=s3://bucket/salas"], "is a URI; the pipeline's own artifacts need a file system path"),
    (BASE, ["sweeps.points=1"], r"sweeps.points: must be >= 2"),
    (BASE, ["target.extra_latent_dims=[2, 9]"], r"target.extra_latent_dims: latent dim 9 is above the env's native action dim 4"),
    (BASE, ["td3.precision=fp16"], r"td3.precision: must be one of fp32, bf16, bf16-auto, got 'fp16'"),
    (BASE, ["td3.training.bf16_matmul=auto"], r"td3.training.bf16_matmul: is set by td3.precision"),
    (BASE, ["td3.kernels=blas"], r"td3.kernels: must be one of mkl, onednn, got 'blas'"),
    (BASE, ["td3.training.matmul_kernels=onednn"], r"td3.training.matmul_kernels: is set by td3.kernels"),
    (BASE, ["td3.training.store_buffer_in_checkpoints=false"], r"is set by td3.exact_resume"),
    (BASE, ["search.min_seeds=0"], r"search.min_seeds: min_seeds must be in 1..seeds.source \(10\), got 0"),
    (BASE, ["evaluation.lockstep=fast"], r"evaluation.lockstep: must be one of exact, batched, sequential, got 'fast'"),
    (BASE, ["evaluation.lockstep=off"], r"evaluation.lockstep: expected a string, got False"),  # YAML's boolean
])
def test_bad_configs_fail_with_a_message_that_names_the_problem(tmp_path, text, overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_write(tmp_path, text), overrides)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(str(tmp_path / "nope.yaml"))


def test_a_folder_frozen_before_a_new_field_existed_still_resumes(tmp_path):
    import yaml

    from salas_ray.pipeline.runner import freeze_config

    path = tmp_path / "cfg.yaml"
    path.write_text(BASE + f"storage_path: {tmp_path}\n")
    exp = load_config(str(path))
    frozen = freeze_config(exp)
    old = yaml.safe_load(open(frozen))
    del old["target"]["extra_latent_dims"]  # as written by a version without the field
    yaml.safe_dump(old, open(frozen, "w"), sort_keys=False)
    assert freeze_config(exp) == frozen  # the default counts as unchanged
    with pytest.raises(ConfigError, match="differs in: target"):
        freeze_config(load_config(str(path), ["target.extra_latent_dims=[1]"]))


def test_a_folder_that_ran_mkl_s_generic_kernels_resumes_only_with_them(tmp_path):
    """resources.mkl_kernels became on by default: a folder made with it off, or before the field
    existed (off then), is refused with the field and the override that resumes it."""
    import yaml

    from salas_ray.pipeline.runner import freeze_config

    path = tmp_path / "cfg.yaml"
    path.write_text(BASE + f"storage_path: {tmp_path}\n")
    frozen = freeze_config(load_config(str(path), ["resources.mkl_kernels=false"]))
    for before_the_field in (False, True):
        if before_the_field:
            old = yaml.safe_load(open(frozen))
            del old["resources"]["mkl_kernels"]  # as written by a version without the field
            yaml.safe_dump(old, open(frozen, "w"), sort_keys=False)
        with pytest.raises(ConfigError, match=r"differs in: resources: resources\.mkl_kernels \(folder False, now "
                                              r"True\).*pass resources\.mkl_kernels=false to resume"):
            freeze_config(load_config(str(path)))
        assert freeze_config(load_config(str(path), ["resources.mkl_kernels=false"])) == frozen


def test_a_moved_or_renamed_folder_is_the_same_experiment(tmp_path):
    """storage_path and name say where a folder is, not what it holds: a moved folder resumes."""
    from salas_ray.pipeline.runner import freeze_config

    path = tmp_path / "cfg.yaml"
    path.write_text(BASE + f"storage_path: {tmp_path / 'old'}\n")
    frozen = freeze_config(load_config(str(path)))
    os.rename(tmp_path / "old", tmp_path / "new")
    moved = load_config(str(path), [f"storage_path={tmp_path / 'new'}"])
    assert freeze_config(moved) == os.path.join(str(tmp_path / "new"), "t", "config.yaml") != frozen
    with pytest.raises(ConfigError, match="differs in: seeds"):
        freeze_config(load_config(str(path), [f"storage_path={tmp_path / 'new'}", "seeds.source=3"]))


def test_hindsight_is_one_switch_that_trains_every_dim_everywhere(tmp_path):
    """target.hindsight: the search measures every dim to the full budget (exhaustive, no early
    stop, as the frozen config shows) and the target stage trains every dim of K beside k~*."""
    from salas_ray.pipeline.plan import stage_costs

    base = BASE.replace("[1, 2]", "[1, 2, 3]") + "target: {extra_latent_dims: [4]}\n"
    plain = load_config(_write(tmp_path, base))
    assert (plain.search.mode, plain.search.early_stop) == ("binary", True)
    assert plain.target_latent_dims(k_star=1) == [4] and plain.target_latent_dims(k_star=4) == []
    config = load_config(_write(tmp_path, base), ["target.hindsight=true"])
    assert (config.search.mode, config.search.early_stop) == ("exhaustive", False)
    assert config.to_dict()["search"]["mode"] == "exhaustive"  # what freeze_config writes
    assert config.target_latent_dims(k_star=2) == [1, 3, 4]
    assert config.target_latent_dims(k_star=None) == [1, 2, 3, 4]
    agents = lambda exp: next(c for c in stage_costs(exp) if c.stage == "target").what  # noqa: E731
    assert agents(plain).startswith("4 agents")  # native, native + mu, k~*, latent-4
    assert agents(config).startswith("6 agents")  # native, native + mu, latent-1..4
    search = lambda exp: next(c for c in stage_costs(exp) if c.stage == "search")  # noqa: E731
    assert search(config).train_expected == search(config).train_upper == 3 * 10 * config.budgets.latent_source


@pytest.mark.parametrize("override", ["search.mode=binary", "search.early_stop=true"])
def test_hindsight_refuses_a_search_that_would_not_measure_every_dim(tmp_path, override):
    with pytest.raises(ConfigError, match=r"contradicts target.hindsight: true"):
        load_config(_write(tmp_path, BASE), ["target.hindsight=true", override])
    assert load_config(_write(tmp_path, BASE), ["target.hindsight=true", "search.mode=exhaustive"]).search.early_stop is False
