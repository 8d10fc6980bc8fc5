"""MKL's fast kernels on any x86 CPU: a one-function preload that answers MKL's vendor check.

Torch's CPU build links Intel's MKL for its matmuls (`F.linear` goes to MKL's sgemm). MKL asks
`mkl_serv_intel_cpu_true()` whether the CPU is Intel's and, when not, runs generic kernels
instead of those the CPU supports: on this project's AMD EPYC (AVX-512) a 256x256x256 fp32
matmul ran at 80 GFLOP/s, and at 175 with the answer forced to yes
(`benchmarks/speed/td3_throughput.py`: TD3 from 0.81x to 1.13x SBX's env steps/s, one core).
On an Intel CPU the answer is already yes and nothing changes.

The library is the one line `int mkl_serv_intel_cpu_true(void) { return 1; }`, built once with
the system's C compiler into ~/.cache/salas_ray/ and put in LD_PRELOAD for the processes a
local Ray starts (`resources.mkl_kernels`); on a Ray started beforehand or a cluster, the job's
`runtime_env` sets it for every worker Ray starts for the job (`runtime_env_for`), after
`install_on_nodes` has written the library to the same path on every node. MKL reads the answer
once, when a process starts, so a process started without it keeps the generic kernels. Which kernels ran is part of a
result (they round differently), so `salas_ray.provenance` records it for each launch.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Dict, Optional, Sequence, Tuple

SOURCE = "int mkl_serv_intel_cpu_true(void) { return 1; }\n"
LIBRARY = f"libsalas_mkl_intel_cpu_true-{hashlib.sha256(SOURCE.encode()).hexdigest()[:12]}.so"


class KernelsUnavailable(RuntimeError):
    """The preload cannot be built here (no C compiler, or no writable cache folder)."""


def cpuinfo(field: str) -> Optional[str]:
    """The first CPU's `field` in /proc/cpuinfo ("vendor_id", "model name", ...), None where
    there is no such file or field."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, sep, value = line.partition(":")
                if sep and key.strip() == field:
                    return value.strip()
    except OSError:
        pass
    return None


def cpu_vendor() -> Optional[str]:
    """The CPU's vendor id (GenuineIntel, AuthenticAMD, ...), None off Linux."""
    return cpuinfo("vendor_id")


def needed() -> bool:
    """Whether MKL would pick generic kernels in this process's children: an x86 CPU that is not
    Intel's, under a torch that uses MKL."""
    import torch

    vendor = cpu_vendor()
    return vendor is not None and vendor != "GenuineIntel" and torch.backends.mkl.is_available()


def cache_dir() -> str:
    return os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "salas_ray")


def library(folder: Optional[str] = None) -> str:
    """The preload library's path, built there first if it is not yet (atomically: compiled to a
    temporary name, then renamed). Raises KernelsUnavailable with the fix when it cannot be."""
    folder = folder or cache_dir()
    path = os.path.join(folder, LIBRARY)
    if os.path.isfile(path):
        return path
    compiler = shutil.which(os.environ.get("CC") or "cc") or shutil.which("gcc")
    if not compiler:
        raise KernelsUnavailable("resources.mkl_kernels: no C compiler here to build its one-line preload "
                                 "(install one, e.g. `apt install gcc`), or set resources.mkl_kernels=false")
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            source, built = os.path.join(tmp, "shim.c"), os.path.join(tmp, LIBRARY)
            with open(source, "w") as f:
                f.write(SOURCE)
            done = subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", built, source],
                                  capture_output=True, text=True, timeout=120)
            if done.returncode != 0:
                raise KernelsUnavailable(f"resources.mkl_kernels: {compiler} could not build its preload "
                                         f"({done.stderr.strip()[-300:]}); set resources.mkl_kernels=false")
            os.replace(built, path)
    except OSError as err:
        raise KernelsUnavailable(f"resources.mkl_kernels: cannot build its preload in {folder} ({err}); "
                                 "set XDG_CACHE_HOME to a writable folder, or resources.mkl_kernels=false") from err
    return path


def with_preload(environ: Dict[str, str], path: str) -> Dict[str, str]:
    """`environ` with `path` first in LD_PRELOAD (once)."""
    present = [p for p in environ.get("LD_PRELOAD", "").replace(":", " ").split() if p and p != path]
    return {**environ, "LD_PRELOAD": " ".join([path, *present])}


#: Set in the environment of a process `restart_with_preload` started, so it never loops.
_RESTARTED = "SALAS_MKL_PRELOAD_RESTARTED"


def restart_with_preload(argv: Optional[Sequence[str]] = None) -> None:
    """Start this process again as `argv` (python's own arguments; default: this process's own,
    `sys.orig_argv[1:]`) with the preload in LD_PRELOAD, for work done in the process itself
    (`salas plan` measures TD3 there): MKL reads its answer once, at start. Returns without
    restarting where MKL needs none, where the preload is in already, or where it cannot be built
    (a note says why: MKL then keeps its generic kernels)."""
    if not needed() or active():
        return
    try:
        path = library()
    except KernelsUnavailable as err:
        print(f"[salas] note: {err}; this process runs MKL's generic kernels", file=sys.stderr)
        return
    if os.environ.get(_RESTARTED) == path:  # started again already, and it did not take
        return
    env = {**with_preload(dict(os.environ), path), _RESTARTED: path}
    os.execve(sys.executable, [sys.executable, *(sys.orig_argv[1:] if argv is None else argv)], env)


def active() -> bool:
    """Whether this process runs with the preload (it is mapped into the process)."""
    try:
        with open("/proc/self/maps") as f:
            return any(LIBRARY in line for line in f)
    except OSError:
        return False


@functools.lru_cache(maxsize=None)
def _probe_task():
    import ray

    return ray.remote(num_cpus=0)(active)


#: Answers of `workers_active`, per Ray connection (the driver's node id, new with every Ray
#: started, and its job id): a worker's environment is fixed when Ray starts it.
_probed: Dict[Tuple[str, str], bool] = {}


def workers_active(timeout_s: float = 60.0) -> Optional[bool]:
    """Whether the connected Ray's worker processes run with the preload (one probe task per Ray
    connection, since a probe may cost a worker's start; None without Ray, or when no worker
    answers within `timeout_s`)."""
    import ray

    if not ray.is_initialized():
        return None
    context = ray.get_runtime_context()
    key = (context.get_node_id(), context.get_job_id())
    if key not in _probed:
        probe = _probe_task().remote()
        try:
            _probed[key] = bool(ray.get(probe, timeout=timeout_s))
        except ray.exceptions.GetTimeoutError:
            ray.cancel(probe, force=True)
            return None
    return _probed[key]


def runtime_env_for(path: str) -> Dict[str, Dict[str, str]]:
    """The job-level runtime_env that puts `path` first in LD_PRELOAD of every worker process Ray
    starts for the job (Ray sets env_vars before it execs a worker; `${LD_PRELOAD}` keeps what the
    node's environment preloads)."""
    return {"env_vars": {"LD_PRELOAD": f"{path} ${{LD_PRELOAD}}"}}


def _write_library(path: str, data: bytes) -> bool:
    """On a node: the library's bytes at `path` (atomically), unless a file is there already."""
    from salas_ray.atomic import write_atomically

    if os.path.isfile(path):
        return True

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(data)

    try:
        write_atomically(path, write, suffix=".so")
        return True
    except OSError:
        return False


def install_on_nodes(path: str) -> Dict[str, bool]:
    """Write the driver's built library to `path` on every alive node of the connected Ray (one
    one-shot task per node, pinned to it, with no preload itself); {node id: whether it is
    there now}. A node that joins later runs its workers without it (the loader says so)."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    with open(path, "rb") as f:
        data = f.read()
    task = ray.remote(num_cpus=0, max_calls=1)(_write_library)
    nodes = [n["NodeID"] for n in ray.nodes() if n.get("Alive")]
    done = [task.options(scheduling_strategy=NodeAffinitySchedulingStrategy(node, soft=False),
                         runtime_env={"env_vars": {"LD_PRELOAD": ""}}).remote(path, data) for node in nodes]
    return dict(zip(nodes, ray.get(done)))
