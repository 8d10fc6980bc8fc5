"""Tune's experiment state files, mended after a kill or a full disk cut their copies short.

Tune writes its experiment state into a staging folder in Ray's session folder and then copies
it into the experiment folder, in place: a driver killed during the copy leaves an empty or
truncated experiment_state-*.json, and Tune then "restarts" the experiment from nothing instead
of resuming it. `repair_experiment_state` (run before every restore, `tune_io.experiment`) puts
the complete staging copy back, or else sets the broken file aside so Tune resumes from an
older one. (An atomic write in Tune's own `sync_up_experiment_state` would be the real fix.)
The search algorithm's state, saved beside it (`search_gen_state-*.json` and the searcher's
`searcher-state-*.pkl`, both pickles), is copied the same way and mended the same way
(`repair_search_state`): a truncated one made Tune's restore fail on "pickle data was truncated".

The state also keeps the controller's decisions for trials in flight (a STOP to carry out once
a save lands); `drop_in_flight_decisions` empties them, since a restored controller would end a
restored trial with a decision of the run that stopped.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import shutil
from typing import List, Optional

from salas_ray.atomic import write_atomically
from salas_ray.tune_io.trial_folders import trial_states

logger = logging.getLogger(__name__)


def _is_json(path: str) -> bool:
    try:
        with open(path) as f:
            json.load(f)
        return True
    except (OSError, ValueError):
        return False


def default_ray_temp_dir() -> str:
    """Ray's temp folder when none is given: `ray` under RAY_TMPDIR, else under TMPDIR, else /tmp
    (as Ray's own `get_default_system_temp_dir` on Linux)."""
    return os.path.join(os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp", "ray")


def _ray_temp_roots() -> List[str]:
    """Where Ray keeps its session folders: this process's node's, and the default."""
    roots = []
    try:
        from ray._private import worker

        if worker._global_node is not None:
            roots.append(worker._global_node.get_temp_dir_path())
    except (ImportError, AttributeError):
        pass
    roots.append(default_ray_temp_dir())
    return list(dict.fromkeys(os.path.abspath(r) for r in roots))


def staging_copies(tune_dir: str, relative: str) -> List[str]:
    """Tune's driver-side copies of `relative` (a file of the experiment folder `tune_dir`, e.g.
    an experiment_state-*.json or <trial>/error.txt), which it writes first and syncs into the
    folder later: <ray temp>/session_*/artifacts/<time>/<experiment name>/driver_artifacts/<relative>,
    newest first."""
    name = os.path.basename(os.path.abspath(tune_dir))
    found = [path for root in _ray_temp_roots()
             for path in glob.glob(os.path.join(root, "session_*", "artifacts", "*", name, "driver_artifacts",
                                                relative))]
    return sorted(found, key=os.path.getmtime, reverse=True)


def _is_pickle(path: str) -> bool:
    import ray.cloudpickle as cloudpickle

    try:
        with open(path, "rb") as f:
            cloudpickle.load(f)
        return True
    except Exception:  # noqa: BLE001 - a truncated pickle fails in many ways (EOFError, UnpicklingError, ...)
        return False


def _staging_copy(tune_dir: str, file_name: str, whole) -> Optional[str]:
    """The newest complete staging copy of `file_name` (None if gone or broken too)."""
    return next((path for path in staging_copies(tune_dir, file_name) if whole(path)), None)


#: The search algorithm's state files Tune saves with each experiment snapshot (Ray 2.60:
#: SearchGenerator.CKPT_FILE_TMPL and Searcher.CKPT_FILE_TMPL), both pickles.
SEARCH_STATE_PATTERNS = ("search_gen_state-*.json", "searcher-state-*.pkl")


def repair_search_state(tune_dir: str) -> List[str]:
    """Before `Tuner.restore(tune_dir)`: mend the search algorithm's state files a kill or a full
    disk cut short: each broken one is replaced by its complete staging copy, else set aside
    (renamed *.broken) so that Tune restores the newest complete one. Returns the files mended
    or set aside."""
    here = os.path.abspath(tune_dir)
    broken = [path for pattern in SEARCH_STATE_PATTERNS for path in sorted(glob.glob(os.path.join(here, pattern)))
              if not _is_pickle(path)]
    for path in broken:
        _mend(here, path, _is_pickle, "Tune restores the search from the previous one")
    return broken


def _mend(here: str, path: str, whole, otherwise: str) -> None:
    """`path`, a state file cut short: its complete staging copy put back (atomically), else the
    file set aside as *.broken (`otherwise` says what Tune does then)."""
    copy = _staging_copy(here, os.path.basename(path), whole)
    if copy is not None:
        write_atomically(path, lambda tmp: shutil.copyfile(copy, tmp), suffix=os.path.splitext(path)[1])
        logger.warning("%s was cut short (the driver was killed, or the disk filled, while Tune copied it); "
                       "restored it from Tune's staging copy %s", path, copy)
    else:
        os.replace(path, path + ".broken")
        logger.warning("%s was cut short (a kill or a full disk while Tune copied it) and no complete copy "
                       "is left: set aside as %s.broken; %s", path, os.path.basename(path), otherwise)


def repair_experiment_state(tune_dir: str) -> List[str]:
    """Before `Tuner.restore(tune_dir)`: mend experiment_state-*.json files a kill left broken.

    A broken file is replaced by its complete staging copy when Ray's session folder still has
    it, else set aside (renamed *.broken) so Tune restores from the newest complete one. Raises
    if no complete state is left (Tune could only start the experiment anew). Returns the
    files mended or set aside."""
    here = os.path.abspath(tune_dir)
    files = glob.glob(os.path.join(here, "experiment_state-*.json"))
    broken = [path for path in files if not _is_json(path)]
    for path in broken:
        _mend(here, path, _is_json, "Tune resumes from the previous state file")
    if broken and not any(_is_json(path) for path in glob.glob(os.path.join(here, "experiment_state-*.json"))):
        raise RuntimeError(
            f"Tune's experiment state in {here} was cut short by a kill and no complete copy is left "
            f"(set aside: {', '.join(os.path.basename(p) + '.broken' for p in broken)}): Tune cannot resume "
            "this experiment. Start the stage anew (remove the folder, or rerun with a new name)")
    return broken



def _complete_lines(path: str) -> Optional[List[bytes]]:
    """The newline-terminated lines of `path` (a last line still being written is left out);
    None if it cannot be read."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    return data.split(b"\n")[:-1]


def _all_rows_of_trial(lines: List[bytes], trial_id: str) -> bool:
    """Whether every line is a result row of Tune's trial `trial_id`."""
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            return False
        if not isinstance(row, dict) or row.get("trial_id") != trial_id:
            return False
    return True


def repair_trial_results(tune_dir: str) -> List[str]:
    """Before `Tuner.restore(tune_dir)`: put back the result rows a driver kill kept from the folder.

    Tune appends each result to the trial's result.json in its staging folder and copies that
    folder into the experiment folder now and then, the experiment state with it, file by file.
    A driver killed between two copies can leave a state that names a checkpoint beside a
    result.json that lacks the rows up to it: the restored trial goes on from the checkpoint
    and those rows are gone for good (a curve with its first evaluations missing: issue 36's
    chaos run, whose threshold then lacked the step-400 median). The staging copy of the killed
    run is still in Ray's session folder; where it holds the folder's rows and more, and only
    rows of that trial (its Tune trial id, from the experiment state), it replaces the folder's
    result.json (atomically). Rows after the checkpoint come back too; the restored trial then
    reports those iterations again, as after any restore (readers count each step once).
    Returns the result.json files extended."""
    here = os.path.abspath(tune_dir)
    mended = []
    # The newest state file is whole here: mend_for_restore runs repair_experiment_state first.
    for trial, state in sorted(trial_states(here).items(), key=lambda item: item[0] or ""):
        trial_id = state["trial_id"]
        if not trial or not trial_id:
            continue
        path = os.path.join(here, trial, "result.json")
        lines = _complete_lines(path) if os.path.exists(path) else []
        if lines is None:
            continue
        for copy in staging_copies(here, os.path.join(trial, "result.json")):
            staged = _complete_lines(copy)
            if (staged is not None and len(staged) > len(lines) and staged[:len(lines)] == lines
                    and _all_rows_of_trial(staged, trial_id)):
                def write(tmp: str, staged=staged) -> None:
                    with open(tmp, "wb") as f:
                        f.writelines(line + b"\n" for line in staged)

                os.makedirs(os.path.dirname(path), exist_ok=True)
                write_atomically(path, write, suffix=".json")
                logger.warning("%s lacked %d result row(s) that Tune's staging copy %s holds (the driver was "
                               "killed before Tune copied them): put back", path, len(staged) - len(lines), copy)
                mended.append(path)
                break
    return mended


#: Tune's per-trial decisions waiting on a save (`_cached_trial_decisions`) or on the rest of a
#: result batch (`_queued_trial_decisions`): state of the driver that saved them, in flight.
IN_FLIGHT_DECISIONS = ("_cached_trial_decisions", "_queued_trial_decisions")


def drop_in_flight_decisions(tune_dir: str) -> List[str]:
    """Before `Tuner.restore(tune_dir)`: empty the trial decisions Tune's saved state holds.

    Tune saves its controller's attributes with the experiment state, among them the decision
    it was to carry out for each trial once that trial's checkpoint was saved. A restored
    controller takes them up again: after the trial's first save in the new run, a STOP saved
    by the old run (a trial at its budget, or stopped by `stop_all`, when the driver died or the
    disk filled) ends the restored trial there, short of its budget. Seen: a search trial that
    the full disk stopped resumed from its checkpoint, trained one more iteration and was ended,
    and its dim was decided on the shortened curve. A restored trial needs none of them: it
    reports again and is decided on those results. Returns the `trial_id: decision` dropped."""
    dropped: List[str] = []
    for path in sorted(glob.glob(os.path.join(os.path.abspath(tune_dir), "experiment_state-*.json"))):
        try:
            with open(path) as f:
                state = json.load(f)
        except (OSError, ValueError):
            continue  # repair_experiment_state's business
        runner = state.get("runner_data") if isinstance(state, dict) else None
        if not isinstance(runner, dict):
            continue
        held = {key: runner.get(key) for key in IN_FLIGHT_DECISIONS if runner.get(key)}
        if not held:
            continue
        here = [f"{trial}: {decision}" for decisions in held.values() for trial, decision in sorted(decisions.items())]
        for key in held:
            runner[key] = {}

        def write(tmp: str, state=state) -> None:
            with open(tmp, "w") as f:
                json.dump(state, f)

        write_atomically(path, write, suffix=".json")
        logger.warning("%s held Tune's decisions for trials in flight when it was saved (%s); dropped, so that no "
                       "restored trial is ended by a decision of the run that stopped", path, ", ".join(here))
        dropped += here
    return dropped
