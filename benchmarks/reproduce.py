"""Reproduce SALAS on ReacherTracker4-v3 / ReacherTracker8-v3 (the paper's App. D) on this machine.

    python benchmarks/reproduce.py run [--config tune_configs/reproduce_rt8.yaml] [--storage-path DIR]
    python benchmarks/reproduce.py publish ~/salas_results/reproduce_rt4 docs/results/reacher_tracker4

`run` is `salas run CONFIG` (default reproduce_rt4.yaml; each config explains its scaling, about
90 min on 2 cores); it resumes if stopped. `publish` writes the experiment's report
(analysis.report) and copies report.md and the PNG figures (not the raw results, not the PDFs)
into a docs folder.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "tune_configs", "reproduce_rt4.yaml")


def publish(experiment_dir: str, docs_dir: str) -> str:
    from salas_ray.analysis.report import write_report

    report = write_report(experiment_dir)
    figures = os.path.join(docs_dir, "figures")
    os.makedirs(figures, exist_ok=True)
    for name in sorted(os.listdir(os.path.join(experiment_dir, "figures"))):
        if name.endswith(".png"):
            shutil.copyfile(os.path.join(experiment_dir, "figures", name), os.path.join(figures, name))
    with open(report) as f:
        text = f.read()
    text = re.sub(r"\s*\(\[PDF\]\([^)]*\)\)", "", text)  # PDFs stay with the experiment
    text = text.replace(os.path.abspath(experiment_dir), f"STORAGE_PATH/{os.path.basename(experiment_dir)}")
    out = os.path.join(docs_dir, "generated_report.md")
    with open(out, "w") as f:
        f.write(text)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run (or resume) the reproduction experiment")
    run.add_argument("--storage-path", default="~/salas_results")
    run.add_argument("--config", default=CONFIG, help="default: tune_configs/reproduce_rt4.yaml")
    pub = sub.add_parser("publish", help="report.md and PNG figures of an experiment into a docs folder")
    pub.add_argument("experiment_dir")
    pub.add_argument("docs_dir")
    args = parser.parse_args(argv)
    if args.command == "run":
        from salas_ray.cli import main as salas

        return salas(["run", args.config, "--storage-path", args.storage_path])
    print(publish(args.experiment_dir, args.docs_dir))
    return 0


if __name__ == "__main__":
    sys.exit(main())
