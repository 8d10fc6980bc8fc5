"""One stage of an experiment run on two kernel paths, back to back: its wall time per path.

`salas plan` prices the paper's configs at each path's measured throughput (plan_costs); this is
the check on a real run: the same stage of the same config, once per path, alone on the machine,
and the ratio of their wall times beside the ratio of the rates `salas plan` measured.

    # each path into its own folder (from a worktree of a fixed commit), then:
    python -m benchmarks.experiments.stage_walls publish --stage native-source \\
        --run generic=~/salas_results/rt4_stage_generic/reproduce_rt4 \\
        --run preload=~/salas_results/rt4_stage_preload/reproduce_rt4 \\
        --plans docs/results/plan_costs_default/reacher_tracker4 docs/results/rt4_stage_default

`publish` copies each run's summary.json and config.yaml into OUT/<label>/ and writes OUT/README.md
from those copies (`table OUT` rewrites it from them alone). `--plans PREFIX` reads PREFIX.mkl.json
and PREFIX.mkl-preload.json, the plan_costs files of the same env, for the rates' ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from typing import Dict, List, Optional

import yaml

from salas_ray.atomic import write_atomically, write_json, write_text


def _row(label: str, run_dir: str, stage: str) -> Dict:
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    info = summary["stages"].get(stage) or {}
    if not info.get("done"):
        raise SystemExit(f"stage_walls: {stage} is not done in {run_dir}: run it to the end first")
    steps = summary.get("timesteps", {}).get(stage)  # its trials' last results
    if steps is None:
        raise SystemExit(f"stage_walls: {run_dir}/summary.json has no env steps for {stage} (timesteps)")
    environment = summary["runs"][-1]["environment"]
    return {"label": label, "wall_s": info["last_run_wall_s"], "cpu_utilisation": info.get("cpu_utilisation"),
            "cpus": info.get("cpus"), "startup_s": info.get("startup_s"), "env_steps": int(steps),
            "core_hours": info["cpu_s"] / 3600 if info.get("cpu_s") is not None else None,
            "env_steps_per_s": int(steps) / info["last_run_wall_s"], "commit": environment["commit"]["sha"][:7],
            "cpu": environment["cpu"]["model"], "workers_preload": environment.get("mkl", {}).get("workers_preload"),
            "launches": len(summary["runs"])}


def _plan_measure_steps() -> int:
    """How many env steps `salas plan` times by default (its --measure-steps)."""
    import inspect

    from salas_ray.pipeline.plan import measure_throughput

    return inspect.signature(measure_throughput).parameters["steps"].default


def _plan_stage(config_path: str, stage: str, throughput: Dict) -> Optional[Dict]:
    """The stage's row of `salas plan` (its env steps, trial starts and core-hours) for the run's
    own config, priced at `throughput` (a plan file's)."""
    from salas_ray.pipeline import load_config
    from salas_ray.pipeline.plan import plan

    return next((r for r in plan(load_config(config_path), throughput)["stages"] if r["stage"] == stage), None)


def _copy(src: str, dst: str) -> None:
    write_atomically(dst, lambda tmp: shutil.copyfile(src, tmp))  # whole or absent


def publish(stage: str, runs: List[str], out: str, plans: Optional[str], note: str = "") -> str:
    os.makedirs(out, exist_ok=True)
    meta = {"stage": stage, "runs": [], "note": note}
    for spec in runs:
        label, _, path = spec.partition("=")
        path = os.path.expanduser(path)
        if not label or not os.path.isfile(os.path.join(path, "summary.json")):
            raise SystemExit(f"stage_walls: --run {spec!r}: want LABEL=EXPERIMENT_DIR (a folder with summary.json)")
        os.makedirs(os.path.join(out, label), exist_ok=True)
        for name in ("summary.json", "config.yaml"):
            _copy(os.path.join(path, name), os.path.join(out, label, name))
        meta["runs"].append(label)
    if plans:
        for path in ("mkl", "mkl-preload"):
            _copy(f"{plans}.{path}.json", os.path.join(out, f"plan.{path}.json"))
    write_json(os.path.join(out, "stage_walls.json"), meta)
    return table(out)


def table(out: str) -> str:
    with open(os.path.join(out, "stage_walls.json")) as f:
        meta = json.load(f)
    stage = meta["stage"]
    rows = [_row(label, os.path.join(out, label), stage) for label in meta["runs"]]
    config_path = os.path.join(out, rows[0]["label"], "config.yaml")
    with open(config_path) as f:
        name = yaml.safe_load(f)["name"]
    lines = [f"# {stage} of {name} on each kernel path, back to back (issue 36, section 3)", "",
             f"Each run is `salas run tune_configs/{name}.yaml --stage {stage}` into a fresh folder, on "
             f"{rows[0]['cpu']} ({rows[0]['cpus']:g} CPUs), at commit {rows[0]['commit']}"
             + (f"; {meta['note']}" if meta.get("note") else "") + ". Every number here is computed by "
             "`python -m benchmarks.experiments.stage_walls table` from the files in this folder.", "",
             "| path | workers preloaded | env steps | wall s | env steps/s | CPU use (of the CPUs) | core-hours | "
             "start-up s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['workers_preload']} | {r['env_steps']:,} | {r['wall_s']:,.1f} | "
                     f"{r['env_steps_per_s']:,.0f} | {r['cpu_utilisation']:.2f} | {r['core_hours']:.3f} | "
                     f"{r['startup_s']:.1f} |")
    data = {"stage": stage, "rows": rows}
    if len(rows) == 2:
        ratio = rows[1]["wall_s"] / rows[0]["wall_s"]
        data["wall_ratio"] = ratio
        data["rate_ratio"] = rows[1]["env_steps_per_s"] / rows[0]["env_steps_per_s"]
        lines += ["", f"Wall time, {rows[1]['label']} / {rows[0]['label']}: **{ratio:.2f}** "
                      f"({rows[1]['label']} runs {data['rate_ratio']:.2f}x the "
                      f"env steps/s of {rows[0]['label']})."]
    plan_paths = [os.path.join(out, f"plan.{p}.json") for p in ("mkl", "mkl-preload")]
    if all(os.path.isfile(p) for p in plan_paths):
        throughputs = []
        for p in plan_paths:
            with open(p) as f:
                throughputs.append(json.load(f)["throughput"])
        rates = [tp["train"] for tp in throughputs]
        data["plan_train_rate_ratio"] = rates[0] / rates[1]
        lines += ["", f"`salas plan`'s TD3 rates for the same env (one trial on one core; "
                      f"[plan_costs_default](../plan_costs_default/README.md)): {rates[0]:.0f} (mkl) and {rates[1]:.0f} "
                      f"(mkl-preload) env steps/s, a ratio of {rates[0] / rates[1]:.2f}, which is what the plan "
                      "expects of a stage's wall time that is all TD3 training."]
        priced = [_plan_stage(config_path, stage, tp) for tp in throughputs]
        if None not in priced:  # the plan's cost of this very stage, at those rates
            stage_row, hours = priced[0], [row["core_hours_upper"] for row in priced]
            data["plan_stage_core_hours"] = hours
            data["plan_stage_core_hours_ratio"] = hours[1] / hours[0]
            lines += ["", f"Priced by the plan at those rates, this stage ({stage_row['train_upper']:,} training and "
                          f"{stage_row['rollout_steps']:,} evaluation env steps, {stage_row['trial_starts']} trial "
                          f"starts) costs {hours[0]:.3f} core-hours (mkl) and {hours[1]:.3f} (mkl-preload): a "
                          f"ratio of **{hours[1] / hours[0]:.2f}**, against the measured {data.get('wall_ratio', 0):.2f}."]
            if len(rows) == 2 and all(r["core_hours"] for r in rows):
                over = [r["core_hours"] / h for r, h in zip(rows, hours)]
                data["measured_over_plan_core_hours"] = over
                lines += ["", f"Measured core-hours over the plan's: {rows[0]['label']} {over[0]:.2f}, {rows[1]['label']} "
                              f"{over[1]:.2f}. The plan prices one trial alone on one core; here five trials share "
                              "two. That sharing costs the preload's matmuls more than the generic path's is a "
                              "hypothesis no run here has tested."]
    remeasured = sorted(name for name in os.listdir(out) if name.startswith("plan_now."))
    if remeasured:
        by_label: Dict[str, List[float]] = {}
        for name in remeasured:  # plan_now.<label>.<n>.json: `salas plan --json` of the run's own config
            with open(os.path.join(out, name)) as f:
                by_label.setdefault(name.split(".")[1], []).append(json.load(f)["throughput"]["train"])
        data["plan_now_train_rates"] = by_label
        data["plan_measure_steps"] = _plan_measure_steps()
        shown = "; ".join(f"{label} {', '.join(f'{r:.0f}' for r in rates)}" for label, rates in by_label.items())
        lines += ["", f"`salas plan`'s own measurement on this config (`plan_now.*.json`, run right after the stages, "
                      f"twice per path): {shown} env steps/s. Its {data['plan_measure_steps']:,}-step measurement "
                      "spreads more than "
                      "the two paths differ on this VM; the stage's minutes of training do not."]
    text = "\n".join(lines) + "\n"
    write_text(os.path.join(out, "README.md"), text, suffix=".md")
    write_json(os.path.join(out, "table.json"), data)
    print(text)
    return text


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("publish", help="copy each run's summary and config into OUT, and write OUT/README.md")
    p.add_argument("out")
    p.add_argument("--stage", required=True)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=EXPERIMENT_DIR")
    p.add_argument("--plans", default=None, metavar="PREFIX", help="PREFIX.mkl.json and PREFIX.mkl-preload.json")
    p.add_argument("--note", default="", help="how the machine was loaded, said in the README")
    t = sub.add_parser("table", help="rewrite OUT/README.md from the files published there")
    t.add_argument("out")
    args = parser.parse_args(argv)
    if args.command == "publish":
        publish(args.stage, args.run, args.out, args.plans, args.note)
    else:
        table(args.out)


if __name__ == "__main__":
    main()
