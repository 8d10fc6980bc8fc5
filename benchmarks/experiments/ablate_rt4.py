"""Ablations of the ReacherTracker4 reproduction (issue 15): which choices move k~* between 1 and 2?

    python -m benchmarks.experiments.ablate_rt4 run   --from ~/salas_results/reproduce_rt4 [--storage-path DIR]
                                                      [--only NAME ...] [--through-target]
    python -m benchmarks.experiments.ablate_rt4 table --from ~/salas_results/reproduce_rt4 [--storage-path DIR]
                                                      [--out FILE.md]

Every variant is `salas run tune_configs/reproduce_rt4.yaml <overrides> --from BASE`: the natives,
the random baseline and the action dataset are the base experiment's (never retrained; a variant
whose natives would differ is refused by --from), the latent spaces are refit only where the
variant changes them, and only the threshold and the search run (the question is the search's
answer, k~*; the target stage would cost 46 min per variant here; `--through-target` runs it, the
sweeps and the report too, e.g. for the autoencoder against PCA in p_M). Each variant is its own
experiment folder `<storage>/rt4_ablate_<name>`, so `run` resumes (or skips) what is done.

`table` prints (and with --out writes, atomically, as markdown and FILE.json) one row per variant:
beta, t_native, the search path (dim, t_dim, decision, bootstrap agreement) and k~*, read from each
folder's threshold.json, search.json and search log.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Dict, List, Tuple

from benchmarks.common import add_out_option, tune_config, write_table

CONFIG = tune_config("reproduce_rt4.yaml")
UP_TO_SEARCH = "stages=[native-source,random-baseline,action-dataset,latent-spaces,threshold,search]"
#: What runs past the search. Passed as --stage flags, not as a `stages` override: the frozen config
#: (the folder's identity) stays the one the search-only run wrote, so a variant can be taken further.
THROUGH_TARGET = ["native-source", "random-baseline", "action-dataset", "latent-spaces", "threshold", "search",
                  "target", "sweeps", "report"]

#: name -> (what it tests, the dotted overrides). The base experiment is the row "paper-exact".
VARIANTS: Dict[str, Tuple[str, List[str]]] = {
    "box": ("latent box [-1,1]^k~ scaled to the data's range (SPEC 4's old choice) instead of the unit box",
            ["latent.scale=box"]),
    "no_dim1": ("K = {2, 3, 4}: the paper's K without 1", ["latent.dims=[2,3,4]"]),
    "beta93": ("threshold fraction 0.93 instead of 0.9 (beta moves above latent-1's plateau?)",
               ["search.threshold_fraction=0.93"]),
    "beta95": ("threshold fraction 0.95", ["search.threshold_fraction=0.95"]),
    "autoencoder": ("nested autoencoder latent spaces instead of PCA (issue 16; beyond the paper)",
                    ["latent.method=autoencoder"]),
}


def folder(storage: str, name: str) -> str:
    return os.path.join(os.path.expanduser(storage), f"rt4_ablate_{name}")


def run(base: str, storage: str, only: List[str], through_target: bool = False) -> int:
    from salas_ray.cli import main as salas

    failed = 0
    for name, (_, overrides) in VARIANTS.items():
        if only and name not in only:
            continue
        print(f"[ablate] {name}: {' '.join(overrides)}", flush=True)
        stages = [arg for stage in THROUGH_TARGET for arg in ("--stage", stage)] if through_target else []
        rc = salas(["run", CONFIG, *overrides, UP_TO_SEARCH, *stages,
                    "--name", f"rt4_ablate_{name}",
                    "--storage-path", os.path.expanduser(storage), "--from", base])
        failed += rc != 0
    return 1 if failed else 0


def row(experiment_dir: str) -> Dict:
    """One variant's answer: threshold, search path with confidence, k~*, cost."""
    from salas_ray.analysis.load import load_search, load_threshold, search_path

    threshold = load_threshold(experiment_dir)
    search = load_search(experiment_dir)
    path = [{"dim": p["dim"], "t": p["t"], "beats_native": p["beats_native"], "decision": p["decision"],
             "agree": (p["fixed_beta"] or {}).get("agree"),
             "agree_beta_resampled": (p["beta_resampled"] or {}).get("agree")}
            for p in search_path(experiment_dir) or []]
    return {"beta": threshold["beta"], "r_native": threshold["r_native"], "t_native": threshold["t_native"],
            "path": path, "k_star": search["k_star"], "status": search["status"],
            "spent": (search.get("cost") or {}).get("spent")}


def _fmt_path(path: List[Dict]) -> str:
    steps = []
    for p in path:
        t = "never" if p["t"] is None or p["t"] == float("inf") else f"{p['t']:,.0f}"
        agree = "" if p["agree"] is None else f", {p['agree']:.0%}"
        if p.get("agree_beta_resampled") is not None:
            agree += f" / {p['agree_beta_resampled']:.0%} beta resampled"
        steps.append(f"{p['dim']}: t={t} {'beats' if p['beats_native'] else 'loses'} ({p['decision']}{agree})")
    return "; ".join(steps)


def table(base: str, storage: str) -> Tuple[str, Dict]:
    rows = [("paper-exact (base)", "the reproduction's own search: unit box, K = {1..4}, fraction 0.9", base)]
    rows += [(name, what, folder(storage, name)) for name, (what, _) in VARIANTS.items()]
    lines = ["| variant | what changes | beta | t_native | search path (dim: t_dim, decision, agreement) | k~* |",
             "|---|---|---|---|---|---|"]
    data = {}
    for name, what, path in rows:
        if not os.path.isfile(os.path.join(path, "search.json")):
            lines.append(f"| {name} | {what} | not run | | | |")
            continue
        r = row(path)
        data[name] = r
        lines.append(f"| {name} | {what} | {r['beta']:.1f} | {r['t_native']:,.0f} | {_fmt_path(r['path'])} "
                     f"| **{r['k_star']}** |")
    fits = {name: _fit(path) for name, _, path in rows if os.path.isfile(os.path.join(path, "latent_spaces.npz"))}
    methods = {name: fit for name, fit in fits.items() if name in ("paper-exact (base)", "autoencoder")}
    if len(methods) == 2:
        lines += ["", "Fit of the latent spaces, R^2 of arctanh(D) per k~:", "",
                  "| k~ | " + " | ".join(f"{n} ({f['method']})" for n, f in methods.items()) + " |",
                  "|---|" + "---|" * len(methods)]
        for d in range(len(next(iter(methods.values()))["r2"])):
            lines.append(f"| {d + 1} | " + " | ".join(f"{f['r2'][d]:.3f}" for f in methods.values()) + " |")
        data["fits"] = methods
    return "\n".join(lines) + "\n", data


def _fit(experiment_dir: str) -> Dict:
    from salas_ray.latent import load_latent_spaces

    spaces = load_latent_spaces(os.path.join(experiment_dir, "latent_spaces.npz"))
    return {"method": spaces.method, "r2": [float(x) for x in spaces.r2]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "table"):
        p = sub.add_parser(name)
        p.add_argument("--from", dest="base", required=True, help="the finished reproduce_rt4 experiment folder")
        p.add_argument("--storage-path", default="~/salas_results")
        if name == "run":
            p.add_argument("--only", nargs="*", default=[], choices=sorted(VARIANTS))
            p.add_argument("--through-target", action="store_true",
                           help="also the target stage, sweeps and report (about 50 min per variant here)")
        else:
            add_out_option(p)
    args = parser.parse_args(argv)
    if args.command == "run":
        return run(args.base, args.storage_path, args.only, args.through_target)
    text, data = table(args.base, args.storage_path)
    print(text)
    write_table(args.out, text, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
