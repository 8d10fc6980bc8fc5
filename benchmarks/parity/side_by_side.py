"""Run variants of a benchmark side by side: one process per variant, one core and torch thread each.

`run_variants(module, variants, args)` starts `python -m MODULE --worker VARIANT --worker-out FILE
ARGS` for every variant at once and returns all the rows they wrote; `write_rows(out, rows)` is what
a worker calls after each run (atomically, so a killed run leaves the rows it finished).
`seed_runs_main` is the whole command line of a benchmark that runs every (env, seed) per variant;
`compare_pair` prints and returns the table of two variants' final returns.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from benchmarks.common import REPO, add_json_option, local_ray


def write_rows(out: str, rows: List[Dict]) -> None:
    from salas_ray.atomic import write_json

    print(json.dumps(rows[-1]), flush=True)
    write_json(out, rows)


def read_rows(out: str) -> List[Dict]:
    """The rows a worker wrote to `out` so far ([] if none)."""
    if not os.path.isfile(out):
        return []
    with open(out) as f:
        return json.load(f)


def run_variants(module: str, variants: Sequence[str], args: Sequence[str], folder: Optional[str] = None) -> List[Dict]:
    """Every variant's worker at once; their rows go to `folder` (a fresh temporary one if None),
    one file per variant, where a later call with the same folder finds them and goes on."""
    tmp = folder or tempfile.mkdtemp(prefix=module.rsplit(".", 1)[-1] + "_")
    os.makedirs(tmp, exist_ok=True)
    # The workers import `benchmarks` from this repo wherever they are started.
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [REPO, os.environ.get("PYTHONPATH")]))}
    procs = {}
    for variant in variants:
        out = os.path.join(tmp, f"{variant}.json")
        cmd = [sys.executable, "-m", module, "--worker", variant, "--worker-out", out, *args]
        procs[variant] = (subprocess.Popen(cmd, env=env), out)
    for variant, (proc, _) in procs.items():
        if proc.wait() != 0:
            sys.exit(f"{variant} runs failed (exit {proc.returncode})")
    return [row for _, out in procs.values() for row in read_rows(out)]


def seed_runs_main(module: str, doc: str, variants: Sequence[str], envs: Sequence[str],
                   run: Callable[[str, str, int], Dict], ray_for: Sequence[str] = (), argv=None,
                   default_seeds: Sequence[int] = (0, 1, 2), default_variants: Optional[Sequence[str]] = None,
                   ) -> Optional[Tuple[argparse.Namespace, List[Dict]]]:
    """`--envs`, `--seeds`, `--variants`, `--rows-dir`, `--json`: in a worker, `run(variant, env,
    seed)` for each pair not yet in its rows (one torch thread; a one-CPU local Ray for the
    variants in `ray_for`) and None; in the parent, the variants side by side and (args, their
    rows for these envs and seeds)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(envs))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(default_seeds))
    parser.add_argument("--variants", nargs="+", choices=list(variants), default=list(default_variants or variants),
                        help="which to run side by side (default: %(default)s)")
    parser.add_argument("--rows-dir", default=None, metavar="DIR",
                        help="keep each variant's finished runs here; the same command goes on from them")
    add_json_option(parser)
    parser.add_argument("--worker", choices=list(variants), help=argparse.SUPPRESS)
    parser.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.worker:
        rows = run_variants(module, args.variants, ["--envs", *args.envs, "--seeds", *map(str, args.seeds)],
                            folder=args.rows_dir)
        wanted = {(e, s) for e in args.envs for s in args.seeds}  # a kept folder may hold more
        return args, [r for r in rows if (r["env"], r["seed"]) in wanted]
    import torch

    torch.set_num_threads(1)
    if args.worker in ray_for:
        local_ray()
    results = read_rows(args.worker_out)
    done = {(r["env"], r["seed"]) for r in results}
    for env_id in args.envs:
        for seed in args.seeds:
            if (env_id, seed) not in done:
                results.append(run(args.worker, env_id, seed))
                write_rows(args.worker_out, results)
    return None


def compare_pair(rows: List[Dict], envs: Sequence[str], key: str, base: str, other: str) -> Dict[str, Dict]:
    """Per env, `other`'s final returns against `base`'s (rows told apart by `rows[i][key]`):
    both medians, the gap, the spread of `base` over seeds (what a gap is measured against) and
    the wall time ratio; printed as a table and returned as {env: {...}}."""
    print(f"{'env':<26}{base + ' median':>15}{other + ' median':>15}{'gap':>9}{base + ' range':>15}"
          f"{'wall ' + base + '/' + other:>18}   per seed {base} / {other}")
    summary = {}
    for env_id in envs:
        get = lambda v, k="final_return": [r[k] for r in rows if r["env"] == env_id and r[key] == v]  # noqa: E731
        a, b = get(base), get(other)
        wall = statistics.median(get(base, "wall_s")) / statistics.median(get(other, "wall_s"))
        gap = statistics.median(b) - statistics.median(a)
        print(f"{env_id:<26}{statistics.median(a):>15.1f}{statistics.median(b):>15.1f}{gap:>9.1f}"
              f"{max(a) - min(a):>15.1f}{wall:>18.2f}   {[round(x, 1) for x in a]} / {[round(x, 1) for x in b]}")
        summary[env_id] = {f"{base}_median": statistics.median(a), f"{other}_median": statistics.median(b),
                           "gap": gap, f"{base}_range": max(a) - min(a), f"wall_{base}_over_{other}": wall}
    return summary
