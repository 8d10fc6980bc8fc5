"""Does tuning pay? `salas tune` on ReacherTracker4-v3, then the best config vs the preset on fresh seeds.

1. runs (or resumes) the tune of tune_configs/tune_reacher_tracker4.yaml (scaled by the flags);
2. trains the best config and the config as written (the authors' preset) over fresh seeds,
   none of which the tune saw, for the tune's budget each;
3. prints both median final returns (and every seed's).

A best config that only won on its tuning seeds does not beat the preset here. Everything lands
in the experiment's tune/ folder (run/, check_best/, check_preset/), so a rerun resumes; the
comparison is written there as check.json (and, with `--json PATH`, there too).

    .venv/bin/python -m benchmarks.experiments.tune_reacher_tracker4 --quick      # minutes: tiny budgets
    .venv/bin/python -m benchmarks.experiments.tune_reacher_tracker4              # the full tune: hours
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import yaml

from benchmarks.common import add_json_option, tune_config, write_results

#: --quick: short episodes, small nets, a few hundred steps per seed.
QUICK = ["env_config={horizon: 100, max_episode_steps: 100}", "evaluation.every=300", "evaluation.episodes=2",
         "td3.hiddens=[64, 64]", "td3.training.num_steps_sampled_before_learning_starts=200",
         "td3.training.replay_buffer_config={capacity: 20000}", "tune.num_samples=2", "tune.seeds=2",
         "tune.budget=600", "name=tune_reacher_tracker4_quick"]


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=tune_config("tune_reacher_tracker4.yaml"))
    parser.add_argument("--storage-path", default=None, help="default: the config's")
    parser.add_argument("--num-samples", type=int, default=None, help="configs to try (default: the config's)")
    parser.add_argument("--seeds", type=int, default=None, help="tuning seeds per config (default: the config's)")
    parser.add_argument("--budget", type=int, default=None, help="env steps per seed (default: the config's)")
    parser.add_argument("--fresh-seeds", type=int, default=5, help="seeds of the final comparison")
    parser.add_argument("--quick", action="store_true", help="tiny budgets, to check the script runs")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                        help="a dotted config override (repeatable), e.g. evaluation.episodes=10")
    parser.add_argument("--address", default=None, help="Ray cluster address (default: local)")
    add_json_option(parser)
    return parser.parse_args(argv)


def overrides(args: argparse.Namespace) -> list:
    out = list(QUICK) if args.quick else []
    for flag, key in (("num_samples", "tune.num_samples"), ("seeds", "tune.seeds"), ("budget", "tune.budget")):
        if getattr(args, flag) is not None:
            out.append(f"{key}={getattr(args, flag)}")
    if args.storage_path:
        out.append(f"storage_path={args.storage_path}")
    return out + list(args.sets)


def train_fresh(exp, stage: str, seeds, latent) -> np.ndarray:
    """Final eval returns of one TD3 agent per seed (Tune trials under <experiment>/tune/<stage>,
    beside the tune's own folder, so the experiment's stage readers never take them for a stage)."""
    import dataclasses

    from salas_ray import layout
    from salas_ray.pipeline.trials import run_seed_trials

    under_tune = dataclasses.replace(exp, storage_path=exp.experiment_dir, name=layout.HYPERPARAMS_DIR)
    agent = layout.NATIVE if latent is None else layout.latent_agent(latent["dim"])
    records = run_seed_trials(under_tune, stage, agent=agent, seeds=seeds, timesteps=exp.tune.budget, latent=latent)
    return np.array([r.final_return for r in sorted(records, key=lambda r: r.seed)])


def main(argv=None) -> int:
    from salas_ray import layout
    from salas_ray.pipeline.config import config_from_dict, load_config
    from salas_ray.pipeline.lock import experiment_lock
    from salas_ray.pipeline.runner import connect_ray
    from salas_ray.hyperparams.space import apply_params, flatten_space
    from salas_ray.hyperparams.run import latent_space, preflight, run_tune

    args = parse_args(argv)
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    exp = load_config(args.config, overrides(args))
    preflight(exp)
    with experiment_lock(exp.experiment_dir):
        connect_ray(args.address)
        paths = run_tune(exp)
        with open(paths["best"]) as f:
            best = yaml.safe_load(f)
        tuned = config_from_dict(apply_params(exp.to_dict(), flatten_space(best)))
        seeds = layout.seeds(exp.seed, "tuning_check", args.fresh_seeds)  # none of the tuning seeds
        latent = latent_space(exp)
        returns = {"best": train_fresh(tuned, "check_best", seeds, latent),
                   "preset": train_fresh(exp, "check_preset", seeds, latent)}
    print(f"\n{exp.env}: {exp.tune.num_samples} configs x {exp.tune.seeds} seeds tuned, "
          f"then {len(seeds)} fresh seeds ({seeds[0]}..{seeds[-1]}) x {exp.tune.budget} env steps each")
    print(f"best config: {best['td3']}")
    for name, values in returns.items():
        print(f"{name:>7}: median final return {np.median(values):9.2f}   per seed {np.round(values, 2).tolist()}")
    check = {"env": exp.env, "num_samples": exp.tune.num_samples, "tuning_seeds": exp.tune.seeds,
             "budget": exp.tune.budget, "fresh_seeds": list(seeds), "best_td3": best["td3"],
             "final_returns": {k: v.tolist() for k, v in returns.items()},
             "median_final": {k: float(np.median(v)) for k, v in returns.items()}}
    write_results(os.path.join(exp.experiment_dir, layout.HYPERPARAMS_DIR, "check.json"), check)
    write_results(args.json, check)
    return 0


if __name__ == "__main__":
    sys.exit(main())
