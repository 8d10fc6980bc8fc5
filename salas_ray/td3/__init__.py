"""TD3 on RLlib's new API stack (RLlib 2.60 ships none)."""

from salas_ray.td3.td3 import EVAL_ENV_STEPS, TD3, TD3Config
from salas_ray.td3.presets import PRESETS, apply_preset

__all__ = ["TD3", "TD3Config", "EVAL_ENV_STEPS", "PRESETS", "apply_preset"]
