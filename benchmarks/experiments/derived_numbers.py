"""The numbers docs/results READMEs derive from their published data (issue 35): sums, ratios,
unit changes, each a named formula over the files of the README's folder or of a folder or
config it links to.

    python -m benchmarks.experiments.derived_numbers [--check]

writes derived.json into each folder below (strict JSON, sorted keys, written atomically), where
`benchmarks/experiments/readme_numbers.py` reads it as data beside the README. A formula is code
over published files, never a number typed in; derived.json lists the files it read. --check
writes nothing and exits 1 if a derived.json is not what this would write now.

A hindsight folder (hindsight_*, once `benchmarks/experiments/hindsight.py` has published a run
into it) gets the hindsight formulas; `hindsight.py readme` writes its derived.json and reads the
README's derived numbers back from it.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys
from typing import Any, Callable, Dict, List, Optional, Tuple

import yaml

from benchmarks.common import REPO

RESULTS = os.path.join(REPO, "docs", "results")
CONFIGS = os.path.join(REPO, "tune_configs")
COMMAND = "python -m benchmarks.experiments.derived_numbers"
NAME = "derived.json"
REPORT = "generated_report.md"
_NUM = re.compile(r"[-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?")


def number(text: str) -> float:
    """The first number of a table cell: '1,522 s' -> 1522.0, '-354.1 [-444, -237.3]' -> -354.1."""
    m = _NUM.search(text)
    if not m:
        raise ValueError(f"no number in {text!r}")
    return float(m.group(0).replace(",", ""))


def interval(text: str) -> Tuple[float, float, float]:
    """(value, lo, hi) of a cell 'value [lo, hi]'."""
    value, rest = text.split("[", 1)
    lo, hi = rest.split("]", 1)[0].split(",")
    return number(value), number(lo), number(hi)


class Folder:
    """A docs/results folder's published files (`name`: the folder's name there, or a path), read
    by the formulas; records each file read, relative to the folder whose derived.json it is."""

    def __init__(self, name: str, reads: Optional[List[str]] = None, base: Optional[str] = None):
        self.name = name
        self.path = os.path.join(RESULTS, name)
        self.base = base or self.path
        self.reads: List[str] = [] if reads is None else reads

    def _open(self, path: str) -> str:
        rel = os.path.relpath(path, self.base)
        if rel not in self.reads:
            self.reads.append(rel)
        with open(path) as f:
            return f.read()

    def text(self, rel: str) -> str:
        return self._open(os.path.join(self.path, rel))

    def json(self, rel: str) -> Any:
        return json.loads(self.text(rel))

    def config(self, name: str) -> Dict[str, Any]:
        """A shipped config's values (tune_configs/NAME.yaml; its README links it)."""
        return yaml.safe_load(self._open(os.path.join(CONFIGS, name + ".yaml")))

    def other(self, name: str) -> "Folder":
        """Another docs/results folder (this README links it); its reads are recorded here."""
        return Folder(name, self.reads, self.base)

    def table(self, *markers: str, rel: str = REPORT) -> List[Dict[str, str]]:
        """The first markdown table after `markers` (lines starting so, in that order), as rows."""
        lines = self.text(rel).splitlines()
        i = 0
        for marker in markers:
            while not lines[i].startswith(marker):
                i += 1
            i += 1
        while not lines[i].startswith("|"):
            i += 1
        header = [c.strip() for c in lines[i].strip("|").split("|")]
        rows = []
        for line in lines[i + 2:]:
            if not line.startswith("|"):
                break
            rows.append(dict(zip(header, (c.strip() for c in line.strip("|").split("|")))))
        return rows

    def row(self, rows: List[Dict[str, str]], **match: str) -> Dict[str, str]:
        found = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
        if len(found) != 1:
            raise KeyError(f"{self.name}: {len(found)} rows match {match}")
        return found[0]

    def stage_seconds(self) -> Dict[str, float]:
        """Wall seconds per stage, from the report's Stages table."""
        return {r["stage"]: number(r["wall time (all runs)"]) for r in self.table("## Stages")}

    def threshold(self) -> Dict[str, float]:
        rows = self.table("## Threshold")
        get = lambda start: number(next(r["value"] for r in rows if r["quantity"].startswith(start)))  # noqa: E731
        return {"r_random": get("r_random"), "r_native": get("r_native"), "fraction": get("fraction"),
                "beta": get("beta"), "t_native": get("t_native")}

    def search_t(self) -> Dict[int, float]:
        """t_beta per evaluated dim, from the report's Search table (never reached: absent)."""
        out = {}
        for r in self.table("## Search"):
            t = r["t_beta(dim) (search)"]
            if any(c.isdigit() for c in t):
                out[int(r["dim"])] = number(t)
        return out

    def final(self, physics: str) -> Dict[str, Dict[str, str]]:
        """The report's Final performance table of `physics` ('source', 'target'), by agent."""
        return {r["agent"]: r for r in self.table("## Final performance", f"**{physics}**")}


def minutes(seconds: Dict[str, float], named: List[str]) -> Dict[str, float]:
    """The minutes of the `named` stages, of the rest together, and of all (and all's seconds)."""
    out = {f"{stage}_min": seconds[stage] / 60 for stage in named}
    out["rest_min"] = sum(s for stage, s in seconds.items() if stage not in named) / 60
    out["total_min"] = sum(seconds.values()) / 60
    out["total_s"] = sum(seconds.values())
    return out


# ---- the formulas, per folder -------------------------------------------------------------------------


def hindsight_run(d: Folder) -> Dict[str, Any]:
    """A published hindsight run: its wall time, all stages (summary.json)."""
    stages = d.json("summary.json").get("stages", {})
    wall_s = sum(s.get("wall_s_total", 0.0) for s in stages.values())
    return {"wall_s_all_stages": wall_s, "wall_min_all_stages": wall_s / 60}


def ci_coverage(d: Folder) -> Dict[str, Any]:
    """The exact coverage of the seeds' min-max range as a CI of the median, at each n measured:
    it misses only when every draw falls on one side of the median."""
    ns = sorted({row["n"] for row in d.json("ci_coverage.json")})
    return {"min_max_range_coverage": {str(n): 1 - 2 * 0.5 ** n for n in ns}}


def reacher_tracker4(d: Folder) -> Dict[str, Any]:
    """The RT4 reproduction: stage minutes; t_native / t per searched dim in M_source."""
    s = d.stage_seconds()
    out = {"wall": minutes(s, ["native-source", "search", "target", "sweeps"])}
    th, t = d.threshold(), d.search_t()
    out["speedup_source"] = {f"latent{k}": th["t_native"] / v for k, v in t.items()}
    return out


def reacher_tracker4_rerun(d: Folder) -> Dict[str, Any]:
    """The RT4 rerun against the published run: wall times and their ratios; the sweeps' CPU share
    per agent (the CPUs over the target agents) and env steps per agent (params x points x
    episodes x the horizon, the dataset's actions over its episodes)."""
    before, after = d.other("reacher_tracker4").stage_seconds(), d.stage_seconds()
    config = d.config("reproduce_rt4")
    cpus = number(d.table("## Stages")[0]["CPU use (last run)"].split("of")[1])
    target_agents = sum(number(r["trials"]) for r in d.table("## Trials") if r["stage"].startswith("target"))
    actions = number(re.search(r"\(([\d,]+) actions", d.text(REPORT)).group(1))
    horizon = actions / config["latent"]["dataset_episodes"]
    sweep_params = len({r["param"] for r in d.table("## Sweeps")})
    training = ["native-source", "search", "target"]
    return {
        "wall_before_total_min": sum(before.values()) / 60, "wall_before_total_s": sum(before.values()),
        "wall_after_total_min": sum(after.values()) / 60, "wall_after_total_s": sum(after.values()),
        "after_over_before": {stage: after[stage] / before[stage] for stage in after if before.get(stage)},
        "total_after_over_before": sum(after.values()) / sum(before.values()),
        "training_stages_share_of_wall": sum(after[stage] for stage in training) / sum(after.values()),
        "sweeps_cpu_per_agent": cpus / target_agents,
        "sweeps_env_steps_per_agent": (sweep_params * config["sweeps"]["points"] * config["sweeps"]["episodes"]
                                       * horizon),
    }


def reacher_tracker8(d: Folder) -> Dict[str, Any]:
    """The RT8 reproduction: stage minutes, its budgets against the paper's config (and RT4's),
    t_native / t per searched dim, the width of p_M's CIs of the mean, and the r_native a beta
    above latent-1's plateau needs."""
    s = d.stage_seconds()
    run, paper = d.config("reproduce_rt8"), d.config("reacher_tracker8")
    rt4, rt4_paper = d.config("reproduce_rt4"), d.config("reacher_tracker4")
    th, t = d.threshold(), d.search_t()
    widths = {agent: (lambda v: v[2] - v[1])(interval(r["mean"])) for agent, r in d.final("target").items()}
    plateau = number(d.final("source")["latent1"]["median"])  # latent-1's final median in M_source
    return {
        "wall": minutes(s, ["native-source", "search", "target", "sweeps"]),
        "budget_scale": run["budgets"]["native_source"] / paper["budgets"]["native_source"],
        "budget_scale_rt4": rt4["budgets"]["native_source"] / rt4_paper["budgets"]["native_source"],
        "paper_natives_longer": paper["budgets"]["native_source"] / run["budgets"]["native_source"],
        "warmup_share_of_native": (run["td3"]["training"]["num_steps_sampled_before_learning_starts"]
                                   / run["budgets"]["native_source"]),
        "speedup_source": {f"latent{k}": th["t_native"] / v for k, v in t.items()},
        "p_m_mean_ci_width": widths,
        # beta = r_random + fraction (r_native - r_random) rises above latent-1's plateau when
        # r_native > r_random + (plateau - r_random) / fraction
        "r_native_for_beta_above_latent1": th["r_random"] + (plateau - th["r_random"]) / th["fraction"],
    }


def tune_reacher_tracker4(d: Folder) -> Dict[str, Any]:
    """The full tune's env steps: samples x seeds x budget of the shipped config."""
    tune = d.config("tune_reacher_tracker4")["tune"]
    return {"full_run_env_steps": tune["num_samples"] * tune["seeds"] * tune["budget"]}


def search_only_run(d: Folder) -> Dict[str, Any]:
    """A run through the search (issue 26's): its stage minutes."""
    return {"wall": minutes(d.stage_seconds(), ["native-source", "search"])}


REGISTRY: Dict[str, Callable[..., Dict[str, Any]]] = {
    "ci_coverage": ci_coverage,
    "reacher_tracker4": reacher_tracker4,
    "reacher_tracker4_rerun": reacher_tracker4_rerun,
    "reacher_tracker8": reacher_tracker8,
    "tune_reacher_tracker4": tune_reacher_tracker4,
    "why_k1_rt4_exhaustive": search_only_run,
    "why_k1_rt4_k234": search_only_run,
    "why_k1_rt4_paper_natives": search_only_run,
    "why_k1_rt4_precursor": search_only_run,
    "why_k1_rt4_reward20": search_only_run,
}


def is_hindsight_run(folder: str) -> bool:
    """A hindsight folder that holds a published run (not only its plan)."""
    path = os.path.join(RESULTS, folder)
    return (os.path.basename(folder).startswith("hindsight_")
            and all(os.path.isfile(os.path.join(path, f)) for f in ("summary.json", "hindsight.json")))


def formula(folder: str) -> Optional[Callable[..., Dict[str, Any]]]:
    return REGISTRY.get(folder) or (hindsight_run if is_hindsight_run(folder) else None)


def folders() -> List[str]:
    """Every docs/results folder with formulas (a hindsight folder once a run is published in it)."""
    hindsight = [os.path.basename(p) for p in glob.glob(os.path.join(RESULTS, "hindsight_*")) if is_hindsight_run(p)]
    return sorted(set(REGISTRY) | set(hindsight))


def _rounded(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, float):
        return float(f"{value:.10g}")
    return value


Formula = Callable[[Folder], Dict[str, Any]]


def derive(folder: str, f: Optional[Formula] = None) -> Dict[str, Any]:
    """What derived.json of `folder` (a docs/results folder's name, or a path) holds: the values
    of its formulas (or of `f`) and the files they read."""
    f = f or formula(folder)
    if f is None:
        raise KeyError(f"no formulas for docs/results/{folder}")
    d = Folder(folder)
    values = f(d)
    return {"command": COMMAND, "formulas": f"benchmarks/experiments/derived_numbers.py: {f.__name__}",
            "reads": sorted(d.reads), "values": _rounded(values)}


def render(folder: str, f: Optional[Formula] = None) -> str:
    """derived.json's text: strict JSON, sorted keys."""
    from salas_ray.atomic import strict_json_value

    return json.dumps(strict_json_value(derive(folder, f)), indent=1, sort_keys=True, allow_nan=False) + "\n"


def write(folder: str, f: Optional[Formula] = None) -> Dict[str, Any]:
    """Write `folder`'s derived.json (atomically) and return what it holds."""
    from salas_ray.atomic import write_text

    text = render(folder, f)
    write_text(os.path.join(RESULTS, folder, NAME), text, suffix=".json")
    return json.loads(text)


def stale() -> List[str]:
    """The folders whose derived.json is missing or not what `write` would write now."""
    out = []
    for folder in folders():
        path = os.path.join(RESULTS, folder, NAME)
        if not os.path.isfile(path) or open(path).read() != render(folder):
            out.append(folder)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a derived.json is stale")
    args = parser.parse_args(argv)
    if args.check:
        bad = stale()
        for folder in bad:
            print(f"docs/results/{folder}/{NAME} is not what `{COMMAND}` writes now")
        return 1 if bad else 0
    for folder in folders():
        write(folder)
        print(f"wrote docs/results/{folder}/{NAME}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
