"""Env-runner throughput of a latent agent: PCA's map vs the autoencoder's decoder (issue 16).

One process, one TD3 algorithm per latent method on the same env, the same latent dim and
latent spaces fit on the same action dataset; each round samples `--steps` env steps from the
training env runner of each (policy actions through the module-to-env connectors: exploration,
the latent map, unsquash; then env.step), alternating PCA, AE, PCA, AE, ... Prints the median
steps/s of each and the median per-round ratio AE / PCA (the machine is noisy: pairs within a
round, medians over rounds: benchmarks/harness.py). Also times the two maps alone on a batch of
one. `--json PATH` writes it all.

    python -m benchmarks.speed.latent_map_speed [--env salas/ReacherTracker20-v3] [--dim 3] [--rounds 9]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from benchmarks.common import add_json_option, local_ray, write_results
from benchmarks.harness import alternate


def _algo(env: str, action_map):
    from salas_ray.td3 import TD3Config

    config = (TD3Config().environment(env)
              .training(num_steps_sampled_before_learning_starts=0, action_map=action_map)
              .env_runners(rollout_fragment_length=1)
              .debugging(seed=0))
    return config.build_algo()


def _map_alone(spaces, dim: int, n: int = 20000) -> float:
    """Microseconds per call of the connector's map on one latent action."""
    decode = spaces.action_decoder(dim, np.float32)
    latent = np.random.default_rng(0).uniform(-1, 1, (1, dim)).astype(np.float32)
    start = time.perf_counter()
    for _ in range(n):
        decode(latent)
    return (time.perf_counter() - start) / n * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="salas/ReacherTracker20-v3")
    parser.add_argument("--dim", type=int, default=3)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per method per round")
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--dataset", type=int, default=20000, help="actions in the synthetic dataset")
    add_json_option(parser)
    args = parser.parse_args(argv)

    import gymnasium as gym
    import ray
    import torch

    import salas_ray.envs  # noqa: F401  (registers the envs)
    from salas_ray.latent import fit_autoencoder_spaces, fit_latent_spaces
    from salas_ray.layout import latent_action_map

    torch.set_num_threads(1)
    local_ray()
    k = int(np.prod(gym.make(args.env).action_space.shape))
    rng = np.random.default_rng(0)  # actions near a 3-dim curved surface, like a trained policy's
    t = rng.uniform(-1, 1, (args.dataset, 3))
    z = np.tanh(t @ rng.normal(size=(3, k)) + 0.3 * np.sin(2 * t) @ rng.normal(size=(3, k)))
    folder = tempfile.mkdtemp(prefix="latent_speed_")
    paths = {"pca": os.path.join(folder, "pca.npz"), "autoencoder": os.path.join(folder, "ae.npz")}
    spaces = {"pca": fit_latent_spaces(z), "autoencoder": fit_autoencoder_spaces(z, steps=2000)}
    for method, path in paths.items():
        spaces[method].save(path)
    algos = {m: _algo(args.env, latent_action_map(p, args.dim)) for m, p in paths.items()}
    try:
        def sampler(algo):
            def run(n: int) -> int:
                algo.env_runner.sample(num_timesteps=n)
                return n

            return run

        timings = alternate({m: sampler(a) for m, a in algos.items()}, chunk=args.steps, rounds=args.rounds,
                            warmup=200)  # the warm-up: allocations, first resets
        ratios = timings.paired_ratios("autoencoder", "pca")
        print(f"{args.env}, latent dim {args.dim} (native {k}), {args.steps} env steps x {args.rounds} rounds, "
              "1 env, 1 thread")
        map_us = {method: _map_alone(spaces[method], args.dim) for method in algos}
        for method in algos:
            print(f"  {method:>11}: median {timings.median(method):8.1f} env steps/s   "
                  f"map alone {map_us[method]:6.1f} us/call")
        print(f"  ratio autoencoder / pca: median {statistics.median(ratios):.3f} "
              f"(min {min(ratios):.3f}, max {max(ratios):.3f}); drop {1 - statistics.median(ratios):+.1%}")
        r2 = {method: float(spaces[method].r2[args.dim - 1]) for method in algos}
        print(f"  autoencoder R^2 at dim {args.dim}: {r2['autoencoder']:.3f}, PCA: {r2['pca']:.3f}")
        write_results(args.json, {"env": args.env, "dim": args.dim, "native_dim": k,
                                  "env_steps_per_s": timings.summary(),
                                  "ratio_autoencoder_to_pca": {"median": statistics.median(ratios), "rounds": ratios},
                                  "map_alone_us_per_call": map_us, "r2": r2})
    finally:
        for algo in algos.values():
            algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
