"""`salas tune CONFIG [key=value ...]`: the hyperparameter search of a config's `tune:` section."""

from __future__ import annotations

import argparse
import os


def add_tune_parser(subparsers) -> argparse.ArgumentParser:
    tune = subparsers.add_parser(
        "tune",
        help="search TD3 hyperparameters over a config's tune: section (several seeds per config)",
        description="Hyperparameter search over the `tune:` section of an experiment config: every sampled "
        "config trains tune.seeds TD3 agents for tune.budget env steps each and is judged by the median over "
        "them. Outputs: STORAGE_PATH/NAME/tune/ (Tune's folder), tune_results.csv, best_config.yaml and "
        "figures/tune_*.png; running the same command again resumes where it stopped.",
    )
    tune.add_argument("config", help="experiment YAML with a tune: section, e.g. tune_configs/tune_smoke.yaml, or a "
                      "shipped config by name, e.g. tune_smoke (`salas configs`)")
    tune.add_argument("overrides", nargs="*", metavar="key=value",
                      help="dotted overrides of any config field, e.g. tune.num_samples=8 tune.budget=20000")
    tune.add_argument("--storage-path", default=None, help="where experiment folders go (default: the config's)")
    tune.add_argument("--name", default=None, help="experiment folder name (default: the config's name)")
    tune.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else local)")
    tune.add_argument("--no-dashboard", dest="dashboard", action="store_false",
                      help="start the local Ray without its dashboard; not with --address")
    return tune


def cmd_tune(args: argparse.Namespace) -> int:
    """Check everything (config, Optuna, latent spaces) before Ray starts, then run or resume."""
    from salas_ray.pipeline import load_config
    from salas_ray.pipeline.runner import cli_overrides, driver, exit_status
    from salas_ray.hyperparams.run import TuneFailed, preflight, run_tune

    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # Tune's classic table, with the tune's columns

    def tune() -> None:
        exp = load_config(args.config, cli_overrides(args.overrides, args.storage_path, args.name))
        preflight(exp)
        with driver(exp, args.address, "tune of", command="tune", dashboard=args.dashboard):
            paths = run_tune(exp)
        for label, path in paths.items():
            print(f"[salas] {label}: {path}")

    return exit_status(tune, failures=(TuneFailed,))
