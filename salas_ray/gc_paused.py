"""Heavy imports with Python's cyclic garbage collector paused: a quarter less of their CPU.

Every Tune trial is a fresh process that imports torch, RLlib and Tune before it trains: about a
million objects that live as long as the process. The cyclic collector runs after every few
hundred new container objects and rescans its older generations as they grow, which at these
budgets is about a quarter of the import's CPU (`benchmarks/speed/trial_startup.py` times it).
None of those passes frees anything that matters: modules are never garbage. So the collector
is paused for the imports, and what they made is then frozen (`gc.freeze`: moved out of the
generations the collector scans, the CPython docs' advice for objects that live as long as the
process), so no later collection rescans it either. The price: the few import-time cycles that
are garbage (about 15k objects of 320k, a few MB of a trial's ~500 MB) stay until the process
ends. Nothing here changes a result, only when (or whether) such cycles are freed.
"""

from __future__ import annotations

import contextlib
import gc
from typing import Iterator


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic collector off inside the block; after it (even on an error) every object then
    tracked is frozen, and the collector is back as it was."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()
