"""Learning parity of the bf16 opt-in (SPEC section 8): fp32 vs bf16 hidden matmuls, same seeds.

bf16 is allowed only with a benchmark showing the final returns stay within seed noise of
fp32. Both precisions run the same env, budget and seeds, as two parallel processes (one
core each, 1 torch thread); each run is scored by the mean return of 10 deterministic
episodes at the end. The table prints per-seed returns, medians and the bf16 - fp32 gap
next to the spread of fp32 over seeds (`--json PATH` writes every run and the medians).

    python -m benchmarks.parity.precision_parity                    # 3 seeds, both envs
    python -m benchmarks.parity.precision_parity --seeds 0 1 2 3 4 --envs Pendulum-v1
"""

from __future__ import annotations

import time
from typing import Dict, Mapping, Optional

from benchmarks.common import write_results
from benchmarks.parity.side_by_side import compare_pair, seed_runs_main

SETTINGS = {
    "Pendulum-v1": dict(timesteps=15_000, preset=None, learning_starts=1000, gamma=0.98),
    # The SALAS env with the authors' preset (batch 128, [256, 256], gamma 0.98).
    "salas/ReacherTracker4-v3": dict(timesteps=20_000, preset="reacher_tracker", learning_starts=2000, gamma=0.98),
}
EVAL_EPISODES = 10


def run(env_id: str, seed: int, precision: str, settings: Optional[Mapping[str, Dict]] = None,
        matmul_kernels: str = "mkl") -> Dict:
    """One seed trained on the whole budget, scored by EVAL_EPISODES deterministic episodes;
    `settings` (default SETTINGS) names the env's budget, preset, warm-up and gamma."""
    import salas_ray.envs  # noqa: F401
    from salas_ray.td3 import TD3Config, apply_preset

    s = (settings or SETTINGS)[env_id]
    config = TD3Config().environment(env_id)
    if s["preset"]:
        config = apply_preset(config, s["preset"])
    else:
        config.rl_module(model_config={"actor_hiddens": [256, 256], "critic_hiddens": [256, 256]})
        config.training(actor_lr=1e-3, critic_lr=1e-3)
    config = (
        config.training(gamma=s["gamma"], num_steps_sampled_before_learning_starts=s["learning_starts"],
                        replay_buffer_config={"capacity": s["timesteps"]},
                        bf16_matmul={"fp32": False, "bf16": True}[precision], matmul_kernels=matmul_kernels)
        .reporting(min_sample_timesteps_per_iteration=s["timesteps"])
        .evaluation(evaluation_interval=1, evaluation_duration=EVAL_EPISODES, evaluation_duration_unit="episodes")
        .debugging(seed=seed)
    )
    algo = config.build_algo()
    start = time.perf_counter()
    result = algo.train()  # one iteration = the whole budget, then the evaluation
    wall = time.perf_counter() - start
    algo.stop()
    return {"precision": precision, "env": env_id, "seed": seed, "wall_s": wall,
            "final_return": float(result["evaluation"]["env_runners"]["episode_return_mean"])}


def main(argv=None) -> None:
    parsed = seed_runs_main(__spec__.name, __doc__, ("fp32", "bf16"), SETTINGS,
                            lambda precision, env_id, seed: run(env_id, seed, precision), ray_for=("fp32", "bf16"),
                            argv=argv)
    if parsed is None:
        return
    args, rows = parsed
    import torch

    amx = bool(torch.cpu._is_amx_tile_supported())
    print(f"bf16 on this CPU natively (AMX): {amx}")
    print(f"\nfinal deterministic return ({EVAL_EPISODES} episodes), seeds {args.seeds}")
    summary = compare_pair(rows, args.envs, "precision", "fp32", "bf16")
    write_results(args.json, {"settings": {e: SETTINGS[e] for e in args.envs}, "eval_episodes": EVAL_EPISODES,
                              "seeds": args.seeds, "amx": amx, "envs": summary, "runs": rows})


if __name__ == "__main__":
    main()
