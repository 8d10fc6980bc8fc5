"""The one harness of the speed benchmarks that time alternatives: alternating chunks, medians, ratios.

A shared machine's speed drifts (other processes, clocks, caches): timing variant A for a minute
and then B compares two machines. `alternate` runs one chunk of every variant per round, in order
(A B C A B C ...), in one process, so drift hits them all alike; the `Timings` it returns give each
variant's median rate over its chunks, the ratio of two medians, and the "paired" ratio: per round,
A's chunk over B's chunk of the same round (they ran seconds apart), and the median over rounds.

A variant is a callable `run(n)` that does `n` units of work (env steps, updates, calls) and returns
how many it did (None: `n`), or a `Timed(units, seconds)` when it times its own inner loop (setup
such as a reset excluded). The harness also records the CPU cores each chunk kept busy (process
CPU time / wall time).

    from benchmarks.harness import alternate
    timings = alternate({"pca": run_pca, "autoencoder": run_ae}, chunk=2000, rounds=9, warmup=200)
    timings.median("pca"), timings.paired("autoencoder", "pca"), timings.summary()
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, NamedTuple, Optional, Union


class Timed(NamedTuple):
    """What a variant that times itself returns: `units` of work done in `seconds`."""

    units: float
    seconds: float


Variant = Callable[[int], Union[int, float, Timed, None]]


@dataclass
class Timings:
    """Per variant, in round order: the rate (units/s) and the cores busy of each chunk."""

    chunk: int
    rounds: int
    rates: Dict[str, List[float]] = field(default_factory=dict)
    cores: Dict[str, List[float]] = field(default_factory=dict)

    def median(self, name: str) -> float:
        return statistics.median(self.rates[name])

    def medians(self) -> Dict[str, float]:
        return {name: self.median(name) for name in self.rates}

    def ratio(self, a: str, b: Optional[str]) -> float:
        """median(a) / median(b); nan where b was not timed."""
        return self.median(a) / self.median(b) if b in self.rates else math.nan

    def paired_ratios(self, a: str, b: str) -> List[float]:
        """Round by round: a's chunk over b's chunk of the same round."""
        return [x / y for x, y in zip(self.rates[a], self.rates[b])]

    def paired(self, a: str, b: Optional[str]) -> float:
        """The median over rounds of `paired_ratios(a, b)`; nan where b was not timed."""
        return statistics.median(self.paired_ratios(a, b)) if b in self.rates else math.nan

    def cores_busy(self, name: str) -> float:
        return statistics.median(self.cores[name])

    def summary(self) -> Dict[str, Any]:
        """JSON-ready: the chunk, the rounds and, per variant, median, min, max, every chunk's rate, cores busy."""
        return {"chunk": self.chunk, "rounds": self.rounds,
                "variants": {name: {"median": self.median(name), "min": min(r), "max": max(r), "rates": list(r),
                                    "cores_busy": self.cores_busy(name)} for name, r in self.rates.items()}}


def alternate(variants: Mapping[str, Variant], chunk: int, rounds: int, warmup: int = 0) -> Timings:
    """`rounds` rounds of one `chunk` per variant, in the mapping's order; first `warmup` units of each
    (untimed, in the same order: a variant may depend on the one before it)."""
    if warmup:
        for run in variants.values():
            run(warmup)
    timings = Timings(chunk=chunk, rounds=rounds, rates={name: [] for name in variants},
                      cores={name: [] for name in variants})
    for _ in range(rounds):
        for name, run in variants.items():
            start, cpu = time.perf_counter(), time.process_time()
            done = run(chunk)
            wall = time.perf_counter() - start
            timings.cores[name].append((time.process_time() - cpu) / wall)
            if isinstance(done, Timed):
                timings.rates[name].append(done.units / done.seconds)
            else:
                timings.rates[name].append((chunk if done is None else done) / wall)
    return timings
