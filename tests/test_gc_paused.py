"""A trial's process imports torch, RLlib and Tune with the cyclic collector paused, then freezes
what they made (salas_ray/gc_paused.py), and gets the collector back."""

import gc
import json
import subprocess
import sys

import pytest

from salas_ray.gc_paused import gc_paused
from tests.helpers import ROOT


@pytest.fixture
def unfrozen():
    """gc_paused freezes every tracked object: give this test process's back to the collector."""
    yield
    gc.unfreeze()


def test_the_collector_is_off_inside_and_back_as_it_was_after_even_on_an_error(unfrozen):
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        made = [[] for _ in range(1000)]  # what an import makes, and keeps
    assert gc.isenabled()
    assert gc.get_freeze_count() >= len(made)  # frozen: later collections never scan them
    with pytest.raises(RuntimeError):
        with gc_paused():
            raise RuntimeError("an import failed")
    assert gc.isenabled()
    gc.disable()  # whoever had it off keeps it off
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


COUNT_COLLECTIONS = """
import contextlib, gc, json, sys
import ray  # a Ray worker has imported Ray before it unpickles the trainable
import salas_ray.gc_paused
import {package}  # its own __init__ runs before the module's pause
if sys.argv[1] == "off":
    salas_ray.gc_paused.gc_paused = contextlib.nullcontext
runs = [0]
gc.callbacks.append(lambda phase, info: runs.__setitem__(0, runs[0] + (phase == "start")))
import {module}
print(json.dumps({{"collections": runs[0], "enabled": gc.isenabled(), "frozen": gc.get_freeze_count(),
                  "torch": "torch" in sys.modules,
                  "rllib": "ray.rllib" in sys.modules}}))
"""


@pytest.mark.parametrize("module", ["salas_ray.trainables", "salas_ray.hyperparams.trainable"])
def test_importing_a_trainable_runs_almost_no_collections_and_leaves_the_collector_on(module):
    code = COUNT_COLLECTIONS.format(module=module, package=module.rsplit(".", 1)[0])

    def imported(pause):
        done = subprocess.run([sys.executable, "-c", code, pause], cwd=ROOT, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    shipped = imported("on")
    assert shipped["enabled"]
    if module == "salas_ray.trainables":
        assert shipped["torch"] and shipped["rllib"]  # the heavy stack did load, inside the pause
        assert shipped["collections"] < 10, shipped
        assert shipped["frozen"] > 100_000, shipped  # what they made is out of the collector's way
        unpaused = imported("off")  # the same import without the pause: hundreds
        assert unpaused["collections"] > 20 * max(1, shipped["collections"]), (shipped, unpaused)
    else:
        assert shipped["torch"] and shipped["rllib"] and shipped["collections"] < 10, shipped
