"""Run an experiment's stages in order on a local Ray instance or a cluster, resumably."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import yaml

from salas_ray import layout, mkl_kernels, provenance
from salas_ray.atomic import write_atomically, write_json
from salas_ray.parallel import TASK_CPU_SECONDS, TASK_SPANS
from salas_ray.pipeline import integrity, progress, stage_table, tracking
from salas_ray.pipeline.config import ConfigError, ExperimentConfig, config_from_dict, resolve_preset
from salas_ray.pipeline.lock import experiment_lock
from salas_ray.pipeline.stages import artifact, read_json
from salas_ray.pipeline.trials import StageFailed, check_placeable
from salas_ray.pipeline.utilisation import describe, machine_cpu_ticks, stage_utilisation, steal_share
from salas_ray.tune_io.storage import StorageFull, storage_full_at
from salas_ray.tune_io.trial_folders import read_trials


def connect_ray(address: Optional[str], metadata: Optional[Dict[str, str]] = None,
                runtime_env: Optional[Dict] = None, dashboard: bool = True) -> Dict[str, Optional[str]]:
    """ray.init on `address` (or RAY_ADDRESS); else a local instance, with the dashboard unless
    `dashboard` is False (`--no-dashboard`: about 4 CPU s less per launch, and its idle load).

    `metadata`: the job's, as the dashboard's Jobs page shows it (its Name column is `job_name`;
    pipeline.dashboard.job_metadata). `runtime_env`: the job's (every worker Ray starts for it).
    Returns where to watch the run: {"dashboard": URL or None,
    "metrics": URL or None}, the latter being this node's Prometheus endpoint (the salas_*
    gauges are there).
    """
    import ray

    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        check_reachable(address)
    if not ray.is_initialized():
        job_config = ray.job_config.JobConfig(metadata=dict(metadata)) if metadata else None
        try:
            ray.init(address=address, include_dashboard=None if address else dashboard,
                     log_to_driver=False, logging_level="ERROR", job_config=job_config, runtime_env=runtime_env)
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


def cli_overrides(overrides: Sequence[str], storage_path: Optional[str], name: Optional[str]) -> List[str]:
    """The dotted overrides of a command line, with --storage-path and --name as two more."""
    return [*overrides, *([f"storage_path={storage_path}"] if storage_path else []),
            *([f"name={name}"] if name else [])]


def exit_status(command: Callable[[], None], failures: Tuple[type, ...] = (StageFailed,)) -> int:
    """A command's exit status, each error printed as `salas: ...`: 2 for bad input (a
    ConfigError: nothing ran, or nothing more), 1 for a run that failed (`failures`, or a full
    disk: StorageFull), else 0."""
    try:
        command()
    except ConfigError as err:
        print(f"salas: {err}", file=sys.stderr)
        return 2
    except failures + (StorageFull,) as err:
        print(f"salas: {err}", file=sys.stderr)
        return 1
    return 0


@contextlib.contextmanager
def driver(exp: ExperimentConfig, address: Optional[str], label: str,
           command: str = "run", dashboard: bool = True) -> Iterator[Dict[str, Optional[str]]]:
    """The one driver of `exp`'s folder: its lock first (a second driver is refused at once,
    before Ray starts), then Ray, as a job named `salas <command> <name>` in the dashboard;
    prints where to watch the run. `dashboard=False` (`--no-dashboard`) starts a local Ray
    without one; a cluster's dashboard is the cluster's, so that is refused with an address."""
    from salas_ray.pipeline.dashboard import job_metadata

    address = address or os.environ.get("RAY_ADDRESS")
    if address and not dashboard:
        raise ConfigError(f"--no-dashboard: Ray at {address} is a running cluster, whose dashboard started with it "
                          "(`ray start --include-dashboard=false` starts one without); drop --no-dashboard, or "
                          "--address / RAY_ADDRESS to start a local Ray")
    if address:
        check_reachable(address)  # fails in seconds, before anything is written
    tracking.preflight(exp)  # a missing extra or a bad tracking_uri, before Ray starts
    with experiment_lock(exp.experiment_dir):
        preload_mkl_kernels(exp, address)
        runtime_env = preload_runtime_env(exp, address)
        watch = connect_ray(address, job_metadata(exp, command), runtime_env, dashboard=dashboard)
        if runtime_env:
            library = mkl_kernels.library()  # built already: preload_runtime_env named it
            missing = [node for node, there in mkl_kernels.install_on_nodes(library).items() if not there]
            if missing:
                print(f"[salas] note: could not write MKL's preload to {library} on node(s) {', '.join(missing)}; "
                      "their workers run MKL's generic kernels")
        print(f"[salas] {label} {exp.name}: {exp.experiment_dir}")
        if exp.resources.mkl_kernels and mkl_kernels.needed() and not mkl_kernels.workers_active():
            try:
                how = f"Start Ray with LD_PRELOAD={mkl_kernels.library()} to have them"
            except mkl_kernels.KernelsUnavailable as err:  # a cluster's driver without a compiler
                how = str(err)
            print("[salas] note: resources.mkl_kernels is on, but this Ray's workers run without its preload (Ray "
                  f"was started before, or is a cluster): MKL keeps its generic kernels. {how}")
        if watch["dashboard"]:
            print(f"[salas] Ray dashboard: {watch['dashboard']}")
        if watch["metrics"]:
            print(f"[salas] Prometheus metrics (salas_search_*, salas_trial_*, salas_stage_*): {watch['metrics']}")
        yield watch


def preload_runtime_env(exp: ExperimentConfig, address: Optional[str]) -> Optional[Dict]:
    """With resources.mkl_kernels and a Ray that `salas run` does not start (--address, RAY_ADDRESS):
    the job's runtime_env that preloads MKL's answer into every worker Ray starts for the job,
    on every node (the library is written to each by `mkl_kernels.install_on_nodes`). None where
    the local Ray gets it through the environment instead (preload_mkl_kernels), or MKL needs none."""
    import ray

    address = address or os.environ.get("RAY_ADDRESS")
    if not exp.resources.mkl_kernels or not address or ray.is_initialized() or not mkl_kernels.needed():
        return None
    try:
        return mkl_kernels.runtime_env_for(mkl_kernels.library())
    except mkl_kernels.KernelsUnavailable:  # a cluster's driver without a compiler: the note below says so
        return None


def preload_mkl_kernels(exp: ExperimentConfig, address: Optional[str]) -> None:
    """With resources.mkl_kernels, the local Ray about to start (and every worker it starts)
    gets MKL's preload in its environment (salas_ray.mkl_kernels); a no-op where MKL needs none."""
    import ray

    if not exp.resources.mkl_kernels or address or ray.is_initialized() or not mkl_kernels.needed():
        return
    try:
        os.environ.update(mkl_kernels.with_preload(dict(os.environ), mkl_kernels.library()))
    except mkl_kernels.KernelsUnavailable as err:  # on by default: a note, not a refusal to run
        print(f"[salas] note: {err}. Until then MKL runs its generic kernels on this CPU (slower; "
              "each trial records `mkl_preload: false`)")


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
    path = artifact(exp, layout.CONFIG)
    resolved = exp.to_dict()
    if os.path.isfile(path):
        with open(path) as f:
            existing = yaml.safe_load(f)
        # A field the schema gained since the folder was made counts as its default, except one
        # whose default changed since: resources.mkl_kernels came in off, so a folder without it ran
        # MKL's generic kernels.
        if isinstance(existing.get("resources"), dict):
            existing["resources"].setdefault("mkl_kernels", False)
        try:
            existing = resolve_preset(config_from_dict(existing)).to_dict()
        except (ConfigError, TypeError, AttributeError):
            pass
        # Where the folder is (storage_path, name) is not what it holds: a moved folder resumes;
        # nor is which stages a run asks for (`stages`, like --stage), nor where its trials are
        # tracked (`tracking`: a resumed run may turn it on), nor how often trials checkpoint
        # (`checkpoint_every`: a restore continues exactly, whichever).
        changed = sorted(k for k in resolved if existing.get(k) != resolved[k]
                         and k not in ("storage_path", "name", "stages", "tracking", "checkpoint_every"))
        if changed:
            hint = ""
            ran_with = (existing.get("resources") or {}).get("mkl_kernels")
            if ran_with is not None and ran_with != resolved["resources"]["mkl_kernels"]:
                hint = (f" resources.mkl_kernels is on by default since 2026-12-24 (MKL's own kernels on a CPU that is "
                        f"not Intel's); this folder ran with it {'on' if ran_with else 'off'}: pass "
                        f"resources.mkl_kernels={str(ran_with).lower()} to resume it with the kernels it started with.")
            raise ConfigError(
                f"{exp.experiment_dir} already holds an experiment with a different config (differs in: "
                f"{', '.join(changed)}: {'; '.join(_differing_fields(existing, resolved, changed))}); nothing was "
                f"changed. Resume it with the same config and overrides, or pick another --name.{hint}"
            )
        return path
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            yaml.safe_dump(resolved, f, sort_keys=False)

    write_atomically(path, write, suffix=".yaml")
    return path


def _differing_fields(existing: Dict[str, Any], resolved: Dict[str, Any], keys: List[str]) -> List[str]:
    """The dotted fields under `keys` where the folder's config and this run's differ, with both
    values (`resources.mkl_kernels (folder false, now true)`)."""
    out = []
    for key in keys:
        old, new = existing.get(key), resolved.get(key)
        if isinstance(old, dict) and isinstance(new, dict):
            out += [f"{key}.{k} (folder {old.get(k)!r}, now {new.get(k)!r})"
                    for k in sorted(set(old) | set(new), key=str) if old.get(k) != new.get(k)]
        else:
            out.append(f"{key} (folder {old!r}, now {new!r})")
    return out


def run_experiment(exp: ExperimentConfig, stages: Optional[List[str]] = None, echo=print,
                   reuse_from: Optional[str] = None) -> Dict[str, Any]:
    """Run `stages` (default: the config's, else every stage) and the stages upstream of them,
    in pipeline order; each returns at once when its outputs are complete.

    `reuse_from`: an experiment folder whose finished upstream stages this one takes instead of
    running them (pipeline.reuse). Holds the experiment's lock throughout: a second driver on the
    same folder is refused.
    """
    with experiment_lock(exp.experiment_dir), storage_full_at(exp.experiment_dir):  # artifact or summary writes
        return _run_stages(exp, stages, echo, reuse_from)


def _run_stages(exp: ExperimentConfig, stages: Optional[List[str]], echo, reuse_from: Optional[str]) -> Dict[str, Any]:
    import ray

    asked = list(stages or exp.stages or stage_table.NAMES)
    if ray.is_initialized():
        check_placeable(exp)
    unknown = [stage for stage in asked if stage not in stage_table.BY_NAME]
    if unknown:
        raise ConfigError(f"unknown stage(s) {', '.join(unknown)}; stages: {', '.join(stage_table.NAMES)}")
    stage_table.check_budgets(exp, asked)
    tracking.check_installed(exp)
    freeze_config(exp)
    tracking.start(exp)  # the experiment's parent run, found again or made
    summary_path = artifact(exp, layout.SUMMARY)
    summary = read_json(summary_path) if os.path.isfile(summary_path) else {"stages": {}}
    verified = integrity.check(summary, exp.experiment_dir)  # an upstream file edited or replaced since made
    if layout.CONFIG not in summary.get(integrity.ARTIFACTS, {}):
        integrity.record(summary, exp.experiment_dir, "config", [layout.CONFIG])
        write_json(summary_path, summary)
    if reuse_from:
        from salas_ray.pipeline.reuse import reuse_upstream, source_dir

        source = source_dir(reuse_from)
        taken = reuse_upstream(exp, source)
        echo(f"[salas] taken from {source}: {', '.join(taken) or 'nothing (none reusable, or all here already)'}")
        reused = summary.setdefault("reused_from", {"stages": []})
        reused.update(dir=source, stages=sorted(set(reused["stages"]) | set(taken)))
        write_json(summary_path, summary)
    order = stage_table.with_upstream(asked)
    launch = provenance.record_launch(summary, order)
    if launch:
        changed = provenance.differences(summary["runs"][launch - 1]["environment"], summary["runs"][launch]["environment"])
        if changed:
            echo("[salas] note: this launch runs on other code, libraries or CPU than the last ("
                 + "; ".join(f"{k}: {a} -> {b}" for k, (a, b) in changed.items())
                 + "); trials it continues may differ in the last bits from an undisturbed run")
    write_json(summary_path, summary)
    values: Dict[str, Any] = {}
    for name in order:
        row = stage_table.stage(name)
        needed_by = [a for a in asked if name in stage_table.with_upstream([a])]  # directly or not
        echo(f"[salas] {name}: running" + ("" if name in asked else f" (upstream of {', '.join(needed_by)})"))
        info = summary["stages"].setdefault(name, {})
        if not info.get("done"):  # this launch computes it, or the rest of it
            provenance.computed_by(info, launch)
            write_json(summary_path, summary)
        start, task_cpu_before, tasks_before = time.time(), TASK_CPU_SECONDS[0], len(TASK_SPANS)
        driver_cpu_before, ticks_before = time.process_time(), machine_cpu_ticks()
        try:
            with progress.reporting(exp, name, echo):  # a progress line every 30 s and at the end
                values[name] = row.run(exp, **{stage_table.stage(up).argument: values[up] for up in row.upstream})
        except StageFailed as err:
            info = summary["stages"].setdefault(name, {})
            info.update(done=False, failed=str(err))
            write_json(summary_path, summary)
            tracking.finish(exp, failed=True)
            later = order[order.index(name) + 1:]
            raise StageFailed(f"stage {name} failed: {err}"
                              + (f". Not run: {', '.join(later)}" if later else "")) from err
        elapsed = time.time() - start
        info = summary["stages"].setdefault(name, {})
        info["last_run_wall_s"] = round(elapsed, 1)  # a resumed, complete stage takes ~0 s
        info["wall_s_total"] = round(info.get("wall_s_total", 0.0) + elapsed, 1)
        info["done"] = True
        info.pop("failed", None)
        used = stage_utilisation(exp.experiment_dir, name, start, start + elapsed, TASK_CPU_SECONDS[0] - task_cpu_before,
                                 TASK_SPANS[tasks_before:],
                                 driver_cpu_s=time.process_time() - driver_cpu_before if row.in_driver else None)
        in_driver = used.get("driver_cpu_utilisation")
        stolen = steal_share(ticks_before, machine_cpu_ticks())
        if used["cpu_utilisation"] is not None or in_driver is not None:  # else a resumed, complete stage: its last real run's stays
            info.update(cpu_utilisation=used["cpu_utilisation"], cpu_s=used["cpu_s"], cpus=used["cpus"],
                        cpu_wall_s=round(elapsed, 1),  # the run these figures are of
                        startup_s=used["startup_s"], cpu_utilisation_after_startup=used["cpu_utilisation_after_startup"])
            for key, value in (("driver_cpu_utilisation", in_driver), ("steal_share", stolen)):
                if value is not None:
                    info[key] = value
                else:
                    info.pop(key, None)
        if row.reuse_fields is not None:  # an upstream artifact, written once: its content is checked from now on
            made = [o for o in integrity.checked_outputs(row.outputs) if o not in verified]  # not digested again
            integrity.record(summary, exp.experiment_dir, name, made)
        summary.update(_results_so_far(exp))
        write_json(summary_path, summary)
        tracking.stage_done(exp)  # the tracker caught up with the folder
        progress.publish_gauges(exp)  # the dashboard shows it done
        echo(f"[salas] {name}: done in {elapsed:.0f} s{describe(used, stolen)}")
    tracking.finish(exp)
    return summary


def _results_so_far(exp: ExperimentConfig) -> Dict[str, Any]:
    """The headline numbers: k~*, t per evaluated dim vs t_native, env steps spent per stage."""
    out: Dict[str, Any] = {"timesteps": {}}

    def spent(folder: str, r) -> int:
        if folder in layout.CONTINUES:  # continued from another trial's checkpoint: only the steps added here
            return int(r.steps[-1] - r.steps[0]) + exp.evaluation.every
        return int(r.steps[-1])

    for folder in layout.trial_folders(exp.experiment_dir):
        stage = stage_table.stage_of_folder(folder)
        if stage is None:  # not a pipeline stage's folder: nothing to count, nothing to read
            continue
        steps = sum(spent(folder, r) for r in read_trials(artifact(exp, folder)) if len(r.steps))
        if steps:
            out["timesteps"][stage] = out["timesteps"].get(stage, 0) + steps
    if os.path.isfile(artifact(exp, layout.THRESHOLD)):
        th = read_json(artifact(exp, layout.THRESHOLD))
        out.update(beta=th["beta"], t_native=th["t_native"])
    if os.path.isfile(artifact(exp, layout.SEARCH)):
        found = read_json(artifact(exp, layout.SEARCH))
        out.update(k_star=found["k_star"], search_status=found["status"], t=found["t"])
        if found.get("cost"):
            out["search_cost"] = {k: found["cost"][k] for k in ("minimum", "spent", "ratio")}
    return out
