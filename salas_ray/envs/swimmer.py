"""Swimmer{n}-v3: Gymnasium's Swimmer extended to n links (n = 20: 19 actuated joints).

SPEC section 2 (paper App. A):

* n capsule links of length 1, radius 0.1, density 1000 (the head as in Gymnasium's swimmer:
  ``fromto 1.5 -> 0.5`` in the root body), medium density 4000 and viscosity 0.1, actuated
  hinges in [-100, 100] deg, motors gear 150 with ctrlrange [-1, 1], joint armature 0.1,
  timestep 0.01 (RK4), frame_skip 4, 1000 steps per episode. Contacts disabled (Gymnasium's
  swimmer has none either).
* Root: the head slides along x only (``slider_x``), plus a rotation hinge about z
  (``root_rot``): nq = nv = n + 1 (21 for n = 20).
* Observation = qpos[2:] (the n - 1 actuated joint angles) + qvel (n + 1) = dim 2n (40);
  float64.
* Reward = forward velocity of the head, ``(x_after - x_before) / dt`` of the head's x slide
  over the env step (as Gymnasium's swimmer), minus ``1e-4 ||a||^2``.
* Reset: every hinge angle (the root rotation and the n - 1 actuated joints) uniform in
  [-0.1, 0.1]; x slide 0 and all velocities 0.
* Physics (``physics_family = "swimmer"``): ``density`` sets ``model.opt.density``;
  ``damping`` sets the damping of the n - 1 actuated joints (nominal model: 1, SPEC's default;
  Gymnasium's swimmer has 0). The root DoFs have no damping.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from salas_ray.envs.base import LeanMujocoEnv
from salas_ray.envs.reacher_tracker import check_links

TIMESTEP = 0.01
FRAME_SKIP = 4
GEAR = 150.0
CTRL_COST_WEIGHT = 1e-4
MAX_EPISODE_STEPS = 1000


def swimmer_xml(links: int) -> str:
    """MJCF of the n-link swimmer, generated for any n >= 2."""
    n = check_links(links)
    chain = []
    for i in range(1, n):
        pos = "0.5 0 0" if i == 1 else "-1 0 0"
        chain.append(
            f'<body name="link{i}" pos="{pos}">'
            f'<geom name="link{i}" type="capsule" fromto="0 0 0 -1 0 0" size="0.1"/>'
            f'<joint name="joint{i}" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" '
            f'range="-100 100" damping="1"/>'
        )
    chain.append("</body>" * (n - 1))
    motors = "".join(
        f'<motor name="motor{i}" joint="joint{i}" ctrllimited="true" ctrlrange="-1 1" '
        f'gear="{GEAR}"/>'
        for i in range(1, n)
    )
    return f"""<mujoco model="swimmer{n}">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="{TIMESTEP}" integrator="RK4" density="4000" viscosity="0.1">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" condim="1" density="1000" rgba="0.8 0.6 0.4 1"/>
    <joint armature="0.1"/>
  </default>
  <worldbody>
    <light name="light" pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.1" size="{10 + n} {10 + n} 0.1"
          rgba="0.8 0.9 0.8 1"/>
    <body name="head" pos="0 0 0">
      <camera name="track" mode="trackcom" pos="0 {-n / 2} {n / 2}" xyaxes="1 0 0 0 1 1"/>
      <geom name="head" type="capsule" fromto="1.5 0 0 0.5 0 0" size="0.1"/>
      <joint name="slider_x" type="slide" axis="1 0 0" pos="0 0 0" damping="0"/>
      <joint name="root_rot" type="hinge" axis="0 0 1" pos="0 0 0" damping="0"/>
      {"".join(chain)}
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""


class SwimmerEnv(LeanMujocoEnv):
    """The n-link swimmer (see the module docstring)."""

    physics_family = "swimmer"

    def __init__(
        self,
        links: int = 20,
        physics: Any = "source",
        ctrl_cost_weight: float = CTRL_COST_WEIGHT,
        render_mode: str | None = None,
    ):
        n = check_links(links)
        super().__init__(swimmer_xml(n), FRAME_SKIP, physics, render_mode)
        self.links = n
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        m = self.model
        assert m.nq == n + 1 and m.nv == n + 1 and m.nu == n - 1
        self._actuated_dofs = np.array(
            [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}")]
             for i in range(1, n)]
        )
        self._nominal_damping = m.dof_damping.copy()
        self._nominal_density = float(m.opt.density)

        d = self.data
        self._qpos = d.qpos
        self._ctrl = d.ctrl
        self._hinges = d.qpos[1:]
        self._joint_qpos = d.qpos[2:]
        self._qvel_view = d.qvel
        dim = (n - 1) + (n + 1)
        self._obs = np.zeros(dim, dtype=np.float64)
        self._o_q = self._obs[: n - 1]
        self._o_v = self._obs[n - 1:]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n - 1,), np.float32)

    def _apply_physics(self, values: dict[str, float]) -> None:
        m = self.model
        m.opt.density = values["density"]
        m.dof_damping[:] = self._nominal_damping
        m.dof_damping[self._actuated_dofs] = values["damping"]

    def _reset_state(self) -> None:
        self._hinges[:] = self.np_random.uniform(-0.1, 0.1, self.links)
        mujoco.mj_forward(self.model, self.data)

    def _fill_obs(self) -> np.ndarray:
        self._o_q[:] = self._joint_qpos
        self._o_v[:] = self._qvel_view
        return self._obs

    def step(self, action):
        x_before = self._qpos[0]
        ctrl = self._ctrl
        ctrl[:] = action
        mujoco.mj_step(self.model, self.data, self.frame_skip)
        x_velocity = (self._qpos[0] - x_before) / self.dt
        ctrl_cost = self.ctrl_cost_weight * float(ctrl.dot(ctrl))  # float64 copy of a
        obs = self._fill_obs().copy()
        info = {"x_velocity": x_velocity, "reward_ctrl": -ctrl_cost}
        return obs, x_velocity - ctrl_cost, False, False, info


def make_swimmer(links: int = 20, max_episode_steps: int | None = None, **kwargs) -> gym.Env:
    """Factory behind ``salas/Swimmer-v3``: the env wrapped in its own TimeLimit."""
    env = SwimmerEnv(links=links, **kwargs)
    steps = MAX_EPISODE_STEPS if max_episode_steps is None else max_episode_steps
    return gym.wrappers.TimeLimit(env, steps)
