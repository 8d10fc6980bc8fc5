"""resources.mkl_kernels (salas_ray.mkl_kernels): the one-line preload that answers MKL's vendor
check is built once, reaches the processes of a local Ray, and changes MKL's kernels only on a
CPU that is not Intel's."""

import json
import os
import subprocess
import sys

import pytest

from salas_ray import mkl_kernels
from tests.helpers import ROOT

MATMUL = ("import json, torch; from salas_ray import mkl_kernels; torch.manual_seed(0); "
          "x, w = torch.randn(256, 256), torch.randn(256, 256); "
          "print(json.dumps({'active': mkl_kernels.active(), 'sum': float((x @ w).double().sum())}))")


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    try:
        return mkl_kernels.library(str(tmp_path_factory.mktemp("cache")))
    except mkl_kernels.KernelsUnavailable as err:
        pytest.skip(str(err))


def _python(code, env):
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_library_is_built_once_and_kept(library):
    built = os.stat(library).st_mtime_ns
    assert mkl_kernels.library(os.path.dirname(library)) == library and os.stat(library).st_mtime_ns == built
    assert os.listdir(os.path.dirname(library)) == [os.path.basename(library)]  # no temp file left


def test_without_a_compiler_the_error_says_how_to_go_on(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    with pytest.raises(mkl_kernels.KernelsUnavailable, match=r"no C compiler.*resources.mkl_kernels=false"):
        mkl_kernels.library(str(tmp_path / "cache"))


def test_the_preload_goes_first_once_and_keeps_others():
    env = mkl_kernels.with_preload({"LD_PRELOAD": "/a.so /lib/x.so", "HOME": "/h"}, "/lib/x.so")
    assert env == {"LD_PRELOAD": "/lib/x.so /a.so", "HOME": "/h"}
    assert mkl_kernels.with_preload({}, "/lib/x.so")["LD_PRELOAD"] == "/lib/x.so"


def test_the_preload_changes_mkl_s_kernels_only_where_the_cpu_is_not_intel_s(library):
    plain = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    without, with_it = _python(MATMUL, plain), _python(MATMUL, mkl_kernels.with_preload(plain, library))
    assert (without["active"], with_it["active"]) == (False, True)
    if mkl_kernels.needed():  # e.g. AMD: MKL ran generic kernels before, which round otherwise
        assert with_it["sum"] != without["sum"]
    else:
        assert with_it["sum"] == without["sum"]


@pytest.mark.slow  # starts a Ray
def test_a_local_ray_started_with_the_switch_on_runs_its_workers_with_the_preload(library, tmp_path):
    """What `salas run` does (runner.preload_mkl_kernels) before it starts Ray, in a fresh process."""
    code = ("import json, os, ray; from salas_ray import mkl_kernels; "
            f"os.environ.update(mkl_kernels.with_preload(dict(os.environ), {library!r})); "
            "ray.init(num_cpus=1, include_dashboard=False, logging_level='ERROR'); "
            "print(json.dumps({'workers': mkl_kernels.workers_active(), 'driver': mkl_kernels.active()}))")
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "RAY_ADDRESS")}
    assert _python(code, env) == {"workers": True, "driver": False}


def test_salas_run_puts_the_preload_in_the_environment_of_the_ray_it_starts_when_asked(library, monkeypatch):
    import ray

    from salas_ray.pipeline import load_config
    from salas_ray.pipeline import runner

    # setenv, not delenv: undo then removes what the runner puts there (delenv of an absent
    # variable records nothing, and the preload would leak into every later test's subprocesses)
    smoke = os.path.join(ROOT, "tune_configs", "smoke.yaml")
    # Loaded before ray.is_initialized is patched: loading may register envs with Tune, which
    # would start Ray if it believed none was up.
    off, on = load_config(smoke, ["resources.mkl_kernels=false"]), load_config(smoke, [])
    monkeypatch.setenv("LD_PRELOAD", "")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(mkl_kernels, "needed", lambda: True)
    monkeypatch.setattr(mkl_kernels, "library", lambda: library)
    runner.preload_mkl_kernels(off, None)  # switched off: nothing
    assert os.environ["LD_PRELOAD"] == ""
    runner.preload_mkl_kernels(on, "10.0.0.1:6379")  # a cluster's own: the job's runtime_env instead
    assert os.environ["LD_PRELOAD"] == ""
    assert runner.preload_runtime_env(on, "10.0.0.1:6379") == {"env_vars": {"LD_PRELOAD": f"{library} ${{LD_PRELOAD}}"}}
    assert runner.preload_runtime_env(off, "10.0.0.1:6379") is None
    assert runner.preload_runtime_env(on, None) is None  # a local Ray salas starts: the environment
    runner.preload_mkl_kernels(on, None)  # on by default
    assert os.environ["LD_PRELOAD"].split()[0] == library


def test_salas_run_notes_and_goes_on_where_the_preload_cannot_be_built(monkeypatch, capsys):
    """On by default, so a machine with no C compiler must still run: MKL's generic kernels,
    and a note that says why and what fixes it."""
    import ray

    from salas_ray.pipeline import load_config
    from salas_ray.pipeline import runner

    exp = load_config(os.path.join(ROOT, "tune_configs", "smoke.yaml"), [])
    monkeypatch.setenv("LD_PRELOAD", "")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(mkl_kernels, "needed", lambda: True)

    def no_compiler():
        raise mkl_kernels.KernelsUnavailable("resources.mkl_kernels: no C compiler here to build its one-line "
                                             "preload (install one, e.g. `apt install gcc`)")

    monkeypatch.setattr(mkl_kernels, "library", no_compiler)
    runner.preload_mkl_kernels(exp, None)
    assert os.environ["LD_PRELOAD"] == ""
    out = capsys.readouterr().out
    assert "no C compiler" in out and "apt install gcc" in out and "generic kernels" in out


def test_no_test_leaves_the_preload_in_this_process_s_environment():
    """Runs after the tests above (file order): a leaked LD_PRELOAD would give every later
    subprocess run MKL's other kernels, and other curves than the in-process references."""
    assert mkl_kernels.LIBRARY not in os.environ.get("LD_PRELOAD", "")


def test_the_workers_are_probed_once_per_ray_connection(monkeypatch):
    """A probe may cost a worker's start: `salas run` asks twice per launch (the note, the launch
    record), and a new Ray (a new node id) is asked again."""
    import types

    import ray

    node = ["node-a"]
    probes = []

    class _Probe:
        def remote(self):
            probes.append(node[0])
            return node[0]

    monkeypatch.setattr(mkl_kernels, "_probed", {})
    monkeypatch.setattr(mkl_kernels, "_probe_task", lambda: _Probe())
    monkeypatch.setattr(ray, "is_initialized", lambda: True)
    monkeypatch.setattr(ray, "get_runtime_context",
                        lambda: types.SimpleNamespace(get_node_id=lambda: node[0], get_job_id=lambda: "01000000"))
    monkeypatch.setattr(ray, "get", lambda ref, timeout=None: ref == "node-b")
    assert mkl_kernels.workers_active() is False and mkl_kernels.workers_active() is False
    node[0] = "node-b"  # Ray shut down and started again, with the preload this time
    assert mkl_kernels.workers_active() is True and mkl_kernels.workers_active() is True
    assert probes == ["node-a", "node-b"]


def test_a_process_that_trains_in_itself_starts_again_once_with_the_preload(monkeypatch, capsys):
    """`salas plan` and `salas train` run TD3 in their own process, and MKL reads its answer when
    the process starts: they start again, once, with the preload (never in a loop)."""
    started = []
    monkeypatch.setattr(os, "execve", lambda exe, argv, env: started.append((argv, env)))
    monkeypatch.setattr(mkl_kernels, "needed", lambda: True)
    monkeypatch.setattr(mkl_kernels, "active", lambda: False)
    monkeypatch.setattr(mkl_kernels, "library", lambda: "/cache/lib.so")
    monkeypatch.setenv("LD_PRELOAD", "/other.so")
    monkeypatch.delenv(mkl_kernels._RESTARTED, raising=False)
    mkl_kernels.restart_with_preload(["-m", "salas_ray.cli", "plan", "smoke"])
    (argv, env), = started
    assert argv[1:] == ["-m", "salas_ray.cli", "plan", "smoke"]
    assert env["LD_PRELOAD"] == "/cache/lib.so /other.so" and env[mkl_kernels._RESTARTED] == "/cache/lib.so"
    monkeypatch.setenv(mkl_kernels._RESTARTED, "/cache/lib.so")  # the restarted process, where it did not take
    mkl_kernels.restart_with_preload(["plan"])
    monkeypatch.setattr(mkl_kernels, "active", lambda: True)  # ... or where it did
    mkl_kernels.restart_with_preload(["plan"])
    monkeypatch.delenv(mkl_kernels._RESTARTED)

    def no_compiler():
        raise mkl_kernels.KernelsUnavailable("resources.mkl_kernels: no C compiler here")

    monkeypatch.setattr(mkl_kernels, "active", lambda: False)
    monkeypatch.setattr(mkl_kernels, "library", no_compiler)
    mkl_kernels.restart_with_preload(["plan"])
    assert len(started) == 1
    assert "no C compiler here; this process runs MKL's generic kernels" in capsys.readouterr().err
