"""TD3 learning quality: salas_ray's TD3 vs stable-baselines3's TD3 at equal budgets and seeds.

Both implementations get identical hyperparameters (below), the same env ids, budgets and
seeds, and are scored the same way: the mean return of 10 deterministic episodes at the end.
The two implementations run as two parallel processes (one core each, 1 torch thread), each
going through its runs in order; the table reports the median over seeds of each (`--json PATH`
writes every run and the medians).

    python -m benchmarks.parity.td3_learning                 # Pendulum-v1 and Reacher-v5, 3 seeds
    python -m benchmarks.parity.td3_learning --seeds 0 1 2 3 4 --envs Pendulum-v1
"""

from __future__ import annotations

import statistics
import time
from typing import Dict

import numpy as np

from benchmarks.common import write_results
from benchmarks.parity.side_by_side import seed_runs_main

SETTINGS = {
    # rl-baselines3-zoo's TD3 settings for these envs, except the net (both [256, 256]).
    "Pendulum-v1": dict(timesteps=15_000, gamma=0.98, lr=1e-3, learning_starts=1000),
    "Reacher-v5": dict(timesteps=40_000, gamma=0.99, lr=1e-3, learning_starts=1000),
}
BATCH, HIDDEN, SIGMA, EVAL_EPISODES = 256, [256, 256], 0.1, 10


def run_sb3(env_id: str, seed: int) -> Dict:
    import gymnasium as gym
    from stable_baselines3 import TD3
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.noise import NormalActionNoise

    s = SETTINGS[env_id]
    env = gym.make(env_id)
    act_dim = env.action_space.shape[0]
    model = TD3("MlpPolicy", env, learning_rate=s["lr"], buffer_size=s["timesteps"], learning_starts=s["learning_starts"],
                batch_size=BATCH, gamma=s["gamma"], train_freq=1, gradient_steps=1,
                action_noise=NormalActionNoise(np.zeros(act_dim), SIGMA * np.ones(act_dim)),
                policy_kwargs={"net_arch": HIDDEN}, seed=seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(s["timesteps"])
    wall = time.perf_counter() - start
    eval_env = gym.make(env_id)
    eval_env.reset(seed=10_000 + seed)
    mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=EVAL_EPISODES, deterministic=True)
    return {"impl": "sb3", "env": env_id, "seed": seed, "final_return": float(mean), "wall_s": wall}


def run_ours(env_id: str, seed: int) -> Dict:
    from salas_ray.td3 import TD3Config

    s = SETTINGS[env_id]
    algo = (
        TD3Config()
        .environment(env_id)
        .training(actor_lr=s["lr"], critic_lr=s["lr"], gamma=s["gamma"], train_batch_size_per_learner=BATCH,
                  num_steps_sampled_before_learning_starts=s["learning_starts"],
                  replay_buffer_config={"capacity": s["timesteps"]}, exploration_noise_sigma=SIGMA)
        .rl_module(model_config={"actor_hiddens": HIDDEN, "critic_hiddens": HIDDEN})
        .reporting(min_sample_timesteps_per_iteration=s["timesteps"])
        .evaluation(evaluation_interval=1, evaluation_duration=EVAL_EPISODES, evaluation_duration_unit="episodes")
        .debugging(seed=seed)
        .build_algo()
    )
    start = time.perf_counter()
    result = algo.train()  # one iteration = the whole budget, then the evaluation
    wall = time.perf_counter() - start
    final = result["evaluation"]["env_runners"]["episode_return_mean"]
    algo.stop()
    return {"impl": "ours", "env": env_id, "seed": seed, "final_return": float(final), "wall_s": wall}


def main(argv=None) -> None:
    parsed = seed_runs_main(__spec__.name, __doc__, ("ours", "sb3"), SETTINGS,
                            lambda impl, env_id, seed: (run_ours if impl == "ours" else run_sb3)(env_id, seed),
                            ray_for=("ours",), argv=argv)
    if parsed is None:
        return
    args, rows = parsed
    print(f"\nfinal deterministic return ({EVAL_EPISODES} episodes), seeds {args.seeds}, batch {BATCH}, {HIDDEN}")
    print(f"{'env':<14}{'steps':>8}{'ours median':>13}{'sb3 median':>12}   ours per seed / sb3 per seed")
    medians = {}
    for env_id in args.envs:
        ours = [r["final_return"] for r in rows if r["env"] == env_id and r["impl"] == "ours"]
        sb3 = [r["final_return"] for r in rows if r["env"] == env_id and r["impl"] == "sb3"]
        print(f"{env_id:<14}{SETTINGS[env_id]['timesteps']:>8}{statistics.median(ours):>13.1f}"
              f"{statistics.median(sb3):>12.1f}   {[round(x, 1) for x in ours]} / {[round(x, 1) for x in sb3]}")
        medians[env_id] = {"ours": statistics.median(ours), "sb3": statistics.median(sb3)}
    write_results(args.json, {"settings": {e: SETTINGS[e] for e in args.envs}, "batch": BATCH, "hidden": HIDDEN,
                              "eval_episodes": EVAL_EPISODES, "seeds": args.seeds, "median_final_return": medians,
                              "runs": rows})


if __name__ == "__main__":
    main()
