"""A resumable, kill-safe Tune experiment in a folder: the one place that starts or restores one.

Every SALAS Tune experiment (a stage's seed trials, the search, a hyperparameter search) runs
through `fit_experiment`. A folder Tune can restore is mended first (a state file a kill cut
short: `state_repair`; a folder moved since: `relocation`) and restored, its unfinished trials
resumed from their checkpoints; any other folder gets a new experiment, with its place recorded
so that a later move can be undone. The trainable must be one that restores kill-safely
(`kill_safe.KillSafeRestore` first in its MRO), since a driver kill can leave its trial folder
naming a checkpoint that is gone.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Callable, ContextManager, Optional, Sequence

from salas_ray.tune_io.relocation import record_location, relocate_tune_experiment
from salas_ray.tune_io.state_repair import (drop_in_flight_decisions, repair_experiment_state, repair_search_state,
                                           repair_trial_results)
from salas_ray.tune_io.storage import (StorageFull, free_bytes, is_storage_error, storage_errors_in_one_line,
                                       storage_failed_trials)

#: Below this much free space, an error from Tune's driver is taken for the full disk it most
#: likely is (Tune then fails in ways that name no errno: an empty error file it reads back).
LOW_SPACE_BYTES = 1 << 20


def mend_for_restore(path: str):
    """What runs before every `Tuner.restore(path)`: a state file a kill cut short is mended
    (`repair_experiment_state`, `repair_search_state`), result rows a kill kept from the folder are put
    back from Tune's staging copies (`repair_trial_results`), the trial decisions the stopped run left in flight are dropped
    (`drop_in_flight_decisions`), and the paths in the saved trials are re-rooted if the folder
    has moved (`relocate_tune_experiment`). Returns the moves applied."""
    repair_experiment_state(path)
    repair_search_state(path)
    repair_trial_results(path)
    drop_in_flight_decisions(path)
    return relocate_tune_experiment(path)


def fit_experiment(
    path: str,
    trainable,
    new_tuner: Optional[Callable[[], "object"]],
    *,
    resume_errored: bool = True,
    param_space: Optional[dict] = None,
    while_resuming: Optional[Callable[[str], ContextManager]] = None,
    callbacks: Sequence[object] = (),
):
    """Run the Tune experiment in `path` to its end: restore it when Tune can (unfinished trials
    resume; errored ones too with `resume_errored`), else start it with `new_tuner()`, a Tuner
    whose RunConfig names `path` (storage_path/name). Returns Tune's ResultGrid.

    `param_space`: the param space again, for a restored experiment that still makes trials
    (Tune keeps non-JSON config values only as placeholders in its saved state).
    `while_resuming(path)`: a context the restored experiment runs in (the search's searcher
    learns from it where its folder is now). `new_tuner=None`: restoring only (FileNotFoundError
    when there is nothing to restore). `callbacks`: Tune callbacks for this fit, new or restored
    (e.g. `tracking`'s loggers), kept out of the saved tuner so a later restore may differ.

    A full disk (`tune_io.storage`) raises StorageFull, whether Tune's driver died of it or its
    trials ended in storage errors; on the next run those trials are resumed, errored or not.
    """
    from ray import tune

    path = os.path.abspath(path)
    if tune.Tuner.can_restore(path):
        mend_for_restore(path)
        retry = resume_errored or bool(storage_failed_trials(path))  # a full disk is no trial's fault
        tuner = tune.Tuner.restore(path, trainable=trainable, resume_unfinished=True, resume_errored=retry,
                                   param_space=param_space)
        context = while_resuming(path) if while_resuming else contextlib.nullcontext()
    elif new_tuner is None:
        raise FileNotFoundError(f"no Tune experiment to resume in {path}")
    else:
        tuner = new_tuner()  # refuses bad input before anything is written
        record_location(path)
        context = contextlib.nullcontext()
    if callbacks:
        from salas_ray.tune_io.tracking import add_callbacks

        add_callbacks(tuner, callbacks)
    started = time.time()
    try:
        with context, storage_errors_in_one_line():
            results = tuner.fit()
    except Exception as err:
        free = free_bytes(path)
        # Trials that failed for storage in this run: an earlier run's (not yet resumed when a
        # restore fails for another reason) would pass that other error off as a full disk.
        if (is_storage_error(err) or storage_failed_trials(path, since=started)
                or (free is not None and free < LOW_SPACE_BYTES)):
            raise StorageFull(path) from err
        raise
    if storage_failed_trials(path):
        raise StorageFull(path)
    return results
