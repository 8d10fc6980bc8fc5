"""What exact resume costs: checkpoint size and save/restore time with the replay buffer inside.

Exact resume (SPEC section 8) stores the filled part of the replay buffer in every checkpoint.
This fills a ReacherTracker20 agent's buffer (obs 29, actions 20, the paper's 1e6 capacity)
to each given size with synthetic transitions, then times `algo.save_to_path` and
`TD3.from_checkpoint` and measures the folder on disk. The pipeline keeps only the newest
checkpoint per trial and writes one every 10 evaluations (native/target) or at every
evaluation (search), so these figures times the checkpoint count are the IO a trial pays.
Measured here (2-core VM, page cache warm): 1M transitions = 322 MB, save 0.40 s, restore 0.36 s.

    python -m benchmarks.speed.checkpoint_cost                   # 100k, 500k and 1M transitions
    python -m benchmarks.speed.checkpoint_cost --sizes 1000000 --reps 3 --json cost.json
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time

from benchmarks.common import add_json_option, local_ray, write_results


def folder_bytes(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path) for f in files)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=int, default=[100_000, 500_000, 1_000_000])
    parser.add_argument("--reps", type=int, default=2)
    add_json_option(parser)
    args = parser.parse_args(argv)

    import numpy as np
    import torch

    import salas_ray.envs  # noqa: F401
    from ray.rllib.core.columns import Columns

    from salas_ray.td3 import TD3, TD3Config, apply_preset

    torch.set_num_threads(1)
    local_ray()
    config = apply_preset(TD3Config().environment("salas/ReacherTracker20-v3"), "reacher_tracker")
    algo = config.build_algo()
    buffer = algo.replay_buffer
    rng = np.random.default_rng(0)
    print(f"buffer: capacity {buffer.capacity}, obs {buffer.obs_dim}, actions {buffer.act_dim}")
    print(f"{'transitions':>12}{'size MB':>10}{'save s':>9}{'restore s':>11}{'bytes/transition':>18}")
    filled, rows = 0, []
    for size in sorted(args.sizes):
        chunk = size - filled
        buffer.add({Columns.OBS: rng.normal(size=(chunk, buffer.obs_dim)).astype(np.float32),
                    Columns.ACTIONS: rng.uniform(-1, 1, (chunk, buffer.act_dim)).astype(np.float32),
                    Columns.REWARDS: rng.normal(size=chunk).astype(np.float32),
                    Columns.NEXT_OBS: rng.normal(size=(chunk, buffer.obs_dim)).astype(np.float32),
                    Columns.TERMINATEDS: np.zeros(chunk, np.float32)})
        filled = size
        saves, restores, nbytes = [], [], 0
        for _ in range(args.reps):
            path = tempfile.mkdtemp(prefix="ckpt_cost_")
            start = time.perf_counter()
            algo.save_to_path(path)
            saves.append(time.perf_counter() - start)
            nbytes = folder_bytes(path)
            start = time.perf_counter()
            restored = TD3.from_checkpoint(path)
            restores.append(time.perf_counter() - start)
            assert len(restored.replay_buffer) == size
            restored.stop()
            shutil.rmtree(path)
        rows.append({"transitions": size, "bytes": nbytes, "save_s": statistics.median(saves),
                     "restore_s": statistics.median(restores), "bytes_per_transition": nbytes / size})
        print(f"{size:>12,}{nbytes / 1e6:>10.0f}{rows[-1]['save_s']:>9.2f}{rows[-1]['restore_s']:>11.2f}"
              f"{nbytes / size:>18.0f}")
    algo.stop()
    write_results(args.json, {"capacity": buffer.capacity, "obs_dim": buffer.obs_dim, "act_dim": buffer.act_dim,
                              "reps": args.reps, "rows": rows})


if __name__ == "__main__":
    main()
