"""The TD3 trainable SALAS hands to Tune: RLlib's algorithm, restoring kill-safely.

TD3 itself is a general RLlib algorithm and knows nothing of SALAS or of how SALAS survives a
driver kill; the kill-safe restore (`tune_io.kill_safe`) is mixed in here, at the Tune boundary.
"""

from __future__ import annotations

from salas_ray.td3 import TD3
from salas_ray.tune_io.kill_safe import KillSafeRestore


class KillSafeTD3(KillSafeRestore, TD3):
    """TD3 for SALAS's Tune experiments: a trial resumes past a checkpoint deleted before a driver kill."""
