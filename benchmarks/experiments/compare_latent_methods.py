"""PCA vs autoencoder latent action spaces on one task (issue 16): fit, search and target side by side.

    python -m benchmarks.experiments.compare_latent_methods --pca DIR_PCA --ae DIR_AE [--out DIR] [--n-boot 10000]

DIR_PCA and DIR_AE are two experiment folders of the same task and natives, e.g. the RT4
reproduction and its autoencoder variant (`python -m benchmarks.experiments.ablate_rt4 run --from
DIR_PCA --only autoencoder --through-target`, which takes the natives, random baseline and action dataset of
DIR_PCA and refits only the latent spaces). Prints, and with --out writes (atomically, strict
JSON + markdown + figures):

- the fit: reconstruction R^2 of arctanh(D) per k~ for both methods on the same dataset;
- the search: beta, t_native, the path (dim, t_dim, decision) and k~* of each;
- the target distribution p_M: final eval return per (method, agent) with 90% bootstrap CIs of
  the median and the mean, and, for each agent both methods trained, the paired difference
  AE - PCA over the shared target seeds (mean and its CI);
- the natives' reproducibility: both folders train the target natives from the same seeds, so
  their final returns must be the same.

Figures: r2.png (Fig. 4 for both), target_curves.png (median p_M curves of every latent agent of
both methods and the native), target_final.png (final returns, median and 90% CI).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any, Dict, List

import numpy as np

METHODS = ("pca", "autoencoder")


def _method_of(folder: str) -> str:
    from salas_ray.analysis.load import load_config

    config = load_config(folder) or {}
    return str((config.get("latent") or {}).get("method", "pca"))


def fit_quality(pca_dir: str, ae_dir: str) -> Dict[str, List[float]]:
    """R^2 of arctanh(D) per k~ (k~ = 1..native dim): PCA's cumulative explained variance and the AE's."""
    from salas_ray.latent import load_latent_spaces
    from salas_ray.layout import LATENT_SPACES

    pca = load_latent_spaces(os.path.join(pca_dir, LATENT_SPACES))
    ae = load_latent_spaces(os.path.join(ae_dir, LATENT_SPACES))
    if pca.method != "pca" or ae.method != "autoencoder":
        raise SystemExit(f"--pca must hold PCA latent spaces and --ae autoencoder ones; got {pca.method} "
                         f"and {ae.method}")
    return {"pca": [float(x) for x in pca.r2], "autoencoder": [float(x) for x in ae.r2],
            "pca_on_ae_data": [float(x) for x in ae.pca_r2]}


def code_occupancy(pca_dir: str, ae_dir: str, dims=(1, 2)) -> List[Dict[str, Any]]:
    """Where the native agent's own actions sit in each latent box [-1, 1]^k~: per latent unit the
    1-99% range of the dataset's codes, and the fraction of the box those ranges span. The latent
    agent starts near code 0 and warms up uniformly over the whole box."""
    from salas_ray.latent import load_latent_spaces
    from salas_ray.layout import ACTION_DATASET, LATENT_SPACES

    with np.load(os.path.join(pca_dir, ACTION_DATASET), allow_pickle=False) as data:
        actions = data["actions"]
    rows = []
    for folder, method in ((pca_dir, "pca"), (ae_dir, "autoencoder")):
        spaces = load_latent_spaces(os.path.join(folder, LATENT_SPACES))
        for k in dims:
            codes = spaces.to_latent(actions, k)
            lo, hi = np.percentile(codes, 1, axis=0), np.percentile(codes, 99, axis=0)
            span = np.prod((np.minimum(hi, 1.0) - np.maximum(lo, -1.0)) / 2.0)
            rows.append({"method": method, "dim": k, "p1": lo.tolist(), "p99": hi.tolist(),
                         "box_fraction": float(span), "centre": ((lo + hi) / 2).tolist()})
    return rows


def search_summary(folder: str) -> Dict[str, Any]:
    from salas_ray.analysis.load import load_search, load_search_log, load_threshold

    th = load_threshold(folder) or {}
    search = load_search(folder) or {}
    path = []
    for event in load_search_log(folder) or []:
        if event.get("event") == "step":
            path.append({"dim": int(event["dim"]), "t": event.get("t"),
                         "decision": "beats native" if event.get("beats_native") else "loses"})
    return {"beta": th.get("beta"), "t_native": th.get("t_native"), "k_star": search.get("k_star"),
            "status": search.get("status"), "path": path, "cost": search.get("cost")}


def target_table(folder: str, method: str):
    """The p_M (target) rows of one experiment's long table, agents tagged with the method."""
    from salas_ray.analysis.load import load

    df = load(folder)
    df = df[df["physics"] == "target"].copy()
    df["method"] = method
    df["trial"] = method + "/" + df["trial"].astype(str)  # both folders name their trials alike
    df["group"] = [a if a == "native" else f"{method} {a}" for a in df["agent"]]
    return df


def _paired(pca_final, ae_final, agent: str, n_boot: int) -> Dict[str, Any] | None:
    from salas_ray.analysis.stats import bootstrap_ci

    a = pca_final[pca_final["agent"] == agent].set_index("seed")["eval_return"]
    b = ae_final[ae_final["agent"] == agent].set_index("seed")["eval_return"]
    seeds = sorted(set(a.index) & set(b.index))
    if not seeds:
        return None
    diff = np.array([float(b[s]) - float(a[s]) for s in seeds])
    mean, lo, hi = bootstrap_ci(diff, "mean", 0.9, n_boot, seed=0)
    return {"agent": agent, "seeds": [int(s) for s in seeds], "ae_minus_pca": diff.tolist(),
            "mean": mean, "mean_lo": lo, "mean_hi": hi, "ae_better": int((diff > 0).sum())}


def compare(pca_dir: str, ae_dir: str, n_boot: int = 10_000) -> Dict[str, Any]:
    import pandas as pd

    from salas_ray.analysis.stats import final_performance, final_returns

    for folder, want in ((pca_dir, "pca"), (ae_dir, "autoencoder")):
        if not os.path.isdir(folder):
            raise SystemExit(f"{folder}: no such experiment folder")
        if _method_of(folder) != want:
            raise SystemExit(f"{folder}: its config has latent.method={_method_of(folder)}, expected {want}")
    result: Dict[str, Any] = {"pca_dir": os.path.abspath(pca_dir), "ae_dir": os.path.abspath(ae_dir),
                              "r2": fit_quality(pca_dir, ae_dir), "codes": code_occupancy(pca_dir, ae_dir),
                              "search": {"pca": search_summary(pca_dir), "autoencoder": search_summary(ae_dir)}}
    pca_df, ae_df = target_table(pca_dir, "pca"), target_table(ae_dir, "autoencoder")
    pca_final, ae_final = final_returns(pca_df), final_returns(ae_df)
    natives = _paired(pca_final, ae_final, "native", n_boot)
    result["natives_identical"] = None if natives is None else bool(np.all(np.asarray(natives["ae_minus_pca"]) == 0.0))
    result["natives_max_abs_diff"] = None if natives is None else float(np.max(np.abs(natives["ae_minus_pca"])))
    if result["natives_identical"]:  # one native agent: it does not depend on the latent method
        ae_df = ae_df[ae_df["agent"] != "native"]
    else:  # shown apart, so a difference is seen
        for df, method in ((pca_df, "pca"), (ae_df, "autoencoder")):
            df.loc[df["agent"] == "native", "group"] = f"native ({method} folder)"
    both = pd.concat([pca_df, ae_df], ignore_index=True)
    perf = final_performance(both, by=("method", "group"), n_boot=n_boot, seed=0)
    result["target"] = [{k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
                        for row in perf.to_dict("records")]
    shared = sorted((set(pca_final["agent"]) & set(ae_final["agent"])) - {"native"})
    result["paired"] = [p for p in (_paired(pca_final, ae_final, a, n_boot) for a in shared) if p]
    result["sweeps"] = sweeps_summary(pca_dir, ae_dir, n_boot)
    result["_frames"] = both  # for the figures; dropped before writing
    return result


def sweeps_summary(pca_dir: str, ae_dir: str, n_boot: int) -> List[Dict[str, Any]]:
    """Per (agent, swept parameter): the median over the agent's trials of each trial's mean return
    over its sweep episodes (all values of the parameter), with its 90% CI. Natives from DIR_PCA."""
    import pandas as pd

    from salas_ray.analysis.load import load_sweeps
    from salas_ray.analysis.stats import bootstrap_ci

    frames = []
    for folder, method in ((pca_dir, "pca"), (ae_dir, "autoencoder")):
        df = load_sweeps(folder)
        if df is None:
            continue
        df = df[df["stage"].astype(str).str.startswith("target")].copy()
        if method == "autoencoder":
            df = df[df["agent"] != "native"]
        df["group"] = [a if a == "native" else f"{method} {a}" for a in df["agent"]]
        frames.append(df)
    if not frames:
        return []
    df = pd.concat(frames, ignore_index=True)
    rows = []
    for (group, param), part in df.groupby(["group", "param"], sort=True):
        per_trial = part.groupby("trial")["return"].mean().to_numpy(float)
        median, lo, hi = bootstrap_ci(per_trial, "median", 0.9, n_boot, seed=0)
        rows.append({"group": group, "param": param, "n": int(per_trial.size), "median": median,
                     "median_lo": lo, "median_hi": hi})
    return rows


def _fmt(x, digits: int = 1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def markdown(result: Dict[str, Any]) -> str:
    r2 = result["r2"]
    lines = ["## Fit: reconstruction R^2 of arctanh(D)", "",
             "| k~ | " + " | ".join(str(k) for k in range(1, len(r2["pca"]) + 1)) + " |",
             "|---|" + "---|" * len(r2["pca"]),
             "| PCA | " + " | ".join(f"{x:.3f}" for x in r2["pca"]) + " |",
             "| autoencoder | " + " | ".join(f"{x:.3f}" for x in r2["autoencoder"]) + " |", "",
             "## Where the native agent's actions sit in the latent box", "",
             "Per latent unit, the 1-99% range of the action dataset's codes; the fraction of [-1, 1]^k~ "
             "those ranges span.", "", "| method | k~ | 1-99% range per unit | centre | box fraction |",
             "|---|---|---|---|---|"]
    for row in result["codes"]:
        ranges = ", ".join(f"[{a:.2f}, {b:.2f}]" for a, b in zip(row["p1"], row["p99"]))
        centre = ", ".join(f"{c:.2f}" for c in row["centre"])
        lines.append(f"| {row['method']} | {row['dim']} | {ranges} | {centre} | {row['box_fraction']:.4f} |")
    lines += ["",
             "## Search", "", "| method | beta | t_native | path (dim: t, decision) | k~* | spent / minimum |",
             "|---|---|---|---|---|---|"]
    for method in METHODS:
        s = result["search"][method]
        path = "; ".join(f"{p['dim']}: {_fmt(p['t'], 0) if p['t'] is not None else 'never'}, {p['decision']}"
                         for p in s["path"])
        cost = s.get("cost") or {}
        lines.append(f"| {method} | {_fmt(s['beta'])} | {_fmt(s['t_native'], 0)} | {path} | {s['k_star']} | "
                     f"{cost.get('spent', 'n/a')} / {cost.get('minimum', 'n/a')} |")
    lines += ["", "## Target distribution p_M: final eval return (90% bootstrap CI)", "",
              "| agent | n | median [CI] | mean [CI] | IQM |", "|---|---|---|---|---|"]
    for row in result["target"]:
        lines.append(f"| {row['group']} | {row['n']} | {_fmt(row['median'])} [{_fmt(row['median_lo'])}, "
                     f"{_fmt(row['median_hi'])}] | {_fmt(row['mean'])} [{_fmt(row['mean_lo'])}, "
                     f"{_fmt(row['mean_hi'])}] | {_fmt(row['iqm'])} |")
    lines += ["", "## Paired by target seed: AE - PCA final return", "",
              "| agent | seeds | mean difference [90% CI] | seeds where AE is better |", "|---|---|---|---|"]
    for p in result["paired"]:
        lines.append(f"| {p['agent']} | {len(p['seeds'])} | {_fmt(p['mean'])} [{_fmt(p['mean_lo'])}, "
                     f"{_fmt(p['mean_hi'])}] | {p['ae_better']} / {len(p['seeds'])} |")
    if result.get("sweeps"):
        lines += ["", "## Sweeps over fixed physics (target-trained agents)", "",
                  "Median over trials of each trial's mean return across the sweep's values and episodes (90% CI).", "",
                  "| agent | parameter | n | median [CI] |", "|---|---|---|---|"]
        for row in result["sweeps"]:
            lines.append(f"| {row['group']} | {row['param']} | {row['n']} | {_fmt(row['median'])} "
                         f"[{_fmt(row['median_lo'])}, {_fmt(row['median_hi'])}] |")
    same = result["natives_identical"]
    lines += ["", f"Target natives of both folders (same seeds): "
              f"{'bit-identical' if same else 'differ'} (max |difference| {result['natives_max_abs_diff']:.3g})."
              if same is not None else "No target natives in both folders.", ""]
    return "\n".join(lines)


def figures(result: Dict[str, Any], out: str) -> List[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from salas_ray.analysis.plots import explained_variance, save_figure
    from salas_ray.analysis.stats import curve_summary

    from salas_ray.layout import LATENT_SPACES

    # Fig. 4 of the AE spaces: their R^2 beside PCA's on the same dataset (stored in the same file).
    written = explained_variance(os.path.join(result["ae_dir"], LATENT_SPACES), os.path.join(out, "r2.png"),
                                 dims=(1, 2), title="Fit on the same action dataset", formats=(".png",))

    df = result["_frames"]
    summary = curve_summary(df, by=("group",), n_boot=2000, seed=0)
    fig, ax = plt.subplots(figsize=(6.4, 4))
    colors = {"native": "#252525", "native (pca folder)": "#252525", "native (autoencoder folder)": "#737373"}
    palette = iter(("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"))
    for group in sorted(summary["group"].unique(), key=lambda g: (not g.startswith("native"), g.split()[-1], g)):
        curve = summary[summary["group"] == group]
        color = colors.get(group) or next(palette)
        style = "--" if group.startswith("autoencoder") else "-"
        ax.plot(curve["env_steps"], curve["median"], style, color=color, lw=1.5,
                label=f"{group} (n={int(curve['n_seeds'].iloc[0])})")
        ax.fill_between(curve["env_steps"], curve["median_lo"], curve["median_hi"], color=color, alpha=0.12, lw=0)
    beta = result["search"]["pca"]["beta"]
    if beta is not None:
        ax.axhline(beta, color="#cb181d", ls=":", lw=1, label=f"beta = {beta:.4g} (M_source)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("median eval return in p_M")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Target distribution p_M: PCA (solid) vs autoencoder (dashed), 90% belts", fontsize=9)
    written += save_figure(fig, os.path.join(out, "target_curves"), formats=(".png",))

    rows = result["target"]
    fig, ax = plt.subplots(figsize=(max(4, 1.1 * len(rows) + 1), 3.6))
    x = np.arange(len(rows))
    med = np.array([r["median"] for r in rows])
    err = np.abs(np.vstack([med - np.array([r["median_lo"] for r in rows]),
                            np.array([r["median_hi"] for r in rows]) - med]))
    ax.bar(x, med, yerr=err, capsize=4, alpha=0.85,
           color=["#252525" if r["group"].startswith("native") else "#08519c" if r["method"] == "autoencoder" else "#9ecae1"
                  for r in rows])
    ax.set_xticks(x)
    ax.set_xticklabels([f"{r['group'].replace(' ', chr(10))}\n(n={r['n']})" for r in rows], fontsize=7)
    ax.axhline(0, color="black", lw=0.5)
    ax.set_ylabel("final eval return in p_M (median)")
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("Final performance in p_M (median, 90% CI)", fontsize=9)
    written += save_figure(fig, os.path.join(out, "target_final"), formats=(".png",))
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pca", required=True, help="experiment folder with PCA latent spaces")
    parser.add_argument("--ae", required=True, help="experiment folder with autoencoder latent spaces")
    parser.add_argument("--out", help="write comparison.md, comparison.json and the figures here")
    parser.add_argument("--n-boot", type=int, default=10_000)
    args = parser.parse_args(argv)
    result = compare(os.path.expanduser(args.pca), os.path.expanduser(args.ae), args.n_boot)
    text = markdown(result)
    print(text)
    if args.out:
        from salas_ray.atomic import write_json, write_text

        os.makedirs(args.out, exist_ok=True)
        for path in figures(result, args.out):
            print(f"wrote {path}")
        payload = {k: v for k, v in result.items() if not k.startswith("_")}
        write_json(os.path.join(args.out, "comparison.json"), payload)
        write_text(os.path.join(args.out, "comparison.md"), text, suffix=".md")
        print(f"wrote {os.path.join(args.out, 'comparison.json')} and comparison.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
