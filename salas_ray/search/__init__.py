"""The search stage: SALAS's Algorithm 1 (binary search over latent dims) as a Ray Tune Searcher."""

from salas_ray.search.decision import (
    BinarySearchState,
    is_decided_early,
    median_curve,
    run_binary_search,
    speculative_candidates,
    time_to_threshold,
    validate_search_inputs,
)
from salas_ray.search.run import SEARCH_LOG, SearchResult, read_search_result, resume_search, run_search
from salas_ray.search.searcher import SALASSearcher
from salas_ray.search.stopper import SALASStopper

__all__ = ["BinarySearchState", "is_decided_early", "median_curve", "run_binary_search", "speculative_candidates",
           "time_to_threshold", "validate_search_inputs", "SALASSearcher", "SALASStopper", "SEARCH_LOG", "SearchResult", "read_search_result", "resume_search", "run_search"]
