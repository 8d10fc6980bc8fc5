"""What computed an experiment: the code, the libraries its numbers depend on, and the CPU.

Why: a seed gives the same curves bit for bit only on the same code, the same libraries and
the same kind of CPU. Torch (through MKL or oneDNN) picks its matmul kernels by instruction set,
and each kernel rounds its own way, so one seed trains other agents on another CPU. When a rerun
differs from an earlier run, these records say first whether anything of that changed.
`salas run` appends one record per launch to summary.json's "runs", and each stage lists the
launches that computed it.
"""

from __future__ import annotations

import copy
import functools
import os
import platform
import subprocess
import time
from importlib import metadata
from typing import Any, Dict, List, Optional

from salas_ray import mkl_kernels

#: The distributions whose versions can change a result (physics, networks, sampling, PCA).
PACKAGES = ("ray", "torch", "numpy", "mujoco", "gymnasium", "scikit-learn", "scipy")


def package_folder() -> str:
    """Where the salas_ray package is: in a git checkout for an editable install."""
    import salas_ray

    return os.path.dirname(os.path.abspath(salas_ray.__file__))


@functools.lru_cache(maxsize=None)
def environment() -> Dict[str, Any]:
    """This process's code, libraries and CPU (the same for the whole process, so computed once)."""
    import torch

    import salas_ray

    return {
        "salas_ray": salas_ray.__version__,
        "commit": source_commit(package_folder()),
        "python": platform.python_version(),
        "packages": {name: _version(name) for name in PACKAGES},
        "platform": platform.platform(),
        "cpu": {"model": cpu_model(), "cpus": os.cpu_count(),
                "torch_capability": torch.backends.cpu.get_cpu_capability(),
                "torch_threads": torch.get_num_threads()},
        # MKL's kernels (salas_ray.mkl_kernels): on a CPU that is not Intel's, generic ones unless
        # the preload is in; the driver's here, the Ray workers' in the launch record
        "mkl": {"vendor": mkl_kernels.cpu_vendor(), "driver_preload": mkl_kernels.active()},
    }


def _version(name: str) -> Optional[str]:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def source_commit(folder: str) -> Optional[Dict[str, Any]]:
    """{"sha", "dirty"} of the git checkout holding `folder` (an editable install), None for an
    installed wheel or without git. `dirty`: tracked files differ from the commit."""
    def git(*args: str) -> Optional[str]:
        try:
            done = subprocess.run(["git", "-C", folder, *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    sha = git("rev-parse", "HEAD")
    if not sha:
        return None
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"sha": sha, "dirty": None if status is None else bool(status)}


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what the platform says."""
    return mkl_kernels.cpuinfo("model name") or platform.processor() or platform.machine()


def record_launch(summary: Dict[str, Any], stages: List[str]) -> int:
    """Append this launch (its time, asked stages and environment) to summary["runs"]; its index."""
    runs = summary.setdefault("runs", [])
    environment_now = copy.deepcopy(environment())
    environment_now["mkl"]["workers_preload"] = mkl_kernels.workers_active()  # None without Ray
    runs.append({"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "stages": list(stages),
                 "environment": environment_now})
    return len(runs) - 1


def computed_by(stage_info: Dict[str, Any], launch: int) -> None:
    """Note in a stage's summary entry that launch `launch` computed (some of) it."""
    launches = stage_info.setdefault("runs", [])
    if launch not in launches:
        launches.append(launch)


#: What of the checkout can change a result: a commit that changed none of these (docs, tests,
#: benchmarks) runs the same code.
CODE_PATHS = ("salas_ray", "pyproject.toml")


def same_code(sha_a: str, sha_b: str, folder: Optional[str] = None) -> bool:
    """Whether two commits of this checkout hold the same CODE_PATHS (False when git cannot say:
    a commit not in this checkout, or no git)."""
    try:
        done = subprocess.run(["git", "-C", folder or package_folder(), "diff", "--quiet", sha_a, sha_b, "--",
                               *CODE_PATHS], capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return False
    return done.returncode == 0  # 1: they differ; 128: git could not compare them


def differences(a: Dict[str, Any], b: Dict[str, Any]) -> Dict[str, Any]:
    """{dotted key: (a's, b's)} where two environments differ (cpu counts and threads aside:
    they change speed, not results; and two commits whose code is the same, `same_code`)."""
    from ray.tune.utils import flatten_dict

    fa, fb = flatten_dict(a, delimiter="."), flatten_dict(b, delimiter=".")
    ignored = {"cpu.cpus", "cpu.torch_threads", "commit.dirty"}
    out = {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb))
           if k not in ignored and fa.get(k) != fb.get(k)}
    shas = out.get("commit.sha")
    if shas and all(shas) and same_code(*shas):
        del out["commit.sha"]
    return out
