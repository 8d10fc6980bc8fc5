"""SALAS on Ray: Simulation-Acquired Latent Action Spaces.

Importing the package registers the SALAS environments with Gymnasium (ids under the
``salas/`` namespace) and with Ray Tune's env registry, so ``gym.make("salas/...")`` and
``config.environment("salas/...")`` both work in the driver and in every Ray worker.
"""

from salas_ray.envs import register_envs as _register_envs

_register_envs()

__version__ = "0.1.0"
