"""The plug-in point for agents that act in another action space than their env's.

`TD3Config.training(action_map={"class": "pkg.module.Class", **kwargs})` names a ConnectorV2
that maps the module's actions (in its own box [-1, 1]^d) to the env's normalized actions in
[-1, 1]^k. TD3 inserts it right after the exploration noise, so noise, replay buffer and critic
live in the module's space; `UnsquashToEnvBounds` then rescales to the env's bounds. The spec is
plain data, so trial configs (params.json) and checkpoints stay JSON.

The class must take its kwargs as keyword arguments and expose, once built:
- `module_action_space`: the Box the RLModule acts in (d dims);
- `env_action_dim`: the k native dims it writes (checked against the env before training).
"""

from __future__ import annotations

import importlib
from typing import Any, Dict

from ray.rllib.connectors.connector_v2 import ConnectorV2


def build_action_map(spec: Dict[str, Any]) -> ConnectorV2:
    """The connector piece an action_map spec names, built with its kwargs."""
    if not isinstance(spec, dict) or not isinstance(spec.get("class"), str) or "." not in spec["class"]:
        raise ValueError(f"action_map must be a dict with 'class' (an import path like "
                         f"'pkg.module.Class') and the class's keyword arguments, got {spec!r}")
    module_name, _, class_name = spec["class"].rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"action_map class {spec['class']!r} cannot be imported ({err})") from None
    piece = cls(**{k: v for k, v in spec.items() if k != "class"})
    for attribute in ("module_action_space", "env_action_dim"):
        if not hasattr(piece, attribute):
            raise ValueError(f"action_map class {spec['class']!r} has no {attribute!r} (see salas_ray.td3.action_map)")
    return piece
