"""What the paper's five experiments cost, by `salas plan`, per matmul-kernel path (issue 36).

    python -m benchmarks.experiments.plan_costs run docs/results/plan_costs     # measures: run it alone
    python -m benchmarks.experiments.plan_costs run OUT --paths mkl mkl-preload # the default against the old
    python -m benchmarks.experiments.plan_costs table docs/results/plan_costs   # the table, from the JSON

`run` calls `salas plan CONFIG --json` for each config as shipped, once per kernel path (PATHS:
each path's overrides), the paths back to back per config (so drift between them is small), each in a fresh process: it
measures that config's TD3 training rate, its evaluation rate and a trial's start-up on this
machine, and counts env steps, rollout steps and trials. Each plan is written as
`CONFIG.PATH.json`, with `environment.json` saying where and when (commit, CPU, date).

`table` writes `costs_table.md` from those files alone: rates, steps, trials and core-hours per
path, and the ratio of the core-hours. The README beside it is the reader's; its numbers come
from the table (tests/test_results_readmes.py).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
from typing import Dict, List

from benchmarks.common import REPO

CONFIGS = ("reacher_tracker20", "swimmer20", "ant", "reacher_tracker8", "reacher_tracker4")
#: The kernel paths, by the overrides that give them: MKL's generic kernels (on a CPU that is not
#: Intel's; the default before 2026-12-24), oneDNN's, and MKL's own through the preload.
PATHS = {
    "mkl": ["td3.kernels=mkl", "resources.mkl_kernels=false"],
    "onednn": ["td3.kernels=onednn", "resources.mkl_kernels=false"],
    "mkl-preload": ["td3.kernels=mkl", "resources.mkl_kernels=true"],
}
KERNELS = ("mkl", "onednn")  # what `run` measures unless told
TABLE = "costs_table.md"


def run(out: str, configs=CONFIGS, kernels=KERNELS) -> None:
    from salas_ray import provenance
    from salas_ray.atomic import write_json

    os.makedirs(out, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "LD_PRELOAD")}
    write_json(os.path.join(out, "environment.json"), provenance.environment())
    for config in configs:
        for k in kernels:
            cmd = [sys.executable, "-m", "salas_ray.cli", "plan", config, "--json", *PATHS[k]]
            done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=1800)
            if done.returncode != 0:
                sys.exit(f"{' '.join(cmd[2:])} failed:\n{done.stderr[-3000:]}")
            plan = json.loads(done.stdout[done.stdout.index("{"):])
            write_json(os.path.join(out, f"{config}.{k}.json"), {"kernels": k, "config": config, **plan})
            print(f"{config} {k}: train {plan['throughput']['train']} env steps/s, "
                  f"{plan['total']['core_hours_expected']:.1f} core-hours expected", flush=True)


def _plans(out: str) -> Dict[str, Dict[str, Dict]]:
    plans: Dict[str, Dict[str, Dict]] = {}
    for path in sorted(glob.glob(os.path.join(out, "*.*.json"))):
        with open(path) as f:
            plan = json.load(f)
        plans.setdefault(plan["config"], {})[plan["kernels"]] = plan
    if not plans:
        sys.exit(f"no plans in {out}: run `python -m {__spec__.name} run {out}` first")
    return plans


def _m(steps: float) -> str:
    return f"{steps / 1e6:,.0f}M" if steps >= 1e7 else f"{steps / 1e6:,.1f}M"


def table(out: str) -> str:
    """costs_table.md from the plans in `out` (returned too)."""
    plans = _plans(out)
    kernels = [k for k in PATHS if any(k in by for by in plans.values())]
    head = (["config"] + [f"TD3 env steps/s, {k}" for k in kernels] + [f"rollout steps/s, {k}" for k in kernels]
            + ["TD3 env steps, no early stop / expected", "rollout steps", "trials started (at most)"]
            + [f"core-hours, {k} (no early stop / expected)" for k in kernels])
    if len(kernels) == 2:
        head.append(f"expected core-hours, {kernels[1]} / {kernels[0]}")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for config in CONFIGS:
        if config not in plans:
            continue
        by = plans[config]
        first = by[kernels[0]]["total"]
        row: List[str] = [config]
        row += [f"{by[k]['throughput']['train']:,.0f}" for k in kernels]
        row += [f"{by[k]['throughput']['rollout']:,.0f}" for k in kernels]
        row += [f"{_m(first['train_upper'])} / {_m(first['train_expected'])}", _m(first["rollout_steps"]),
                f"{first['trial_starts']:,}"]
        row += [f"{by[k]['total']['core_hours_upper']:,.0f} / {by[k]['total']['core_hours_expected']:,.0f}"
                for k in kernels]
        if len(kernels) == 2:
            row.append(f"{by[kernels[1]]['total']['core_hours_expected'] / first['core_hours_expected']:.2f}")
        lines.append("| " + " | ".join(row) + " |")
    with open(os.path.join(out, "environment.json")) as f:
        where = json.load(f)
    commit = (where.get("commit") or {}).get("sha", "?")[:7]
    text = (f"<!-- generated by `python -m {__spec__.name} table {os.path.relpath(out, REPO)}` -->\n"
            + ("`salas plan CONFIG --json td3.kernels=K` for each config as shipped"
               if set(kernels) <= {"mkl", "onednn"} else
               "`salas plan CONFIG --json` for each config as shipped, per path: "
               + "; ".join(f"{k}: `{' '.join(PATHS[k])}`" for k in kernels))
            + f", at commit {commit}, on "
            f"{(where.get('cpu') or {}).get('model', '?')} ({(where.get('cpu') or {}).get('cpus', '?')} CPUs). "
            "Rates: one trial on one core.\n\n" + "\n".join(lines) + "\n")
    from salas_ray.atomic import write_text

    write_text(os.path.join(out, TABLE), text)
    if len(kernels) == 2:
        ratios = [by[kernels[1]]["total"]["core_hours_expected"] / by[kernels[0]]["total"]["core_hours_expected"]
                  for by in plans.values() if all(k in by for k in kernels)]
        write_text(os.path.join(out, "README.md"), (
            "# What the paper's experiments cost, per matmul-kernel path (`salas plan`, issue 36)\n\n"
            + text.split("\n", 1)[1] + "\n"
            + (f"With `td3.kernels: {kernels[1]}` the expected core-hours are {min(ratios):.2f}-{max(ratios):.2f}x "
               f"those with `{kernels[0]}` (the last column)." if kernels == ["mkl", "onednn"] else
               f"With {kernels[1]} the expected core-hours are {min(ratios):.2f}-{max(ratios):.2f}x "
               f"those with {kernels[0]} (the last column).") + " Rates are measured by each `salas plan` call in a "
            "fresh process, the two paths of a config back to back; the machine's speed drifts between "
            "calls (read ratios, not absolute rates). Every number here is in the plan files beside it; "
            f"`python -m {__spec__.name} table` writes this README and the table from them.\n"))
    return text


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="measure and plan every config per kernels path")
    r.add_argument("out")
    r.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    r.add_argument("--paths", dest="kernels", nargs="+", default=list(KERNELS), choices=list(PATHS))
    t = sub.add_parser("table", help="costs_table.md from the published plans")
    t.add_argument("out")
    args = parser.parse_args(argv)
    if args.command == "run":
        run(args.out, args.configs, args.kernels)
    print(table(args.out))


if __name__ == "__main__":
    main()
