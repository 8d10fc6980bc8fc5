"""The paper's figures, drawn with matplotlib from results on disk (PNG and PDF)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from salas_ray.layout import agent_dim, agent_order, is_finetuned


def save_figure(fig, path: str, formats: Sequence[str] = (".png", ".pdf"), dpi: int = 150) -> list[str]:
    """Write `path` in each of `formats` (PNG plus a PDF twin by default), each atomically, and
    close the figure; returns the files written.

    Atomic so that a report re-drawn while someone has the old figure open never shows half a file.
    """
    import matplotlib.pyplot as plt

    from salas_ray.atomic import write_atomically

    root, _ = os.path.splitext(path)
    written = []
    for ext in formats:
        write_atomically(root + ext, lambda tmp, ext=ext: fig.savefig(tmp, format=ext[1:], dpi=dpi,
                                                                      bbox_inches="tight"), suffix=ext)
        written.append(root + ext)
    plt.close(fig)
    return written


def explained_variance(
    spaces: str | LatentSpaces,  # noqa: F821
    path: str,
    *,
    dims: Sequence[int] | None = None,
    title: str | None = None,
    formats: Sequence[str] = (".png", ".pdf"),
) -> list[str]:
    """Fig. 4: cumulative explained variance of arctanh(D) against the latent dimension; for
    autoencoder latent spaces, their reconstruction R^2 beside PCA's on the same data.

    `spaces` is a LatentSpaces / AutoencoderSpaces or the path of a latent_spaces.npz; `dims`
    (e.g. the experiment's K) are marked on the curve.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from salas_ray.latent import load_latent_spaces

    if isinstance(spaces, str):
        spaces = load_latent_spaces(spaces)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    if spaces.method == "autoencoder":
        cumulative = np.asarray(spaces.r2, dtype=float)
        k = np.arange(1, len(cumulative) + 1)
        ax.plot(k, np.asarray(spaces.pca_r2, dtype=float), "s--", color="#9ecae1", ms=3, label="PCA (same data)")
        ax.plot(k, cumulative, "o-", color="#08519c", ms=3, label="autoencoder")
    else:
        ratio = np.asarray(spaces.explained_variance_ratio, dtype=float)
        cumulative = np.cumsum(ratio)
        k = np.arange(1, len(ratio) + 1)
        ax.bar(k, ratio, color="#9ecae1", label="per component")
        ax.plot(k, cumulative, "o-", color="#08519c", ms=3, label="cumulative")
    for d in dims or ():
        ax.annotate(f"{cumulative[d - 1]:.2f}", (d, cumulative[d - 1]), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7)
    ax.set_xlabel("latent dimension $\\tilde{k}$")
    ax.set_ylabel("explained variance of arctanh(D)" if spaces.method == "pca" else "reconstruction $R^2$ of arctanh(D)")
    ax.set_ylim(min(0.0, float(np.min(cumulative)) - 0.05), 1.05)
    ax.set_xticks(k if len(k) <= 20 else k[::2])
    env = spaces.metadata.get("env", "")
    ax.set_title(title or f"Explained variance{' - ' + env if env else ''}", fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    ax.grid(alpha=0.3)
    return save_figure(fig, path, formats=formats)


# ---- shared look -------------------------------------------------------------------------

_FIXED_COLORS = {"native": "#252525", "native+mu": "#e6550d", "finetune-native": "#969696"}
_TAB10 = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
          "#7f7f7f", "#ff7f0e")


def agent_style(agent: str) -> dict:
    """Colour and line style of an agent, the same in every figure (latent{k} by k)."""
    dim = agent_dim(agent)
    color = _FIXED_COLORS.get(agent) or (_TAB10[(dim - 1) % len(_TAB10)] if dim else "#636363")
    return {"color": color, "linestyle": "--" if is_finetuned(agent) else "-"}


def legend_label(agent: str) -> str:
    """How figures name an agent: latent3 -> latent-3, finetune-native -> fine-tuned native."""
    dim = agent_dim(agent)
    if is_finetuned(agent):
        return f"fine-tuned {legend_label(agent[len('finetune-'):])}"
    return f"latent-{dim}" if dim is not None else agent


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _steps_formatter(ax, axis: str = "x") -> None:
    from matplotlib.ticker import EngFormatter

    (ax.xaxis if axis == "x" else ax.yaxis).set_major_formatter(EngFormatter(sep=""))


# ---- Figs. 5, 6, 9, 10: training curves --------------------------------------------------

def training_curves(
    df,
    path: str,
    *,
    statistic: str = "median",
    beta: float | None = None,
    r_random: float | None = None,
    level: float = 0.9,
    n_boot: int = 2000,
    seed: int = 0,
    agents: Sequence[str] | None = None,
    highlight: str | None = None,
    title: str | None = None,
) -> list[str]:
    """Median (or mean) eval return over seeds per agent with its belt; beta and r_random lines.

    The median's belt is a pointwise percentile bootstrap over seeds (with n <= 5 seeds, the seeds'
    min-max range: the legend says "seed range", SPEC section 9); the mean's a Student-t band.

    `df` is the long table of one physics (``analysis.load.load`` rows); the curve of each agent is
    on its seeds' shared eval grid, so a median curve crosses beta exactly where the search saw t.
    """
    from salas_ray.analysis.stats import belt_caption, belt_label, curve_summary

    plt = _pyplot()
    summary = curve_summary(df, by=("agent",), level=level, n_boot=n_boot, seed=seed)
    order = [a for a in (agents or agent_order(summary["agent"].unique())) if a in set(summary["agent"])]
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for agent in order:
        curve = summary[summary["agent"] == agent]
        style = agent_style(agent)
        width = 2.2 if agent == highlight else 1.3
        n = int(curve["n_seeds"].iloc[0])
        marker = {"marker": "o", "ms": 3} if len(curve) <= 30 else {}  # a short curve is still visible
        ax.plot(curve["env_steps"], curve[statistic], lw=width,
                label=f"{legend_label(agent)} (n={n}; {belt_label(n, level, statistic).split(' (')[0]})",
                **marker, **style)
        if len(curve) == 1:  # one eval point: the belt is an error bar
            y, lo, hi = (float(curve[c].iloc[0]) for c in (statistic, f"{statistic}_lo", f"{statistic}_hi"))
            ax.errorbar(curve["env_steps"], [y], yerr=[[y - lo], [hi - y]], color=style["color"], capsize=3)
        ax.fill_between(curve["env_steps"], curve[f"{statistic}_lo"], curve[f"{statistic}_hi"],
                        color=style["color"], alpha=0.15, lw=0)
    if beta is not None and np.isfinite(beta):
        ax.axhline(beta, color="#cb181d", ls="--", lw=1, label=f"threshold $\\beta$ = {beta:.4g}")
    if r_random is not None and np.isfinite(r_random):
        ax.axhline(r_random, color="#6baed6", ls=":", lw=1, label=f"random policy = {r_random:.4g}")
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"{statistic} eval return")
    _steps_formatter(ax)
    caption = belt_caption(summary.groupby("agent")["n_seeds"].first().tolist(), level, statistic) \
        if len(summary) else ""
    ax.set_title((title or f"{statistic.capitalize()} training curves") + (f" (belt: {caption})" if caption else ""),
                 fontsize=9)
    ax.grid(alpha=0.3)
    if order:
        ax.legend(fontsize=7, loc="best")
    else:
        ax.text(0.5, 0.5, "no evaluations yet", ha="center", va="center", transform=ax.transAxes)
    return save_figure(fig, path)


# ---- Figs. 11, 12: final performance -----------------------------------------------------

def final_performance(
    perf,
    path: str,
    *,
    statistic: str = "mean",
    r_random: float | None = None,
    title: str | None = None,
) -> list[str]:
    """Bars of the final eval return per agent (mean, median or iqm) with their CI as error bars.

    `perf` is ``analysis.stats.final_performance`` for one physics.
    """

    plt = _pyplot()
    agents = agent_order(perf["agent"].unique()) if len(perf) else []
    rows = perf.set_index("agent").loc[agents] if agents else perf
    fig, ax = plt.subplots(figsize=(max(3.5, 0.8 * len(agents) + 1.5), 3.4))
    x = np.arange(len(agents))
    centre = rows[statistic].to_numpy(float) if agents else np.zeros(0)
    err = np.abs(np.vstack([centre - rows[f"{statistic}_lo"].to_numpy(float),
                            rows[f"{statistic}_hi"].to_numpy(float) - centre])) if agents else None
    colors = [agent_style(a)["color"] for a in agents]
    bars = ax.bar(x, centre, yerr=err, color=colors, alpha=0.85, capsize=4, ecolor="#525252")
    for bar, agent in zip(bars, agents):
        if is_finetuned(agent):
            bar.set_hatch("//")
    ax.set_xticks(x)
    ax.set_xticklabels([f"{legend_label(a).replace('fine-tuned ', 'fine-tuned' + chr(10))}\n(n={int(rows.loc[a, 'n'])})"
                        for a in agents], fontsize=7)
    if r_random is not None and np.isfinite(r_random):
        ax.axhline(r_random, color="#6baed6", ls=":", lw=1, label=f"random policy = {r_random:.4g}")
        ax.legend(fontsize=7)
    ax.axhline(0, color="black", lw=0.5)
    ax.set_ylabel(f"final eval return ({statistic})")
    ax.set_title(title or f"Final performance ({statistic}, 90% CI)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    if not agents:
        ax.text(0.5, 0.5, "no evaluations yet", ha="center", va="center", transform=ax.transAxes)
    return save_figure(fig, path)


# ---- Figs. 7, 13-15: sweeps over fixed physics values ------------------------------------

def sweep_boxes(
    sweeps,
    path: str,
    *,
    meta: dict | None = None,
    params: Sequence[str] | None = None,
    agents: Sequence[str] | None = None,
    title: str | None = None,
) -> list[str]:
    """One panel per randomized parameter: x = its fixed value, one box per agent of episode returns.

    Each box pools every episode of every trial of that agent at that value (the paper: all 20
    agents x 50 episodes). `sweeps` is ``analysis.load.load_sweeps``; `meta` (sweeps.json) marks
    each parameter's default value.
    """

    plt = _pyplot()
    params = list(params or (meta or {}).get("params", {}) or sorted(sweeps["param"].unique()))
    params = [p for p in params if p in set(sweeps["param"])]
    agents = list(agents or agent_order(sweeps["agent"].unique()))
    ncols = min(2, max(1, len(params)))
    nrows = max(1, math.ceil(len(params) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.4 * nrows), squeeze=False)
    width = 0.8 / max(1, len(agents))
    for ax, param in zip(axes.flat, params):
        rows = sweeps[sweeps["param"] == param]
        values = sorted(rows["value"].unique())
        for j, agent in enumerate(agents):
            data = [rows[(rows["value"] == v) & (rows["agent"] == agent)]["return"].to_numpy(float) for v in values]
            keep = [i for i, d in enumerate(data) if d.size]
            if not keep:
                continue
            positions = np.arange(len(values))[keep] - 0.4 + width * (j + 0.5)
            color = agent_style(agent)["color"]
            ax.boxplot([data[i] for i in keep], positions=positions, widths=width * 0.85, patch_artist=True,
                       showfliers=True, flierprops={"markersize": 2, "markeredgecolor": color},
                       boxprops={"facecolor": color, "alpha": 0.55, "edgecolor": color},
                       medianprops={"color": "black"}, whiskerprops={"color": color}, capprops={"color": color})
            ax.plot([], [], "s", color=color, alpha=0.6, label=legend_label(agent))
        default = ((meta or {}).get("params", {}).get(param) or {}).get("default")
        labels = [f"{v:g}" + ("\n(default)" if default is not None and np.isclose(v, default) else "") for v in values]
        ax.set_xticks(np.arange(len(values)))
        ax.set_xticklabels(labels, fontsize=7)
        ax.set_xlim(-0.6, len(values) - 0.4)
        ax.set_xlabel(param)
        ax.set_ylabel("episode return")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(params):]:
        ax.set_visible(False)
    if not params:
        axes[0, 0].set_visible(True)
        axes[0, 0].text(0.5, 0.5, "no sweeps yet", ha="center", va="center", transform=axes[0, 0].transAxes)
    fig.suptitle(title or "Returns at fixed physics values (others at default)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


# ---- the search path ---------------------------------------------------------------------

def search_path(
    steps: Sequence[tuple],
    path: str,
    *,
    t_native: float,
    k_star: int | None = None,
    budget: float | None = None,
    title: str | None = None,
    confidence: dict | None = None,
) -> list[str]:
    """The dims Algorithm 1 evaluated, in order, with t_beta(dim) against t_native.

    `steps` is ``[(dim, t), ...]`` in evaluation order; an infinite t (never reached beta, or not
    before t_native with early stop) is drawn as a hatched bar to the top marked "never reached".
    `confidence` ({dim: share of bootstrap resamples agreeing}, or {dim: (fixed-beta share,
    beta-resampled share)}) is printed under each decision.
    """
    plt = _pyplot()
    steps = [(int(d), float(t)) for d, t in steps]
    finite = [t for _, t in steps if math.isfinite(t)]
    candidates = finite + [v for v in (t_native, budget) if v is not None and math.isfinite(v)]
    top = 1.2 * max(candidates) if candidates else 1.0
    fig, ax = plt.subplots(figsize=(max(3.8, 0.9 * len(steps) + 2), 3.4))
    for i, (dim, t) in enumerate(steps):
        style = agent_style(f"latent{dim}")
        beats = t < t_native
        if math.isfinite(t):
            ax.bar(i, t, color=style["color"], alpha=0.8, edgecolor="black" if dim == k_star else "none", lw=1.5)
            ax.annotate(f"{t:,.0f}", (i, t), textcoords="offset points", xytext=(0, 3), ha="center", fontsize=7)
        else:
            ax.bar(i, top, color="white", edgecolor=style["color"], hatch="//", lw=1)
            ax.text(i, top * 0.5, "never\nreached", ha="center", va="center", fontsize=7,
                    bbox={"facecolor": "white", "edgecolor": "none", "pad": 1})
        sure = (confidence or {}).get(dim)
        sure = sure if isinstance(sure, (tuple, list)) or sure is None else (sure,)
        shown = "" if sure is None else " (" + " / ".join(f"{x:.0%}" for x in sure if x is not None) + ")"
        ax.text(i, -0.06 * top, ("beats" if beats else "loses") + shown,
                ha="center", va="top", fontsize=6, color="#238b45" if beats else "#a50f15")
    if math.isfinite(t_native):
        ax.axhline(t_native, color="#252525", ls="--", lw=1, label=f"$t_{{native}}$ = {t_native:,.0f}")
    else:
        ax.plot([], [], " ", label="$t_{native}$ = never (native never reached $\\beta$)")
    ax.set_xticks(range(len(steps)))
    ax.set_xticklabels([f"{i + 1}: $\\tilde{{k}}$={d}" for i, (d, _) in enumerate(steps)], fontsize=7)
    ax.set_ylim(-0.12 * top, top)
    ax.set_ylabel("env steps to reach $\\beta$ ($t_\\beta$)")
    _steps_formatter(ax, "y")
    result = "none helps" if k_star is None else f"$\\tilde{{k}}^*$ = {k_star}"
    ax.set_title(title or f"Search path (evaluation order): {result}", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    ax.grid(alpha=0.3, axis="y")
    if not steps:
        ax.text(0.5, 0.5, "no step decided yet", ha="center", va="center", transform=ax.transAxes)
    return save_figure(fig, path)
