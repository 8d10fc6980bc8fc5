"""Issue 26: why SALAS picks k~* = 1 on ReacherTracker4 where App. D says 2. The numbers of each run.

    python -m benchmarks.experiments.why_k1 [--storage-path ~/salas_results] [--out docs/results/why_k1_runs.md]

Reads the finished experiment folders of the issue's runs (tune_configs/why_k1_rt4_*.yaml; each
config says how to run it) and prints one row per run: what it varies, r_native, beta, t_native,
the search path with both confidence figures of every step (fixed beta / beta resampled), k~*;
and, for the exhaustive run, t per dim with its bootstrap interval against the binary search's
pick. With --out it writes the table (markdown) and FILE.json, atomically. A run that is not
finished is listed as such; nothing is made up.
"""

from __future__ import annotations

import argparse
import math
import os
from typing import Dict, List, Optional

from benchmarks.common import add_out_option, write_table

#: experiment name -> (hypothesis tested, what the run varies)
RUNS = {
    "why_k1_rt4_paper_natives": ("budget", "App. D's budgets: native 200k, warm-up 10k, latent 100k; K = 1..4"),
    "why_k1_rt4_exhaustive": ("binary search = argmin", "run 1's natives; every dim of K measured (search.mode exhaustive)"),
    "why_k1_rt4_k234": ("K", "run 1's natives; K = (2, 3, 4), RT20's style"),
    "why_k1_rt4_reward20": ("reward constant", "c = 20 instead of c = k = 4, own natives, the 1/4-scale budgets"),
    "why_k1_rt4_precursor": ("precursor env", "env_config.variant precursor, own natives, the 1/4-scale budgets"),
}


def _steps(t) -> str:
    return "never" if t is None or (isinstance(t, float) and math.isinf(t)) else f"{t:,.0f}"


def _share(figure: Optional[Dict]) -> str:
    return "n/a" if not figure else f"{figure['agree']:.0%}"


def answer(experiment_dir: str) -> Optional[Dict]:
    """threshold, path (dim, t, decision, both confidences), k~*, and the exhaustive block."""
    from salas_ray.analysis.load import load_search, load_threshold, search_path

    th, search, path = load_threshold(experiment_dir), load_search(experiment_dir), search_path(experiment_dir)
    if th is None or search is None or path is None:
        return None
    return {"r_random": th["r_random"], "r_native": th["r_native"], "beta": th["beta"], "t_native": th["t_native"],
            "path": path, "k_star": search["k_star"], "status": search["status"], "mode": search.get("mode"),
            "exhaustive": search.get("exhaustive"), "t": search["t"], "cost": search.get("cost")}


def _path(path: List[Dict]) -> str:
    return "; ".join(f"{p['dim']}: t={_steps(p['t'])}, {'beats' if p['beats_native'] else 'loses'} "
                     f"({_share(p['fixed_beta'])} / {_share(p['beta_resampled'])})" for p in path)


def tables(storage: str) -> tuple[str, Dict]:
    lines = ["| run | hypothesis | what it varies | r_native | beta | t_native | path: dim: t, vs native "
             "(confidence fixed beta / beta resampled) | k~* |", "|---|---|---|---|---|---|---|---|"]
    data: Dict[str, Dict] = {}
    for name, (hypothesis, what) in RUNS.items():
        r = answer(os.path.join(storage, name))
        if r is None:
            lines.append(f"| {name} | {hypothesis} | {what} | not finished | | | | |")
            continue
        data[name] = r
        lines.append(f"| {name} | {hypothesis} | {what} | {r['r_native']:.1f} | {r['beta']:.1f} | "
                     f"{_steps(r['t_native'])} | {_path(r['path'])} | **{r['k_star']}** |")
    ex = data.get("why_k1_rt4_exhaustive", {}).get("exhaustive")
    if ex:
        from salas_ray.analysis.report import t_interval_text

        e = data["why_k1_rt4_exhaustive"]
        lines += ["", "Every dim (the exhaustive run): t_beta per dim with its 90% percentile bootstrap interval "
                  "over the 5 seeds.", "", "| dim | t_beta | 90% interval | vs native | argmin |", "|---|---|---|---|---|"]
        for dim, t in sorted(e["t"].items()):
            lines.append(f"| {dim} | {_steps(t)} | {t_interval_text(ex['t_interval'].get(str(dim), {}))} | "
                         f"{'beats' if t < e['t_native'] else 'loses'} | {'yes' if dim in ex['argmin'] else ''} |")
        lines += ["", f"Binary search on these times: path {' -> '.join(map(str, ex['binary_path']))}, pick "
                  f"**{ex['binary_pick']}**; argmin of t: **{', '.join(map(str, ex['argmin'])) or 'none'}**; "
                  f"pick is the argmin: {ex['pick_is_argmin']}; 'beats native' monotone along K: "
                  f"{ex['beats_monotone']}; t unimodal along K: {ex['t_unimodal']}."]
    return "\n".join(lines) + "\n", data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--storage-path", default="~/salas_results")
    add_out_option(parser)
    args = parser.parse_args(argv)
    text, data = tables(os.path.expanduser(args.storage_path))
    print(text)
    write_table(args.out, text, data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
