"""The TD3 trainable SALAS hands to Tune: RLlib's algorithm, restoring kill-safely.

TD3 itself is a general RLlib algorithm and knows nothing of SALAS or of how SALAS survives a
driver kill; the kill-safe restore (`tune_io.kill_safe`) is mixed in here, at the Tune boundary.
"""

from __future__ import annotations

from salas_ray.gc_paused import gc_paused

# A trial's process imports this module first (Ray unpickles KillSafeTD3 by reference): torch,
# RLlib and Tune load here, with the cyclic collector paused (salas_ray/gc_paused.py).
with gc_paused():
    from salas_ray import layout, mkl_kernels
    from salas_ray.td3 import TD3
    from salas_ray.tune_io.kill_safe import KillSafeRestore


def trial_words(experiment: str, trial: str) -> str:
    """`search latent2 seed3`: a trial's stage folder and what its folder name says, in words."""
    parsed = layout.parse_trial_name(trial)
    if parsed is None:
        return f"{experiment} {trial}"
    source = f" from {parsed.source}" if parsed.source is not None else ""
    return f"{experiment} {parsed.agent}{source} seed{parsed.seed}"


#: Result key: whether this trial's process runs with resources.mkl_kernels' preload (MKL's
#: kernels for the CPU), beside TD3's own `update_kernels`.
MKL_PRELOAD = "mkl_preload"


class KillSafeTD3(KillSafeRestore, TD3):
    """TD3 for SALAS's Tune experiments: a trial resumes past a checkpoint deleted before a driver kill."""

    def step(self):
        results = super().step()
        results[MKL_PRELOAD] = mkl_kernels.active()  # which kernels ran is part of the result
        return results

    def __repr__(self) -> str:
        """What the Ray dashboard's Actors page shows (its Repr column): which trial of which stage
        this actor trains, e.g. `search latent2 seed3`, where RLlib's says only the env."""
        storage = getattr(self, "_storage", None)
        experiment, trial = getattr(storage, "experiment_dir_name", None), getattr(storage, "trial_dir_name", None)
        return trial_words(experiment, trial) if experiment and trial else super().__repr__()
