"""A lean Gymnasium env on the official ``mujoco`` bindings.

Gymnasium's ``MujocoEnv`` does more per step than these envs need (renderer objects,
``np.concatenate`` of fresh copies, ``data.body(name)`` look-ups). This base keeps a step to:
copy the action into ``data.ctrl``, one ``mj_step(..., nstep=frame_skip)`` call, and filling
a preallocated observation buffer. Rendering (``render_mode="rgb_array"``) builds its
``mujoco.Renderer`` lazily on the first ``render()``.

Subclasses set ``self.observation_space``/``self.action_space`` and implement
``_apply_physics(values)``, ``_reset_state()``, ``_fill_obs()`` and ``step``.
Observations are float64 (MuJoCo's own precision); cast in the RL module if needed.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from salas_ray import mujoco_snapshot
from salas_ray.envs.physics import PhysicsSampler, resolve_physics


class PhysicsEnvState:
    """`get_env_state` / `set_env_state` for a MuJoCo env with randomized physics.

    What a checkpoint needs to continue an episode exactly: the physics drawn for it (the
    model is rebuilt from the nominal values, so nothing compounds), the whole `MjData`, the
    env's RNG (which also draws the next episode's physics), and the attributes a subclass
    names in `_episode_state` (e.g. the target's phase). TD3's env runner calls these.
    """

    _episode_state: tuple = ()

    def get_env_state(self) -> dict:
        return {
            "physics_values": dict(self.physics_values),
            **mujoco_snapshot.capture(self),
            "episode": {name: copy.deepcopy(getattr(self, name)) for name in self._episode_state},
        }

    def set_env_state(self, state: dict) -> None:
        self._apply_physics(state["physics_values"])  # before the data: mj_setConst uses it as scratch
        self.physics_values = dict(state["physics_values"])
        mujoco_snapshot.restore(self, state)
        for name, value in state["episode"].items():
            setattr(self, name, copy.deepcopy(value))


class LeanMujocoEnv(PhysicsEnvState, gym.Env):
    """Base of the ReacherTracker and Swimmer envs (source / target / fixed physics)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}
    physics_family: str = ""

    def __init__(
        self,
        xml: str,
        frame_skip: int,
        physics: Any = "source",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ):
        # Validate first, so bad input fails before any model is compiled.
        self._physics: PhysicsSampler = resolve_physics(self.physics_family, physics)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; allowed: "
                f"{', '.join(self.metadata['render_modes'])} or None"
            )
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.frame_skip = int(frame_skip)
        self.dt = float(self.model.opt.timestep) * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.render_mode = render_mode
        self._width, self._height = width, height
        self._renderer = None
        self.physics_values: dict[str, float] = dict(self._physics.defaults)

    # -- physics -------------------------------------------------------------------------
    @property
    def physics_mode(self) -> str:
        return self._physics.mode

    def _apply_physics(self, values: dict[str, float]) -> None:  # pragma: no cover
        raise NotImplementedError

    def _reset_state(self) -> None:  # pragma: no cover
        raise NotImplementedError

    def _fill_obs(self) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    # -- gym API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset; ``options={"physics": mode_or_dict}`` overrides the physics for this reset."""
        super().reset(seed=seed)
        sampler = self._physics
        if options and "physics" in options:
            sampler = resolve_physics(self.physics_family, options["physics"])
        values = sampler.sample(self.np_random)
        self._apply_physics(values)
        self.physics_values = values
        mujoco.mj_resetData(self.model, self.data)
        self._reset_state()
        return self._fill_obs().copy(), {"physics": dict(values)}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self._height, self._width)
        self._renderer.update_scene(self.data)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
