"""The fastest TD3 loop our update's own kernels allow, against SBX: is 1.2x SBX reachable?

`td3_throughput` says how fast our loop runs against SBX's; this says how fast it could run. One
real fused update (td3/torch/fused_update.py, two updates: one with the delayed actor step, one
without) is recorded at the aten level (TorchDispatchMode) and its ops are split into what no
implementation of exact fp32 TD3 with these networks can skip:

- the big matmuls (every dimension >= 64: the 256x256x256 products),
- the small matmuls (the input and output layers: K = obs + act, N = 1 or act),
- Adam (its fused kernels, bound by memory: params, grads and two moments per parameter),

and the rest (~100 elementwise kernels, their dispatch and our Python). Each class is timed by
replaying its recorded calls on the update's own buffers, one after another, as the update runs
them. Beside them: the bare sampling of a TD3 step (gym's env as gym.make makes it, our actor's
forward, Gaussian noise, our replay buffer's add, and its sample for the next `f` updates), the
whole bare update, our loop and SBX's loop and train(). All alternate in chunks (A B A B ...,
benchmarks/harness.py), pinned to one core, in the default config (MKL's own kernels through the
preload, as `salas run` trains).

The bound at each f: an env step costs at least one update's big and small matmuls and Adam plus
the bare sampling of one step. SBX's loop time over that bound is the largest ratio to SBX any
loop built on these kernels could reach if everything else cost nothing: elementwise kernels,
RLlib's episodes, metrics and connectors, Python. It is an upper bound, not a plan.

    python -m benchmarks.speed.td3_bound                          # Reacher-v5, f=1 and f=16
    python -m benchmarks.speed.td3_bound --fragments 16 --repeats 9 --json out.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Callable, Dict, List, Tuple

import gymnasium as gym
import torch

from benchmarks.common import add_json_option, local_ray, write_results
from benchmarks.harness import alternate
from benchmarks.speed.td3_throughput import (BATCH, HIDDEN, BareSampler, gemm_rates, make_bare_update, make_ours,
                                             make_peer_update, make_sb3, pin)

#: A matmul is "big" when all its dimensions are at least this: the hidden layers' products.
BIG = 64

Call = Tuple[Callable, tuple, dict]


def _matmul_dims(func, args) -> Tuple[int, int, int]:
    """(M, K, N) of an aten mm / addmm call."""
    a, b = (args[0], args[1]) if func.__name__.startswith("mm") else (args[1], args[2])
    return a.shape[0], a.shape[1], b.shape[1]


def classify(calls: List[Call]) -> Dict[str, List[Call]]:
    """The recorded aten calls of an update, by kind: big / small matmuls, Adam, the rest."""
    kinds: Dict[str, List[Call]] = {"big matmuls": [], "small matmuls": [], "adam": [], "rest": []}
    for call in calls:
        func, args, _ = call
        name = func.__name__  # e.g. "addmm.out", "mm.out", "_fused_adam_.default"
        if name.split(".")[0] in ("mm", "addmm"):
            kind = "big matmuls" if min(_matmul_dims(func, args)) >= BIG else "small matmuls"
        elif name.startswith("_fused_adam_"):
            kind = "adam"
        else:
            kind = "rest"
        kinds[kind].append(call)
    return kinds


def record_updates(obs_dim: int, act_dim: int):
    """td3_throughput's bare fused update (`run(n)`: n updates) and the aten calls of two of its
    updates (the first with the delayed actor step), recorded on its own buffers."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class Recorder(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.calls: List[Call] = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            self.calls.append((func, args, kwargs))
            return func(*args, **kwargs)

    run = make_bare_update(obs_dim, act_dim, bf16=False, fused=True)
    run(4)  # Adam's state exists; the policy delay's phase is even again
    recorder = Recorder()
    with recorder:
        run(2)
    return run, recorder.calls


def make_replay(calls: List[Call], per_update: float = 0.5):
    """`run(n)`: the recorded calls (of two updates) replayed as often as n updates make them run."""
    def run(n: int) -> int:
        rounds = max(1, round(n * per_update))
        with torch.no_grad():  # as the update runs them (its parameters require grad)
            for _ in range(rounds):
                for func, args, kwargs in calls:
                    func(*args, **kwargs)
        return rounds / per_update

    return run


def make_bare_sampling(env_id: str, fragment: int, seed: int):
    """`run(n)`: n env steps of the least a TD3 sampler does (td3_throughput's `BareSampler`: gym's
    env, our actor's forward, Gaussian noise 0.1, the replay buffer's add) and, every `fragment`
    steps, the replay sample of the next `fragment` updates; no update."""
    sampler = BareSampler(env_id, seed)

    def run(n: int) -> int:
        for _ in range(n):
            sampler.step()
            if sampler.steps % fragment == 0 and len(sampler.replay) >= BATCH:
                sampler.replay.sample(fragment * BATCH, sampler.rng)
        return n

    run(2 * BATCH)  # a replay buffer to sample from
    return run


def with_parts(run, algo):
    """Our loop `run` (td3_throughput's make_ours), each chunk also split into the time spent in
    the env runner's `sample()`, in the learner call (`update_from_columns`: replayed columns to
    tensors, the updates, the learner's hooks) and in the rest of the training step, per env
    step: `parts` holds one dict per chunk (ms)."""
    spent = {"sample()": 0.0, "learner call": 0.0}
    runner, learner = algo.env_runner_group.local_env_runner, algo._local_learner

    def timed(fn, key):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - start

        return call

    runner.sample = timed(runner.sample, "sample()")  # what RLlib's synchronous_parallel_sample calls
    learner.update_from_columns = timed(learner.update_from_columns, "learner call")
    parts: List[Dict[str, float]] = []

    def chunk(n: int) -> int:
        before, start = dict(spent), time.perf_counter()
        done = run(n)
        wall = time.perf_counter() - start
        part = {key: (spent[key] - before[key]) * 1e3 / done for key in spent}
        part["rest of the training step"] = wall * 1e3 / done - sum(part.values())
        parts.append(part)
        return done

    chunk.parts = parts
    return chunk


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Reacher-v5")
    parser.add_argument("--fragments", nargs="+", type=int, default=[1, 16], help="the loops' f (env steps per learner call)")
    parser.add_argument("--chunk", type=int, default=400, help="env steps (or updates) per timed chunk")
    parser.add_argument("--repeats", type=int, default=7, help="timed chunks per variant")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    add_json_option(parser)
    args = parser.parse_args(argv)
    from salas_ray import mkl_kernels

    mkl_kernels.restart_with_preload()  # the default config's kernels (td3_throughput's --mkl-kernels)
    print(f"MKL preload (resources.mkl_kernels): {'on' if mkl_kernels.active() else 'off'}; "
          f"CPU vendor {mkl_kernels.cpu_vendor()}")
    pinned = pin(parser, 1)
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    torch.set_num_threads(1)
    import ray

    local_ray(away_from_cpus=pinned)  # Ray's own processes off the timed core

    env = gym.make(args.env)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    update, calls = record_updates(obs_dim, act_dim)
    kinds = classify(calls)
    variants: Dict[str, Callable] = {"bare fused update": update}
    variants.update({kind: make_replay(kinds[kind]) for kind in ("big matmuls", "small matmuls", "adam")})
    for f in args.fragments:
        sbx = make_sb3(args.env, f, args.learning_starts, args.seed, jax=True)
        ours = make_ours(args.env, f, args.learning_starts, args.seed, bf16=False, compile_=False)
        for run in (sbx, ours):
            run(args.learning_starts + 2 * f)  # past learning_starts
        variants[f"sbx f={f}"] = sbx
        variants[f"ours f={f}"] = with_parts(ours, ours.algo)
        variants[f"sbx train({f}) only"] = make_peer_update(sbx.model, gradient_steps=f)
        variants[f"bare sampling f={f}"] = make_bare_sampling(args.env, f, args.seed)
    timings = alternate(variants, chunk=args.chunk, rounds=args.repeats, warmup=32)
    ms = {name: 1e3 / rate for name, rate in timings.medians().items()}  # per env step or update
    counts = {kind: len(c) / 2 for kind, c in kinds.items()}

    print(f"\n{args.env} (obs {obs_dim}, act {act_dim}), batch {BATCH}, {HIDDEN}, one core, "
          f"{args.repeats} x {args.chunk} per variant; ms per env step (loops) or per update")
    for name in variants:
        print(f"{name:<24}{ms[name]:>9.3f} ms")
    parts = ms["big matmuls"] + ms["small matmuls"] + ms["adam"]
    rest = ms["bare fused update"] - parts
    print(f"one update: {counts['big matmuls']:.1f} big and {counts['small matmuls']:.1f} small matmuls, "
          f"{counts['adam']:.1f} Adam calls, {counts['rest']:.1f} other aten calls; the rest (bare update - "
          f"matmuls - Adam) {rest:.3f} ms ({rest / ms['bare fused update']:.0%} of the update)")
    loop_parts = {}
    for f in args.fragments:
        timed_chunks = variants[f"ours f={f}"].parts[1:]  # the first is the harness's warm-up
        loop_parts[f] = {key: statistics.median(p[key] for p in timed_chunks) for key in timed_chunks[0]}
        print(f"ours f={f}, ms per env step (medians over chunks): "
              + ", ".join(f"{key} {value:.3f}" for key, value in loop_parts[f].items())
              + f"; bare sampling {ms[f'bare sampling f={f}']:.3f}, bare update {ms['bare fused update']:.3f}")
    bounds = {}
    for f in args.fragments:
        floor = parts + ms[f"bare sampling f={f}"]
        best = ms[f"sbx f={f}"] / floor
        now = timings.paired(f"ours f={f}", f"sbx f={f}")
        need = ms[f"sbx f={f}"] / 1.2
        bounds[f] = {"floor_ms": floor, "sbx_ms": ms[f"sbx f={f}"], "ours_ms": ms[f"ours f={f}"],
                     "best_vs_sbx": best, "ours_vs_sbx_paired": now, "ms_for_1_2x": need,
                     "ms_left_for_the_rest_at_1_2x": need - floor, "ours_rest_ms": ms[f"ours f={f}"] - floor,
                     "ours_parts_ms": loop_parts[f]}
        print(f"f={f}: the bound (matmuls + Adam + bare sampling) {floor:.3f} ms per env step; SBX {ms[f'sbx f={f}']:.3f} "
              f"-> at most {best:.2f}x SBX with everything else free; ours {ms[f'ours f={f}']:.3f} ({now:.2f}x, paired). "
              f"1.2x needs <= {need:.3f} ms: {need - floor:.3f} ms for everything else, where ours spends "
              f"{ms[f'ours f={f}'] - floor:.3f}")
    gemm = gemm_rates()
    print("fp32 256x256x256 matmul, GFLOP/s: " + ", ".join(f"{k} {v:.0f}" for k, v in gemm.items()))
    ray.shutdown()
    write_results(args.json, {"env": args.env, "batch": BATCH, "hidden": HIDDEN, "chunk": args.chunk,
                              "repeats": args.repeats, "ms": ms, "calls_per_update": counts, "rest_ms": rest,
                              "timings": timings.summary(), "bounds": {str(f): b for f, b in bounds.items()},
                              "matmul_gflops": gemm})


if __name__ == "__main__":
    main()
