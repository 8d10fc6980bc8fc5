"""Physics tables on any Gymnasium MuJoCo env: semantics, every bad-table error, the pipeline."""

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import salas_ray.envs  # noqa: F401
from salas_ray.envs.physics_table import PhysicsRandomization, PhysicsTableError, make_env
from salas_ray.pipeline import ConfigError, load_config

from tests.helpers import ROOT, run_in_repo

HOPPER = {
    "torso_mass": {"field": "body_mass", "names": ["torso"], "range": [0.5, 2.0], "mode": "scale"},
    "friction": {"field": "geom_friction", "names": "all", "range": [0.5, 1.5], "mode": "scale"},
    "gravity": {"field": "opt.gravity", "range": [0.5, 2.0], "mode": "scale"},
    "damping": {"field": "dof_damping", "names": ["thigh_joint"], "range": [0.5, 5.0], "mode": "absolute",
                "default": 1.0},
    "gear": {"field": "actuator_gear", "names": "all", "range": [0.8, 1.2]},
    "timestep": {"field": "opt.timestep", "range": [0.5, 1.5]},
}


def _model(env):
    return env.unwrapped.model


def test_target_draws_are_in_bounds_relative_to_nominal_and_never_compound():
    nominal = _model(gym.make("Hopper-v5"))
    env = make_env("Hopper-v5", {"physics": "target", "physics_table": HOPPER})
    assert isinstance(env, PhysicsRandomization)
    torso, thigh_dof = 1, 3
    for i in range(30):
        _, info = env.reset(seed=i) if i % 2 else env.reset()
        v, m = info["physics"], _model(env)
        for name, spec in HOPPER.items():
            assert spec["range"][0] <= v[name] <= spec["range"][1], name
        # Each value applied to the nominal model, whatever came before.
        assert m.body_mass[torso] == pytest.approx(nominal.body_mass[torso] * v["torso_mass"], rel=1e-12)
        np.testing.assert_allclose(m.body_inertia[torso], nominal.body_inertia[torso] * v["torso_mass"], rtol=1e-12)
        np.testing.assert_allclose(m.body_mass[2:], nominal.body_mass[2:], rtol=0)  # other bodies untouched
        np.testing.assert_allclose(m.geom_friction, nominal.geom_friction * v["friction"], rtol=1e-12)
        np.testing.assert_allclose(m.opt.gravity, nominal.opt.gravity * v["gravity"], rtol=1e-12)
        assert m.dof_damping[thigh_dof] == v["damping"] and m.dof_damping[4] == nominal.dof_damping[4]
        np.testing.assert_allclose(m.actuator_gear[:, 0], nominal.actuator_gear[:, 0] * v["gear"], rtol=1e-12)
        assert m.opt.timestep == pytest.approx(nominal.opt.timestep * v["timestep"], rel=1e-12)
    source = make_env("Hopper-v5", {"physics": "source", "physics_table": HOPPER})
    _, info = source.reset(seed=0)
    assert info["physics"] == {"torso_mass": 1.0, "friction": 1.0, "gravity": 1.0, "damping": 1.0, "gear": 1.0,
                               "timestep": 1.0}
    np.testing.assert_array_equal(_model(source).body_mass, nominal.body_mass)


def test_draws_are_reproducible_from_the_env_seed_and_fixed_values_hold():
    a = make_env("Hopper-v5", {"physics": "target", "physics_table": HOPPER})
    b = make_env("Hopper-v5", {"physics": "target", "physics_table": HOPPER})
    draws_a = [a.reset(seed=7)[1]["physics"]] + [a.reset()[1]["physics"] for _ in range(3)]
    draws_b = [b.reset(seed=7)[1]["physics"]] + [b.reset()[1]["physics"] for _ in range(3)]
    assert draws_a == draws_b and draws_a[0] != draws_a[1]
    assert a.reset(seed=8)[1]["physics"] != draws_a[0]
    fixed = make_env("Hopper-v5", {"physics": {"gravity": 2.0}, "physics_table": HOPPER})
    for _ in range(3):
        assert fixed.reset()[1]["physics"]["gravity"] == 2.0 and fixed.reset()[1]["physics"]["friction"] == 1.0
    with pytest.raises(ValueError, match=r"'gravity'=3.0 .* outside its bounds; allowed: \[0.5, 2.0\]"):
        make_env("Hopper-v5", {"physics": {"gravity": 3.0}, "physics_table": HOPPER})


@pytest.mark.parametrize("table, message", [
    ({"x": {"field": "body_mas", "range": [1, 2]}}, r"physics.x.field: unknown field 'body_mas'; allowed: body_mass"),
    ({"x": {"field": "body_mass", "names": ["torsoo"], "range": [0.5, 2]}},
     r"physics.x.names: no body 'torsoo' in this model; its bodies: world, torso, thigh, leg, foot"),
    ({"x": {"field": "dof_damping", "names": ["knee"], "range": [0.5, 2]}}, r"its joints: rootx, rootz, rooty"),
    ({"x": {"field": "body_mass", "range": [0, 2]}}, r"physics.x.range: .* MuJoCo needs body_mass > 0"),
    ({"x": {"field": "opt.timestep", "range": [-1, 2]}}, r"MuJoCo needs opt.timestep > 0"),
    ({"x": {"field": "dof_damping", "range": [-1, 2], "mode": "absolute", "default": 1}}, r"dof_damping >= 0"),
    ({"x": {"field": "opt.gravity", "names": ["torso"], "range": [1, 2]}}, r"opt.gravity is one value .* no names"),
    ({"x": {"field": "opt.gravity", "range": [2, 1]}}, r"physics.x.range: low must be below high"),
    ({"x": {"field": "opt.gravity", "range": [1]}}, r"physics.x.range: expected \[low, high\]"),
    ({"x": {"field": "opt.gravity", "range": [0.5, 2], "mode": "multiply"}}, r"physics.x.mode: must be scale or"),
    ({"x": {"field": "opt.gravity", "range": [0.5, 2], "rnage": 1}}, r"physics.x: unknown key\(s\) \['rnage'\]"),
    ({"x": {"field": "opt.gravity", "range": [0.5, 0.9]}}, r"physics.x.default: 1.0 is outside range"),
    ({"x": {"field": "dof_damping", "range": [0.5, 2], "mode": "absolute"}}, r"physics.x.default: the nominal"),
])
def test_bad_tables_name_the_key_and_the_fix(table, message):
    with pytest.raises(PhysicsTableError, match=message):
        make_env("Hopper-v5", {"physics_table": table})


def test_an_empty_table_is_refused():
    from salas_ray.envs.physics_table import parse_table

    with pytest.raises(PhysicsTableError, match="physics: the table is empty"):
        parse_table({}, gym.make("Hopper-v5"))


def test_a_table_needs_a_mujoco_env_and_target_physics_needs_a_table():
    with pytest.raises(PhysicsTableError, match="Pendulum-v1 is not a MuJoCo env"):
        make_env("Pendulum-v1", {"physics_table": HOPPER})
    with pytest.raises(PhysicsTableError, match="Hopper-v5 has no physics table"):
        make_env("Hopper-v5", {"physics": "target"})


def _write(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    return str(path)


def test_config_checks_the_table_at_load(tmp_path):
    base = "name: t\nenv: Hopper-v5\nlatent: {dims: [1, 2]}\n"
    with pytest.raises(ConfigError, match=r"physics.m.names: no body 'chest'.*its bodies: world, torso"):
        load_config(_write(tmp_path, base + "physics: {m: {field: body_mass, names: [chest], range: [0.5, 2]}}\n"))
    with pytest.raises(ConfigError, match="salas/ReacherTracker4-v3 has its own physics table"):
        load_config(_write(tmp_path, "name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: [1]}\n"
                                     "physics: {m: {field: body_mass, range: [0.5, 2]}}\n"))
    config = load_config(_write(tmp_path, base))
    assert config.td3.preset is None  # auto -> the reference TD3 defaults, named in the frozen config
    assert load_config(os.path.join(ROOT, "tune_configs", "reacher_tracker4.yaml")).td3.preset == "reacher_tracker"


def test_an_env_without_a_table_stops_cleanly_before_the_target_stage(tmp_path, capsys):
    from salas_ray.pipeline import stages

    exp = load_config(_write(tmp_path, f"name: t\nenv: Hopper-v5\nstorage_path: {tmp_path}\nlatent: {{dims: [1, 2]}}\n"))
    with pytest.raises(stages.StageFailed, match=r"Hopper-v5 has no physics table.*run the source stages only"):
        stages.target(exp, native_source=[], latent_spaces="", search={})
    with pytest.raises(stages.StageFailed, match="no physics table"):
        stages.sweeps(exp, target={})
    assert not os.path.exists(os.path.join(exp.experiment_dir, "target_native"))


def test_the_shipped_reacher_v5_table_draws_every_parameter_in_range_from_the_seed():
    """The Reacher-v5 config's table, as its target stage builds the env (the pipeline's run on a
    table below is Hopper's: the code path is the same, the table is what differs)."""
    exp = load_config(os.path.join(ROOT, "tune_configs", "smoke_reacher_v5.yaml"))
    nominal = _model(gym.make("Reacher-v5"))
    env = make_env("Reacher-v5", {"physics": "target", "physics_table": exp.physics})
    draws = [env.reset(seed=3)[1]["physics"]] + [env.reset()[1]["physics"] for _ in range(5)]
    assert draws[0] == make_env("Reacher-v5", {"physics": "target", "physics_table": exp.physics}).reset(seed=3)[1]["physics"]
    for name, spec in exp.physics.items():
        values = [d[name] for d in draws]
        assert all(spec["range"][0] <= v <= spec["range"][1] for v in values) and len(set(values)) == len(values), name
    m, last = _model(env), draws[-1]
    body0, body1 = (gym.make("Reacher-v5").unwrapped.model.body(n).id for n in ("body0", "body1"))
    np.testing.assert_allclose(m.body_mass[[body0, body1]], nominal.body_mass[[body0, body1]] * last["arm_mass"], rtol=1e-12)
    np.testing.assert_allclose(m.actuator_gear[:, 0], nominal.actuator_gear[:, 0] * last["gear"], rtol=1e-12)
    np.testing.assert_allclose(m.dof_damping[:2], last["damping"], rtol=0)


@pytest.mark.slow
@pytest.mark.parametrize("config", ["smoke_hopper_v5.yaml"])
def test_the_pipeline_runs_on_gymnasium_envs_with_a_table(tmp_path, ray_session, config):
    import pandas as pd
    import yaml

    overrides = ["budgets.native_source=1000", "budgets.latent_source=500", "budgets.target=500",
                 "budgets.finetune=500", "evaluation.every=250", "random_baseline_episodes=2",
                 "latent.dataset_episodes=1", "sweeps.episodes=1",
                 "td3.training.num_steps_sampled_before_learning_starts=100",
                 # The target stage's baselines are env-agnostic (the smoke run on RT4 covers them):
                 # here its native and latent agents are what trains on the table's physics.
                 "target.native_plus_mu=false", "target.finetune=false"]
    assert run_in_repo(["run", f"tune_configs/{config}", "--storage-path", str(tmp_path), *overrides]) == 0
    exp = os.path.join(str(tmp_path), config.removesuffix(".yaml"))
    frozen = yaml.safe_load(open(os.path.join(exp, "config.yaml")))
    table = frozen["physics"]
    assert frozen["td3"]["preset"] is None
    # Target trials train on drawn physics and report it.
    trial = sorted(d for d in os.listdir(os.path.join(exp, "target_native")) if d.startswith("native_seed"))[0]
    rows = [json.loads(line) for line in open(os.path.join(exp, "target_native", trial, "result.json"))]
    drawn = rows[-1]["env_runners"]["physics"]
    assert set(drawn) == set(table)
    for name, spec in table.items():
        assert spec["range"][0] <= drawn[name] <= spec["range"][1] and drawn[name] != 1.0
    # Sweeps cover every declared parameter at both bounds, the others at their defaults.
    sweeps = pd.read_csv(os.path.join(exp, "sweeps.csv"))
    assert set(sweeps["param"]) == set(table)
    for name, spec in table.items():
        part = sweeps[sweeps["param"] == name]
        assert sorted(set(part["value"])) == [float(v) for v in spec["range"]]
        np.testing.assert_allclose(part[f"physics.{name}"], part["value"])
    assert os.path.isfile(os.path.join(exp, "report.md"))
