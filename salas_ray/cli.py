"""The ``salas`` command line.

    salas run CONFIG [options] [key=value ...]   run (or resume) a SALAS experiment
    salas tune CONFIG [options] [key=value ...]  search TD3 hyperparameters (the config's tune: section)
    salas status EXPERIMENT_DIR                  what is done, what is running, the search log
    salas report EXPERIMENT_DIR                  figures and report.md from what is on disk so far
    salas plan CONFIG [options] [key=value ...]  env steps and core-hours per stage, before anything runs
    salas train ENV [options]                    train one TD3 agent on a SALAS (or any) env
    salas envs                                   list the SALAS envs and their physics tables
    salas configs                                list the shipped experiment configs (CONFIG may be a name)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import List, Optional


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="salas",
        description="SALAS on Ray: TD3 agents, latent action spaces and the binary search.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser(
        "run",
        help="run or resume a SALAS experiment from a YAML config",
        description="Run the SALAS pipeline (or one stage of it) from a YAML config in tune_configs/. "
        "Outputs go to STORAGE_PATH/NAME; running the same command again resumes where it stopped. "
        "Uses a local Ray instance (with the dashboard), or a cluster when --address or RAY_ADDRESS is set.",
    )
    run.add_argument("config", help="experiment YAML, e.g. tune_configs/smoke.yaml, or a shipped config by name, "
                     "e.g. smoke (`salas configs` lists them)")
    run.add_argument("overrides", nargs="*", metavar="key=value",
                     help="dotted overrides of any config field, e.g. budgets.target=50000 search.early_stop=false")
    run.add_argument("--stage", action="append", default=None,
                     help="run only this stage (repeatable); default: the config's stages in order")
    run.add_argument("--storage-path", default=None, help="where experiment folders go (default: the config's)")
    run.add_argument("--name", default=None, help="experiment folder name (default: the config's name)")
    run.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else local)")
    run.add_argument("--no-dashboard", dest="dashboard", action="store_false",
                     help="start the local Ray without its dashboard (about 4 CPU s less per launch, and its idle "
                     "load); not with --address")
    run.add_argument("--from", dest="reuse_from", default=None, metavar="EXPERIMENT_DIR",
                     help="take the finished upstream stages (native-source .. latent-spaces) of another experiment "
                     "whose config agrees on them, instead of running them (for ablations; that folder is not changed)")
    run.add_argument("--job-metadata", action="store_true",
                     help="print the job metadata this run gives Ray (as JSON) and exit, for `ray job submit "
                     "--metadata-json`, whose Jobs row shows the submission's metadata")

    status = sub.add_parser("status", help="show what an experiment has done so far",
                            description="Each stage done, running or waiting, its env steps against `salas plan`'s, "
                            "the measured rate and an ETA; the search's bracket and decisions; trials per stage. "
                            "Reads the folder only (no Ray): works from another shell while it runs.")
    status.add_argument("experiment_dir")
    status.add_argument("--watch", nargs="?", type=float, const=5.0, default=None, metavar="SECONDS",
                        help="redraw every SECONDS (default 5) until the experiment is done or Ctrl-C")

    report = sub.add_parser("report", help="write the figures and report.md of an experiment",
                            description="Figures (PNG and PDF under EXPERIMENT_DIR/figures) and EXPERIMENT_DIR/report.md "
                            "from whatever the experiment has on disk; a running or half-finished experiment "
                            "gets a partial report that says what is missing.")
    report.add_argument("experiment_dir")

    train = sub.add_parser(
        "train",
        help="train one TD3 agent and report deterministic evaluations",
        description="Train one TD3 agent (RLlib new API stack) on a local Ray instance, "
        "evaluating the deterministic policy every --eval-every env steps.",
    )
    train.add_argument("env", help="env id, e.g. salas/ReacherTracker4-v3, salas/Swimmer20-v3, Pendulum-v1")
    train.add_argument("--timesteps", type=_positive_int, default=20_000, help="env steps to train (default 20000)")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--physics", default="source",
                       help="SALAS envs only: source, target, or fixed values as name=value,... (default source)")
    train.add_argument("--preset", default="auto",
                       help="hyperparameters: auto (the authors' for SALAS envs, TD3 defaults otherwise), "
                       "none, reacher_tracker, swimmer or ant")
    train.add_argument("--learning-starts", type=_non_negative_int, default=None,
                       help="random-action warm-up steps (default: the preset's, capped at a tenth of --timesteps)")
    train.add_argument("--eval-every", type=_positive_int, default=None,
                       help="env steps between evaluations (default: a tenth of --timesteps)")
    train.add_argument("--eval-episodes", type=_positive_int, default=10)
    train.add_argument("--bf16", choices=["auto", "on", "off"], default="off",
                       help="bf16 hidden matmuls in the learner, an opt-in (auto: on CPUs with AMX); "
                       "default off: fp32, the paper's numerics")
    train.add_argument("--latent", default=None, metavar="LATENT_SPACES.npz:DIM",
                       help="act in latent space DIM of a latent_spaces.npz (e.g. an experiment's): one latent "
                       "agent, no YAML; DIM native_plus_mu: the paper's W = I baseline")
    train.add_argument("--output", default=None, help="write the final checkpoint to this folder")

    plan = sub.add_parser(
        "plan", help="what an experiment will cost: env steps and core-hours per stage",
        description="Env steps per stage (without early stop, and expected with it) and core-hours, from the "
        "config alone plus a short TD3 throughput measurement on this machine (or --steps-per-second).")
    plan.add_argument("config", help="experiment YAML, or a shipped config by name (`salas configs`)")
    plan.add_argument("overrides", nargs="*", metavar="key=value")
    plan.add_argument("--steps-per-second", type=float, default=None,
                      help="TD3 training env steps/s of one trial on one core (default: measure it here)")
    plan.add_argument("--rollout-steps-per-second", type=float, default=None,
                      help="evaluation/rollout env steps/s (no updates) of one trial on one core (default: measure)")
    plan.add_argument("--startup-cpu-s", type=float, default=None,
                      help="CPU seconds a trial process spends starting (imports, building TD3) (default: measure)")
    plan.add_argument("--measure-steps", type=_positive_int, default=2000,
                      help="env steps of the throughput measurement (default 2000)")
    plan.add_argument("--decide-at", type=float, default=None,
                      help="with early stop, the search decides at this fraction of the latent budget (default "
                      "0.25: where the published searches decided, salas_ray.pipeline.plan.DECIDE_AT)")
    plan.add_argument("--json", action="store_true", help="print the plan as JSON")

    sub.add_parser("envs", help="list the SALAS envs and their randomized physics parameters")
    grafana = sub.add_parser("grafana", help="the Grafana dashboard of a SALAS run: its path, or installed beside Ray's",
                             description="Prints the path of the Grafana dashboard JSON shipped with salas (the search's "
                             "bracket and dims against beta, each stage's progress and steps/s, every trial). --install "
                             "copies it into the dashboards folder Ray provisions Grafana from (RAY_METRICS_GRAFANA_"
                             "DASHBOARD_OUTPUT_DIR, else <Ray temp dir>/session_latest/metrics/grafana/dashboards).")
    grafana.add_argument("--install", action="store_true", help="copy it beside Ray's own dashboards")
    grafana.add_argument("--ray-temp-dir", default=None,
                         help="Ray's temp dir (ray start --temp-dir; default $RAY_TMPDIR/ray, else /tmp/ray)")
    sub.add_parser("configs", help="list the experiment configs shipped with salas (run one by name)",
                   description="The experiment YAMLs shipped inside the package, each with its opening comment. "
                   "Every command that takes a CONFIG takes one of these names (salas run smoke) or a path.")
    from salas_ray.hyperparams.cli import add_tune_parser

    add_tune_parser(sub)
    return parser


def _physics_arg(text: str):
    if text in ("source", "target"):
        return text
    values = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"salas: --physics {text!r}: expected source, target or name=value[,name=value]")
        values[name.strip()] = float(value)
    return values


def _latent_arg(text: str):
    """--latent PATH:DIM as the pipeline's latent spec ({"path", "dim"} or the native + mu kind)."""
    path, sep, dim = text.rpartition(":")
    if not sep or not path:
        raise ValueError(f"--latent {text!r}: expected LATENT_SPACES.npz:DIM, e.g. salas_results/rt4/latent_spaces.npz:2")
    if not os.path.isfile(path):
        raise ValueError(f"--latent {text!r}: no file {path!r}; run the latent-spaces stage of an experiment first")
    if dim == "native_plus_mu":
        return {"path": os.path.abspath(path), "kind": "native_plus_mu"}
    if not dim.isdigit() or int(dim) < 1:
        raise ValueError(f"--latent {text!r}: DIM must be a latent dimension >= 1 or native_plus_mu, got {dim!r}")
    return {"path": os.path.abspath(path), "dim": int(dim)}


def _with_mkl_kernels_here(exp, args: argparse.Namespace) -> None:
    """For a command that trains TD3 in its own process: with resources.mkl_kernels, that process
    starts again with MKL's preload (the `salas` command only, never main() called from Python)."""
    if exp.resources.mkl_kernels and args.own_process:
        from salas_ray import mkl_kernels

        mkl_kernels.restart_with_preload()


def cmd_plan(args: argparse.Namespace) -> int:
    import json

    from salas_ray.pipeline import ConfigError, load_config
    from salas_ray.pipeline.plan import DECIDE_AT, format_plan, measure_throughput, plan

    args.decide_at = DECIDE_AT if args.decide_at is None else args.decide_at
    if not 0 < args.decide_at <= 1:
        print(f"salas: --decide-at must be in (0, 1], got {args.decide_at}", file=sys.stderr)
        return 2
    try:
        exp = load_config(args.config, args.overrides)
        from salas_ray.pipeline import stage_table

        stage_table.check_budgets(exp)  # as `salas run` would
    except ConfigError as err:
        print(f"salas: {err}", file=sys.stderr)
        return 2
    given = {"train": args.steps_per_second, "rollout": args.rollout_steps_per_second,
             "startup_cpu_s": args.startup_cpu_s}
    if any(v is not None and v <= 0 for v in given.values()):
        print("salas: --steps-per-second, --rollout-steps-per-second and --startup-cpu-s must be > 0",
              file=sys.stderr)
        return 2
    throughput = dict(given)
    if None in given.values():
        _with_mkl_kernels_here(exp, args)  # measured in this process: with the trials' kernels
        print(f"[salas] measuring TD3 throughput on {exp.env} ({args.measure_steps} env steps) ...", file=sys.stderr)
        measured = measure_throughput(exp, args.measure_steps, startup=args.startup_cpu_s is None)
        throughput = {k: v if v is not None else measured[k] for k, v in given.items()}
        throughput["mkl_preload"] = measured["mkl_preload"]
    result = plan(exp, throughput, args.decide_at)
    print(json.dumps(result, indent=1) if args.json else "\n".join(format_plan(result)))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """One TD3 agent, built as the pipeline builds a trial's (`pipeline.trials.td3_config`)."""
    import ray
    import torch

    from salas_ray.envs.registration import is_salas_env
    from salas_ray.pipeline import ConfigError
    from salas_ray.pipeline.config import config_from_dict, native_action_dim, preset_name, validate_td3
    from salas_ray.pipeline.trials import td3_config
    from salas_ray.td3 import EVAL_ENV_STEPS

    eval_every = args.eval_every or max(1, args.timesteps // 10)
    precision = {"auto": "bf16-auto", "on": "bf16", "off": "fp32"}[args.bf16]
    spec = {"name": "train", "env": args.env, "evaluation": {"every": eval_every, "episodes": args.eval_episodes},
            "td3": {"preset": None if args.preset == "none" else args.preset, "precision": precision}}
    try:
        exp = config_from_dict(spec)
        native_action_dim(exp.env, exp.env_config)  # a known env, or one clear line
        validate_td3(exp.td3)
        latent = _latent_arg(args.latent) if args.latent else None
        physics = _physics_arg(args.physics) if is_salas_env(exp.env) else "source"
        config = td3_config(exp, physics=physics, latent=latent)
        learning_starts = args.learning_starts
        if learning_starts is None:  # the preset's warm-up, at most a tenth of the run
            learning_starts = min(config.num_steps_sampled_before_learning_starts, args.timesteps // 10)
        config.training(num_steps_sampled_before_learning_starts=learning_starts).debugging(seed=args.seed)
        config.validate()
    except (ConfigError, ValueError) as err:
        print(f"salas: {err}", file=sys.stderr)
        return 2
    preset = preset_name(exp.env, exp.td3.preset) or "none"
    _with_mkl_kernels_here(exp, args)  # it trains in this process

    torch.set_num_threads(1)
    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    algo = config.build_algo()
    print(f"training TD3 on {args.env} (preset {preset}, seed {args.seed}) for {args.timesteps} env steps; "
          f"{learning_starts} random warm-up steps, evaluation every {eval_every} steps over "
          f"{args.eval_episodes} deterministic episodes")
    print(f"{'env steps':>10} {'eval return':>12} {'train return':>13} {'steps/s':>8}")
    steps, start = 0, time.perf_counter()
    result = {}
    while steps < args.timesteps:
        result = algo.train()
        steps = int(result["env_runners"]["num_env_steps_sampled_lifetime"])
        evaluation = result.get("evaluation", {})
        eval_return = evaluation.get("env_runners", {}).get("episode_return_mean", math.nan)
        train_return = result["env_runners"].get("episode_return_mean", math.nan)
        print(f"{int(evaluation.get(EVAL_ENV_STEPS, steps)):>10} {eval_return:>12.2f} {train_return:>13.2f} "
              f"{steps / (time.perf_counter() - start):>8.1f}", flush=True)
    if args.output:
        from salas_ray.atomic import write_dir_atomically

        target = os.path.abspath(args.output)
        write_dir_atomically(target, algo.save_to_path)  # never half a checkpoint on disk
        print(f"checkpoint: {target}")
    algo.stop()
    return 0


def cmd_envs(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import salas_ray.envs  # noqa: F401
    from salas_ray.envs.physics import PHYSICS_PARAMS

    for env_id in sorted(k for k in gym.registry if k.startswith("salas/")):
        print(env_id)
    for family, params in PHYSICS_PARAMS.items():
        print(f"\n{family} physics:")
        for p in params:
            print(f"  {p.name:<11} [{p.low:g}, {p.high:g}] default {p.default:g}  {p.description}")
    from salas_ray.envs.physics_table import describe_fields

    print("\nany other MuJoCo env (e.g. Hopper-v5): declare a `physics:` table in the experiment config,")
    print("  name: {field: F, names: all | [..], range: [lo, hi], mode: scale | absolute, default: v}; fields:")
    for line in describe_fields():
        print(f"  {line}")
    return 0


def cmd_configs(args: argparse.Namespace) -> int:
    """The shipped configs, so that a fresh install shows what `salas run NAME` can run."""
    from salas_ray.pipeline.config import shipped_configs
    from salas_ray.pipeline.config.shipped import shipped_dir, summary

    configs = shipped_configs()
    if not configs:
        print("salas: this install ships no experiment configs; pass the path of a YAML file", file=sys.stderr)
        return 1
    width = max(len(name) for name in configs)
    for name, path in configs.items():
        print(f"{name:<{width}}  {summary(path)}".rstrip())
    print(f"\nrun one by name (salas run smoke, salas plan reacher_tracker4) or copy one from {shipped_dir()} "
          "and edit it")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from salas_ray.pipeline import STAGES, ConfigError, load_config
    from salas_ray.pipeline.runner import cli_overrides, driver, exit_status, run_experiment

    # Tune's classic console table, with SALAS's columns (seed, env steps, eval return).
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")

    def run() -> None:
        exp = load_config(args.config, cli_overrides(args.overrides, args.storage_path, args.name))
        for stage in args.stage or ():
            if stage not in STAGES:
                raise ConfigError(f"--stage {stage!r}: unknown stage; stages: {', '.join(STAGES)}")
        from salas_ray.pipeline import stage_table

        stage_table.check_budgets(exp, args.stage)  # before Ray starts
        if args.job_metadata:  # what `ray job submit --metadata-json` takes; nothing runs
            import json

            from salas_ray.pipeline.dashboard import job_metadata

            print(json.dumps(job_metadata(exp)))
            return
        if args.reuse_from:  # refused before Ray starts when the natives differ
            from salas_ray.pipeline.reuse import reusable_stages, source_config

            reusable_stages(exp, source_config(args.reuse_from))
        with driver(exp, args.address, "experiment", dashboard=args.dashboard):
            run_experiment(exp, args.stage, reuse_from=args.reuse_from)

    return exit_status(run)


def cmd_status(args: argparse.Namespace) -> int:
    from salas_ray import layout

    root = os.path.abspath(args.experiment_dir)
    if not os.path.isfile(os.path.join(root, layout.CONFIG)):
        print(f"salas: {root} is not a SALAS experiment folder (no {layout.CONFIG})", file=sys.stderr)
        return 2
    if args.watch is not None and args.watch <= 0:
        print(f"salas: --watch must be > 0 seconds, got {args.watch:g}", file=sys.stderr)
        return 2
    from salas_ray.pipeline import ConfigError
    from salas_ray.pipeline.plan import stage_costs
    from salas_ray.pipeline.reuse import source_config

    try:
        exp = source_config(root)
    except (ConfigError, ValueError, TypeError) as err:
        print(f"salas: {root}/{layout.CONFIG}: {err}", file=sys.stderr)
        return 2
    costs = stage_costs(exp)  # the plan's model, once
    if args.watch is None:
        print("\n".join(_status_lines(root, exp, costs)))
        return 0
    try:
        while True:
            lines, done = _status_lines(root, exp, costs, trials=False, with_done=True)
            clear = "\033[H\033[J" if sys.stdout.isatty() else ""  # a log file gets one drawing after another
            print(clear + time.strftime("%H:%M:%S ") + "\n".join(lines), flush=True)
            if done:
                return 0
            time.sleep(args.watch)
    except KeyboardInterrupt:
        print()
        return 0


def _status_lines(root: str, exp, costs, trials: bool = True, with_done: bool = False):
    """`salas status`'s text: the progress of each stage, then artifacts and trials (not in --watch)."""
    from salas_ray import layout
    from salas_ray.pipeline.progress import format_progress, progress
    from salas_ray.pipeline.stage_table import stage_files
    from salas_ray.tune_io.trial_folders import read_trials

    p = progress(root, exp, costs=costs)
    lines = [f"experiment: {root}", *format_progress(p)]
    if trials:
        for name in [done for _, done, _ in stage_files() if not done.endswith("/") and done != layout.REPORT]:
            lines.append(f"  {'present' if os.path.exists(os.path.join(root, name)) else 'missing':<8} {name}")
        for stage_dir in layout.trial_folders(root):
            records = read_trials(os.path.join(root, stage_dir))
            if records:
                done = sum(1 for r in records if r.checkpoint and not r.error)
                failed = sum(1 for r in records if r.error)
                lines.append(f"  {stage_dir}: {len(records)} trials ({done} with a checkpoint, {failed} errored)")
                for r in records:
                    last = f"{r.returns[-1]:.1f} at {r.steps[-1]}" if len(r.returns) else "no evaluation yet"
                    lines.append(f"    {r.name:<22} {last}")
    if with_done:
        return lines, p.done or (not p.driver_alive and any(r.state == "failed" for r in p.stages))
    return lines


def cmd_report(args: argparse.Namespace) -> int:
    from salas_ray import layout

    root = os.path.abspath(args.experiment_dir)
    if not os.path.isfile(os.path.join(root, layout.CONFIG)):
        what = "does not exist" if not os.path.isdir(root) else f"is not a SALAS experiment folder (no {layout.CONFIG})"
        print(f"salas: {root} {what}; pass the folder `salas run` made, e.g. ~/salas_results/smoke",
              file=sys.stderr)
        return 2
    from salas_ray.analysis.report import write_report
    from salas_ray.pipeline.stage_table import stage_files

    print(write_report(root, stages=stage_files()))
    return 0


def cmd_grafana(args: argparse.Namespace) -> int:
    from salas_ray.pipeline.dashboard import GRAFANA_DASHBOARD, install_grafana_dashboard

    if not args.install:
        print(GRAFANA_DASHBOARD)
        return 0
    try:
        print(install_grafana_dashboard(args.ray_temp_dir))
    except FileNotFoundError as err:
        print(f"salas: {err}", file=sys.stderr)
        return 2
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    # Overrides may come after options (`salas run C --name N a.b=1`), which argparse's
    # positional matching does not allow: collect the leftover key=value items here.
    args, extra = parser.parse_known_args(argv)
    # The `salas` command itself (not main() called from Python), so a restart of the process
    # (`salas plan`'s, for MKL's preload) starts the same command again.
    args.own_process = argv is None
    if args.command in ("run", "tune", "plan"):
        args.overrides += [item for item in extra if "=" in item and not item.startswith("-")]
        extra = [item for item in extra if item not in args.overrides]
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    from salas_ray.hyperparams.cli import cmd_tune

    commands = {"run": cmd_run, "status": cmd_status, "report": cmd_report, "train": cmd_train, "envs": cmd_envs,
                "tune": cmd_tune, "plan": cmd_plan, "configs": cmd_configs, "grafana": cmd_grafana}
    if args.command not in commands:
        parser.print_help()
        return 0
    return commands[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
