"""SALAS environments: ReacherTracker{k}-v3, Swimmer{n}-v3 and Ant-v5 with randomized physics.

Ids (Gymnasium and Ray, same names; registered on ``import salas_ray.envs``):

* ``salas/ReacherTracker20-v3``, ``salas/ReacherTracker8-v3``, ``salas/ReacherTracker4-v3``;
  ``salas/ReacherTracker-v3`` (``links`` kwarg); ``reacher_tracker_id(k)`` for any k >= 2.
* ``salas/Swimmer20-v3``; ``salas/Swimmer-v3`` (``links`` kwarg); ``swimmer_id(n)``.
* ``salas/Ant-v5``.

Every env takes ``physics="source" | "target" | {name: value}`` (see
:mod:`salas_ray.envs.physics` for the table of parameters, bounds and defaults) and returns
the episode's values in ``reset()``'s ``info["physics"]``.
"""

from salas_ray.envs.ant import SalasAntEnv
from salas_ray.envs.physics import (
    PHYSICS_MODES,
    PHYSICS_PARAMS,
    PhysicsParam,
    PhysicsSampler,
    resolve_physics,
)
from salas_ray.envs.reacher_tracker import ReacherTrackerEnv, reacher_tracker_xml
from salas_ray.envs.registration import (
    ANT_ID,
    ENV_IDS,
    REACHER_TRACKER_FACTORY_ID,
    SWIMMER_FACTORY_ID,
    make_from_config,
    reacher_tracker_id,
    register_envs,
    swimmer_id,
)
from salas_ray.envs.swimmer import SwimmerEnv, swimmer_xml

register_envs()

__all__ = [
    "ANT_ID",
    "ENV_IDS",
    "PHYSICS_MODES",
    "PHYSICS_PARAMS",
    "REACHER_TRACKER_FACTORY_ID",
    "SWIMMER_FACTORY_ID",
    "PhysicsParam",
    "PhysicsSampler",
    "ReacherTrackerEnv",
    "SalasAntEnv",
    "SwimmerEnv",
    "make_from_config",
    "reacher_tracker_id",
    "reacher_tracker_xml",
    "register_envs",
    "resolve_physics",
    "swimmer_id",
    "swimmer_xml",
]
