"""salas/Ant-v5: Gymnasium's Ant-v5 body with the paper's physics randomization.

The paper uses Ant-v3 (mujoco-py, obs dim 111); mujoco-py is not installable, so this is
Gymnasium's ``AntEnv`` (v5, official bindings, obs dim 105: v3's 111 minus the six
``cfrc_ext`` rows of the world body). Everything but the physics is Gymnasium's (rewards,
termination, reset noise, frame_skip 5, 1000 steps per episode).

Physics (``physics_family = "ant"``), applied to the nominal model at every reset:

* ``torso_mass``: scales the torso's mass and inertia (``mj_setConst`` afterwards).
* ``friction``: scales all three friction coefficients of every geom (floor included).
* ``slope``: slope along x in rad, done by rotating the gravity vector about the y axis
  (positive = uphill in +x: gravity gets a -x component). The floor stays level, so the
  forward reward and the healthy-height check need no correction.
* ``gravity``: scales the gravity vector.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from salas_ray.envs.physics import resolve_physics

MAX_EPISODE_STEPS = 1000


class SalasAntEnv(AntEnv):
    """Gymnasium's Ant-v5 with source / target / fixed physics (see the module docstring)."""

    physics_family = "ant"

    def __init__(self, physics: Any = "source", **kwargs):
        self._physics = resolve_physics(self.physics_family, physics)
        super().__init__(**kwargs)
        utils.EzPickle.__init__(self, physics, **kwargs)
        m = self.model
        self._torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self._nominal_mass = m.body_mass.copy()
        self._nominal_inertia = m.body_inertia.copy()
        self._nominal_friction = m.geom_friction.copy()
        self._nominal_gravity = m.opt.gravity.copy()
        self.physics_values: dict[str, float] = dict(self._physics.defaults)
        self._reset_sampler = None

    @property
    def physics_mode(self) -> str:
        return self._physics.mode

    def _apply_physics(self, values: dict[str, float]) -> None:
        m = self.model
        b = self._torso
        m.body_mass[:] = self._nominal_mass
        m.body_inertia[:] = self._nominal_inertia
        m.body_mass[b] = self._nominal_mass[b] * values["torso_mass"]
        m.body_inertia[b] = self._nominal_inertia[b] * values["torso_mass"]
        m.geom_friction[:] = self._nominal_friction * values["friction"]
        s = values["slope"]
        c, sn = math.cos(s), math.sin(s)
        gx, gy, gz = self._nominal_gravity
        # R_y(slope) @ g0, scaled.
        g = values["gravity"]
        m.opt.gravity[:] = (g * (c * gx + sn * gz), g * gy, g * (-sn * gx + c * gz))
        mujoco.mj_setConst(m, self.data)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset; ``options={"physics": mode_or_dict}`` overrides the physics for this reset."""
        self._reset_sampler = None
        if options and "physics" in options:
            self._reset_sampler = resolve_physics(self.physics_family, options["physics"])
        return super().reset(seed=seed, options=options)

    def reset_model(self):
        sampler = self._reset_sampler or self._physics
        values = sampler.sample(self.np_random)
        self._apply_physics(values)
        self.physics_values = values
        return super().reset_model()

    def _get_reset_info(self):
        info = super()._get_reset_info()
        info["physics"] = dict(self.physics_values)
        return info


def ant_gravity(values: dict[str, float], nominal=(0.0, 0.0, -9.81)) -> np.ndarray:
    """The gravity vector that ``values`` give (for tests and analysis)."""
    s, g = values["slope"], values["gravity"]
    gx, gy, gz = nominal
    return g * np.array(
        [math.cos(s) * gx + math.sin(s) * gz, gy, -math.sin(s) * gx + math.cos(s) * gz]
    )
