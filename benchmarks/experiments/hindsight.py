"""App. B in hindsight (issue 35): publish a hindsight run and write its README from the published data.

    salas run tune_configs/hindsight_rt4.yaml --storage-path ~/salas_results      # the run (resumes)
    python -m benchmarks.experiments.hindsight publish ~/salas_results/hindsight_rt4 docs/results/hindsight_rt4
    python -m benchmarks.experiments.hindsight readme docs/results/hindsight_rt4
    python -m benchmarks.experiments.hindsight rules docs/results/hindsight_rt4 docs/results/hindsight_rt8 \\
        --out docs/results/selection_rules_table.md --top docs/results/README.md --top README.md

`publish` writes the experiment's report with this checkout's analysis and copies into the docs
folder what every number is computed from: the tidy per-evaluation data (evaluations.csv.gz), the
frozen config, threshold.json, search.json, hindsight.json, summary.json (commits, machine, wall
and CPU time per stage), the generated report and its PNG figures; then writes the README.
`readme` writes README.md from those files alone, after recomputing hindsight.json from
evaluations.csv.gz and checking that the two agree, so no number in it is typed by hand; a number
it derives (the wall time, a sum over stages) it first writes into derived.json beside it
(`benchmarks/experiments/derived_numbers.py`) and reads back. `rules`
is the table of every selection rule (docs/selection_rules.md) on every published env.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
from typing import Any, Dict, List

import pandas as pd
import yaml

from benchmarks.common import add_out_option, write_table

COPIED = ("config.yaml", "threshold.json", "search.json", "hindsight.json", "summary.json", "evaluations.csv.gz")
MARK_BEGIN, MARK_END = "<!-- hindsight:begin (benchmarks/experiments/hindsight.py) -->", "<!-- hindsight:end -->"


def publish(experiment_dir: str, docs_dir: str) -> str:
    """The run's report and data into `docs_dir`, then its README; returns the README's path."""
    from benchmarks.experiments.reproduce import publish as publish_report

    publish_report(experiment_dir, docs_dir)  # writes the report (and hindsight.json, evaluations.csv.gz)
    for name in COPIED:
        shutil.copyfile(os.path.join(experiment_dir, name), os.path.join(docs_dir, name))
    return write_readme(docs_dir)


def _load(docs_dir: str) -> Dict[str, Any]:
    read = lambda name: json.load(open(os.path.join(docs_dir, name)))  # noqa: E731
    with open(os.path.join(docs_dir, "config.yaml")) as f:
        config = yaml.safe_load(f)
    return {"config": config, "threshold": read("threshold.json"), "search": read("search.json"),
            "hindsight": read("hindsight.json"), "summary": read("summary.json"),
            "evaluations": pd.read_csv(os.path.join(docs_dir, "evaluations.csv.gz"))}


def recompute(docs_dir: str, data: Dict[str, Any] | None = None) -> Dict[str, Any]:
    """hindsight.json computed again from the published evaluations alone (the report's seed and
    resamples), so a reader can check every number of it (`data`: `_load(docs_dir)`, if read)."""
    from salas_ray.analysis.hindsight import hindsight

    data = data or _load(docs_dir)
    return json.loads(json.dumps(hindsight(data["evaluations"], data["config"], data["threshold"], data["search"],
                                           seed=0, resamples=2000)))


def _close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


def _steps(x) -> str:
    return "never" if x is None else f"{float(x):,.0f}"


def _iv(m: Dict[str, Any]) -> str:
    from salas_ray.analysis.hindsight import number

    fmt = lambda v: "n/a" if v is None else number(v)  # noqa: E731
    return f"{fmt(m['value'])} [{fmt(m['lo'])}, {fmt(m['hi'])}]"


def _poi(p) -> str:
    return "n/a" if p is None else f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}]"


def pays_sentence(env: str, h: Dict[str, Any]) -> str:
    """One sentence: does the pick pay in p_M (by the judging measure, docs/selection_rules.md)?"""
    from salas_ray.analysis.hindsight import number

    target = h["physics"]["target"]
    pick, judge = h["pick"]["agent"], h["judge"]
    best = target["best"][judge]
    value = lambda a: target["agents"][a][judge]["value"]  # noqa: E731
    if pick in best:
        # The runner-up beside it: how sure "first" is, with 5 target seeds.
        ranks = target["ranks"][judge]
        second = min((a for a in ranks if a not in best), key=lambda a: ranks[a], default=None)
        closest = ""
        if second is not None:
            poi = target["agents"][second]["probability_of_improvement"].get(pick, {}).get("total_reward")
            closest = f"; next {second} ({number(value(second))}; P({second} > {pick}) = {_poi(poi)})"
        return (f"{env}: the pick ({pick}) pays in p_M: it ranks first of {len(ranks)} agents by "
                f"total reward ({number(value(pick))}{closest}).")
    top = best[0]
    poi = target["agents"][top]["probability_of_improvement"].get(pick, {}).get("total_reward")
    return (f"{env}: the pick ({pick}) does not pay in p_M: it ranks {target['pick_rank'][judge]} of "
            f"{len(target['ranks'][judge])} by total reward ({number(value(pick))}), behind {', '.join(best)} "
            f"({number(value(top))}; P({top} > {pick}) = {_poi(poi)}).")


#: Published runs a hindsight run repeats in part (same config but for hindsight), by folder name.
EARLIER = {"hindsight_rt4": "reacher_tracker4_rerun", "hindsight_rt8": "reacher_tracker8"}
#: What differs between a hindsight run and its earlier run besides the hindsight, where the two
#: disagree; said as what it is: facts about the runs, and the hypothesis no run has tested.
WHY_THEY_DIFFER = {
    "hindsight_rt8": (
        "The two runs do not share their natives: the earlier run's were not published, so this one "
        "trained its own from the same seeds, at another commit and on another CPU (the earlier one "
        "ran on the Intel VM of that week, benchmarks/README.md; this one on the AMD EPYC above, with "
        "MKL's generic kernels). Kernels that round otherwise train other natives from the same seeds, "
        "hence another threshold, action dataset and latent spaces. That this is why the latent agents' "
        "p_M results differ is a hypothesis no run here has tested. Where the two disagree, this run's "
        "ordering of latent1 and latent2 in p_M contradicts the earlier run's (its README says so too)."),
}


def final_medians(report_path: str, physics: str = "target") -> Dict[str, str]:
    """{agent: median [CI]} of a generated report's final-performance table in `physics`."""
    text = open(report_path).read()
    part = text.split(f"**{physics}** (final eval return of each trial", 1)[1].split("\n\n", 2)[1]
    out = {}
    for row in part.splitlines()[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        if len(cells) > 3:
            out[cells[0]] = cells[3]
    return out


def comparison(docs_dir: str) -> List[str]:
    """Lines comparing the p_M final medians with the earlier run this one repeats in part."""
    earlier = EARLIER.get(os.path.basename(os.path.normpath(docs_dir)))
    report = os.path.join(os.path.dirname(os.path.normpath(docs_dir)), earlier or "", "generated_report.md")
    if earlier is None or not os.path.isfile(report):
        return []
    ours, theirs = (final_medians(p) for p in (os.path.join(docs_dir, "generated_report.md"), report))
    shared = [a for a in ours if a in theirs]
    same = [a for a in shared if ours[a] == theirs[a]]
    differ = [f"{a} {ours[a]} here, {theirs[a]} there" for a in shared if ours[a] != theirs[a]]
    line = (f"Against [{earlier}](../{earlier}/generated_report.md) (the same seeds and budgets, dims 1 and 2 only, "
            "with early stop in M_source): the p_M final medians [CI] of " + (", ".join(same) or "no agent")
            + " are the same to the printed digit")
    why = WHY_THEY_DIFFER.get(os.path.basename(os.path.normpath(docs_dir))) if differ else None
    return [line + ("; they differ for " + "; ".join(differ) if differ else "") + "." + (f" {why}" if why else ""), ""]


def write_readme(docs_dir: str) -> str:
    """README.md of a published hindsight run, every number read from the files beside it."""
    from benchmarks.experiments.derived_numbers import hindsight_run, write as write_derived
    from salas_ray.atomic import write_text

    data = _load(docs_dir)
    again = recompute(docs_dir, data)
    if not _close(again, data["hindsight"]):
        raise SystemExit(f"{docs_dir}: hindsight.json does not follow from evaluations.csv.gz; republish the run")
    config, th, search, h, summary = (data[k] for k in ("config", "threshold", "search", "hindsight", "summary"))
    runs = summary.get("runs") or []
    commits = sorted({r["environment"]["commit"]["sha"][:7] for r in runs if r.get("environment", {}).get("commit")})
    machine = runs[0]["environment"]["cpu"] if runs else {}
    # A sum of the published stage times: written into derived.json beside the README and read
    # back, so the README's figure stands in a published file (issue 35).
    wall = write_derived(os.path.abspath(docs_dir), hindsight_run)["values"]["wall_min_all_stages"]
    env = config["env"]
    lines = [f"# App. B in hindsight: {env} (issue 35)", "",
             f"Config `tune_configs/{config['name']}.yaml` (every dim of K = {h['K']} trained to the full budget in "
             f"M_source and in p_M: `target.hindsight: true`), {config['seeds']['source']} source seeds, "
             f"{config['seeds']['target']} target seeds; trained at commit(s) {', '.join(commits) or 'unrecorded'} "
             f"on {machine.get('model', '?')} ({machine.get('cpus', '?')} CPUs), {wall:.1f} min of wall time "
             "over its stages (`derived.json`). The rules judged below were fixed before the run "
             "(docs/selection_rules.md). Every number "
             "here is computed by `benchmarks/experiments/hindsight.py` from the files in this folder; "
             "`hindsight.json` follows from `evaluations.csv.gz` (the script recomputes and compares it).", "",
             "**" + pays_sentence(env, h) + "**", "",
             f"The search (criterion {h['pick']['criterion']}, mode {search.get('mode')}): beta {th['beta']:.2f}, "
             f"r_random {th['r_random']:.1f}, r_native {th['r_native']:.2f}, t_native {_steps(th['t_native'])}; "
             f"t per dim " + ", ".join(f"{d}: {_steps(t)}" for d, t in search["t"].items())
             + f"; k~* = **{search['k_star']}**.", ""]
    if h.get("replay_matches_search") is False:
        lines += ["**Warning: the paper's rule replayed on these curves does not make the search's pick; the curves "
                  "are not the ones the search decided on.**", ""]
    ex = search.get("exhaustive")
    if ex:
        lines += [f"Binary search on the measured times: path {' -> '.join(map(str, ex['binary_path']))}, pick "
                  f"{ex['binary_pick']}; the argmin of t: {', '.join(map(str, ex['argmin'])) or 'none'}.", ""]
    lines += comparison(docs_dir)
    for physics, words in (("source", "M_source"), ("target", "p_M")):
        part = h["physics"].get(physics)
        if not part:
            continue
        lines += [f"## {words} (budget {part['budget']:,.0f} env steps, threshold {part['threshold']:.2f})", "",
                  "| agent | seeds | total reward [90% CI] | final median [CI] | jumpstart [CI] | transfer ratio [CI] | "
                  "time to threshold [CI] | P(X > native) | P(X > pick) |", "|---|---|---|---|---|---|---|---|---|"]
        for agent, a in part["agents"].items():
            p = a["probability_of_improvement"]
            t = a["time_to_threshold"]
            lines.append(f"| {agent}{' (pick)' if agent == h['pick']['agent'] else ''} | {a['n_seeds']} | "
                         f"{_iv(a['total_reward'])} | {_iv(a['asymptotic'])} | {_iv(a['jumpstart'])} | "
                         f"{_iv(a['transfer_ratio'])} | {_steps(t['value'])} [{_steps(t['lo'])}, {_steps(t['hi'])}] | "
                         f"{_poi((p.get('native') or {}).get('total_reward'))} | "
                         f"{_poi((p.get(h['pick']['agent']) or {}).get('total_reward'))} |")
        lines += [""] + [f"- {part['verdict'][m]}." for m in part["verdict"]] + [""]
    lines += ["## The selection rules (docs/selection_rules.md)", "", rules_table([docs_dir]), "",
              "Intervals: order-statistic CI for medians, percentile bootstrap over seeds for total reward, transfer "
              "ratio and time to threshold; P(X > Y): rliable's probability of improvement on the seeds' total "
              "rewards. The full report, with Figures 9-12 for every dim, is `generated_report.md`.", ""]
    path = os.path.join(docs_dir, "README.md")
    write_text(path, "\n".join(lines), suffix=".md")
    return path


def rules_table(docs_dirs: List[str]) -> str:
    """Every rule's pick on every published env, its p_M ranks and whether it pays."""
    lines = ["| env | criterion | pick | path | p_M rank by total reward | p_M rank by final median | "
             "P(pick > paper's pick) in p_M | env steps | vs paper's rule | picks the p_M best |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    verdicts: Dict[str, List[bool]] = {}
    for docs_dir in docs_dirs:
        data = _load(docs_dir)
        for r in data["hindsight"].get("criteria", []):
            verdicts.setdefault(r["criterion"], []).append(r["pays"])
            lines.append(f"| {data['config']['env']} | {r['criterion']} | "
                         f"{'none (native)' if r['pick'] is None else r['pick']} | {' -> '.join(map(str, r['path']))} | "
                         f"{r['rank_total_reward']} of {r['n_agents']} | {r['rank_asymptotic']} of {r['n_agents']} | "
                         f"{'same pick' if r['same_as_paper'] else _poi(r['poi_over_paper_pick'])} | "
                         f"{r['env_steps']:,} | {r['env_steps_vs_paper']:.2f} | {'yes' if r['pays'] else 'no'} |")
    lines += ["", "A rule ships as a documented option only if it picks the p_M best on every env here "
              f"({len(docs_dirs)} of the 2 the issue asks for): "
              + "; ".join(f"{name}: {'ships' if all(v) and len(v) >= 2 else 'does not ship'}"
                          f" ({sum(v)} of {len(v)})" for name, v in verdicts.items()) + "."]
    return "\n".join(lines)


def update_top_readme(path: str, docs_dirs: List[str]) -> None:
    """One sentence per env, whether its pick pays in p_M, between the hindsight markers of `path`
    (added at the end the first time)."""
    from salas_ray.atomic import write_text

    sentences = []
    for d in docs_dirs:
        data = _load(d)
        sentences.append(f"- {pays_sentence(data['config']['env'], data['hindsight'])} "
                         f"([{os.path.basename(d)}]({os.path.relpath(d, os.path.dirname(path))}/README.md))")
    block = "\n".join([MARK_BEGIN, *sentences, MARK_END])
    text = open(path).read()
    if MARK_BEGIN in text:
        head, rest = text.split(MARK_BEGIN, 1)
        text = head + block + rest.split(MARK_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    write_text(path, text, suffix=".md")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    pub = sub.add_parser("publish", help="report, data and README of a hindsight run into a docs folder")
    pub.add_argument("experiment_dir")
    pub.add_argument("docs_dir")
    readme = sub.add_parser("readme", help="README.md of a published run, from its files alone")
    readme.add_argument("docs_dir")
    rules = sub.add_parser("rules", help="the selection rules on every published env")
    rules.add_argument("docs_dirs", nargs="+")
    rules.add_argument("--top", action="append", default=[], metavar="README.md",
                       help="also write one sentence per env (does its pick pay in p_M?) into this README (repeatable)")
    add_out_option(rules)
    args = parser.parse_args(argv)
    if args.command == "publish":
        print(publish(os.path.expanduser(args.experiment_dir), args.docs_dir))
    elif args.command == "readme":
        print(write_readme(args.docs_dir))
    else:
        text = rules_table(args.docs_dirs) + "\n"
        print(text)
        write_table(args.out, text, {"docs_dirs": args.docs_dirs})
        for top in args.top:
            update_top_readme(top, args.docs_dirs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
