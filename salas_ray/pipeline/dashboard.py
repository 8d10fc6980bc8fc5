"""A SALAS run as the Ray dashboard and Prometheus show it: per-trial and per-stage gauges.

Beside the search's own gauges (search.gauges: salas_search_*), the driver exports
- per trial, one series each (tags experiment, stage, agent, dim, seed): ``salas_trial_env_steps``
  and ``salas_trial_eval_return`` (the last evaluation), set from every Tune result;
- per stage (tags experiment, stage): ``salas_stage_env_steps`` against
  ``salas_stage_env_steps_planned``, ``salas_stage_eta_seconds`` and ``salas_stage_state``
  (STATE_CODES), with ``salas_experiment_eta_seconds`` (tag experiment): what `salas status`
  computes, set by `salas run`'s progress reporter every 30 s.
No series per evaluation point: the cardinality is one series per trial and per stage. Every
value stays on the endpoint while the driver lives (salas_ray.live_gauges: Ray would drop a
series not set again within two export intervals). Best effort, as the search's: without Ray, or
if its metrics fail, the run goes on unwatched. The driver's
metadata (`job_metadata`) names its job on the Jobs page.
Ray exports them with its `ray_` prefix (``ray_salas_trial_env_steps``); ``grafana_dashboard.json``
beside this module charts them.
"""

from __future__ import annotations

import logging
import math
import os
from typing import Any, Dict, Optional

from ray.tune import Callback

from salas_ray import layout
from salas_ray.reporting import EVAL_RETURN, EVAL_STEP, STEPS

logger = logging.getLogger(__name__)

def job_metadata(exp, command: str = "run") -> Dict[str, str]:
    """The driver job's metadata (strings, as Ray's JobConfig wants): `job_name` is what the
    dashboard's Jobs page shows in its Name column. Ray sets a job's metadata once, when its
    driver connects, so the stage running now is a gauge (salas_stage_state), not metadata. A
    run sent with `ray job submit` shows its submission's metadata instead: pass these with
    `--metadata-json "$(salas run CONFIG --job-metadata)"` (docs: Watching a run)."""
    return {"job_name": f"salas {command} {exp.name}", "salas_command": command, "salas_experiment": exp.name,
            "salas_env": exp.env, "salas_experiment_dir": exp.experiment_dir,
            "salas_stages": ",".join(exp.stages) if exp.stages else "all"}


#: The Grafana dashboard of these gauges (`salas grafana`; docs: Watching a run).
GRAFANA_DASHBOARD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "grafana_dashboard.json")


def install_grafana_dashboard(ray_temp_dir: Optional[str] = None) -> str:
    """Copy GRAFANA_DASHBOARD into the folder Ray provisions Grafana's dashboards from (as Ray's
    metrics head does: RAY_METRICS_GRAFANA_DASHBOARD_OUTPUT_DIR, else the latest session's
    metrics/grafana/dashboards), so Grafana started on Ray's config shows it beside Ray's own."""
    import shutil

    from salas_ray.tune_io.state_repair import default_ray_temp_dir

    folder = os.environ.get("RAY_METRICS_GRAFANA_DASHBOARD_OUTPUT_DIR") or os.path.join(
        os.path.expanduser(ray_temp_dir or default_ray_temp_dir()), "session_latest", "metrics", "grafana",
        "dashboards")
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"no Grafana dashboards folder at {folder}: start Ray first (`salas run` or `ray start "
                                "--head`), or pass --ray-temp-dir if Ray uses another temp dir")
    path = os.path.join(folder, "salas_grafana_dashboard.json")
    shutil.copyfile(GRAFANA_DASHBOARD, path + ".tmp")
    os.replace(path + ".tmp", path)
    return path


#: salas_stage_state's values.
STATE_CODES = {"waiting": 0, "running": 1, "done": 2, "stopped": 3, "failed": 4}
TRIAL_TAGS = ("experiment", "stage", "agent", "dim", "seed")
STAGE_TAGS = ("experiment", "stage")


class _Gauges:
    """A family of gauges (SPECS: key -> (name, description, tag keys)), defined on first use in
    this Ray job and kept on the endpoint (salas_ray.live_gauges)."""

    SPECS: Dict[str, tuple] = {}

    def handles(self) -> Optional[Dict[str, str]]:
        """{key: gauge name}, or None without Ray (or its metrics)."""
        from salas_ray import live_gauges

        if not all([live_gauges.define(*spec) for spec in self.SPECS.values()]):
            return None
        return {key: spec[0] for key, spec in self.SPECS.items()}

    @staticmethod
    def set(name: str, value: float, tags: Dict[str, str]) -> None:
        from salas_ray import live_gauges

        live_gauges.set_value(name, value, tags)


def trial_tags(experiment: str, stage: str, config: Dict[str, Any]) -> Dict[str, str]:
    """The tags of one trial's series: what it is, in the words of the trial folders."""
    agent = layout.agent_of(config)
    if config.get("init_weights_from"):  # a fine-tuning run, named as its trial folder is
        agent = layout.finetuned(agent)
    dim = layout.agent_dim(agent)
    return {"experiment": experiment, "stage": stage, "agent": agent, "dim": "" if dim is None else str(dim),
            "seed": str(config.get("seed", ""))}


class TrialGauges(_Gauges, Callback):
    """A Tune callback: each trial's env steps and last evaluation return as gauges."""

    SPECS = {
        "steps": ("salas_trial_env_steps", "env steps a trial has trained", TRIAL_TAGS),
        "return": ("salas_trial_eval_return", "a trial's last evaluation return (deterministic episodes)",
                   TRIAL_TAGS),
    }

    def __init__(self, experiment: str, stage: str) -> None:
        self.experiment, self.stage = experiment, stage

    def on_trial_result(self, iteration, trials, trial, result, **info) -> None:
        m = self.handles()
        if not m:
            return
        from ray.tune.utils import flatten_dict

        flat = flatten_dict(result, delimiter="/")
        tags = trial_tags(self.experiment, self.stage, trial.config)
        steps = flat.get(STEPS)
        if steps is not None:
            self.set(m["steps"], float(steps), tags)
        value = flat.get(EVAL_RETURN)
        if value is not None and flat.get(EVAL_STEP) is not None and math.isfinite(float(value)):
            self.set(m["return"], float(value), tags)


class StageGauges(_Gauges):
    """Each stage's env steps against its plan, its ETA and state, and the experiment's ETA."""

    SPECS = {
        "steps": ("salas_stage_env_steps", "TD3 env steps a stage's trials have trained", STAGE_TAGS),
        "planned": ("salas_stage_env_steps_planned", "TD3 env steps the plan expects of a stage", STAGE_TAGS),
        "eta": ("salas_stage_eta_seconds", "seconds to a stage's end (-1: not known yet)", STAGE_TAGS),
        "state": ("salas_stage_state", "0 waiting, 1 running, 2 done, 3 stopped, 4 failed", STAGE_TAGS),
        "experiment_eta": ("salas_experiment_eta_seconds", "seconds to the experiment's end (-1: not known yet)",
                           ("experiment",)),
    }

    def show(self, experiment: str, p) -> None:
        """Set every gauge from a `progress.Progress`."""
        m = self.handles()
        if not m:
            return
        for row in p.stages:
            tags = {"experiment": experiment, "stage": row.stage}
            self.set(m["steps"], float(row.done_steps), tags)
            self.set(m["planned"], float(row.planned), tags)
            self.set(m["eta"], -1.0 if row.eta_s is None else float(row.eta_s), tags)
            self.set(m["state"], float(STATE_CODES.get(row.state, -1)), tags)
        self.set(m["experiment_eta"], -1.0 if p.eta_s is None else float(p.eta_s), {"experiment": experiment})
