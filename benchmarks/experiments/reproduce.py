"""Reproduce SALAS on ReacherTracker4-v3 / ReacherTracker8-v3 (the paper's App. D) on this machine.

    python -m benchmarks.experiments.reproduce run [--config tune_configs/reproduce_rt8.yaml] [--storage-path DIR]
    python -m benchmarks.experiments.reproduce publish ~/salas_results/reproduce_rt4 docs/results/reacher_tracker4

`run` is `salas run CONFIG` (default reproduce_rt4.yaml; each config explains its scaling, about
90 min on 2 cores); it resumes if stopped. `publish` writes the experiment's report
(salas_ray.analysis.report) and copies report.md and the PNG figures (not the raw results, not the
PDFs) into a docs folder. With `--json PATH`, `run` also writes the experiment's summary (k~*, t per
dim, env steps and wall time per stage) and `publish` what it wrote.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
from typing import Any, Dict, List

from benchmarks.common import add_json_option, tune_config, write_results

CONFIG = tune_config("reproduce_rt4.yaml")


def publish(experiment_dir: str, docs_dir: str) -> Dict[str, Any]:
    """generated_report.md and figures/*.png of `experiment_dir` into `docs_dir`; the paths written."""
    from salas_ray.analysis.report import write_report
    from salas_ray.atomic import write_text

    report = write_report(experiment_dir)
    figures = os.path.join(docs_dir, "figures")
    os.makedirs(figures, exist_ok=True)
    copied: List[str] = []
    for name in sorted(os.listdir(os.path.join(experiment_dir, "figures"))):
        if name.endswith(".png"):
            copied.append(os.path.join(figures, name))
            shutil.copyfile(os.path.join(experiment_dir, "figures", name), copied[-1])
    with open(report) as f:
        text = f.read()
    text = re.sub(r"\s*\(\[PDF\]\([^)]*\)\)", "", text)  # PDFs stay with the experiment
    text = text.replace(os.path.abspath(experiment_dir), f"STORAGE_PATH/{os.path.basename(experiment_dir)}")
    out = os.path.join(docs_dir, "generated_report.md")
    write_text(out, text, suffix=".md")
    return {"experiment_dir": os.path.abspath(experiment_dir), "report": out, "figures": copied}


def run(config: str, storage_path: str) -> Dict[str, Any]:
    """`salas run CONFIG --storage-path P`; its exit code and the experiment's summary.json (None if absent)."""
    import json

    from salas_ray import layout
    from salas_ray.cli import main as salas
    from salas_ray.pipeline import load_config

    rc = salas(["run", config, "--storage-path", storage_path])
    experiment_dir = load_config(config, [f"storage_path={os.path.expanduser(storage_path)}"]).experiment_dir
    summary_path = os.path.join(experiment_dir, layout.SUMMARY)
    summary = None
    if os.path.isfile(summary_path):
        with open(summary_path) as f:
            summary = json.load(f)
    return {"config": os.path.abspath(config), "experiment_dir": experiment_dir, "exit_code": rc, "summary": summary}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run_cmd = sub.add_parser("run", help="run (or resume) the reproduction experiment")
    run_cmd.add_argument("--storage-path", default="~/salas_results")
    run_cmd.add_argument("--config", default=CONFIG, help="default: tune_configs/reproduce_rt4.yaml")
    pub = sub.add_parser("publish", help="report.md and PNG figures of an experiment into a docs folder")
    pub.add_argument("experiment_dir")
    pub.add_argument("docs_dir")
    for p in (run_cmd, pub):
        add_json_option(p)
    args = parser.parse_args(argv)
    if args.command == "run":
        result = run(args.config, args.storage_path)
        write_results(args.json, result)
        return result["exit_code"]
    result = publish(args.experiment_dir, args.docs_dir)
    print(result["report"])
    write_results(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
