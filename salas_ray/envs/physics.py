"""Randomized physics parameters: the one table of bounds and defaults, and its sampler.

Table 1 of the paper (SPEC section 2) lives here and nowhere else. Every env family asks
:func:`resolve_physics` for a :class:`PhysicsSampler` at construction and draws one set of
values from it at every reset, from the env's own seeded ``np_random``.

Modes (the ``physics`` kwarg of every SALAS env):

* ``"source"``: every parameter at its default (M_source).
* ``"target"``: every parameter uniform in ``[low, high]``, drawn afresh at every reset (p_M).
* a mapping ``{name: value}``: fixed values (sweeps). Names left out stay at their default;
  values must lie inside the bounds (inclusive).

How a value is applied (scale of a nominal model value, or an absolute value) is the env's
business; the ``kind`` column documents it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "PhysicsParam",
    "PHYSICS_PARAMS",
    "PHYSICS_MODES",
    "PhysicsSampler",
    "resolve_physics",
]


@dataclass(frozen=True)
class PhysicsParam:
    """One randomized physics parameter (a row of the paper's Table 1)."""

    name: str
    low: float
    high: float
    default: float
    description: str
    kind: str  # "scale" (multiplies a nominal model value) or "absolute"


PHYSICS_PARAMS: dict[str, tuple[PhysicsParam, ...]] = {
    "reacher_tracker": (
        PhysicsParam("mass", 0.5, 2.0, 1.0,
                     "scale of every link's mass (and inertia) of the arm", "scale"),
        PhysicsParam("damping", 1.0, 10.0, 1.0,
                     "damping of the arm's hinge joints", "absolute"),
    ),
    "swimmer": (
        PhysicsParam("density", 2000.0, 6000.0, 4000.0,
                     "density of the medium (mjOption.density)", "absolute"),
        PhysicsParam("damping", 1.0, 5.0, 1.0,
                     "damping of the actuated hinge joints", "absolute"),
    ),
    "ant": (
        PhysicsParam("torso_mass", 0.5, 2.0, 1.0,
                     "scale of the torso's mass (and inertia)", "scale"),
        PhysicsParam("friction", 0.5, 1.5, 1.0,
                     "scale of the friction coefficients of all geoms", "scale"),
        PhysicsParam("slope", -0.1, 0.1, 0.0,
                     "slope along x in rad (gravity rotated about y; > 0 is uphill in +x)",
                     "absolute"),
        PhysicsParam("gravity", 0.5, 2.0, 1.0, "scale of the gravity vector", "scale"),
    ),
}

PHYSICS_MODES = ("source", "target")


class PhysicsSampler:
    """Validated physics mode of one env family; draws one value per parameter per reset."""

    def __init__(self, family: str, physics: str | Mapping[str, Any] = "source",
                 params: tuple[PhysicsParam, ...] | None = None):
        # `params`: a table of its own (a config's `physics:` table for any MuJoCo env,
        # envs.physics_table); else the SALAS family's row of Table 1.
        if params is None and family not in PHYSICS_PARAMS:
            raise ValueError(
                f"unknown env family {family!r}; allowed: {', '.join(PHYSICS_PARAMS)}"
            )
        self.family = family
        self.params: tuple[PhysicsParam, ...] = tuple(params) if params is not None else PHYSICS_PARAMS[family]
        self.names = tuple(p.name for p in self.params)
        self.defaults = {p.name: float(p.default) for p in self.params}
        self._low = np.array([p.low for p in self.params], dtype=np.float64)
        self._high = np.array([p.high for p in self.params], dtype=np.float64)

        if isinstance(physics, str):
            if physics not in PHYSICS_MODES:
                raise ValueError(
                    f"unknown physics mode {physics!r} for {family}; allowed: "
                    f"'source', 'target' or a dict of fixed values for "
                    f"{', '.join(self.names)}"
                )
            self.mode = physics
            self.fixed = dict(self.defaults)
        elif isinstance(physics, Mapping):
            self.mode = "fixed"
            self.fixed = dict(self.defaults)
            by_name = {p.name: p for p in self.params}
            for name, value in physics.items():
                if name not in by_name:
                    raise ValueError(
                        f"unknown physics parameter {name!r} for {family}; "
                        f"allowed: {', '.join(self.names)}"
                    )
                p = by_name[name]
                try:
                    if isinstance(value, bool):
                        raise TypeError
                    v = float(value)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"physics parameter {name!r} for {family} must be a number, "
                        f"got {value!r}"
                    ) from None
                if not (p.low <= v <= p.high) or math.isnan(v):
                    raise ValueError(
                        f"physics parameter {name!r}={v!r} for {family} is outside its "
                        f"bounds; allowed: [{p.low}, {p.high}]"
                    )
                self.fixed[name] = v
        else:
            raise ValueError(
                f"unknown physics mode {physics!r} for {family}; allowed: 'source', "
                f"'target' or a dict of fixed values for {', '.join(self.names)}"
            )

    def sample(self, np_random: np.random.Generator) -> dict[str, float]:
        """Values for one episode (a fresh plain dict of floats)."""
        if self.mode == "target":
            draws = np_random.uniform(self._low, self._high)
            return {n: float(v) for n, v in zip(self.names, draws)}
        return dict(self.fixed)

    def bounds(self) -> dict[str, tuple[float, float]]:
        return {p.name: (float(p.low), float(p.high)) for p in self.params}

    def __repr__(self) -> str:
        what = self.fixed if self.mode == "fixed" else self.mode
        return f"PhysicsSampler({self.family!r}, {what!r})"


def resolve_physics(
    family: str, physics: str | Mapping[str, Any] | PhysicsSampler = "source"
) -> PhysicsSampler:
    """Validate ``physics`` for ``family`` (raises ``ValueError``) and return its sampler."""
    if isinstance(physics, PhysicsSampler):
        if physics.family != family:
            raise ValueError(
                f"physics sampler for {physics.family!r} given to a {family!r} env"
            )
        return physics
    return PhysicsSampler(family, physics)
