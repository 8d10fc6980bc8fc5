"""Does `salas plan` hold? A finished experiment's wall time per stage against its plan.

For each stage of the experiment folder (its frozen config, `summary.json`'s stage wall times and
CPU use, its trials' env steps), two predictions of the stage's wall time on the run's CPUs:

* **plan**: `salas plan`'s expected env steps (search decisions at `--decide-at` of the latent
  budget), at the throughputs `salas plan` measures (the config's own TD3 and rollout round);
* **model**: the same throughputs applied to the env steps the run really took (its search
  decided where it did) and their evaluations, so a miss here is the throughput model's, not the
  guess of where the search decides.

Each is (training steps / train rate + rollout steps / rollout rate + trials started x a trial's
start-up CPU) / CPUs, as `salas plan`'s core-hours over the CPUs; the model's trials started are
those the run started (their first results), the plan's its count. Prints the three per stage and the ratios predicted / actual (issue
29's goal: within about 20%). The throughput measurement runs here and now: run it on the machine
the experiment ran on, alone.

    python -m benchmarks.experiments.plan_check EXPERIMENT_DIR [--steps-per-second X --rollout-steps-per-second Y
        --startup-cpu-s Z] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from typing import Dict, List

from benchmarks.common import add_json_option, local_ray, write_results

TRAINING_STAGES = ("native-source", "search", "target")


def started_trials(experiment_dir: str) -> Dict[str, List[float]]:
    """{stage: the start-up CPU seconds of each trial process it started} (restores included)."""
    from salas_ray.pipeline import stage_table
    from salas_ray.pipeline.utilisation import trial_startups

    return {stage: [cpu for _, cpu in trial_startups(experiment_dir, stage)] for stage in stage_table.NAMES}


def _median(values: List[float]) -> float:
    return statistics.median(values) if values else float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment_dir")
    parser.add_argument("--steps-per-second", type=float, default=None, help="TD3 env steps/s (default: measure)")
    parser.add_argument("--rollout-steps-per-second", type=float, default=None, help="rollout env steps/s (default: measure)")
    parser.add_argument("--startup-cpu-s", type=float, default=None, help="a trial's start-up CPU s (default: measure)")
    parser.add_argument("--decide-at", type=float, default=None, help="default: salas plan's (plan.DECIDE_AT)")
    add_json_option(parser)
    args = parser.parse_args(argv)

    from salas_ray.pipeline.plan import DECIDE_AT, _horizon, measure_throughput, plan
    from salas_ray.pipeline.reuse import source_config

    exp = source_config(args.experiment_dir)
    args.decide_at = DECIDE_AT if args.decide_at is None else args.decide_at
    with open(os.path.join(args.experiment_dir, "summary.json")) as f:
        summary = json.load(f)
    if args.steps_per_second and args.rollout_steps_per_second and args.startup_cpu_s:
        rates = {"train": args.steps_per_second, "rollout": args.rollout_steps_per_second,
                 "startup_cpu_s": args.startup_cpu_s}
    else:
        local_ray(1)
        rates = measure_throughput(exp)
    planned = {row["stage"]: row for row in plan(exp, rates, args.decide_at)["stages"]}
    horizon = _horizon(exp)
    rows = []
    startups = started_trials(args.experiment_dir)
    print(f"{exp.name}: throughput train {rates['train']:,.0f}, rollout {rates['rollout']:,.0f} env steps/s per core; "
          f"a trial's start-up {rates['startup_cpu_s']:.1f} CPU s (the run's trials: median "
          f"{_median([c for cs in startups.values() for c in cs]):.1f})")
    print(f"{'stage':<16}{'actual':>9}{'plan':>9}{'plan/act':>9}{'model':>9}{'model/act':>10}{'CPU use':>9}")
    for stage, info in summary["stages"].items():
        if stage not in planned or not info.get("cpu_wall_s"):
            continue
        row = planned[stage]
        cpus = info.get("cpus") or 1.0
        rollout_s = row["rollout_steps"] / rates["rollout"]
        startup = rates["startup_cpu_s"]
        plan_s = (row["train_expected"] / rates["train"] + rollout_s + row["trial_starts"] * startup) / cpus
        took = summary.get("timesteps", {}).get(stage, 0) if stage in TRAINING_STAGES else 0
        # a training stage's evaluations: episodes x horizon every `evaluation.every` steps it took
        evaluated = took * exp.evaluation.episodes * horizon / exp.evaluation.every if took else row["rollout_steps"]
        model_s = (took / rates["train"] + evaluated / rates["rollout"] + len(startups.get(stage, ())) * startup) / cpus
        actual = info["cpu_wall_s"]
        rows.append({"stage": stage, "actual_s": actual, "plan_s": plan_s, "model_s": model_s,
                     "plan_over_actual": plan_s / actual, "model_over_actual": model_s / actual,
                     "train_steps_planned": row["train_expected"], "train_steps_taken": took,
                     "trials_planned": row["trial_starts"], "trials_started": len(startups.get(stage, ())),
                     "rollout_steps": row["rollout_steps"], "cpus": cpus,
                     "cpu_utilisation": info.get("cpu_utilisation")})
        print(f"{stage:<16}{actual:>8,.0f}s{plan_s:>8,.0f}s{plan_s / actual:>9.2f}{model_s:>8,.0f}s"
              f"{model_s / actual:>10.2f}{info.get('cpu_utilisation') or 0:>9.2f}")
    actual = sum(r["actual_s"] for r in rows)
    total = {"actual_s": actual, "plan_s": sum(r["plan_s"] for r in rows), "model_s": sum(r["model_s"] for r in rows)}
    print(f"{'total':<16}{actual:>8,.0f}s{total['plan_s']:>8,.0f}s{total['plan_s'] / actual:>9.2f}"
          f"{total['model_s']:>8,.0f}s{total['model_s'] / actual:>10.2f}")
    write_results(args.json, {"experiment": exp.name, "throughput": rates, "decide_at": args.decide_at,
                              "stages": rows, "total": total})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
