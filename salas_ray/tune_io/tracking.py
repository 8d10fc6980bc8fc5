"""Tune trials as experiment-tracker runs that survive a driver kill: found again, never doubled.

Tune's own logger callbacks (`MLflowLoggerCallback`, `WandbLoggerCallback`) start a fresh run
whenever a trial starts in a new driver (ray issues #36257, #19978): after a SIGKILL and
`Tuner.restore`, each trial gets a second run, and the iterations a restored trial repeats after
its checkpoint are logged twice. Here the tracker itself is the ledger, so nothing is kept in the
driver that a kill could lose:

- each run carries a stable key tag (`RUN_KEY_TAG`: the caller's prefix + the trial's folder
  name); a trial that (re)starts continues the run with its key, else one is made;
- a result is logged only when its step is past the run's last logged step (read back from the
  tracker on restart): a repeated iteration counts the first time, as steps must increase;
- a result's metrics go in one batch (one transaction in MLflow's SQL store), so a step is
  there whole or not at all.

Plain Tune plumbing: which result keys are metrics, which one is the step, and which tags a
trial gets are the caller's (`metrics`, `step`, `tags_for`).
"""

from __future__ import annotations

import math
import os
import re
import time
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from salas_ray.reporting import nested

#: The tag that names a run across drivers: "<prefix>/<trial folder>" (or the caller's key).
RUN_KEY_TAG = "tune_io.run_key"
#: MLflow's own tag that nests a run under a parent run.
PARENT_TAG = "mlflow.parentRunId"

_PARAMS_PER_BATCH = 100  # MLflow's log_batch limit
_BAD_KEY_CHARS = re.compile(r"[^\w\-. :/]")  # what MLflow allows in a param or metric key


def lookup(result: Mapping[str, Any], flat_key: str) -> Any:
    """A flat key as it is, else ``result["a"]["b"]`` for ``"a/b"`` (reporting.nested; None when
    absent): Tune hands loggers nested results."""
    return result[flat_key] if flat_key in result else nested(dict(result), flat_key)


def trial_folder_name(trial) -> str:
    """The trial's folder name (stable across restores, unlike a display name with an id)."""
    return trial.custom_dirname or os.path.basename(os.path.normpath(trial.local_path))


def flat_params(config: Mapping[str, Any], max_value: int = 6000, max_key: int = 250) -> Dict[str, str]:
    """A trial config as MLflow params: flattened with "/", keys made legal, values as strings cut
    to MLflow's limits (a param is a label, not the config's exact record: params.json is)."""
    out: Dict[str, str] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, Mapping) and value:
            for k, v in value.items():
                walk(f"{prefix}/{k}" if prefix else str(k), v)
            return
        key = _BAD_KEY_CHARS.sub("_", prefix)[:max_key]
        if key:
            out.setdefault(key, str(value)[:max_value])

    walk("", config)
    return out


def _check_key(key: str) -> str:
    if "'" in key or "\\" in key:
        raise ValueError(f"a tracker run key cannot hold quotes or backslashes: {key!r}")
    return key


class MLflowLedger:
    """An MLflow experiment as the record of which runs exist and what they hold: runs found by
    key, their last step, params and metrics added only where missing."""

    def __init__(self, client, experiment_id: str):
        self.client = client
        self.experiment_id = experiment_id

    @classmethod
    def open(cls, tracking_uri: Optional[str], experiment_name: str,
             artifact_location: Optional[str] = None) -> "MLflowLedger":
        """The MLflow experiment `experiment_name` at `tracking_uri` (made if missing)."""
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=tracking_uri)
        found = client.get_experiment_by_name(experiment_name)
        if found is not None:
            return cls(client, found.experiment_id)
        return cls(client, client.create_experiment(experiment_name, artifact_location=artifact_location))

    def find_run(self, key: str):
        """The run tagged `key` (the oldest, should a crash ever have made two), or None."""
        runs = self.client.search_runs([self.experiment_id], filter_string=f"tags.`{RUN_KEY_TAG}` = '{_check_key(key)}'",
                                       order_by=["attributes.start_time ASC"], max_results=10)
        return runs[0] if runs else None

    def ensure_run(self, key: str, name: str, tags: Mapping[str, str], parent_run_id: Optional[str] = None,
                   *, reopen: bool = True):
        """(the run tagged `key`, whether it was made now): made (named `name`, with `tags`) if
        there is none; an existing one gets the tags it lacks and, with `reopen`, is marked
        running again (its trial restarted)."""
        tags = {str(k): str(v) for k, v in tags.items()}
        if parent_run_id:
            tags[PARENT_TAG] = parent_run_id
        run = self.find_run(key)
        if run is None:
            return self.client.create_run(self.experiment_id, run_name=name, tags={**tags, RUN_KEY_TAG: key}), True
        from mlflow.entities import RunTag

        missing = [RunTag(k, v) for k, v in tags.items() if run.data.tags.get(k) != v]
        if missing:
            self.client.log_batch(run.info.run_id, tags=missing)
        if reopen and run.info.status != "RUNNING":
            self.client.update_run(run.info.run_id, status="RUNNING")
        return run, False

    def last_step(self, run_id: str, metric: str) -> Optional[int]:
        """The largest step logged for `metric` (None: nothing yet)."""
        history = self.client.get_metric_history(run_id, metric)
        return max((m.step for m in history), default=None)

    def log_params(self, run, params: Mapping[str, str]) -> None:
        """`params` the run does not hold yet (MLflow refuses a changed param: the first value stays)."""
        from mlflow.entities import Param

        have = run.data.params if run is not None and hasattr(run, "data") else {}
        new = [Param(k, v) for k, v in params.items() if k not in have]
        for i in range(0, len(new), _PARAMS_PER_BATCH):
            self.client.log_batch(run.info.run_id, params=new[i:i + _PARAMS_PER_BATCH])

    def log_step(self, run_id: str, step: int, values: Mapping[str, float]) -> None:
        """Every metric of one step in one batch (all or nothing)."""
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self.client.log_batch(run_id, metrics=[Metric(k, float(v), now, int(step)) for k, v in values.items()])

    def log_points(self, run_id: str, points: Iterable[Tuple[int, Mapping[str, float]]],
                   last: Optional[int]) -> Optional[int]:
        """Each (step, metrics) past `last`, in order, skipping a step that does not increase;
        returns the new last step."""
        for step, values in points:
            if last is None or step > last:
                self.log_step(run_id, step, values)
                last = int(step)
        return last

    def finish(self, run_id: str, failed: bool = False) -> None:
        self.client.set_terminated(run_id, status="FAILED" if failed else "FINISHED")


def result_point(result: Mapping[str, Any], metrics: Mapping[str, str], step: str) -> Optional[Tuple[int, Dict[str, float]]]:
    """(step, {metric name: value}) of a result that has the step and every metric, else None."""
    at = lookup(result, step)
    values = {name: lookup(result, key) for name, key in metrics.items()}
    if at is None or any(v is None for v in values.values()):
        return None
    try:
        at_f = float(at)
        if not math.isfinite(at_f):
            return None
        return int(at_f), {name: float(v) for name, v in values.items()}
    except (TypeError, ValueError):
        return None


def _mlflow_callback_base():
    from ray.air.integrations.mlflow import MLflowLoggerCallback

    return MLflowLoggerCallback


def resumable_mlflow_callback(tracking_uri: Optional[str], *, experiment_name: str, key_prefix: str,
                              metrics: Mapping[str, str], step: str,
                              tags_for: Optional[Callable[[Any], Mapping[str, str]]] = None,
                              parent_run_id: Optional[str] = None, artifact_location: Optional[str] = None,
                              params_for: Optional[Callable[[Any], Mapping[str, Any]]] = None):
    """A `ResumableMLflowLoggerCallback` (built here so this module imports without Ray's MLflow
    integration, i.e. without mlflow installed)."""
    cls = _resumable_mlflow_class()
    return cls(tracking_uri, experiment_name=experiment_name, key_prefix=key_prefix, metrics=metrics, step=step,
               tags_for=tags_for, parent_run_id=parent_run_id, artifact_location=artifact_location,
               params_for=params_for)


_CLASS_CACHE: Dict[str, type] = {}


def _resumable_mlflow_class() -> type:
    if "mlflow" in _CLASS_CACHE:
        return _CLASS_CACHE["mlflow"]
    base = _mlflow_callback_base()

    class ResumableMLflowLoggerCallback(base):
        """Tune's MLflowLoggerCallback with run identity that survives a driver kill (module doc):
        one run per trial folder, found again by `RUN_KEY_TAG`, each step logged once.

        `metrics` ({MLflow name: flat result key}) are logged at the step `step` (a flat result
        key), for results that have all of them; `tags_for(trial)` adds tags; `parent_run_id`
        nests every run under one parent; `params_for(trial)` (default: the trial's config) gives
        the params.
        """

        def __init__(self, tracking_uri=None, *, experiment_name, key_prefix, metrics, step, tags_for=None,
                     parent_run_id=None, artifact_location=None, params_for=None):
            super().__init__(tracking_uri, experiment_name=experiment_name)
            self.key_prefix = key_prefix.rstrip("/")
            self.metrics = dict(metrics)
            self.step = step
            self.tags_for = tags_for
            self.parent_run_id = parent_run_id
            self.artifact_location = artifact_location
            self.params_for = params_for
            self._ledger: Optional[MLflowLedger] = None
            self._last: Dict[Any, Optional[int]] = {}

        def setup(self, *args, **kwargs):
            self.mlflow_util.setup_mlflow(tracking_uri=self.tracking_uri, experiment_name=self.experiment_name,
                                          artifact_location=self.artifact_location)
            self._ledger = MLflowLedger(self.mlflow_util._get_client(), self.mlflow_util.experiment_id)
            self.tags = {}
            self._trial_runs = {}

        def run_key(self, trial) -> str:
            return f"{self.key_prefix}/{trial_folder_name(trial)}"

        def log_trial_start(self, trial):
            ledger = self._ledger
            tags = dict(self.tags_for(trial)) if self.tags_for else {}
            run, _ = ledger.ensure_run(self.run_key(trial), trial_folder_name(trial), tags, self.parent_run_id)
            run_id = run.info.run_id
            if trial not in self._trial_runs:  # a restart in this driver keeps what it knows
                self._last[trial] = ledger.last_step(run_id, next(iter(self.metrics)))
            self._trial_runs[trial] = run_id
            config = self.params_for(trial) if self.params_for else trial.config
            ledger.log_params(ledger.client.get_run(run_id), flat_params(config))

        def log_trial_result(self, iteration, trial, result):
            if trial not in self._trial_runs:
                self.log_trial_start(trial)
            point = result_point(result, self.metrics, self.step)
            if point is None:
                return
            self._last[trial] = self._ledger.log_points(self._trial_runs[trial], [point], self._last.get(trial))

        def log_trial_end(self, trial, failed: bool = False):
            if trial in self._trial_runs:
                self._ledger.finish(self._trial_runs[trial], failed)

    _CLASS_CACHE["mlflow"] = ResumableMLflowLoggerCallback
    return ResumableMLflowLoggerCallback


def stable_run_id(key: str) -> str:
    """A tracker run id from a run key (W&B ids: at most 64 characters, no / \\ # ? % :)."""
    import hashlib

    return hashlib.sha256(key.encode()).hexdigest()[:32]


def wandb_offline_records(run_file: str) -> list:
    """The protobuf records of an offline W&B run file (`run-<id>.wandb`: a leveldb-style log of
    32 KiB blocks after a 7-byte header; wandb ships no Python reader of it). A record a kill cut
    short ends the reading."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    with open(run_file, "rb") as f:
        data = f.read()
    records = []
    pos, block, pending = 7, 32768, b""
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if length == 0 and kind == 0:  # the rest of a block is padding
            pos += left
            continue
        if pos + 7 + length > len(data):
            break  # cut short
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind in (2, 3):  # first / middle piece of a record
            pending = (pending if kind == 3 else b"") + chunk
            continue
        record = pb.Record()
        try:
            record.ParseFromString(chunk if kind == 1 else pending + chunk)
        except Exception:  # noqa: BLE001 (a torn record: protobuf's DecodeError)
            break
        records.append(record)
    return records


def wandb_offline_steps(trial_dir: Optional[str], run_id: str) -> List[int]:
    """The steps an offline W&B run holds, read from its files under the trial folder (Tune's W&B
    actor runs in it): every `wandb/offline-run-*-<run_id>/run-<run_id>.wandb`
    (`wandb_offline_records`). This is the only record of what a killed driver's W&B writer kept."""
    import glob
    import json

    steps: List[int] = []
    pattern = os.path.join(glob.escape(trial_dir or ""), "wandb", f"offline-run-*-{run_id}", f"run-{run_id}.wandb")
    for path in sorted(glob.glob(pattern)) if trial_dir else []:
        for record in wandb_offline_records(path):
            if record.WhichOneof("record_type") == "history":
                for item in record.history.item:
                    if (item.key or "/".join(item.nested_key)) == "_step":
                        steps.append(int(json.loads(item.value_json)))
    return steps


def resumable_wandb_callback(*, project: str, key_prefix: str, metrics: Mapping[str, str], step: str,
                             group: Optional[str] = None, mode: str = "offline",
                             tags_for: Optional[Callable[[Any], Mapping[str, str]]] = None, **init_kwargs):
    """A `ResumableWandbLoggerCallback`: one W&B run per trial folder (its id derived from the run
    key, resumed with resume="allow"), the eval curve at env steps, each step once."""
    return _resumable_wandb_class()(project=project, key_prefix=key_prefix, metrics=metrics, step=step,
                                    group=group, mode=mode, tags_for=tags_for, **init_kwargs)


def _resumable_wandb_class() -> type:
    if "wandb" in _CLASS_CACHE:
        return _CLASS_CACHE["wandb"]
    from ray.air.constants import TRAINING_ITERATION
    from ray.air.integrations.wandb import WandbLoggerCallback, _QueueItem

    class ResumableWandbLoggerCallback(WandbLoggerCallback):
        """Tune's WandbLoggerCallback with run identity that survives a driver kill (module doc):
        its run id is the trial's run key hashed (Tune's is the trial id, with resume=False), and
        only `metrics` are logged, at the step `step`, a step past the last one at most once.
        Offline, the last step is read back from the run's files in the trial folder
        (`wandb_offline_steps`); online, W&B's own resume drops a step below the run's current one."""

        def __init__(self, *, project, key_prefix, metrics, step, group=None, mode="offline", tags_for=None,
                     **init_kwargs):
            super().__init__(project=project, group=group, mode=mode, **init_kwargs)
            self.key_prefix = key_prefix.rstrip("/")
            self.metrics = dict(metrics)
            self.step = step
            self.tags_for = tags_for
            self._last: Dict[Any, Optional[int]] = {}

        def run_key(self, trial) -> str:
            return f"{self.key_prefix}/{trial_folder_name(trial)}"

        def setup(self, *args, **kwargs):
            # Tune's setup wants an API key unless $WANDB_MODE says offline; the mode here is ours.
            mode = self.kwargs.get("mode")
            if mode not in ("offline", "disabled"):
                return super().setup(*args, **kwargs)
            before = os.environ.get("WANDB_MODE")
            os.environ["WANDB_MODE"] = mode
            try:
                return super().setup(*args, **kwargs)
            finally:
                if before is None:
                    os.environ.pop("WANDB_MODE", None)
                else:
                    os.environ["WANDB_MODE"] = before

        def log_trial_start(self, trial):
            run_id = stable_run_id(self.run_key(trial))
            if trial not in self._last:  # a restart in this driver keeps what it knows
                offline = self.kwargs.get("mode") == "offline"
                self._last[trial] = max(wandb_offline_steps(trial.local_path, run_id), default=None) if offline else None
            tags = dict(self.tags_for(trial)) if self.tags_for else {}
            config = {**flat_params(trial.config), **{f"tag/{k}": v for k, v in tags.items()}}
            init = dict(id=run_id, name=trial_folder_name(trial), resume="allow",
                        reinit=True, allow_val_change=True, group=self.group or trial.experiment_dir_name,
                        project=self.project, config=config, tags=[f"{k}:{v}" for k, v in tags.items()][:64])
            init.update(self.kwargs)
            self._start_logging_actor(trial, [], **init)

        def log_trial_result(self, iteration, trial, result):
            if trial not in self._trial_logging_actors:
                self.log_trial_start(trial)
            point = result_point(result, self.metrics, self.step)
            last = self._last.get(trial)
            if point is None or (last is not None and not point[0] > last):
                return
            self._last[trial] = point[0]
            self._trial_queues[trial].put((_QueueItem.RESULT, {TRAINING_ITERATION: point[0], **point[1]}))

    _CLASS_CACHE["wandb"] = ResumableWandbLoggerCallback
    return ResumableWandbLoggerCallback


def sync_run_from_points(ledger: MLflowLedger, key: str, name: str, points: Sequence[Tuple[int, Mapping[str, float]]],
                         *, tags: Mapping[str, str], params: Mapping[str, Any], parent_run_id: Optional[str] = None,
                         failed: bool = False) -> str:
    """A run brought up to date from a trial's points on disk (its result.json's curve), as the
    callback would have logged them: for trials that ran while tracking was off, or whose stage
    was complete before. A run made here is ended at once (FAILED with `failed`); an existing
    one keeps its status. Returns its id."""
    run, made = ledger.ensure_run(key, name, tags, parent_run_id, reopen=False)
    run_id = run.info.run_id
    ledger.log_params(ledger.client.get_run(run_id), flat_params(params))
    metric = next(iter(points[0][1])) if points else None
    last = ledger.last_step(run_id, metric) if metric else None
    ledger.log_points(run_id, points, last)
    if made:
        ledger.finish(run_id, failed=failed)
    return run_id


def add_callbacks(tuner, callbacks: Sequence[Any]) -> None:
    """Give a Tuner (new or restored) `callbacks` for this fit only. Added after construction, they
    stay out of the tuner.pkl Tune writes then, so a restore never brings back a previous run's
    callbacks (whose tracking settings may have changed, or be off now); and `Tuner.restore`
    takes no RunConfig, hence the Tuner's own run config is extended here."""
    local = getattr(tuner, "_local_tuner", None)
    if local is None:  # Ray Client: the tuner lives remotely
        raise RuntimeError("tracking callbacks need a local Tuner (not Ray Client)")
    run_config = local.get_run_config()
    run_config.callbacks = [*(run_config.callbacks or []), *callbacks]
