"""The report's "Tuning" section, from what `salas tune` left in <experiment>/tune/ (if anything).

``tuning_lines(experiment_dir)`` returns markdown lines, or [] when the experiment has no tune
output, so the report of an untuned experiment is unchanged. It never raises: an unreadable
output becomes a line in the section.
"""

from __future__ import annotations

import os

import pandas as pd

from salas_ray import layout

HYPERPARAMS_DIR, RESULTS, BEST = layout.HYPERPARAMS_DIR, layout.HYPERPARAMS_RESULTS, layout.HYPERPARAMS_BEST
FIGURE_PARAMS, FIGURE_HISTORY = layout.HYPERPARAMS_FIGURE_PARAMS, layout.HYPERPARAMS_FIGURE_HISTORY
TOP = 10  # configs listed in the table


def tuning_lines(experiment_dir: str) -> list[str]:
    """## Tuning: settings, the best configs, best_config.yaml and the figures; [] without a tune."""
    folder = os.path.join(os.path.abspath(experiment_dir), HYPERPARAMS_DIR)
    if not os.path.isfile(os.path.join(folder, RESULTS)):
        return []
    lines = ["## Tuning", ""]
    try:
        lines += _body(folder)
    except Exception as err:  # noqa: BLE001  (a corrupt output must not hide the rest of the report)
        lines += [f"*Tuning: could not be built ({type(err).__name__}: {err})*", ""]
    return lines


def _body(folder: str) -> list[str]:
    table = pd.read_csv(os.path.join(folder, RESULTS))
    params = [c for c in table.columns if c.startswith("td3.")]
    seeds = [c for c in table.columns if c.startswith("objective_seed")]
    done = table[table["objective"].notna()].sort_values("objective", ascending=False)
    early = int(table["stopped_early"].astype(bool).sum())
    errored = int(table["error"].astype(bool).sum())
    summary = (f"{len(table)} configs tried (`{HYPERPARAMS_DIR}/{RESULTS}`), {len(seeds)} seeds each, {early} stopped "
               f"early by the scheduler, {errored} errored. A config's objective is the median over its seeds. "
               "Best first:")
    lines = [summary, ""]
    header = ["config", *(p.split(".")[-1] for p in params), "env steps/seed", "objective", "per seed"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in done.head(TOP).iterrows():
        cells = [row["config"], *(_cell(row[p]) for p in params), _cell(row["env_steps"]), _cell(row["objective"]),
                 ", ".join(_cell(row[s]) for s in seeds)]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    lines.append("")
    best = os.path.join(folder, BEST)
    if os.path.isfile(best):
        with open(best) as f:
            lines += [f"Best config (`{HYPERPARAMS_DIR}/{BEST}`):", "", "```yaml", f.read().rstrip(), "```", ""]
    for rel, caption in ((FIGURE_PARAMS, "Tuning: objective vs each parameter"),
                         (FIGURE_HISTORY, "Tuning: optimisation history")):
        if os.path.isfile(os.path.join(folder, rel)):
            lines += [f"![{caption}]({HYPERPARAMS_DIR}/{rel})", "", f"*{caption}*", ""]
    return lines


def _cell(value) -> str:
    if isinstance(value, float):
        return "n/a" if pd.isna(value) else f"{value:.4g}"
    return str(value)
