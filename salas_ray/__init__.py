"""SALAS on Ray: Simulation-Acquired Latent Action Spaces.

Importing ``salas_ray.envs`` registers the SALAS environments with Gymnasium (ids under the
``salas/`` namespace) and with Ray Tune's env registry, so ``gym.make("salas/...")`` and
``config.environment("salas/...")`` both work in the driver and in every Ray worker. Importing
``salas_ray`` or ``salas_ray.td3`` registers nothing.
"""

__version__ = "0.1.0"
