"""The physics table, its sampler, and bad-input errors of every env family."""

import math

import gymnasium as gym
import numpy as np
import pytest

import salas_ray.envs  # noqa: F401  (registers the envs)
from salas_ray.envs import (
    PHYSICS_PARAMS,
    PhysicsSampler,
    ReacherTrackerEnv,
    SalasAntEnv,
    SwimmerEnv,
    resolve_physics,
)


def test_table_matches_spec():
    table = {f: {p.name: (p.low, p.high, p.default) for p in ps}
             for f, ps in PHYSICS_PARAMS.items()}
    assert table == {
        "reacher_tracker": {"mass": (0.5, 2.0, 1.0), "damping": (1.0, 10.0, 1.0)},
        "swimmer": {"density": (2000.0, 6000.0, 4000.0), "damping": (1.0, 5.0, 1.0)},
        "ant": {"torso_mass": (0.5, 2.0, 1.0), "friction": (0.5, 1.5, 1.0),
                "slope": (-0.1, 0.1, 0.0), "gravity": (0.5, 2.0, 1.0)},
    }
    for ps in PHYSICS_PARAMS.values():
        for p in ps:
            assert p.low <= p.default <= p.high and p.description


def test_sampler_modes():
    rng = np.random.default_rng(0)
    assert PhysicsSampler("swimmer", "source").sample(rng) == {"density": 4000.0, "damping": 1.0}
    s = resolve_physics("swimmer", {"damping": 2})
    assert s.mode == "fixed"
    v = s.sample(rng)
    assert v == {"density": 4000.0, "damping": 2.0} and all(type(x) is float for x in v.values())
    t = resolve_physics("ant", "target")
    a, b = t.sample(np.random.default_rng(3)), t.sample(np.random.default_rng(3))
    assert a == b and a != t.sample(np.random.default_rng(4))
    assert resolve_physics("ant", t) is t
    with pytest.raises(ValueError, match="for 'ant'"):
        resolve_physics("swimmer", t)


@pytest.mark.parametrize("family,ctor", [
    ("reacher_tracker", lambda **kw: ReacherTrackerEnv(links=3, **kw)),
    ("swimmer", lambda **kw: SwimmerEnv(links=3, **kw)),
    ("ant", lambda **kw: SalasAntEnv(**kw)),
])
def test_bad_physics_input(family, ctor):
    names = ", ".join(p.name for p in PHYSICS_PARAMS[family])
    with pytest.raises(ValueError, match=rf"unknown physics parameter 'mas' for {family}; "
                                         rf"allowed: {names}"):
        ctor(physics={"mas": 1.0})
    with pytest.raises(ValueError, match=r"unknown physics mode 'targte'.*'source', 'target'"):
        ctor(physics="targte")
    with pytest.raises(ValueError, match="unknown physics mode 3"):
        ctor(physics=3)
    p = PHYSICS_PARAMS[family][0]
    bad = p.high + 1.0
    with pytest.raises(ValueError, match=rf"'{p.name}'={bad!r} .*outside.*\[{p.low}, {p.high}\]"):
        ctor(physics={p.name: bad})
    with pytest.raises(ValueError, match="outside"):
        ctor(physics={p.name: math.nan})
    with pytest.raises(ValueError, match="must be a number, got 'x'"):
        ctor(physics={p.name: "x"})
    # The boundary values themselves are allowed.
    ctor(physics={p.name: p.low})
    ctor(physics={p.name: p.high})


def test_bad_input_via_gym_make_and_reset_options():
    with pytest.raises(ValueError, match="unknown physics parameter 'mas' for reacher_tracker; "
                                         "allowed: mass, damping"):
        gym.make("salas/ReacherTracker20-v3", physics={"mas": 1.0})
    with pytest.raises(ValueError, match=r"'damping'=11\.0 .*\[1\.0, 10\.0\]"):
        gym.make("salas/ReacherTracker4-v3", physics={"damping": 11})
    env = gym.make("salas/Swimmer20-v3")
    with pytest.raises(ValueError, match="unknown physics parameter 'mass' for swimmer"):
        env.reset(seed=0, options={"physics": {"mass": 1.0}})


@pytest.mark.parametrize("k", [1, 0, -3, 2.5, "4", True])
def test_bad_links(k):
    with pytest.raises(ValueError, match=rf"links must be an integer >= 2, got {k!r}"):
        ReacherTrackerEnv(links=k)
    with pytest.raises(ValueError, match="links must be an integer >= 2"):
        SwimmerEnv(links=k)
    with pytest.raises(ValueError, match="links must be an integer >= 2"):
        gym.make("salas/ReacherTracker-v3", links=k)


def test_bad_obs_layout():
    with pytest.raises(ValueError, match="unknown obs_layout 'half'; allowed: paper, full"):
        ReacherTrackerEnv(links=3, obs_layout="half")
