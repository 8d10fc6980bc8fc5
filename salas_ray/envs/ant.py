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

``step`` is a lean re-implementation of Gymnasium's ``AntEnv.step``: it returns the same
observation, reward, terminated/truncated flags and info values bit for bit (same ufuncs on
the same data in the same order where floating-point results depend on it; see
``tests/test_env_ant_parity.py``) without the per-step ``data.body(...)`` look-ups, the two
clipped copies of ``cfrc_ext``, ``state_vector`` concatenations and ``np.linalg.norm``. It
reads the reward weights, ranges and flags from the env's attributes each step, so any
``AntEnv`` kwargs (custom ``xml_file``, ``main_body``, weights, ``contact_force_range``,
``exclude_current_positions_from_observation``, ``include_cfrc_ext_in_observation``...)
are handled. It defers to ``AntEnv.step`` for actions that are not float32/float64 arrays
of shape ``(nu,)`` (which also raises Gymnasium's error for a wrong shape), for subclasses
that override any of the hooks ``AntEnv.step`` goes through, and for a forward or healthy
reward weight that is not a Python int/float. Values match Gymnasium's exactly; a few info
entries are Python floats where Gymnasium's are ``np.float64`` (a float subclass).
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from salas_ray.envs.base import PhysicsEnvState
from salas_ray.envs.physics import resolve_physics

try:  # the ufunc behind np.clip, without np.clip's ~2 us of Python dispatch
    from numpy._core.umath import clip as _clip_ufunc
except ImportError:  # pragma: no cover - older NumPy
    from numpy.core.umath import clip as _clip_ufunc

MAX_EPISODE_STEPS = 1000

# AntEnv / MujocoEnv hooks that AntEnv.step goes through; a subclass overriding any of them
# gets the parent's step (the lean one would bypass the override).
_STEP_HOOKS = (
    "_get_obs", "_get_rew", "is_healthy", "healthy_reward", "control_cost",
    "contact_forces", "contact_cost", "state_vector", "do_simulation",
    "_step_mujoco_simulation", "dt",
)


class SalasAntEnv(PhysicsEnvState, AntEnv):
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
        self._init_lean_step()

    # -- lean step -----------------------------------------------------------------------
    def _init_lean_step(self) -> None:
        """Views into ``self.data`` and preallocated buffers for :meth:`step`."""
        cls = type(self)
        # The lean step does the forward / healthy reward products in Python floats, which
        # matches NumPy's result for int/float weights (a NumPy-scalar weight could change
        # the result's dtype: those get AntEnv.step).
        weights = (self._forward_reward_weight, self._healthy_reward)
        self._lean = all(
            getattr(cls, name) is getattr(AntEnv, name) for name in _STEP_HOOKS
        ) and all(type(w) in (int, float) for w in weights)
        m, d = self.model, self.data
        nq, nv = m.nq, m.nv
        self._lean_data = d
        self._act_shape = (m.nu,)
        self._opt = m.opt  # model.opt builds a new wrapper on every access (~0.6 us)
        self._ctrl = d.ctrl
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._qpos_xy = d.qpos[0:2]  # what np.linalg.norm(qpos[0:2]) dots with itself
        self._cfrc = d.cfrc_ext
        self._main_xy = d.xpos[m.body(self._main_body).id, :2]
        # _buf = [qpos | qvel | clipped cfrc_ext[1:]]: qpos|qvel is the state vector (the
        # health check), and the observation is one contiguous slice of it.
        ncf = d.cfrc_ext[1:].size
        self._buf = np.zeros(nq + nv + ncf, dtype=np.float64)
        self._b_qpos = self._buf[:nq]
        self._b_qvel = self._buf[nq:nq + nv]
        self._b_state = self._buf[:nq + nv]
        self._b_cf = self._buf[nq + nv:]
        self._b_cf_start = nq + nv
        self._cf = np.zeros_like(d.cfrc_ext)  # clipped contact forces (all bodies)
        self._cf_tail = self._cf[1:].reshape(-1)
        self._cf_sq = np.zeros_like(d.cfrc_ext)
        # np.square(action) keeps the action's dtype (float32 from the action space).
        self._act_sq = {
            np.dtype(np.float32): np.zeros(m.nu, dtype=np.float32),
            np.dtype(np.float64): np.zeros(m.nu, dtype=np.float64),
        }

    def step(self, action):
        """Gymnasium's ``AntEnv.step``, same results, less Python (module docstring)."""
        if (
            type(action) is not np.ndarray
            or action.shape != self._act_shape
            or not self._lean
            or self.data is not self._lean_data
        ):
            return super().step(action)
        act_sq = self._act_sq.get(action.dtype)
        if act_sq is None:
            return super().step(action)
        model, data = self.model, self.data
        frame_skip = self.frame_skip
        main_xy = self._main_xy
        x_before, y_before = main_xy.tolist()
        self._ctrl[:] = action
        mujoco.mj_step(model, data, frame_skip)
        mujoco.mj_rnePostConstraint(model, data)
        x_after, y_after = main_xy.tolist()
        dt = self._opt.timestep * frame_skip  # MujocoEnv.dt
        x_velocity = (x_after - x_before) / dt
        y_velocity = (y_after - y_before) / dt

        # Observation and state vector.
        buf = self._buf
        self._b_qpos[:] = self._qpos
        self._b_qvel[:] = self._qvel
        lo, hi = self._contact_force_range
        cf = self._cf
        if lo is None or hi is None:
            np.clip(self._cfrc, lo, hi, out=cf)
        else:
            _clip_ufunc(self._cfrc, lo, hi, out=cf)
        self._b_cf[:] = self._cf_tail
        start = 2 if self._exclude_current_positions_from_observation else 0
        if self._include_cfrc_ext_in_observation:
            observation = buf[start:].copy()
        else:
            observation = buf[start:self._b_cf_start].copy()

        # Health: np.isfinite(state).all() and min_z <= z <= max_z. A finite sum of squares
        # means every entry is finite; only a non-finite one (a NaN or inf entry, or an
        # overflow) needs the element-wise test. ``healthy`` is a Python bool: np.bool_ *
        # float costs ~0.7 us.
        state = self._b_state
        finite = math.isfinite(state.dot(state)) or bool(np.isfinite(state).all())
        min_z, max_z = self._healthy_z_range
        healthy = finite and min_z <= buf.item(2) <= max_z

        # Reward, with AntEnv._get_rew's expressions (and NumPy's dtype rules: ctrl_cost is
        # float32 for a float32 action).
        forward_reward = x_velocity * self._forward_reward_weight
        healthy_reward = healthy * self._healthy_reward
        rewards = forward_reward + healthy_reward
        np.square(action, out=act_sq)
        ctrl_cost = self._ctrl_cost_weight * np.add.reduce(act_sq, None)
        np.square(cf, out=self._cf_sq)
        contact_cost = self._contact_cost_weight * np.add.reduce(self._cf_sq, None)
        reward = rewards - (ctrl_cost + contact_cost)
        terminated = (not healthy) and self._terminate_when_unhealthy
        qpos_xy = self._qpos_xy
        info = {
            "x_position": buf[0],
            "y_position": buf[1],
            "distance_from_origin": math.sqrt(qpos_xy.dot(qpos_xy)),
            "x_velocity": x_velocity,
            "y_velocity": y_velocity,
            "reward_forward": forward_reward,
            "reward_ctrl": -ctrl_cost,
            "reward_contact": -contact_cost,
            "reward_survive": healthy_reward,
        }
        if self.render_mode == "human":
            self.render()
        return observation, reward, terminated, False, info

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
        m.opt.gravity[:] = ant_gravity(values, self._nominal_gravity)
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
    """The gravity vector that ``values`` give: the nominal one rotated about y by the slope
    (R_y(slope) @ g0) and scaled by the gravity factor. The env sets exactly this."""
    s, g = values["slope"], values["gravity"]
    gx, gy, gz = nominal
    return g * np.array(
        [math.cos(s) * gx + math.sin(s) * gz, gy, -math.sin(s) * gx + math.cos(s) * gz]
    )
