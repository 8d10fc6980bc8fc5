"""Registration of the SALAS envs with Gymnasium and with Ray Tune's env registry.

Every env id is registered twice under the same name:

* Gymnasium: ``gym.make("salas/ReacherTracker20-v3", physics="target")`` (TimeLimit from
  ``max_episode_steps``).
* Ray: ``register_env("salas/ReacherTracker20-v3", creator)``, where ``creator(env_config)``
  builds the same env from an ``env_config`` dict whose keys are the gym kwargs
  (e.g. ``{"physics": "target", "links": 4}``) and wraps it in the same TimeLimit.

How RLlib resolves the name (``SingleAgentEnvRunner.make_env``, Ray 2.60): if the string is
in Ray's registry (it is, once ``salas_ray`` is imported), the Ray creator is used, called
with the runner's ``EnvContext`` (one for all sub-envs; its ``num_envs`` key, added by the
vector entry point, is dropped); otherwise the string is treated as a gym id and
``gym.make_vec(id, **env_config)`` passes ``env_config`` as gym kwargs. Both give the same
env. Sub-envs draw their physics from their own ``np_random`` (seeded per sub-env by RLlib),
never from the shared context.

Creators are ``functools.partial`` objects of a module-level function holding the full recipe
(entry point, default kwargs, episode length), so they pickle by reference and work in Ray
workers even for ids registered on demand (``reacher_tracker_id(7)``).

Registering is idempotent: a second ``register_envs()`` (or import) changes nothing and warns
nothing. RLlib itself is not: ``SingleAgentEnvRunner.make_env`` re-registers its fixed Gymnasium
id ``rllib-single-agent-env-v0`` for every env runner it builds (a trial's training and evaluation
runners, in one process), and Gymnasium warns "Overriding environment ... already in registry"
each time after the first. That override is RLlib's intended bookkeeping, not a user's clash, so
`quiet_rllib_reregistration` silences exactly that message (any other id's override still warns);
importing this module installs it, in the driver and in every Ray worker that unpickles a creator.
"""

from __future__ import annotations

import functools
import re
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from salas_ray.envs.ant import MAX_EPISODE_STEPS as ANT_STEPS
from salas_ray.envs.reacher_tracker import check_links, default_horizon
from salas_ray.envs.swimmer import MAX_EPISODE_STEPS as SWIMMER_STEPS

NAMESPACE = "salas"
_REACHER_ENTRY = "salas_ray.envs.reacher_tracker:ReacherTrackerEnv"
_SWIMMER_ENTRY = "salas_ray.envs.swimmer:SwimmerEnv"
_ANT_ENTRY = "salas_ray.envs.ant:SalasAntEnv"
REACHER_TRACKER_FACTORY_ID = "salas/ReacherTracker-v3"
SWIMMER_FACTORY_ID = "salas/Swimmer-v3"
ANT_ID = "salas/Ant-v5"

# Keys RLlib may add to an env_config that are not env kwargs.
_RLLIB_KEYS = frozenset({"num_envs"})
# The ids RLlib's env runners register anew for each runner (single- and multi-agent).
RLLIB_RUNNER_ENV_IDS = ("rllib-single-agent-env-v0", "rllib-multi-agent-env-v0")


def quiet_rllib_reregistration() -> None:
    """Ignore Gymnasium's override warning for RLlib's per-runner ids only (see the module doc)."""
    ids = "|".join(re.escape(env_id) for env_id in RLLIB_RUNNER_ENV_IDS)
    warnings.filterwarnings("ignore", message=rf".*Overriding environment ({ids}) already in registry",
                            category=UserWarning)


quiet_rllib_reregistration()


def make_from_config(
    entry_point: str,
    default_kwargs: Mapping[str, Any],
    max_episode_steps: int | None,
    env_config: Mapping[str, Any] | None = None,
) -> gym.Env:
    """Build one env from ``env_config`` (gym kwargs; ``max_episode_steps`` allowed)."""
    kwargs = dict(default_kwargs)
    kwargs.update({k: v for k, v in dict(env_config or {}).items() if k not in _RLLIB_KEYS})
    steps = kwargs.pop("max_episode_steps", max_episode_steps)
    env = load_env_creator(entry_point)(**kwargs)
    if steps is not None:
        env = gym.wrappers.TimeLimit(env, steps)
    return env


def _recipes() -> dict[str, tuple[str, dict[str, Any], int | None]]:
    """The fixed ids: id -> (entry point, kwargs, max_episode_steps)."""
    recipes: dict[str, tuple[str, dict[str, Any], int | None]] = {}
    for k in (20, 8, 4):
        recipes[f"salas/ReacherTracker{k}-v3"] = (
            _REACHER_ENTRY, {"links": k}, default_horizon(k))
    # Factories: the entry point wraps its own TimeLimit (episode length depends on links).
    recipes[REACHER_TRACKER_FACTORY_ID] = (
        "salas_ray.envs.reacher_tracker:make_reacher_tracker", {}, None)
    recipes["salas/Swimmer20-v3"] = (_SWIMMER_ENTRY, {"links": 20}, SWIMMER_STEPS)
    recipes[SWIMMER_FACTORY_ID] = ("salas_ray.envs.swimmer:make_swimmer", {}, None)
    recipes[ANT_ID] = (_ANT_ENTRY, {}, ANT_STEPS)
    return recipes


def _register(env_id: str, entry_point: str, kwargs: dict[str, Any],
              max_episode_steps: int | None) -> str:
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=entry_point, kwargs=dict(kwargs),
                     max_episode_steps=max_episode_steps)
    _register_ray(env_id, ray_creator(entry_point, kwargs, max_episode_steps))
    return env_id


def ray_creator(entry_point: str, kwargs: Mapping[str, Any],
                max_episode_steps: int | None) -> Callable[[Mapping[str, Any]], gym.Env]:
    """A picklable ``creator(env_config)`` for ``ray.tune.registry.register_env``."""
    return functools.partial(make_from_config, entry_point, dict(kwargs), max_episode_steps)


def _register_ray(env_id: str, creator: Callable) -> None:
    from ray.tune.registry import ENV_CREATOR, _global_registry, register_env

    if not _global_registry.contains(ENV_CREATOR, env_id):
        register_env(env_id, creator)


def check_env(env_id: str) -> None:
    """ValueError naming the SALAS envs unless `env_id` is a registered Gymnasium env."""
    register_envs()
    try:
        gym.spec(env_id)
    except gym.error.Error as err:
        known = sorted(k for k in gym.registry if is_salas_env(k))
        raise ValueError(f"unknown env {env_id!r} ({err}); SALAS envs: {', '.join(known)} (or any registered "
                         "Gymnasium MuJoCo env, e.g. Hopper-v5)") from None


def is_salas_env(env_id: str) -> bool:
    """Whether `env_id` is one of the SALAS envs (which carry their own physics table)."""
    return env_id.startswith(f"{NAMESPACE}/")


def preset_family(env_id: str) -> str:
    """The TD3 preset (a key of salas_ray.td3.PRESETS) of a SALAS env id, by its family:
    salas/ReacherTracker8-v3 -> reacher_tracker, salas/Swimmer20-v3 -> swimmer, salas/Ant-v5 -> ant."""
    name = env_id.split("/")[-1].lower()
    for key, prefix in (("reacher_tracker", "reachertracker"), ("swimmer", "swimmer"), ("ant", "ant")):
        if name.startswith(prefix):
            return key
    raise ValueError(f"no TD3 preset for env {env_id!r}; presets exist for the ReacherTracker, Swimmer and Ant "
                     "families (td3.preset names one, or null for the reference TD3 defaults)")


def reacher_tracker_id(links: int) -> str:
    """Register (if needed) and return ``salas/ReacherTracker{k}-v3`` for any k >= 2."""
    k = check_links(links)
    return _register(f"salas/ReacherTracker{k}-v3", _REACHER_ENTRY, {"links": k},
                     default_horizon(k))


def swimmer_id(links: int) -> str:
    """Register (if needed) and return ``salas/Swimmer{n}-v3`` for any n >= 2."""
    n = check_links(links)
    return _register(f"salas/Swimmer{n}-v3", _SWIMMER_ENTRY, {"links": n}, SWIMMER_STEPS)


def register_envs() -> None:
    """Register every SALAS env with Gymnasium and Ray (idempotent)."""
    for env_id, (entry, kwargs, steps) in _recipes().items():
        _register(env_id, entry, kwargs, steps)


ENV_IDS = tuple(_recipes())


def physics_family(env_id: str) -> str:
    """The physics table (a key of PHYSICS_PARAMS) a registered SALAS env randomizes."""
    import gymnasium as gym

    register_envs()
    try:
        env = gym.make(env_id)
    except gym.error.Error as err:
        raise ValueError(f"unknown env {env_id!r} ({err}); `salas envs` lists the SALAS envs") from None
    try:
        family = getattr(env.unwrapped, "physics_family", "")
    finally:
        env.close()
    if not family:
        raise ValueError(f"{env_id!r} is not a SALAS env (it has no physics table); `salas envs` lists them")
    return family
