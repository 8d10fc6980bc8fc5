"""Run an experiment's stages in order on a local Ray instance or a cluster, resumably."""

from __future__ import annotations

import os
import time
from typing import Any, Dict, List, Optional

import yaml

from salas_ray.pipeline.config import STAGES, ConfigError, ExperimentConfig, config_from_dict, resolve_preset
from salas_ray.atomic import write_atomically, write_json
from salas_ray.pipeline.stages import CONTINUED_SEARCH, STAGE_FUNCTIONS, artifact, read_json
from salas_ray.pipeline.lock import experiment_lock
from salas_ray.pipeline.trials import StageFailed, check_placeable


def connect_ray(address: Optional[str]) -> Dict[str, Optional[str]]:
    """ray.init on `address` (or RAY_ADDRESS); else a local instance with the dashboard.

    Returns where to watch the run: {"dashboard": URL or None, "metrics": URL or None}, the
    latter being this node's Prometheus endpoint (the search's salas_search_* gauges are there).
    """
    import ray

    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        check_reachable(address)
    if not ray.is_initialized():
        try:
            ray.init(address=address, include_dashboard=None if address else True,
                     log_to_driver=False, logging_level="ERROR")
        except ConnectionError as err:
            raise _unreachable(address, err) from None
    node = ray._private.worker._global_node
    url = getattr(ray.get_runtime_context(), "dashboard_url", None) or getattr(node, "webui_url", None)
    port = getattr(node, "metrics_export_port", None)
    host = getattr(node, "node_ip_address", None)
    return {
        "dashboard": (url if url.startswith("http") else f"http://{url}") if url else None,
        "metrics": f"http://{host}:{port}/metrics" if port and host else None,
    }


def _unreachable(address: str, err: Exception) -> ConfigError:
    return ConfigError(f"--address {address!r}: no Ray cluster answers there ({err}); start one with "
                       "`ray start --head` (it prints the address), or leave --address and RAY_ADDRESS "
                       "unset for a local instance")


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail in seconds, not minutes, when nothing listens at a cluster address (Ray itself
    retries the GCS for a few minutes). "auto" and other forms without a port are left to Ray."""
    import socket

    target = address.split("://", 1)[-1]
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise _unreachable(address, err) from None


def freeze_config(exp: ExperimentConfig) -> str:
    """Write the resolved config next to the results; refuse to mix two configs in one folder."""
    path = artifact(exp, "config.yaml")
    resolved = exp.to_dict()
    if os.path.isfile(path):
        with open(path) as f:
            existing = yaml.safe_load(f)
        try:  # fields added to the schema since the folder was made count as their defaults
            existing = resolve_preset(config_from_dict(existing)).to_dict()
        except (ConfigError, TypeError, AttributeError):
            pass
        if existing != resolved:
            changed = sorted(k for k in resolved if existing.get(k) != resolved[k])
            raise ConfigError(
                f"{exp.experiment_dir} already holds an experiment with a different config (differs in: "
                f"{', '.join(changed)}); nothing was changed. Resume it with the same config and overrides, "
                "or pick another --name"
            )
        return path
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            yaml.safe_dump(resolved, f, sort_keys=False)

    write_atomically(path, write, suffix=".yaml")
    return path


def run_experiment(exp: ExperimentConfig, stages: Optional[List[str]] = None, echo=print) -> Dict[str, Any]:
    """Run `stages` (default: the config's) in order; each skips itself when already complete.

    Holds the experiment's lock throughout: a second driver on the same folder is refused.
    """
    with experiment_lock(exp.experiment_dir):
        return _run_stages(exp, stages, echo)


def _run_stages(exp: ExperimentConfig, stages: Optional[List[str]], echo) -> Dict[str, Any]:
    import ray

    stages = stages or exp.stages
    if ray.is_initialized():
        check_placeable(exp)
    missing = [stage for stage in stages if stage not in STAGE_FUNCTIONS]
    if missing:
        available = [s for s in STAGES if s in STAGE_FUNCTIONS]
        raise ConfigError(
            f"stage(s) {', '.join(missing)} are not in this version of salas-ray yet; run the others with "
            f"the override \"stages=[{', '.join(s for s in stages if s in STAGE_FUNCTIONS)}]\" "
            f"(available: {', '.join(available)})"
        )
    freeze_config(exp)
    summary_path = artifact(exp, "summary.json")
    summary = read_json(summary_path) if os.path.isfile(summary_path) else {"stages": {}}
    for stage in stages:
        echo(f"[salas] {stage}: running")
        start = time.time()
        try:
            STAGE_FUNCTIONS[stage](exp)
        except StageFailed as err:
            info = summary["stages"].setdefault(stage, {})
            info.update(done=False, failed=str(err))
            write_json(summary_path, summary)
            later = stages[stages.index(stage) + 1:]
            raise StageFailed(f"stage {stage} failed: {err}"
                              + (f". Not run: {', '.join(later)}" if later else "")) from err
        elapsed = time.time() - start
        info = summary["stages"].setdefault(stage, {})
        info["last_run_wall_s"] = round(elapsed, 1)  # a resumed, complete stage takes ~0 s
        info["wall_s_total"] = round(info.get("wall_s_total", 0.0) + elapsed, 1)
        info["done"] = True
        info.pop("failed", None)
        summary.update(_results_so_far(exp))
        write_json(summary_path, summary)
        echo(f"[salas] {stage}: done in {elapsed:.0f} s")
    return summary


STAGE_FOLDER_PREFIXES = {"native-source": ("native_source",), "search": ("search",),
                         "target": ("target_", "finetune_", CONTINUED_SEARCH)}  # target_latent{d} too


def _results_so_far(exp: ExperimentConfig) -> Dict[str, Any]:
    """The headline numbers: k~*, t per evaluated dim vs t_native, env steps spent per stage."""
    from salas_ray.pipeline.trials import read_trials

    out: Dict[str, Any] = {"timesteps": {}}
    folders = sorted(os.listdir(exp.experiment_dir)) if os.path.isdir(exp.experiment_dir) else []

    def spent(folder: str, r) -> int:
        if folder == CONTINUED_SEARCH:  # continued from a search checkpoint: only the steps added here
            return int(r.steps[-1] - r.steps[0]) + exp.evaluation.every
        return int(r.steps[-1])

    for stage, prefixes in STAGE_FOLDER_PREFIXES.items():
        steps = sum(spent(folder, r) for folder in folders if folder.startswith(prefixes)
                    for r in read_trials(artifact(exp, folder)) if len(r.steps))
        if steps:
            out["timesteps"][stage] = steps
    if os.path.isfile(artifact(exp, "threshold.json")):
        th = read_json(artifact(exp, "threshold.json"))
        out.update(beta=th["beta"], t_native=th["t_native"])
    if os.path.isfile(artifact(exp, "search.json")):
        found = read_json(artifact(exp, "search.json"))
        out.update(k_star=found["k_star"], search_status=found["status"], t=found["t"])
        if found.get("cost"):
            out["search_cost"] = {k: found["cost"][k] for k in ("minimum", "spent", "ratio")}
    return out
