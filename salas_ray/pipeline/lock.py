"""One driver per experiment folder, and a writable folder before anything starts.

Two `salas run` commands on one folder would train into the same trial folders and break
each other's Tune state. `experiment_lock` holds an exclusive OS file lock (the `filelock`
package, flock on POSIX) on `<experiment>/.salas.lock` for the whole run. The kernel drops
the lock when its process dies, so a driver killed with SIGKILL never blocks a resume. Who
holds it (host, pid, since when) is written beside it, for the message the second command
prints. On a shared file system across nodes, flock is as reliable as that file system's
locking (NFSv4 and EFS support it).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
import time
from typing import Dict, Iterator

from salas_ray import layout
from salas_ray.atomic import write_json
from salas_ray.pipeline.config import ConfigError

LOCK_FILE = layout.LOCK
HOLDER_FILE = layout.LOCK + ".json"

_held: Dict[str, list] = {}  # lock path -> [FileLock, depth] held by this process


class ExperimentLocked(ConfigError):
    """Another driver runs this experiment."""


def check_writable(experiment_dir: str) -> None:
    """Create `experiment_dir` if needed and check that files can be written in it."""
    try:
        os.makedirs(experiment_dir, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=experiment_dir)
        os.close(fd)
        os.remove(probe)
    except OSError as err:
        raise ConfigError(
            f"storage: cannot create or write the experiment folder {experiment_dir!r} "
            f"({err.strerror or err}); pass a folder you can write with --storage-path "
            "(e.g. --storage-path ~/salas_results)") from None


def _holder(experiment_dir: str) -> str:
    try:
        with open(os.path.join(experiment_dir, HOLDER_FILE)) as f:
            info = json.load(f)
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info["since"]))
        return f"host {info['host']}, pid {info['pid']}, since {since}"
    except (OSError, ValueError, KeyError, TypeError):
        return "holder unknown"


@contextlib.contextmanager
def experiment_lock(experiment_dir: str) -> Iterator[None]:
    """Hold the experiment's lock (re-entrant within this process); refuse at once if taken."""
    from filelock import FileLock, Timeout

    path = os.path.join(experiment_dir, LOCK_FILE)
    if path in _held:
        _held[path][1] += 1
    else:
        check_writable(experiment_dir)
        lock = FileLock(path, timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise ExperimentLocked(
                f"{experiment_dir} is in use by another `salas run` ({_holder(experiment_dir)}); "
                "wait for it to finish (`salas status` shows its progress), or stop it and run this "
                "command again to resume") from None
        write_json(os.path.join(experiment_dir, HOLDER_FILE),
                   {"host": socket.gethostname(), "pid": os.getpid(), "since": time.time()})
        _held[path] = [lock, 1]
    try:
        yield
    finally:
        _held[path][1] -= 1
        if _held[path][1] == 0:
            lock, _ = _held.pop(path)
            lock.release()
