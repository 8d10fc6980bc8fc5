"""SALAS's Algorithm 1 as pure functions: curves in, next step out (no Ray, no Tune).

The binary search (SPEC section 1, decision): lo, hi index K = (k_1 < ... < k_m);
``while lo < hi: mid = (lo + hi) // 2; evaluate K[mid]; if t(K[mid]) < t_native: hi = mid
else: lo = mid + 1``. When the loop ends, K[hi] is evaluated if it never was (it is only
ever un-evaluated when every step went right) and the result is "none" when it does not beat
native. A dimension whose median curve never reaches beta has t = infinity.

The exhaustive mode (beyond the paper, for checking it) measures every dim of K with the same
stopping rule and then plays the binary search on the measured times: its pick is the one the
binary search makes (each trial is reproducible from its seed), and the argmin of t beside it
tests App. B's claim that the search selects the most data-efficient dim.

Curves are ``{eval step: return}`` per seed. The median curve of a dimension lives on the
*shared evaluation grid*: the union of the seeds' eval steps, restricted to the steps every seed
covers (from its first to its last eval); at a grid step each seed contributes its latest eval at
or before that step. When all seeds evaluate at the same steps (the usual case: same config,
same iteration size) this is just the common steps. Points of this grid never change once they
exist (later evals only add later points), which is why deciding early gives the same t.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

Curve = Mapping[float, float]
INF = math.inf


def shared_grid(curves: Mapping[object, Curve]) -> Tuple[np.ndarray, np.ndarray]:
    """(grid, values[seed, grid]): the seeds' eval curves on their shared evaluation grid, each
    seed's latest eval at or before every grid step (seeds without evals are left out)."""
    ordered = []
    for c in curves.values():
        if c:
            steps = np.array(sorted(c), dtype=float)
            ordered.append((steps, np.array([c[s] for s in sorted(c)], dtype=float)))
    if not ordered:
        return np.zeros(0), np.zeros((0, 0))
    start = max(s[0] for s, _ in ordered)
    end = min(s[-1] for s, _ in ordered)
    grid = np.unique(np.concatenate([s for s, _ in ordered]))
    grid = grid[(grid >= start) & (grid <= end)]
    if grid.size == 0:
        return grid, np.zeros((len(ordered), 0))
    return grid, np.stack([v[np.searchsorted(s, grid, side="right") - 1] for s, v in ordered])


def median_curve(curves: Mapping[object, Curve]) -> Tuple[np.ndarray, np.ndarray]:
    """(steps, medians) of several seeds' eval curves on their shared evaluation grid."""
    grid, values = shared_grid(curves)
    if grid.size == 0:
        return np.zeros(0), np.zeros(0)
    return grid, np.median(values, axis=0)


def time_to_threshold(steps: Sequence[float], medians: Sequence[float], beta: float) -> float:
    """The first eval step at which the median reaches beta (>= beta); infinity if never."""
    for step, value in zip(steps, medians):
        if value >= beta:  # NaN never reaches
            return float(step)
    return INF


def is_decided_early(steps: Sequence[float], medians: Sequence[float], beta: float,
                     t_native: float) -> Optional[float]:
    """t if the dimension's outcome is already known from a partial curve, else None.

    Known when the median has reached beta (t is then final: earlier grid points cannot change)
    or when the grid has passed t_native without reaching beta (then t >= t_native: it loses;
    returned as infinity, the exact value being unknowable without training on).
    """
    t = time_to_threshold(steps, medians, beta)
    if t < INF:
        return t
    if len(steps) and steps[-1] >= t_native:
        return INF
    return None


@dataclasses.dataclass(frozen=True)
class BinarySearchState:
    """Algorithm 1's state; ``record`` returns a new state, nothing is mutated."""

    K: Tuple[int, ...]
    t_native: float
    lo: int = 0
    hi: int = -1
    evaluated: Tuple[Tuple[int, float], ...] = ()  # (dim, t) in the order evaluated

    def __post_init__(self):
        object.__setattr__(self, "K", tuple(int(k) for k in self.K))
        if self.hi == -1:
            object.__setattr__(self, "hi", len(self.K) - 1)

    @property
    def times(self) -> Dict[int, float]:
        return dict(self.evaluated)

    def beats(self, dim: int) -> bool:
        return self.times[dim] < self.t_native

    def next_dim(self) -> Optional[int]:
        """The dimension to evaluate next; None when the search is done."""
        if self.lo < self.hi:
            return self.K[(self.lo + self.hi) // 2]
        if self.K[self.hi] not in self.times:
            return self.K[self.hi]
        return None

    @property
    def done(self) -> bool:
        return self.next_dim() is None

    @property
    def result(self) -> Optional[int]:
        """k~* (the smallest dimension found to beat native) or None ("none helps")."""
        if not self.done:
            raise RuntimeError("the search is not finished: evaluate next_dim() first")
        dim = self.K[self.hi]
        return dim if self.beats(dim) else None

    def decision(self, t: float) -> str:
        """What learning t(next_dim()) decides, in the search log's words."""
        if self.lo < self.hi:
            return "left" if t < self.t_native else "right"
        return "final: beats native" if t < self.t_native else "final: none helps"

    def record(self, dim: int, t: float) -> "BinarySearchState":
        """The state after learning t(dim) for the dimension next_dim() asked for."""
        t = _checked(dim, t, self.next_dim())
        evaluated = self.evaluated + ((dim, t),)
        lo, hi = self.lo, self.hi
        if lo < hi:
            mid = (lo + hi) // 2
            if t < self.t_native:
                hi = mid
            else:
                lo = mid + 1
        return dataclasses.replace(self, lo=lo, hi=hi, evaluated=evaluated)


def _checked(dim: int, t: float, want: Optional[int]) -> float:
    if want is None or dim != want:
        raise ValueError(f"recorded dim {dim} but the search asks for {want}")
    t = float(t)
    if math.isnan(t):
        raise ValueError(f"t({dim}) is NaN: use infinity for 'never reached beta'")
    return t


@dataclasses.dataclass(frozen=True)
class ExhaustiveState:
    """Every dim of K in order, each with the binary search's stopping rule; ``result`` is the
    binary search played on the measured times. Same interface as BinarySearchState."""

    K: Tuple[int, ...]
    t_native: float
    evaluated: Tuple[Tuple[int, float], ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "K", tuple(int(k) for k in self.K))

    @property
    def times(self) -> Dict[int, float]:
        return dict(self.evaluated)

    def beats(self, dim: int) -> bool:
        return self.times[dim] < self.t_native

    def pending(self) -> Tuple[int, ...]:
        """The dims not measured yet, in K's order."""
        return tuple(k for k in self.K if k not in self.times)

    def next_dim(self) -> Optional[int]:
        pending = self.pending()
        return pending[0] if pending else None

    @property
    def done(self) -> bool:
        return not self.pending()

    @property
    def binary(self) -> BinarySearchState:
        """The binary search played on the times measured so far, as far as they take it."""
        state = BinarySearchState(self.K, self.t_native)
        while not state.done and state.next_dim() in self.times:
            state = state.record(state.next_dim(), self.times[state.next_dim()])
        return state

    @property
    def lo(self) -> int:
        return self.binary.lo

    @property
    def hi(self) -> int:
        return self.binary.hi

    @property
    def result(self) -> Optional[int]:
        """The binary search's k~* on the measured times (None: "none helps")."""
        if not self.done:
            raise RuntimeError("the exhaustive search is not finished: evaluate next_dim() first")
        return self.binary.result

    def decision(self, t: float) -> str:
        return "measured: beats native" if t < self.t_native else "measured: does not beat native"

    def record(self, dim: int, t: float) -> "ExhaustiveState":
        t = _checked(dim, t, self.next_dim())
        return dataclasses.replace(self, evaluated=self.evaluated + ((dim, t),))


#: search.mode -> the search's state class.
SEARCH_MODES = {"binary": BinarySearchState, "exhaustive": ExhaustiveState}


def exhaustive_summary(K: Sequence[int], t_of: Mapping[int, float], t_native: float) -> Dict[str, object]:
    """What measuring every dim says of the binary search (App. B).

    argmin: the dims with the smallest t (ties listed; [] when none reaches beta); binary_pick:
    the binary search's k~* on these times and its path; pick_is_argmin: the pick is among the
    argmin (or, picking "none", no dim beats native); beats_monotone: whether "beats native"
    is false then true along K (the binary search's assumption); t_unimodal: whether t falls then
    rises along K (infinite t counted as larger than any finite one).
    """
    K = tuple(int(k) for k in K)
    t = [float(t_of[k]) for k in K]
    finite = [x for x in t if x < INF]
    best = min(finite) if finite else None
    argmin = [k for k, x in zip(K, t) if best is not None and x == best]
    pick, state = run_binary_search(K, {k: t_of[k] for k in K}, t_native)
    beats = [x < t_native for x in t]
    first = beats.index(True) if True in beats else len(K)
    turn = int(np.argmin(t)) if finite else 0
    unimodal = all(a >= b for a, b in zip(t[:turn], t[1:turn + 1])) and all(
        a <= b for a, b in zip(t[turn:], t[turn + 1:]))
    return {"argmin": argmin, "t_min": best, "binary_pick": pick, "binary_path": [d for d, _ in state.evaluated],
            "pick_is_argmin": (pick in argmin) if pick is not None else not any(beats),
            "beats_monotone": all(beats[first:]), "t_unimodal": unimodal}


def speculative_candidates(state: BinarySearchState) -> Tuple[int, ...]:
    """The dims the search asks for next if next_dim() wins, and if it loses (deduplicated)."""
    dim = state.next_dim()
    if dim is None:
        return ()
    out = []
    for t in (-INF, INF):
        nxt = state.record(dim, t).next_dim()
        if nxt is not None and nxt not in out:
            out.append(nxt)
    return tuple(out)


def run_binary_search(K: Sequence[int], t_of: Mapping[int, float], t_native: float
                      ) -> Tuple[Optional[int], BinarySearchState]:
    """Play Algorithm 1 to the end with known t per dim: (k~* or None, final state)."""
    state = BinarySearchState(tuple(K), t_native)
    while not state.done:
        dim = state.next_dim()
        state = state.record(dim, t_of[dim])
    return state.result, state


def validate_latent_dims(K, native_dim=None, name: str = "latent_dims") -> tuple:
    """K as a tuple of ints, or a ValueError naming the problem and the fix (`name`: what the
    caller calls K)."""
    try:
        K = tuple(K)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of ints, got {K!r}") from None
    if not K:
        raise ValueError(f"{name} is empty: give the increasing latent dimensions to search, e.g. (1, 2, 4, 8)")
    if not all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k in K):
        raise ValueError(f"{name} must be ints, got {K!r}")
    if any(k < 1 for k in K):
        raise ValueError(f"{name} must be >= 1, got {K!r}")
    if any(b <= a for a, b in zip(K, K[1:])):
        raise ValueError(f"{name} must be strictly increasing, got {K!r}: sort them and drop duplicates "
                         f"(e.g. {tuple(sorted(set(K)))})")
    if native_dim is not None and K[-1] > native_dim:
        raise ValueError(f"latent dim {K[-1]} is above the env's native action dim {native_dim}: "
                         f"keep {name} within 1..{native_dim}")
    return tuple(int(k) for k in K)


def validate_seeds(num_seeds, min_seeds=None, name: str = "num_seeds") -> None:
    if not isinstance(num_seeds, (int, np.integer)) or num_seeds < 1:
        raise ValueError(f"{name} must be an int >= 1, got {num_seeds!r}")
    if min_seeds is not None and not (1 <= min_seeds <= num_seeds):
        raise ValueError(f"min_seeds must be in 1..{name} ({num_seeds}), got {min_seeds!r}")


def validate_search_inputs(K, num_seeds, beta, t_native, native_dim=None, min_seeds=None):
    """ValueErrors naming the problem and the fix, before any trial starts."""
    K = validate_latent_dims(K, native_dim)
    validate_seeds(num_seeds, min_seeds)
    if beta is None or not isinstance(beta, (int, float, np.number)) or math.isnan(float(beta)):
        raise ValueError(f"beta must be a number (the return threshold of the threshold stage), got {beta!r}")
    if t_native is None:
        raise ValueError("t_native is missing: pass the native agents' time to threshold (threshold stage), "
                         "or math.inf if the native median never reached beta")
    if not isinstance(t_native, (int, float, np.number)) or math.isnan(float(t_native)) or t_native <= 0:
        raise ValueError(f"t_native must be a number > 0 (env steps for the native median to reach beta), "
                         f"got {t_native!r}")
    return K
