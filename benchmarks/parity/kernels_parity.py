"""Learning parity of the update's matmul kernels: MKL's (today's default) vs oneDNN's (issue 36).

Torch's MKL picks its kernels by the CPU's vendor: on a CPU that is not Intel's, generic ones at
half the speed. Two routes give the CPU's own kernels: `td3.kernels: onednn` (oneDNN's fp32
matmul in the fused update, chosen by the instruction set, in every process), and the preload of
`resources.mkl_kernels` (MKL's own kernels, through the environment of every Ray worker). Each rounds differently from MKL's generic kernels,
so the same seed learns another agent; a faster path may become the default only if its final
returns cannot be told from the default's. Each variant is one process (one core, one torch
thread), all side by side, over the same envs, budgets and seeds:

  mkl          td3.kernels: mkl, no preload: today's default (MKL's generic kernels on AMD)
  onednn       td3.kernels: onednn, no preload
  mkl-preload  td3.kernels: mkl with resources.mkl_kernels' preload (the worker re-executes with it)

The envs: ReacherTracker4 at reproduce_rt4's native budget (50k steps, 2.5k warm-up, the authors'
preset), and gymnasium's Pendulum-v1 (15k steps). Each run is scored by the mean return of 10
deterministic episodes at the end.

The rule, fixed before the run that judges it (issue 36): on each env, with at least 10 seeds
per variant, the variant shows no difference from `mkl` when the 90% interval of the probability
of improvement P(variant > mkl) holds 0.5 and the two IQMs' 90% intervals overlap. A path may
become the default only where it shows no difference on every env. (No difference shown is not
equivalence shown: at 10 seeds the intervals are wide, and the tables print how wide.)

    python -m benchmarks.parity.kernels_parity --rows-dir ~/salas_results/kernels_parity --json out.json
    python -m benchmarks.parity.kernels_parity --seeds 0 1 --envs Pendulum-v1 --timesteps 2000   # a smoke
    python -m benchmarks.parity.kernels_parity publish out.json docs/results/kernels_parity COMMIT "COMMAND"

`--rows-dir` keeps every finished run; the same command goes on from them after a kill.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
from typing import Dict, List, Optional, Sequence

from benchmarks.common import write_results
from benchmarks.parity.precision_parity import EVAL_EPISODES, run
from benchmarks.parity.side_by_side import seed_runs_main

VARIANTS = ("mkl", "onednn", "mkl-preload")
BASE = "mkl"
SEEDS = tuple(range(10))
SETTINGS = {
    # reproduce_rt4's natives: 50k steps, 2.5k warm-up, the authors' preset (gamma 0.98, batch 128).
    "salas/ReacherTracker4-v3": dict(timesteps=50_000, preset="reacher_tracker", learning_starts=2500, gamma=0.98),
    "Pendulum-v1": dict(timesteps=15_000, preset=None, learning_starts=1000, gamma=0.98),
}
LEVEL = 0.9


def _settings() -> Dict[str, Dict]:
    """SETTINGS, every budget replaced by $KERNELS_PARITY_TIMESTEPS where set (a smoke run)."""
    steps = os.environ.get("KERNELS_PARITY_TIMESTEPS")
    if not steps:
        return SETTINGS
    n = int(steps)
    return {e: {**s, "timesteps": n, "learning_starts": min(s["learning_starts"], n // 2)} for e, s in SETTINGS.items()}


def _with_kernels(variant: str, env_id: str, seed: int) -> Dict:
    from salas_ray import mkl_kernels

    preload = variant == "mkl-preload"
    if preload != mkl_kernels.active():
        raise RuntimeError(f"the {variant} worker runs with the preload {'off' if preload else 'on'}")
    kernels = "onednn" if variant == "onednn" else "mkl"
    return {**run(env_id, seed, "fp32", settings=_settings(), matmul_kernels=kernels), "kernels": variant}


def compare(rows: List[Dict], envs: Sequence[str], variants: Sequence[str]) -> Dict[str, Dict]:
    """Per env and variant: median, IQM and mean with 90% intervals; per variant but `mkl`: the
    probability of improvement over `mkl` with its interval, the wall time ratio, and the rule's
    verdict. Printed as a table and returned."""
    from salas_ray.analysis import stats

    summary: Dict[str, Dict] = {}
    print(f"{'env':<26}{'kernels':<13}{'n':>3}{'median [90% CI]':>28}{'IQM [90% CI]':>28}{'mean [90% CI]':>28}"
          f"{'P(> mkl) [90% CI]':>24}{'wall vs mkl':>13}  verdict")
    for env_id in envs:
        get = {v: [r for r in rows if r["env"] == env_id and r["kernels"] == v] for v in variants}
        finals = {v: [r["final_return"] for r in get[v]] for v in variants}
        base = finals.get(BASE, [])
        base_iqm = stats.stratified_bootstrap_ci({env_id: base}, stats.iqm, LEVEL) if base else None
        out: Dict[str, Dict] = {}
        for v in variants:
            x = finals[v]
            if not x:
                continue
            med, mlo, mhi, coverage = stats.median_ci(x, LEVEL)
            iqm, ilo, ihi = stats.stratified_bootstrap_ci({env_id: x}, stats.iqm, LEVEL)
            mean, alo, ahi = stats.mean_ci(x, LEVEL)
            entry = {"n": len(x), "seeds": [r["seed"] for r in get[v]], "final_returns": x,
                     "median": [med, mlo, mhi], "median_coverage": coverage, "iqm": [iqm, ilo, ihi],
                     "mean": [mean, alo, ahi], "wall_s_median": statistics.median(r["wall_s"] for r in get[v])}
            poi_text = wall_text = verdict = ""
            if v != BASE and base:
                poi = stats.probability_of_improvement(x, base, LEVEL)
                same = poi[1] <= 0.5 <= poi[2] and ilo <= base_iqm[2] and base_iqm[1] <= ihi
                enough = len(x) >= 10 and len(base) >= 10
                verdict = ("no difference shown" if same else "differs") if enough else "too few seeds"
                wall = entry["wall_s_median"] / statistics.median(r["wall_s"] for r in get[BASE])
                entry.update(poi_over_mkl=list(poi), wall_over_mkl=wall, verdict=verdict)
                poi_text, wall_text = f"{poi[0]:.2f} [{poi[1]:.2f}, {poi[2]:.2f}]", f"{wall:.2f}"
            out[v] = entry
            print(f"{env_id:<26}{v:<13}{len(x):>3}{_ci(med, mlo, mhi):>28}{_ci(iqm, ilo, ihi):>28}"
                  f"{_ci(mean, alo, ahi):>28}{poi_text:>24}{wall_text:>13}  {verdict}")
        summary[env_id] = out
    return summary


def _ci(point: float, lo: Optional[float], hi: Optional[float]) -> str:
    if lo is None or hi is None or math.isnan(lo):  # strict JSON writes NaN as null
        return f"{point:.1f} [n/a]"
    return f"{point:.1f} [{lo:.1f}, {hi:.1f}]"


RULE = ("On each env, with at least 10 seeds per variant, a variant shows no difference from `mkl` when "
        "the 90% interval of the probability of improvement P(variant > mkl) holds one half and the two IQMs' "
        "90% intervals overlap. A path may become the default only where it shows no difference on every env "
        "(fixed before the run, in commit 15792e5d90c7; docs/speed.md).")
NAMES = {"mkl": "MKL's generic kernels (no preload)", "onednn": "`td3.kernels: onednn`",
         "mkl-preload": "MKL with `resources.mkl_kernels`' preload"}


def readme(parity: Dict, commit: str, command: str) -> str:
    """The results README of a finished parity run, every number from `parity` (parity.json)."""
    envs = parity["envs"]
    lines = [f"# Learning parity of the update's matmul kernels, {len(parity['seeds'])} seeds (issue 36)", "",
             f"`{command}`, from a worktree at commit {commit}, on {parity['cpu']} ({parity['cpu_vendor']}), "
             f"each variant one process (one core, one torch thread), side by side. MKL picks generic kernels "
             f"here without the preload: {parity['mkl_generic_here']}. Each run is scored by the mean return of "
             f"{parity['eval_episodes']} deterministic episodes at the end; [parity.json](parity.json) holds every run.",
             "", "**The rule:** " + RULE, "",
             "| env | kernels | n | median [90% CI] | IQM [90% CI] | mean [90% CI] | P(> mkl) [90% CI] | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for env_id, by in envs.items():
        for v, e in by.items():
            poi = e.get("poi_over_mkl")
            lines.append(f"| {env_id} | {NAMES.get(v, v)} | {e['n']} | {_ci(*e['median'])} | {_ci(*e['iqm'])} | "
                         f"{_ci(*e['mean'])} | {'' if poi is None else f'{poi[0]:.2f} [{poi[1]:.2f}, {poi[2]:.2f}]'} | "
                         f"{e.get('verdict', 'the reference')} |")
    lines += ["", "Budgets: " + "; ".join(f"{e}: {s['timesteps']:,} env steps, {s['learning_starts']:,} warm-up, "
                                            f"gamma {s['gamma']}" for e, s in parity["settings"].items()) + ".", ""]
    others = sorted({v for by in envs.values() for v in by if v != BASE})
    for v in others:
        verdicts = {env_id: by[v].get("verdict") for env_id, by in envs.items() if v in by}
        if len(verdicts) == len(envs) and all(x == "no difference shown" for x in verdicts.values()):
            lines.append(f"**{NAMES.get(v, v)} shows no difference from MKL's generic kernels on every env**, "
                         "so by the rule it may become the default. No difference shown is not equivalence "
                         "shown: the intervals above say how wide the room is.")
        else:
            lines.append(f"**{NAMES.get(v, v)} may not become the default:** " + ", ".join(
                f"{env_id}: {x}" for env_id, x in verdicts.items()) + ".")
    lines += ["", "An earlier run at three seeds (RT4 at a smaller budget, 2026-12-21, benchmarks/README.md) had "
              "all three RT4 runs with the preload below the generic median, a gap it could not tell from noise; "
              "it kept the preload off. This run, at ten seeds and reproduce_rt4's native budget, is the one "
              "the rule judges by."]
    lines += ["", "Wall times are in parity.json, but they are not a speed measurement: the variants shared two "
              "cores with each other and with other work. Speed is `benchmarks/speed/td3_throughput.py`'s."]
    return "\n".join(lines) + "\n"


def publish(parity_json: str, out: str, commit: str, command: str) -> None:
    """parity.json and its README into `out` (docs/results/kernels_parity)."""
    import json
    import shutil

    from salas_ray.atomic import write_text

    os.makedirs(out, exist_ok=True)
    parity = json.load(open(parity_json))
    if os.path.abspath(parity_json) != os.path.abspath(os.path.join(out, "parity.json")):
        shutil.copyfile(parity_json, os.path.join(out, "parity.json"))
    write_text(os.path.join(out, "README.md"), readme(parity, commit, command))
    print(f"wrote {out}/README.md")


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["publish"]:  # publish PARITY_JSON OUT COMMIT "COMMAND"
        publish(*argv[1:5])
        return
    if "--worker" in argv and argv[argv.index("--worker") + 1] == "mkl-preload":
        from salas_ray import mkl_kernels

        if not mkl_kernels.active():  # MKL reads the answer once, at start: start again with it
            env = mkl_kernels.with_preload(dict(os.environ), mkl_kernels.library())
            os.execve(sys.executable, [sys.executable, "-m", __spec__.name, *argv], env)
    if "--timesteps" in argv:  # the workers read it from their environment
        i = argv.index("--timesteps")
        os.environ["KERNELS_PARITY_TIMESTEPS"] = str(int(argv[i + 1]))
        del argv[i:i + 2]
    parsed = seed_runs_main(__spec__.name, __doc__, VARIANTS, SETTINGS, _with_kernels, ray_for=VARIANTS, argv=argv,
                            default_seeds=SEEDS, default_variants=("mkl", "onednn"))
    if parsed is None:
        return
    args, rows = parsed
    from salas_ray import mkl_kernels
    from salas_ray.provenance import cpu_model

    print(f"CPU {cpu_model()} ({mkl_kernels.cpu_vendor()}); MKL picks generic kernels "
          f"without the preload: {mkl_kernels.needed()}")
    print(f"\nfinal deterministic return ({EVAL_EPISODES} episodes), seeds {args.seeds}")
    summary = compare(rows, args.envs, args.variants)
    write_results(args.json, {"settings": {e: _settings()[e] for e in args.envs}, "eval_episodes": EVAL_EPISODES,
                              "seeds": args.seeds, "level": LEVEL, "cpu": cpu_model(),
                              "cpu_vendor": mkl_kernels.cpu_vendor(), "mkl_generic_here": mkl_kernels.needed(),
                              "envs": summary, "runs": rows})


if __name__ == "__main__":
    main()
