"""Evaluation env steps/s, one episode at a time vs in lockstep, next to the bare ``mj_step`` rate.

For each env (target physics, its TD3 preset's networks, untrained weights: the speed of a
rollout does not depend on what the actor learned), in one process on one core, interleaved
for ``--rounds`` rounds (benchmarks/harness.py):

* ``sequential``: RLlib's evaluation loop (`TD3Config.evaluation(evaluation_lockstep="sequential")`), one
  episode at a time, ``--seq-episodes`` episodes per chunk (its rate does not depend on how many);
* ``exact``: the same evaluation env runner's ``sample(num_episodes=--episodes)`` in lockstep, each
  action rounded as the one-row forward rounds it (the default: the same returns as ``sequential``);
* ``batched``: lockstep with plain batched matmuls (last bits may differ).

Each chunk is one ``eval_env_runner.sample(num_episodes=...)`` call, the call an evaluation round
makes, timed whole (resets, snapshots, metrics and episode objects included). The bare rate is
``env_speed.bench``'s ``mj_step`` loop on the same model (`benchmarks/speed/env_speed.py`). Prints
the medians (env steps/s), each lockstep rate over ``sequential`` and over bare, and with ``--json`` the
lot; the issue's goal is exact >= 50% of bare at 100 episodes.

    python -m benchmarks.speed.rollout_speed [--episodes 100] [--rounds 3] [--envs ID ...] [--json PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import salas_ray.envs  # noqa: F401  (registers the envs)
from benchmarks.common import add_json_option, local_ray, write_results
from benchmarks.harness import Timed, alternate
from benchmarks.speed import env_speed

ENVS = ("salas/ReacherTracker4-v3", "salas/ReacherTracker20-v3", "salas/Swimmer20-v3", "salas/Ant-v5")
MODES = ("sequential", "exact", "batched")


def _algo(env_id: str, lockstep: str, seed: int = 0):
    from salas_ray.pipeline.config import preset_name
    from salas_ray.td3 import TD3Config, apply_preset

    config = TD3Config().environment(env_id, env_config={"physics": "target"}).debugging(seed=seed)
    config = apply_preset(config, preset_name(env_id, "auto"))
    config.evaluation(evaluation_interval=1, evaluation_duration=1, evaluation_lockstep=lockstep)
    return config.build_algo()


def _evaluating(runner, episodes: int):
    """A variant: one evaluation round of `episodes` on `runner`, timed whole, in env steps."""

    def run(_n):
        start = time.perf_counter()
        done = runner.sample(num_episodes=episodes)
        seconds = time.perf_counter() - start
        runner.get_metrics()  # what the algorithm reads after a round (and clears the episodes)
        return Timed(sum(e.env_steps() for e in done), seconds)

    return run


def bench(env_id: str, episodes: int, seq_episodes: int, rounds: int):
    algos = {mode: _algo(env_id, mode) for mode in MODES}
    try:
        variants = {mode: _evaluating(algo.eval_env_runner, seq_episodes if mode == "sequential" else episodes)
                    for mode, algo in algos.items()}
        timings = alternate(variants, chunk=1, rounds=rounds, warmup=1)
        lockstep_off = {mode: algo.eval_env_runner._lockstep_off for mode, algo in algos.items()}
    finally:
        for algo in algos.values():
            algo.stop()
    bare = env_speed.bench(env_id, "target", steps=1000, repeats=5)["bare"]
    out = {mode: timings.median(mode) for mode in MODES}
    out.update(bare=bare, fell_back=lockstep_off, rates={mode: timings.rates[mode] for mode in MODES})
    for mode in ("exact", "batched"):
        out[f"{mode}_over_sequential"] = timings.paired(mode, "sequential")
        out[f"{mode}_over_bare"] = out[mode] / bare
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100, help="episodes of a lockstep round (the protocol's 100)")
    p.add_argument("--seq-episodes", type=int, default=4, help="episodes of a sequential chunk")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--envs", nargs="*", default=list(ENVS))
    add_json_option(p)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    local_ray(1)
    print(f"torch {torch.__version__}; lockstep rounds of {args.episodes} episodes, sequential chunks of "
          f"{args.seq_episodes}; {args.rounds} rounds, medians (env steps/s), one core")
    header = (f"{'env':27s} {'seq':>7s} {'exact':>7s} {'batched':>8s} {'bare':>7s} {'exact/seq':>9s} "
              f"{'batch/seq':>9s} {'exact/bare':>10s} {'batch/bare':>10s}")
    print(header)
    print("-" * len(header))
    rows = []
    for env_id in args.envs:
        r = bench(env_id, args.episodes, args.seq_episodes, args.rounds)
        rows.append({"env_id": env_id, **r})
        print(f"{env_id:27s} {r['sequential']:7.0f} {r['exact']:7.0f} {r['batched']:8.0f} {r['bare']:7.0f} "
              f"{r['exact_over_sequential']:9.2f} {r['batched_over_sequential']:9.2f} {r['exact_over_bare']:10.1%} "
              f"{r['batched_over_bare']:10.1%}", flush=True)
        if any(r["fell_back"][mode] for mode in ("exact", "batched")):
            print(f"  (lockstep fell back: {r['fell_back']})")
    print(f"median exact/sequential {statistics.median(r['exact_over_sequential'] for r in rows):.2f}x")
    write_results(args.json, {"torch": torch.__version__, "episodes": args.episodes,
                              "seq_episodes": args.seq_episodes, "rounds": args.rounds, "rows": rows})


if __name__ == "__main__":
    main()
