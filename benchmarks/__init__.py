"""SALAS benchmarks: long runs, never part of the tests. Run each as a module from the repo root,
e.g. `python -m benchmarks.speed.td3_throughput --help` (benchmarks/README.md lists them all).

- `benchmarks.speed`: throughput and cost, variants timed in alternating chunks (`harness.py`);
- `benchmarks.parity`: learning quality of alternatives at equal budgets and seeds;
- `benchmarks.experiments`: experiment drivers and readers (the reproduction, ablations, issue runs).
"""
