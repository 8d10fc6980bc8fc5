"""Env-runner throughput of a latent agent: PCA's map vs the autoencoder's decoder (issue 16).

One process, one TD3 algorithm per latent method on the same env, the same latent dim and
latent spaces fit on the same action dataset; each round samples `--steps` env steps from the
training env runner of each (policy actions through the module-to-env connectors: exploration,
the latent map, unsquash; then env.step), alternating PCA, AE, PCA, AE, ... Prints the median
steps/s of each and the median per-round ratio AE / PCA (the machine is noisy: pairs within a
round, medians over rounds). Also times the two maps alone on a batch of one.

    python benchmarks/latent_map_speed.py [--env salas/ReacherTracker20-v3] [--dim 3] [--rounds 9]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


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
    args = parser.parse_args(argv)

    import gymnasium as gym
    import ray
    import torch

    import salas_ray.envs  # noqa: F401  (registers the envs)
    from salas_ray.latent import fit_autoencoder_spaces, fit_latent_spaces
    from salas_ray.layout import latent_action_map

    torch.set_num_threads(1)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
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
        for algo in algos.values():
            algo.env_runner.sample(num_timesteps=200)  # warm up (allocations, first resets)
        rates = {m: [] for m in algos}
        for _ in range(args.rounds):
            for method, algo in algos.items():
                start = time.perf_counter()
                algo.env_runner.sample(num_timesteps=args.steps)
                rates[method].append(args.steps / (time.perf_counter() - start))
        ratios = [a / p for a, p in zip(rates["autoencoder"], rates["pca"])]
        print(f"{args.env}, latent dim {args.dim} (native {k}), {args.steps} env steps x {args.rounds} rounds, "
              "1 env, 1 thread")
        for method in algos:
            print(f"  {method:>11}: median {statistics.median(rates[method]):8.1f} env steps/s   "
                  f"map alone {_map_alone(spaces[method], args.dim):6.1f} us/call")
        print(f"  ratio autoencoder / pca: median {statistics.median(ratios):.3f} "
              f"(min {min(ratios):.3f}, max {max(ratios):.3f}); drop {1 - statistics.median(ratios):+.1%}")
        print(f"  autoencoder R^2 at dim {args.dim}: {spaces['autoencoder'].r2[args.dim - 1]:.3f}, "
              f"PCA: {spaces['pca'].r2[args.dim - 1]:.3f}")
    finally:
        for algo in algos.values():
            algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
