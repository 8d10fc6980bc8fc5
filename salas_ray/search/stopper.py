"""SALASStopper: stops the trials the SALASSearcher no longer needs, plus the per-trial budget.

Tune calls the stopper *before* the searcher and skips ``searcher.on_trial_result`` for the
result that stops a trial, so the stopper hands every result to the searcher first. It also
writes the search's progress into the result (``result["salas_search"]``), which is the dict
Tune then logs (result.json, progress.csv, TensorBoard): live Tune result fields per step.
"""

from __future__ import annotations

from typing import Dict, Optional

from ray.tune import Stopper
from ray.tune.utils import flatten_dict

from salas_ray.search.searcher import SPENT, SALASSearcher


class SALASStopper(Stopper):
    """Stop a trial when its dimension is decided (early stop) or cancelled, or at its budget.

    Args:
        searcher: the SALASSearcher of the same Tuner (the very object, not a copy).
        max_env_steps: the per-trial training budget in env steps (None: no budget here).
    """

    def __init__(self, searcher: SALASSearcher, max_env_steps: Optional[int] = None):
        if max_env_steps is not None and max_env_steps <= 0:
            raise ValueError(f"max_env_steps must be > 0 or None, got {max_env_steps!r}")
        self._searcher = searcher
        self._key = searcher.key
        self.max_env_steps = max_env_steps

    @property
    def searcher(self) -> SALASSearcher:
        if self._searcher is None:
            self._searcher = SALASSearcher.live(self._key)
        return self._searcher

    @searcher.setter
    def searcher(self, searcher: SALASSearcher) -> None:
        self._searcher, self._key = searcher, searcher.key

    def __getstate__(self):
        # Never pickle the searcher: Tune re-pickles the stopper with every experiment snapshot
        # and restores that copy, which must act on the live searcher, not a stale copy.
        state = self.__dict__.copy()
        state["_searcher"] = None
        return state

    def __call__(self, trial_id: str, result: Dict) -> bool:
        flat = flatten_dict(result)
        self.searcher.observe(trial_id, flat)
        result["salas_search"] = self.searcher.live_fields(trial_id)
        if self.searcher.should_stop(trial_id):
            return True
        spent = flat.get(SPENT)
        return self.max_env_steps is not None and spent is not None and spent >= self.max_env_steps

    def stop_all(self) -> bool:
        """Stop the experiment once a trial ran out of disk space and no other runs (the searcher
        says so): its dim cannot be decided in this run, and the next one resumes it."""
        return self.searcher.stopped_by_storage
