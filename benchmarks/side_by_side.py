"""Run variants of a benchmark side by side: one process per variant, one core and torch thread each.

`run_variants(script, variants, args)` starts `script --worker VARIANT --out FILE ARGS` for every
variant at once and returns all the rows they wrote; `write_rows(out, rows)` is what a worker
calls after each run (atomically, so a killed run leaves the rows it finished).
`seed_runs_main` is the whole command line of a benchmark that runs every (env, seed) per variant.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from typing import Callable, Dict, List, Optional, Sequence, Tuple


def write_rows(out: str, rows: List[Dict]) -> None:
    print(json.dumps(rows[-1]), flush=True)
    with open(out + ".tmp", "w") as f:
        json.dump(rows, f)
    os.replace(out + ".tmp", out)


def run_variants(script: str, variants: Sequence[str], args: Sequence[str]) -> List[Dict]:
    tmp = tempfile.mkdtemp(prefix=os.path.splitext(os.path.basename(script))[0] + "_")
    procs = {}
    for variant in variants:
        out = os.path.join(tmp, f"{variant}.json")
        cmd = [sys.executable, script, "--worker", variant, "--out", out, *args]
        procs[variant] = (subprocess.Popen(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}), out)
    for variant, (proc, _) in procs.items():
        if proc.wait() != 0:
            sys.exit(f"{variant} runs failed (exit {proc.returncode})")
    return [row for _, out in procs.values() for row in json.load(open(out))]


def seed_runs_main(script: str, doc: str, variants: Sequence[str], envs: Sequence[str],
                   run: Callable[[str, str, int], Dict], ray_for: Sequence[str] = ()
                   ) -> Optional[Tuple[argparse.Namespace, List[Dict]]]:
    """`--envs`, `--seeds`: in a worker, `run(variant, env, seed)` for each pair (one torch
    thread; a one-CPU local Ray for the variants in `ray_for`) and None; in the parent, every
    variant side by side and (args, all rows)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(envs))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--worker", choices=list(variants), help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not args.worker:
        return args, run_variants(script, variants, ["--envs", *args.envs, "--seeds", *map(str, args.seeds)])
    import torch

    torch.set_num_threads(1)
    if args.worker in ray_for:
        import ray

        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    results = []
    for env_id in args.envs:
        for seed in args.seeds:
            results.append(run(args.worker, env_id, seed))
            write_rows(args.out, results)
    return None
