"""A fake experiment folder in the pipeline's exact layout, for tests and for trying the analysis.

No Ray, no training: learning curves are drawn from a known model (return rises from r_random
toward a plateau with time constant tau, plus seeded noise), the threshold and the search are
computed from them with ``salas_ray.search.decision`` as the real stages do, and every file is
written where and how the pipeline writes it (Tune's trial folders with params.json and a
JSON-lines result.json, the stage JSONs, sweeps.csv/json). ``stages`` picks how far the fake
experiment got, so half-finished experiments can be made too.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence

import numpy as np
import yaml

from salas_ray import layout
from salas_ray.atomic import write_json
from salas_ray.search.decision import BinarySearchState, median_curve, time_to_threshold

ALL_STAGES = ("native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold", "search",
              "target", "finetune", "sweeps")
ENV = "salas/ReacherTracker4-v3"
PHYSICS = {"mass": (0.5, 2.0, 1.0), "damping": (1.0, 10.0, 1.0)}  # Table 1, ReacherTracker


def _curve(rng, steps, r_random, plateau, tau, noise):
    return [float(r_random + (plateau - r_random) * (1 - math.exp(-s / tau)) + rng.normal(0, noise)) for s in steps]


def _write_trial(stage_dir: str, name: str, params: dict, steps, returns, *, checkpoint=True,
                 torn_line=False) -> str:
    path = os.path.join(stage_dir, name)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "params.json"), "w") as f:
        json.dump(params, f)
    with open(os.path.join(path, "result.json"), "w") as f:
        for i, (step, value) in enumerate(zip(steps, returns), start=1):
            row = {"training_iteration": i, "time_total_s": 1.5 * i, "num_env_steps_sampled_lifetime": step,
                   "env_runners": {"num_env_steps_sampled_lifetime": step, "episode_return_mean": value - 5.0},
                   "evaluation": {"env_steps_sampled_lifetime_at_evaluation": step,
                                  "env_runners": {"episode_return_mean": value}},
                   "config": {"seed": params.get("seed")}, "trial_id": f"{name}_id", "done": False}
            f.write(json.dumps(row) + "\n")
        if torn_line:  # a writer caught mid-line: half a row, no newline
            f.write(json.dumps({"training_iteration": len(steps) + 1, "evaluation": {"env_runners": {}}})[:40])
    if checkpoint:
        os.makedirs(os.path.join(path, "checkpoint_000000"), exist_ok=True)
    return path


def _params(seed: int, physics: str, latent=None, init_from=None) -> dict:
    params = {"env": ENV, "env_config": {"horizon": 100, "physics": physics}, "seed": seed,
              "action_map": None if latent is None else layout.latent_action_map(**latent), "gamma": 0.98}
    if init_from is not None:
        params["init_weights_from"] = init_from
    return params


def make_experiment(
    root: str,
    *,
    name: str = "synthetic",
    stages: Sequence[str] = ALL_STAGES,
    dims: Sequence[int] = (1, 2, 4),
    seeds: int = 4,
    target_seeds: int = 4,
    evals: int = 12,
    every: int = 100,
    search_done: bool = True,
    torn_line: bool = False,
    empty_trial: bool = False,
    seed: int = 0,
) -> str:
    """Write a fake experiment under ``root/name`` and return its path.

    Latent dim 2 learns fastest in the model, so with dims (1, 2, 4) the search finds k~* = 2.
    ``search_done=False`` leaves the search half-way (log without "done", no search.json);
    ``torn_line`` cuts the last line of one native trial's result.json; ``empty_trial`` adds a
    search trial that has params.json but no evaluation and no checkpoint yet.
    """
    rng = np.random.default_rng(seed)
    exp = os.path.join(root, name)
    os.makedirs(exp, exist_ok=True)
    steps = [every * (i + 1) for i in range(evals)]
    r_random, plateau, noise = -100.0, -10.0, 2.0
    tau = {"native": 4.0 * every, "native+mu": 5.0 * every}
    tau.update({d: (2.0 if d == 2 else 3.0 if d == 4 else 12.0) * every for d in dims})
    budget = steps[-1]
    config = {"name": name, "env": ENV, "env_config": {"horizon": 100}, "storage_path": root,
              "stages": ["native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold",
                         "search", "target", "sweeps", "report"], "seed": 0,
              "evaluation": {"every": every, "episodes": 2}, "seeds": {"source": seeds, "target": target_seeds,
                                                                       "finetune_per_agent": 1},
              "budgets": {"native_source": budget, "latent_source": budget, "target": budget, "finetune": budget},
              "latent": {"dims": list(dims)}, "search": {"threshold_fraction": 0.9}}
    with open(os.path.join(exp, "config.yaml"), "w") as f:
        yaml.safe_dump(config, f, sort_keys=False)
    done: dict = {}
    source_seeds = list(range(seeds))

    if "native-source" in stages:
        stage_dir = os.path.join(exp, "native_source")
        curves = {}
        for s in source_seeds:
            returns_n = _curve(rng, steps, r_random, plateau, tau["native"], noise)
            curves[s] = dict(zip(steps, returns_n))
            _write_trial(stage_dir, f"native_seed{s}", _params(s, "source"), steps, returns_n,
                         torn_line=torn_line and s == source_seeds[-1])
        done["native-source"] = True
    if "random-baseline" in stages:
        random_returns = rng.normal(r_random, 5.0, size=20).tolist()
        write_json(os.path.join(exp, "random_baseline.json"), {
            "median_return": float(np.median(random_returns)), "episodes": 20, "returns": random_returns})
        done["random-baseline"] = True
    if "latent-spaces" in stages:
        from salas_ray.latent import LatentSpaces

        q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
        ratio = np.array([0.6, 0.25, 0.1, 0.05])
        LatentSpaces(q, rng.normal(0, 0.1, 4), np.ones(4), ratio, {"env": ENV}).save(
            os.path.join(exp, "latent_spaces.npz"))
        done["action-dataset"] = done["latent-spaces"] = True
    th = None
    if "threshold" in stages and "native-source" in stages:
        r_native = float(np.median([curves[s][steps[-1]] for s in source_seeds]))
        r_rand = float(np.median(random_returns)) if "random-baseline" in stages else r_random
        beta = r_rand + 0.9 * (r_native - r_rand)
        grid, med = median_curve(curves)
        th = {"beta": beta, "r_random": r_rand, "r_native": r_native, "t_native": time_to_threshold(grid, med, beta),
              "fraction": 0.9, "native_seeds": source_seeds,
              "median_curve": {"steps": grid.tolist(), "returns": med.tolist()}}
        write_json(os.path.join(exp, "threshold.json"), th)
        done["threshold"] = True
    k_star = None
    if "search" in stages and th is not None:
        stage_dir = os.path.join(exp, "search")
        os.makedirs(stage_dir, exist_ok=True)
        state, log = BinarySearchState(tuple(dims), th["t_native"]), []
        while not state.done:
            dim = state.next_dim()
            curves = {}
            for s in source_seeds:
                returns_d = _curve(rng, steps, r_random, plateau, tau[dim], noise)
                curves[s] = dict(zip(steps, returns_d))
                _write_trial(stage_dir, f"latent{dim}_seed{s}",
                             _params(s, "source", {"path": "latent_spaces.npz", "dim": dim, "kind": "latent"}),
                             steps, returns_d)
            t = time_to_threshold(*median_curve(curves), th["beta"])
            before, state = state, state.record(dim, t)
            decision = ("left" if t < th["t_native"] else "right") if before.lo < before.hi else \
                ("final: beats native" if t < th["t_native"] else "final: none helps")
            log.append({"event": "step", "step": len(state.evaluated), "lo": before.lo, "hi": before.hi, "dim": dim,
                        "seeds_finished": seeds, "seeds_failed": 0, "t": None if math.isinf(t) else t,
                        "t_native": th["t_native"], "beta": th["beta"], "beats_native": t < th["t_native"],
                        "decision": decision, "decided_early": False})
            if not search_done:
                break
        if empty_trial:
            _write_trial(stage_dir, f"latent{dims[-1]}_seed99",
                         _params(99, "source", {"path": "latent_spaces.npz", "dim": dims[-1], "kind": "latent"}),
                         [], [], checkpoint=False)
        times = {str(d): (None if math.isinf(t) else t) for d, t in state.evaluated}
        if search_done:
            k_star = state.result
            log.append({"event": "done", "result": k_star, "failure": None, "t": times})
            write_json(os.path.join(exp, "search.json"), {
                "k_star": k_star, "status": "found" if k_star is not None else "none", "t": times,
                "failure": None, "search_log": os.path.join("search", "search_log.jsonl")})
            done["search"] = True
        with open(os.path.join(stage_dir, "search_log.jsonl"), "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in log)
    target_trials = {}
    if "target" in stages and "search" in done:
        kinds = {"target_native": ("native", None, tau["native"], -30.0)}
        if k_star is not None:
            kinds["target_latent"] = (f"latent{k_star}", {"path": "latent_spaces.npz", "dim": k_star, "kind": "latent"},
                                      tau[k_star], -20.0)
        kinds["target_native_plus_mu"] = ("native_plus_mu", {"path": "latent_spaces.npz", "kind": "native_plus_mu"},
                                          tau["native+mu"], -35.0)
        experiments = {}
        for stage, (prefix, latent, t_const, top) in kinds.items():
            names, finals = [], []
            for s in range(1000, 1000 + target_seeds):
                returns_t = _curve(rng, steps, r_random, top, t_const, 3 * noise)
                names.append(_write_trial(os.path.join(exp, stage), f"{prefix}_seed{s}",
                                          _params(s, "target", latent), steps, returns_t).rsplit(os.sep, 1)[1])
                finals.append(returns_t[-1])
            experiments[stage] = {"agent": layout.agent_of_prefix(prefix), "trials": names, "final_returns": finals,
                                  "errored": []}  # the label, as the target stage writes it
            target_trials[stage] = names
        write_json(os.path.join(exp, "target.json"), {"k_star": k_star, "experiments": experiments})
        done["target"] = True
    if "finetune" in stages and "target" in done:
        sources = [("finetune_native", "finetune_native", "native_source", "native", None)]
        if k_star is not None:
            sources.append(("finetune_latent", f"finetune_latent{k_star}", "search", f"latent{k_star}",
                            {"path": "latent_spaces.npz", "dim": k_star, "kind": "latent"}))
        for stage, prefix, src_stage, src_prefix, latent in sources:
            for src in source_seeds[:2]:
                src_trial = f"{src_prefix}_seed{src}"
                init = os.path.join(exp, src_stage, src_trial, "checkpoint_000000")
                s = 2000  # seeds.finetune_per_agent = 1: one run per source agent
                returns_f = _curve(rng, steps, -40.0, -25.0, every, 3 * noise)
                _write_trial(os.path.join(exp, stage), f"{prefix}_from{src}_seed{s}",
                             _params(s, "target", latent, init), steps, returns_f)
    if "sweeps" in stages and target_trials:
        _write_sweeps(exp, rng, target_trials, k_star)
        done["sweeps"] = True
    write_json(os.path.join(exp, "summary.json"),
               {"stages": {stage: {"done": True, "wall_s_total": 1.0, "last_run_wall_s": 1.0} for stage in done}})
    return exp


def _write_sweeps(exp: str, rng, target_trials: dict, k_star, points: int = 3, episodes: int = 4) -> None:
    import pandas as pd

    params = {n: {"values": np.linspace(lo, hi, points).tolist(), "low": lo, "high": hi, "default": d}
              for n, (lo, hi, d) in PHYSICS.items()}
    agents = [("target_native", "native")]
    if k_star is not None:
        agents.append(("target_latent", f"latent{k_star}"))
    rows = []
    for stage, agent in agents:
        for trial in target_trials.get(stage, []):
            seed = int(trial.rsplit("seed", 1)[1])
            for param, spec in params.items():
                for value in spec["values"]:
                    for episode in range(episodes):
                        base = -20.0 if agent != "native" else -30.0
                        ret = base - 5.0 * abs(value - spec["default"]) + rng.normal(0, 2.0)
                        physics = {f"physics.{n}": (value if n == param else PHYSICS[n][2]) for n in PHYSICS}
                        rows.append({"stage": stage, "agent": agent, "trial": trial, "seed": seed, "param": param,
                                     "value": value, "episode": episode, "episode_seed": 3000 + episode,
                                     "return": ret, **physics})
    pd.DataFrame(rows).to_csv(os.path.join(exp, "sweeps.csv"), index=False)
    write_json(os.path.join(exp, "sweeps.json"), {"params": params, "episodes": episodes,
                                                  "agents": [f"{s}/{t}" for s, _ in agents
                                                             for t in target_trials.get(s, [])]})
