"""The search stage: SALAS's Algorithm 1 (binary search over latent dims) as a Ray Tune Searcher.

`decision` (the algorithm, numpy only) loads with the package; what needs Ray Tune (`run`,
`searcher`, `stopper`) loads on first use of its names: every `salas` command checks its config,
and the checks use `decision` (importing Tune there was 1.4 s of every `salas status`).
"""

import importlib

from salas_ray.search.decision import (
    BinarySearchState,
    is_decided_early,
    median_curve,
    run_binary_search,
    speculative_candidates,
    time_to_threshold,
    validate_search_inputs,
)

#: The package's names that live in a module needing Ray Tune: {name: that module}.
_WITH_TUNE = {"SEARCH_LOG": "run", "SearchResult": "run", "read_search_result": "run", "resume_search": "run",
              "run_search": "run", "SALASSearcher": "searcher", "SALASStopper": "stopper"}


def __getattr__(name):
    module = _WITH_TUNE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


__all__ = ["BinarySearchState", "is_decided_early", "median_curve", "run_binary_search", "speculative_candidates",
           "time_to_threshold", "validate_search_inputs", *_WITH_TUNE]
