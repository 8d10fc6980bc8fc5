"""ReacherTracker{k}-v3: a planar k-link arm whose fingertip tracks a target on an ellipse.

SPEC section 2 (paper App. A and App. D):

* k capsule links of length 0.1, radius 0.01 (density 1000); hinge joints about z, the first
  unlimited, the others in [-3.14, 3.14] rad; joint damping 1, armature 1; contacts disabled.
  A ``fingertip`` site 0.01 past the end of the last link.
* One motor per joint: ctrlrange [-1, 1], gear 200. Timestep 0.01 (RK4), frame_skip 2.
* The target is a body on two slide joints (x, y); the env sets it kinematically on the
  ellipse ``g_t = (0.01k cos(2 pi t/h) + 0.07k, 0.02k sin(2 pi t/h) + 0.04k)``; one lap per
  episode of ``h`` steps (h = 200, h = 600 for k = 4). Step t (t = 1..h) moves the target
  to g_t after the physics step, so the last step of an episode closes the lap (g_h = g_0).
* Reward ``r = -c ||fingertip - g_t|| - ||a||^2`` with c = k, both positions read from the
  simulator (``site_xpos`` of the fingertip, ``xpos`` of the target body) after
  ``mj_kinematics`` so they belong to the state after the step (Gymnasium's Reacher reads
  positions one substep stale).
* Reset: each arm joint angle uniform in [-0.1, 0.1], velocities zero, target at g_0.
* Observation, ``obs_layout="paper"`` (default, dim k + 9, 29 for k = 20): cos and sin of the
  first two joint angles, target xy, the k joint velocities, fingertip - target (xyz).
  ``obs_layout="full"`` (deviation from the paper, dim 3k + 5): cos and sin of all k angles,
  target xy, the k joint velocities, fingertip - target (xyz). Observations are float64.
* Physics (``physics_family = "reacher_tracker"``): ``mass`` scales the mass and inertia of
  every arm link (not the target); ``damping`` sets the damping of the k arm hinges.

``variant="precursor"`` (an ablation, not the paper's text) takes three details of the authors'
precursor env code instead: the target laps every 200 steps whatever the horizon (3 laps per
600-step RT4 episode), reset angles are uniform in [-0.2, 0.2], and the distance in the reward
is the one before the step (as Gymnasium's Reacher computes it), the action cost the step's own.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from salas_ray.envs.base import LeanMujocoEnv

LINK_LENGTH = 0.1
LINK_RADIUS = 0.01
FINGERTIP_OFFSET = 0.01
GEAR = 200.0
#: env_config "variant": the paper's env (SPEC section 2), or the precursor code's details.
VARIANTS = ("paper", "precursor")
PRECURSOR_PERIOD = 200  # steps per lap of the target in the precursor code
RESET_NOISE = {"paper": 0.1, "precursor": 0.2}  # reset angles uniform in [-noise, noise]
TIMESTEP = 0.01
FRAME_SKIP = 2
OBS_LAYOUTS = ("paper", "full")


def check_links(links: Any, minimum: int = 2, what: str = "links") -> int:
    """``links`` as an int >= minimum, else ``ValueError`` naming the value."""
    if isinstance(links, bool) or not isinstance(links, (int, np.integer)):
        if isinstance(links, float) and links.is_integer():
            links = int(links)
        else:
            raise ValueError(f"{what} must be an integer >= {minimum}, got {links!r}")
    links = int(links)
    if links < minimum:
        raise ValueError(f"{what} must be an integer >= {minimum}, got {links!r}")
    return links


def default_horizon(links: int) -> int:
    """Episode length h: 600 for k = 4 (App. D), else 200."""
    return 600 if links == 4 else 200


def reacher_tracker_xml(links: int) -> str:
    """MJCF of the k-link ReacherTracker, generated for any k >= 2."""
    k = check_links(links)
    reach = LINK_LENGTH * k + FINGERTIP_OFFSET
    half = 1.2 * reach
    tip = LINK_LENGTH + FINGERTIP_OFFSET
    # Nested chain of link bodies.
    chain = []
    for i in range(k):
        pos = "0 0 0.01" if i == 0 else f"{LINK_LENGTH} 0 0"
        joint_lim = 'limited="false"' if i == 0 else 'limited="true" range="-3.14 3.14"'
        chain.append(
            f'<body name="link{i}" pos="{pos}">'
            f'<joint name="joint{i}" type="hinge" axis="0 0 1" pos="0 0 0" {joint_lim}/>'
            f'<geom name="link{i}" type="capsule" fromto="0 0 0 {LINK_LENGTH} 0 0" '
            f'size="{LINK_RADIUS}"/>'
        )
    chain.append(f'<site name="fingertip" pos="{tip} 0 0" size="0.012" rgba="0 0.8 0.6 1"/>')
    chain.append("</body>" * k)
    motors = "".join(
        f'<motor name="motor{i}" joint="joint{i}" ctrllimited="true" ctrlrange="-1 1" '
        f'gear="{GEAR}"/>'
        for i in range(k)
    )
    return f"""<mujoco model="reacher_tracker{k}">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="{TIMESTEP}" integrator="RK4"><flag contact="disable"/></option>
  <default>
    <joint armature="1" damping="1"/>
    <geom contype="0" conaffinity="0" density="1000" friction="1 0.1 0.1"
          rgba="0.7 0.7 0 1"/>
  </default>
  <visual><global offwidth="640" offheight="640"/></visual>
  <worldbody>
    <light name="light" pos="0 0 {3 * reach}" dir="0 0 -1"/>
    <camera name="top" pos="0 0 {2.6 * reach}" xyaxes="1 0 0 0 1 0"/>
    <geom name="ground" type="plane" pos="0 0 0" size="{half} {half} 0.1"
          rgba="0.9 0.9 0.9 1"/>
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size="0.011"
          rgba="0.9 0.4 0.6 1"/>
    {"".join(chain)}
    <body name="target" pos="0 0 0.01">
      <joint name="target_x" type="slide" axis="1 0 0" limited="false" damping="0"
             armature="0"/>
      <joint name="target_y" type="slide" axis="0 1 0" limited="false" damping="0"
             armature="0"/>
      <geom name="target" type="sphere" size="0.02" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""


class ReacherTrackerEnv(LeanMujocoEnv):
    """The k-link ReacherTracker (see the module docstring)."""

    physics_family = "reacher_tracker"
    # The target's phase and the last distance (the precursor's reward reads it), checkpointed
    # mid-episode.
    _episode_state = ("_t", "_last_dist")

    def __init__(
        self,
        links: int = 20,
        physics: Any = "source",
        obs_layout: str = "paper",
        horizon: int | None = None,
        reward_scale: float | None = None,
        variant: str = "paper",
        render_mode: str | None = None,
    ):
        k = check_links(links)
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)} (paper: the paper's "
                             "env; precursor: the authors' precursor code's target period, reset noise and reward)")
        if obs_layout not in OBS_LAYOUTS:
            raise ValueError(
                f"unknown obs_layout {obs_layout!r}; allowed: {', '.join(OBS_LAYOUTS)}"
            )
        h = default_horizon(k) if horizon is None else check_links(horizon, 1, "horizon")
        super().__init__(reacher_tracker_xml(k), FRAME_SKIP, physics, render_mode)
        self.links = k
        self.horizon = h
        self.obs_layout = obs_layout
        self.reward_scale = float(k if reward_scale is None else reward_scale)
        self.variant = variant
        self._reset_noise = RESET_NOISE[variant]
        self._reward_before_step = variant == "precursor"
        m = self.model

        self._link_bodies = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(k)]
        )
        self._arm_dofs = np.array(
            [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}")]
             for i in range(k)]
        )
        tx = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "target_x")]
        assert tx == k and m.nq == k + 2 and m.nv == k + 2 and m.nu == k
        self._fingertip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "fingertip")
        self._target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")

        # Nominal copies: every reset applies physics relative to these.
        self._nominal_mass = m.body_mass.copy()
        self._nominal_inertia = m.body_inertia.copy()
        self._nominal_damping = m.dof_damping.copy()

        # Target path g_0..g_{p-1}; g_t = path[t % p], one lap per period p (the horizon h, or
        # the precursor's 200 steps).
        p = self.period = PRECURSOR_PERIOD if variant == "precursor" else h
        t = np.arange(p)
        ang = 2.0 * math.pi * t / p
        self.target_path = np.stack(
            [0.01 * k * np.cos(ang) + 0.07 * k, 0.02 * k * np.sin(ang) + 0.04 * k], axis=1
        )
        self._path_rows = [row for row in self.target_path]  # cheap per-step indexing
        self._path_xy = [tuple(row) for row in self.target_path.tolist()]  # Python floats
        self._t = 0
        self._last_dist = 0.0

        # Views into MjData (stable for the lifetime of self.data) and preallocated buffers.
        d = self.data
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._ctrl = d.ctrl
        self._arm_qpos = d.qpos[:k]
        self._arm_qvel = d.qvel[:k]
        self._target_qpos = d.qpos[k:k + 2]
        self._target_qvel = d.qvel[k:k + 2]
        self._tip_xpos = d.site_xpos[self._fingertip]
        self._target_xpos = d.xpos[self._target]
        nc = 2 if obs_layout == "paper" else k
        self._nc = nc
        dim = 2 * nc + 2 + k + 3
        self._obs = np.zeros(dim, dtype=np.float64)
        self._o_cos = self._obs[0:nc]
        self._o_sin = self._obs[nc:2 * nc]
        self._o_target = self._obs[2 * nc:2 * nc + 2]
        self._o_qvel = self._obs[2 * nc + 2:2 * nc + 2 + k]
        self._o_diff = self._obs[2 * nc + 2 + k:]
        self._angles = d.qpos[:nc]

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (k,), np.float32)

    def _apply_physics(self, values: dict[str, float]) -> None:
        m = self.model
        c = values["mass"]
        b = self._link_bodies
        m.body_mass[b] = self._nominal_mass[b] * c
        m.body_inertia[b] = self._nominal_inertia[b] * c
        m.dof_damping[:] = self._nominal_damping
        m.dof_damping[self._arm_dofs] = values["damping"]
        mujoco.mj_setConst(m, self.data)

    def _set_target(self, t: int) -> None:
        # The target's slides feel no force (gravity is along z, no contacts, no damping)
        # and its velocity is zeroed at reset, so it stays exactly where it is put.
        self._target_qpos[:] = self._path_rows[t % self.period]

    def _reset_state(self) -> None:
        self._arm_qpos[:] = self.np_random.uniform(-self._reset_noise, self._reset_noise, self.links)
        self._target_qvel[:] = 0.0  # (mj_resetData did too)
        self._t = 0
        self._set_target(0)
        mujoco.mj_forward(self.model, self.data)
        self._last_dist = float(np.linalg.norm(self._tip_xpos - self._target_xpos))

    def _fill_obs(self) -> np.ndarray:
        if self._nc == 2:  # paper layout: scalar math beats four tiny ufunc calls
            q0, q1 = self._angles.tolist()
            o = self._obs
            o[0] = math.cos(q0)
            o[1] = math.cos(q1)
            o[2] = math.sin(q0)
            o[3] = math.sin(q1)
        else:
            np.cos(self._angles, out=self._o_cos)
            np.sin(self._angles, out=self._o_sin)
        self._o_target[:] = self._target_qpos
        self._o_qvel[:] = self._arm_qvel
        np.subtract(self._tip_xpos, self._target_xpos, out=self._o_diff)
        return self._obs

    def step(self, action):
        # Same numbers as filling the buffers with _fill_obs (the paper layout's obs is built
        # from Python floats in one np.array call: ~1 us less than the slice copies, the
        # np.subtract and the final copy).
        ctrl = self._ctrl
        ctrl[:] = action
        model, data = self.model, self.data
        mujoco.mj_step(model, data, self.frame_skip)
        t = self._t = self._t + 1
        tx, ty = self._path_xy[t % self.period]
        target_qpos = self._target_qpos
        target_qpos[0] = tx
        target_qpos[1] = ty
        mujoco.mj_kinematics(model, data)
        if self._nc == 2:
            px, py, pz = self._tip_xpos.tolist()
            gx, gy, gz = self._target_xpos.tolist()
            x, y, z = px - gx, py - gy, pz - gz
            q0, q1 = self._angles.tolist()
            obs = np.array(
                [math.cos(q0), math.cos(q1), math.sin(q0), math.sin(q1), tx, ty,
                 *self._arm_qvel.tolist(), x, y, z],
                np.float64,
            )
        else:
            obs = self._fill_obs().copy()
            x, y, z = self._o_diff.tolist()
        dist = math.sqrt(x * x + y * y + z * z)
        ctrl_cost = float(ctrl.dot(ctrl))  # ctrl: float64 copy of the action
        reward = -self.reward_scale * (self._last_dist if self._reward_before_step else dist) - ctrl_cost
        self._last_dist = dist
        info = {"distance": dist, "reward_ctrl": -ctrl_cost, "t": t}
        return obs, reward, False, False, info


def make_reacher_tracker(
    links: int = 20, max_episode_steps: int | None = None, **kwargs
) -> gym.Env:
    """Factory behind ``salas/ReacherTracker-v3``: the env wrapped in its own TimeLimit."""
    env = ReacherTrackerEnv(links=links, **kwargs)
    steps = env.horizon if max_episode_steps is None else max_episode_steps
    return gym.wrappers.TimeLimit(env, steps)
