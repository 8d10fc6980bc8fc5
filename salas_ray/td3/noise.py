"""Exploration noise processes for TD3, one independent process per sub-env.

Numpy, with an explicit `Generator`, so the noise is reproducible from the seed and its
full state (generator + OU state) goes into checkpoints.
"""

from __future__ import annotations

from typing import Dict

import numpy as np

NOISE_TYPES = ("gaussian", "ou")


class GaussianNoise:
    """a + N(0, sigma^2): stateless (Fujimoto's default)."""

    def __init__(self, sigma: float):
        self.sigma = float(sigma)

    def sample(self, rng: np.random.Generator, shape: tuple) -> np.ndarray:
        return rng.normal(0.0, self.sigma, size=shape).astype(np.float32)

    def reset(self, env_index: int) -> None:
        pass

    def get_state(self) -> Dict:
        return {}

    def set_state(self, state: Dict) -> None:
        pass


class OrnsteinUhlenbeckNoise:
    """x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1), reset to 0 at each episode start.

    The parameterization (theta 0.15, dt 1e-2, mu 0) is stable-baselines3's
    `OrnsteinUhlenbeckActionNoise`, which the authors' Swimmer agents use with sigma 0.2.
    """

    def __init__(self, sigma: float, theta: float = 0.15, dt: float = 1e-2):
        self.sigma, self.theta, self.dt = float(sigma), theta, dt
        self._x = np.zeros((0, 0), np.float32)  # (num_envs, act_dim), sized on first use

    def sample(self, rng: np.random.Generator, shape: tuple) -> np.ndarray:
        if self._x.shape != tuple(shape):
            self._x = np.zeros(shape, np.float32)
        self._x = (
            self._x
            - self.theta * self._x * self.dt
            + self.sigma * np.sqrt(self.dt) * rng.normal(size=self._x.shape)
        ).astype(np.float32)
        return self._x.copy()

    def reset(self, env_index: int) -> None:
        if env_index < self._x.shape[0]:
            self._x[env_index] = 0.0

    def get_state(self) -> Dict:
        return {"x": self._x.copy()}

    def set_state(self, state: Dict) -> None:
        self._x = np.array(state["x"], np.float32)


def make_noise(noise_type: str, sigma: float):
    if noise_type == "gaussian":
        return GaussianNoise(sigma)
    if noise_type == "ou":
        return OrnsteinUhlenbeckNoise(sigma)
    raise ValueError(f"unknown exploration noise {noise_type!r}; allowed: {', '.join(NOISE_TYPES)}")
