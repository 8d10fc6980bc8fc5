"""salas_ray.layout: names written and read back the same way, seeds that never collide."""

import pytest

from salas_ray import layout
from salas_ray.layout import TrialName, agent_dim, agent_of_prefix, agent_order, parse_trial_name


@pytest.mark.parametrize("trial,agent,seed,source", [
    (TrialName("native", 3), "native", 3, None),
    (TrialName("latent12", 0), "latent12", 0, None),
    (TrialName("native+mu", 1001), "native+mu", 1001, None),
    (TrialName("finetune-native", 2000, "3"), "finetune-native", 2000, "3"),
    (TrialName("finetune-latent3", 2001, "0"), "finetune-latent3", 2001, "0"),
])
def test_trial_names_round_trip(trial, agent, seed, source):
    name = str(trial)
    assert name == name.replace("+", "").replace("-", "")  # folder names are identifiers
    parsed = parse_trial_name(name)
    assert (parsed.agent, parsed.seed, parsed.source) == (agent, seed, source)
    assert parse_trial_name(name + "_a1b2c") == parsed  # Tune's trial names add the trial id


def test_the_spellings_the_stages_write():
    assert str(TrialName("native+mu", 1000)) == "native_plus_mu_seed1000"
    assert str(TrialName("finetune-latent3", 2000, "5")) == "finetune_latent3_from5_seed2000"
    assert parse_trial_name("experiment_state-2026.json") is None and parse_trial_name("native") is None


@pytest.mark.parametrize("name,label", [("native_plus_mu", "native+mu"), ("native+mu", "native+mu"),
                                        ("finetune_latent3", "finetune-latent3"), ("finetune-native", "finetune-native"),
                                        ("latent4", "latent4")])
def test_one_spelling_per_agent(name, label):
    assert agent_of_prefix(name) == label and agent_of_prefix(label) == label


@pytest.mark.parametrize("agent,dim", [("native", None), ("latent12", 12), ("native+mu", None),
                                       ("finetune-native", None), ("finetune-latent3", 3)])
def test_agent_dim(agent, dim):
    assert agent_dim(agent) == dim


def test_agent_order():
    agents = ["finetune-latent3", "native+mu", "latent12", "native", "latent3", "finetune-native"]
    assert agent_order(agents) == ["native", "latent3", "latent12", "native+mu", "finetune-native",
                                   "finetune-latent3"]


def test_the_agent_of_a_trial_config():
    assert layout.agent_of({"action_map": None}) == "native"
    assert layout.agent_of({"action_map": layout.latent_action_map("x.npz", 3)}) == "latent3"
    assert layout.agent_of({"action_map": layout.latent_action_map("x.npz", kind="native_plus_mu")}) == "native+mu"
    assert layout.latent_of({"action_map": layout.latent_action_map("x.npz", 3)}) == {"path": "x.npz", "kind": "latent",
                                                                                      "dim": 3}


def test_the_latent_map_class_is_the_connector():
    from salas_ray.latent.connector import LatentToNativeActions

    assert layout.LATENT_MAP_CLASS == f"{LatentToNativeActions.__module__}.{LatentToNativeActions.__name__}"


def test_seed_streams_never_meet():
    counts = {"source": 1000, "target": 1000, "finetune": 1000, "sweep_episodes": 1000, "tuning": 1000,
              "tuning_check": 1000, "random_baseline_episodes": 5000}
    assert set(counts) == set(layout.SEED_OFFSETS)
    streams = [set(layout.seeds(7, stream, n)) for stream, n in counts.items()]
    assert sum(map(len, streams)) == len(set().union(*streams))
    assert layout.seeds(7, "target", 2) == [1007, 1008]
    with pytest.raises(ValueError, match=r"seeds.source=1001: at most 1000"):
        layout.seeds(0, "source", 1001)


def test_a_config_with_too_many_seeds_is_refused(tmp_path):
    from salas_ray.pipeline import ConfigError, load_config

    path = tmp_path / "exp.yaml"
    path.write_text("name: t\nenv: salas/ReacherTracker4-v3\nlatent: {dims: [1, 2]}\n")
    with pytest.raises(ConfigError, match=r"seeds.target: seeds.target=1500: at most 1000"):
        load_config(str(path), ["seeds.target=1500"])
