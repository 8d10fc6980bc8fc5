"""One Tune trial = one sampled config, trained over several seeds in lockstep.

Seeds as repeats inside one trial (instead of Tune's Repeater, which crashes in ray 2.60): the
searcher and ASHA see one result per config, whose objective is the median over its seeds at
the same env step, so a config is never promoted or stopped on one lucky or unlucky seed.
Each step trains every seed one evaluation interval (one `Algorithm.train()`, which evaluates);
a checkpoint holds every seed's algorithm, so a killed run resumes exactly.
"""

from __future__ import annotations

import contextlib
import json
import os
from typing import Any, Dict, List, Optional, Sequence

from salas_ray.gc_paused import gc_paused

# A tune trial's process imports this module first (Ray unpickles MultiSeedTD3 by reference):
# Tune and TD3's stack load here, with the cyclic collector paused.
with gc_paused():
    from ray import tune

    from salas_ray import layout
    from salas_ray.atomic import write_json
    from salas_ray.tune_io.kill_safe import KillSafeRestore
    from salas_ray.reporting import EVAL_RETURN, EVAL_STEP, STEPS, nested
    from salas_ray.hyperparams.objective import objective, seed_objectives
    from salas_ray.hyperparams.space import Param, apply_params
    from salas_ray.pipeline.config import config_from_dict
    from salas_ray.pipeline.trials import td3_config
    import salas_ray.td3  # noqa: F401  (torch and RLlib, which td3_config's TD3Config needs in setup())

#: The metric the searcher and the scheduler maximize, and the time ASHA counts in.
OBJECTIVE = "objective"
TIME = "env_steps"
def tuning_seeds(exp_seed: int, n: int) -> List[int]:
    """The seeds every config runs: the same for every config (common random numbers), so the
    configs differ in their hyperparameters only (salas_ray.layout's "tuning" stream)."""
    return layout.seeds(exp_seed, "tuning", n)


class SeedsInLockstep(tune.Trainable):
    """TD3 over `seeds`, reporting the median eval return (and each seed's) every evaluation.

    Constants come through tune.with_parameters: the experiment config's dict form, the Params
    (to decode sampled values), the seeds, the budget per seed, the objective's name and the
    latent action space (or None).
    """

    def setup(self, config: Dict[str, Any], *, experiment: Dict[str, Any], params: Sequence[Param],
              seeds: Sequence[int], budget: int, objective_name: str, latent: Optional[Dict[str, Any]]):
        decoded = {p.key: p.decode(config[p.key]) for p in params if p.key in config}
        exp = config_from_dict(apply_params(experiment, decoded))
        base = td3_config(exp, physics="source", latent=latent)
        self.budget, self.objective_name = budget, objective_name
        self.algos = [_build(base.copy(copy_frozen=False).debugging(seed=int(s))) for s in seeds]
        self.steps: List[int] = []  # env steps of each evaluation (the slowest seed's)
        self.returns: List[List[float]] = [[] for _ in seeds]  # per seed, per evaluation

    def step(self) -> Dict[str, Any]:
        steps = []
        for i, algo in enumerate(self.algos):
            result = algo.train()
            self.returns[i].append(float(nested(result, EVAL_RETURN)))
            steps.append(int(nested(result, EVAL_STEP) or nested(result, STEPS)))
        self.steps.append(min(steps))
        per_seed = seed_objectives(self.objective_name, self.steps, self.returns)
        out = {OBJECTIVE: objective(self.objective_name, self.steps, self.returns), TIME: self.steps[-1],
               "median_return": objective("median_final", self.steps, self.returns),
               "done": self.steps[-1] >= self.budget}
        out.update({f"return_seed{i}": r[-1] for i, r in enumerate(self.returns)})
        out.update({f"objective_seed{i}": v for i, v in enumerate(per_seed)})
        return out

    def save_checkpoint(self, checkpoint_dir: str) -> None:
        for i, algo in enumerate(self.algos):
            algo.save_to_path(os.path.join(checkpoint_dir, f"seed{i}"))
        write_json(os.path.join(checkpoint_dir, "curves.json"), {"steps": self.steps, "returns": self.returns})

    def load_checkpoint(self, checkpoint_dir: str) -> None:
        for i, algo in enumerate(self.algos):
            algo.restore_from_path(os.path.join(checkpoint_dir, f"seed{i}"))
        with open(os.path.join(checkpoint_dir, "curves.json")) as f:
            curves = json.load(f)
        self.steps, self.returns = curves["steps"], curves["returns"]
        self._iteration = len(self.steps)  # one evaluation per step (Tune's count may be older: KillSafeRestore)

    def cleanup(self) -> None:
        for algo in self.algos:
            algo.stop()



class MultiSeedTD3(KillSafeRestore, SeedsInLockstep):
    """SeedsInLockstep as Tune runs it: restoring kill-safely, its checkpoints with a manifest."""


def _build(config):
    """config.build_algo(), minus the empty ~/ray_results folder an Algorithm outside Tune makes."""
    algo = config.build_algo()
    with contextlib.suppress(OSError):
        os.rmdir(algo.logdir)
    return algo
