"""A full file system under a Tune experiment: recognised, reported in one line, resumed from.

When the experiment's file system fills, Tune's trials fail on their checkpoint or result
writes (and are retried, and fail again), and Tune's own driver may then die reading the error
file it could not write (`EOFError` from `trial.get_pickled_error()` in its ResultGrid). None of
that is the trial's fault: rerun once there is space, each trial goes on from its last complete
checkpoint. So a trial that ended in a storage error is never taken for finished, nor for a
failed seed: `fit_experiment` raises `StorageFull` instead, and restores such trials on the next
run (Tune's `resume_errored`).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import shutil
from typing import Iterator, List, Optional

from salas_ray.tune_io.state_repair import staging_copies
from salas_ray.tune_io.trial_folders import trial_errored, trial_states

#: errno values that mean "no room": the disk is full, or the user's quota is.
STORAGE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
_MESSAGES = ("No space left on device", "Disk quota exceeded", "[Errno 28]", "[Errno 122]")


class StorageFull(RuntimeError):
    """The experiment's file system is full: free space and rerun the same command."""

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        self.free = free_bytes(self.path)
        super().__init__(f"storage full at {self.path} ({_size(self.free)} free); free space and rerun the "
                         "same command")


def _size(n: Optional[int]) -> str:
    if n is None:
        return "unknown"
    for unit in ("bytes", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:,.0f} {unit}" if unit == "bytes" else f"{n:,.1f} {unit}"
        n /= 1024
    return f"{n} bytes"


@contextlib.contextmanager
def storage_full_at(path: str) -> Iterator[None]:
    """A write inside that finds the disk full (an OSError of `is_storage_error`) raises
    StorageFull(path) instead; every other error passes as it is."""
    try:
        yield
    except OSError as err:
        if is_storage_error(err):
            raise StorageFull(path) from err
        raise


def free_bytes(path: str) -> Optional[int]:
    """Free bytes of the file system holding `path` (its nearest existing folder)."""
    path = os.path.abspath(path)
    while not os.path.exists(path) and os.path.dirname(path) != path:
        path = os.path.dirname(path)
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def is_storage_error(error: BaseException) -> bool:
    """Whether `error`, or any error it was raised from or during, is a full disk or quota."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, OSError) and error.errno in STORAGE_ERRNOS:
            return True
        if any(m in str(error) for m in _MESSAGES):
            return True
        error = error.__cause__ or error.__context__
    return False


def storage_failed_trials(experiment_path: str, since: Optional[float] = None) -> List[str]:
    """The trial folders of a Tune experiment that ended in error because the disk was full: their
    error.txt says so, or Tune could not even write it whole (empty error file). `since` (a
    time.time()): only failures written from then on, i.e. of the run that started then."""
    if not os.path.isdir(experiment_path):
        return []
    states = trial_states(experiment_path)
    failed = []
    for name in sorted(os.listdir(experiment_path)):
        folder = os.path.join(experiment_path, name)
        if not os.path.isdir(folder) or not trial_errored(folder, states):
            continue
        if trial_failed_for_storage(folder, since):
            failed.append(name)
    return failed


def trial_failed_for_storage(trial_dir: str, since: Optional[float] = None) -> bool:
    """Whether a trial's last failure was a full disk: the last entry of its error.txt says so,
    or the file is empty (Tune could not write it). The newest of the folder's copy and Tune's
    driver-side one (synced into the folder only later) is read."""
    trial_dir = os.path.abspath(trial_dir)
    copies = [os.path.join(trial_dir, "error.txt")]
    copies += staging_copies(os.path.dirname(trial_dir), os.path.join(os.path.basename(trial_dir), "error.txt"))
    copies = [path for path in copies if os.path.isfile(path)]
    if not copies:
        return False
    newest = max(copies, key=os.path.getmtime)
    if since is not None and os.path.getmtime(newest) < since:
        return False
    with open(newest, errors="replace") as f:
        text = f.read()
    if not text.strip():
        return True
    last = text.rsplit("Failure # ", 1)[-1]  # Tune appends one entry per failure
    return any(m in last for m in _MESSAGES)


#: Tune's loggers that print a trial's or a state sync's traceback when a write fails.
TUNE_LOGGERS = ("ray.tune.execution.tune_controller", "ray.tune.execution.experiment_state",
                "ray.train._internal.syncer", "ray.tune.tune")


class _OneLineForStorageErrors(logging.Filter):
    """A record whose exception is a full disk loses its traceback and says so in its message."""

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        if error is not None and is_storage_error(error):
            record.msg = f"{record.getMessage().rstrip(': ')}: the disk is full (the run stops; rerun it once there is space)"
            record.args, record.exc_info, record.exc_text = (), None, None
        return True


@contextlib.contextmanager
def storage_errors_in_one_line() -> Iterator[None]:
    """While Tune runs: its log lines about writes that found the disk full come without their
    tracebacks (every other error keeps its traceback)."""
    one_line = _OneLineForStorageErrors()
    loggers = [logging.getLogger(name) for name in TUNE_LOGGERS]
    for log in loggers:
        log.addFilter(one_line)
    try:
        yield
    finally:
        for log in loggers:
            log.removeFilter(one_line)
