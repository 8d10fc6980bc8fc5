"""The tune's outputs in <experiment>/tune/: tune_results.csv (one row per config),
best_config.yaml, and figures/ (objective vs each parameter, the optimisation history)."""

from __future__ import annotations

import math
import os
from typing import Any, Dict, List, Optional

import numpy as np
import pandas as pd
import yaml

from salas_ray import layout
from salas_ray.atomic import strict_json_value, write_atomically
from salas_ray.pipeline.config import ExperimentConfig
from salas_ray.hyperparams.space import Param, encode_choice, apply_params, parse_space
from salas_ray.hyperparams.trainable import OBJECTIVE, TIME

#: Under the experiment folder (salas_ray.layout): the tune's folder, Tune's experiment in it,
#: and the outputs beside.
HYPERPARAMS_DIR, RUN, RESULTS, BEST = layout.HYPERPARAMS_DIR, layout.HYPERPARAMS_RUN, layout.HYPERPARAMS_RESULTS, layout.HYPERPARAMS_BEST
FIGURE_PARAMS, FIGURE_HISTORY = layout.HYPERPARAMS_FIGURE_PARAMS, layout.HYPERPARAMS_FIGURE_HISTORY


def results_table(exp: ExperimentConfig, results) -> pd.DataFrame:
    """One row per config (in the order Tune made them): its parameters, env steps per seed,
    whether ASHA stopped it early, each seed's objective and the config's (the median's)."""
    params = parse_space(exp.tune.space)
    rows = []
    for order, result in enumerate(results):
        metrics, config = result.metrics or {}, result.config or {}
        row: Dict[str, Any] = {"config": os.path.basename(result.path) if result.path else f"config{order}",
                               "order": order}
        row.update({p.key: config.get(p.key) for p in params})
        steps = metrics.get(TIME)
        row[TIME] = steps
        row["stopped_early"] = steps is not None and steps < exp.tune.budget and result.error is None
        row.update({f"objective_seed{i}": metrics.get(f"objective_seed{i}") for i in range(exp.tune.seeds)})
        row[OBJECTIVE] = metrics.get(OBJECTIVE)
        row["error"] = result.error is not None
        rows.append(row)
    columns = ["config", "order", *(p.key for p in params), TIME, "stopped_early",
               *(f"objective_seed{i}" for i in range(exp.tune.seeds)), OBJECTIVE, "error"]
    return pd.DataFrame(rows, columns=columns)


def best_row(table: pd.DataFrame, budget: int) -> Optional[pd.Series]:
    """The best config that ran the whole budget (ASHA's survivors), else the best of any."""
    ok = table[~table["error"].astype(bool) & table[OBJECTIVE].notna()]
    full = ok[ok[TIME] >= budget]
    pool = full if len(full) else ok
    return None if pool.empty else pool.loc[pool[OBJECTIVE].astype(float).idxmax()]


def best_config(exp: ExperimentConfig, row: pd.Series) -> Dict[str, Any]:
    """{"td3": {...}} of the best config: the experiment's td3.training with the tuned values
    set, plus any other tuned td3.* key; ready to paste over the config's td3 block."""
    values = {p.key: p.decode(row[p.key]) for p in parse_space(exp.tune.space)}
    tuned = apply_params({"td3": {"training": dict(exp.td3.training)}}, values)
    return strict_json_value(tuned)


def write_best(path: str, exp: ExperimentConfig, row: pd.Series, n_configs: int) -> None:
    head = (f"# Best of {n_configs} configs of {exp.name} by {exp.tune.objective} over {exp.tune.seeds} seeds "
            f"({row['config']}): objective {float(row[OBJECTIVE]):.6g}\n"
            "# Paste it over the experiment config's td3 keys (its training: is the whole td3.training).\n")
    text = head + yaml.safe_dump(best_config(exp, row), sort_keys=False)
    write_atomically(path, lambda tmp: open(tmp, "w").write(text), suffix=".yaml")


def write_outputs(exp: ExperimentConfig, table: pd.DataFrame) -> Dict[str, str]:
    """tune_results.csv, best_config.yaml (when a config finished) and the figures; their paths."""
    root = os.path.join(exp.experiment_dir, HYPERPARAMS_DIR)
    paths = {"results": os.path.join(root, RESULTS)}
    write_atomically(paths["results"], lambda tmp: table.to_csv(tmp, index=False), suffix=".csv")
    row = best_row(table, exp.tune.budget)
    if row is not None:
        paths["best"] = os.path.join(root, BEST)
        write_best(paths["best"], exp, row, len(table))
    from salas_ray.analysis.plots import save_figure

    params = parse_space(exp.tune.space)
    paths["figure_params"] = os.path.join(root, FIGURE_PARAMS)
    save_figure(plot_params(table, params, exp.tune.objective), paths["figure_params"], formats=(".png",), dpi=120)
    paths["figure_history"] = os.path.join(root, FIGURE_HISTORY)
    save_figure(plot_history(table, exp.tune.objective), paths["figure_history"], formats=(".png",), dpi=120)
    return paths


def _axes(n: int, width: float = 4.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(width * n, 3.2), squeeze=False)
    return fig, list(axes[0])


def plot_params(table: pd.DataFrame, params: List[Param], objective_name: str):
    """The objective of every config against each searched parameter (log axis for loguniform;
    choices as categories); early-stopped configs hollow."""
    fig, axes = _axes(len(params))
    done = table[OBJECTIVE].notna()
    for ax, p in zip(axes, params):
        for early, face in ((False, "C0"), (True, "none")):
            part = table[done & (table["stopped_early"].astype(bool) == early)]
            x = part[p.key]
            if p.kind == "choice":
                labels = [str(encode_choice(c)) for c in p.args]
                x = [labels.index(str(v)) if str(v) in labels else math.nan for v in x]
                ax.set_xticks(range(len(labels)), labels, rotation=30)
            ax.scatter(x, part[OBJECTIVE].astype(float), facecolors=face, edgecolors="C0",
                       label="stopped early" if early else "full budget")
        if p.kind == "loguniform":
            from matplotlib.ticker import NullFormatter

            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # the minor labels overlap
        ax.set_xlabel(p.key.replace("td3.training.", ""))
        ax.set_ylabel(objective_name)
    axes[0].legend(fontsize=7)
    fig.suptitle("Objective vs each parameter (median over seeds)")
    return fig


def plot_history(table: pd.DataFrame, objective_name: str):
    """Each config's objective in the order Tune tried them, and the best so far."""
    fig, (ax,) = _axes(1, width=6.0)
    values = table[OBJECTIVE].astype(float).to_numpy()
    ax.scatter(table["order"], values, label="config")
    best = np.fmax.accumulate(np.where(np.isnan(values), -np.inf, values))
    ax.step(table["order"], np.where(np.isinf(best), np.nan, best), where="post", color="C1", label="best so far")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("config (order tried)")
    ax.set_ylabel(objective_name)
    ax.set_title("Optimisation history")
    ax.legend(fontsize=7)
    return fig
