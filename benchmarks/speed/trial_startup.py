"""What a TD3 trial's process spends before it trains: CPU seconds, as shipped and without each saving.

Every Tune trial is a fresh process: it imports torch, RLlib and SALAS, builds its learner and
env runner, seeds torch, makes its optimizers' state, and checkpoints. At the test suite's tiny
budgets that start-up is most of a trial's CPU, and on a 2-core machine the suite is CPU-bound.
Two things cut it, and each is timed against the same process without it, in alternating fresh
interpreters (medians and paired ratios):
- `td3/torch/lazy_dynamo.py` keeps torch._dynamo out ("dynamo imported": what every trial paid before);
- `salas_ray/gc_paused.py` pauses the cyclic collector while `salas_ray.trainables` imports
  torch, RLlib and Tune ("collector on": the same imports with it running).

Each child: `import salas_ray.trainables` (what a trial worker imports), then a TD3 learner group
and a TD3EnvRunner on `--env` (no Ray: the pieces a trial builds in its own process), 200 sampled
env steps, `--updates` updates of batch 256 on [256, 256] networks, get_state and set_state of
both (the optimizers' state_dict/load_state_dict a checkpoint and a restore call).

    python -m benchmarks.speed.trial_startup                     # 7 rounds, Reacher-v5
    python -m benchmarks.speed.trial_startup --rounds 11 --json startup.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import textwrap

from benchmarks.common import REPO, add_json_option, write_results

CHILD = """
import contextlib, sys, time
t0 = time.process_time()
if {dynamo!r}:
    import torch._dynamo  # what every trial imported before lazy_dynamo
import ray
if not {gc_pause!r}:
    import salas_ray.gc_paused
    salas_ray.gc_paused.gc_paused = contextlib.nullcontext  # before salas_ray.trainables takes it
import salas_ray.trainables
t_import = time.process_time()
import gymnasium as gym
from ray.rllib.core import DEFAULT_MODULE_ID
from salas_ray.td3 import TD3Config
from salas_ray.td3.env_runner import TD3EnvRunner
import numpy as np
from ray.rllib.core.columns import Columns
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

def replay_batch(B, obs_dim, act_dim, seed):
    rng = np.random.default_rng(seed)
    cols = {{Columns.OBS: rng.uniform(-1, 1, (B, obs_dim)), Columns.ACTIONS: rng.uniform(-1, 1, (B, act_dim)),
            Columns.REWARDS: rng.normal(size=B), Columns.NEXT_OBS: rng.uniform(-1, 1, (B, obs_dim)),
            Columns.TERMINATEDS: np.zeros(B)}}
    return MultiAgentBatch({{DEFAULT_MODULE_ID: SampleBatch({{k: v.astype(np.float32) for k, v in cols.items()}})}}, B)
config = (TD3Config().environment({env!r})
          .training(train_batch_size_per_learner=256, num_steps_sampled_before_learning_starts=0,
                    replay_buffer_config={{"capacity": 10000}})
          .rl_module(model_config={{"actor_hiddens": [256, 256], "critic_hiddens": [256, 256]}})
          .debugging(seed=1))
probe = gym.make({env!r})
obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
group = config.build_learner_group(spaces={{DEFAULT_MODULE_ID: (probe.observation_space, probe.action_space)}})
runner = TD3EnvRunner(config=config)
t_build = time.process_time()
runner.sample(num_timesteps=200, random_actions=True)
for seed in range({updates}):
    group.update(batch=replay_batch(256, obs_dim, act_dim, seed))
group.set_state(group.get_state())
runner.set_state(runner.get_state())
t_end = time.process_time()
import json
print(json.dumps({{"import_s": t_import - t0, "build_s": t_build - t_import, "train_and_state_s": t_end - t_build,
                  "cpu_s": t_end - t0, "dynamo_loaded": "torch._dynamo" in sys.modules}}))
"""

VARIANTS = {"shipped": {"dynamo": False, "gc_pause": True}, "collector on": {"dynamo": False, "gc_pause": False},
            "dynamo imported": {"dynamo": True, "gc_pause": True}}


def run_child(variant: dict, env: str, updates: int) -> dict:
    code = textwrap.dedent(CHILD.format(env=env, updates=updates, **variant))
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if out.returncode != 0:
        raise SystemExit(f"the child failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Reacher-v5")
    parser.add_argument("--rounds", type=int, default=7, help="fresh interpreters per variant, alternating")
    parser.add_argument("--updates", type=int, default=10)
    add_json_option(parser)
    args = parser.parse_args(argv)

    rows = {name: [] for name in VARIANTS}
    run_child(VARIANTS["shipped"], args.env, 1)  # warm the page cache (imports read ~1 GB of files)
    for r in range(args.rounds):
        for name, variant in VARIANTS.items():
            rows[name].append(run_child(variant, args.env, args.updates))
        print(f"round {r + 1}/{args.rounds}: " + ", ".join(f"{n} {rows[n][-1]['cpu_s']:.2f} CPU s" for n in VARIANTS))
    if any(row["dynamo_loaded"] for row in rows["shipped"]):
        raise SystemExit("the shipped variant imported torch._dynamo: lazy_dynamo does not hold here")
    summary = {}
    print(f"\n{'variant':<18}{'CPU s':>8}{'import':>8}{'build':>8}{'train+state':>13}   (medians of {args.rounds})")
    for name in VARIANTS:
        med = {k: statistics.median(row[k] for row in rows[name])
               for k in ("cpu_s", "import_s", "build_s", "train_and_state_s")}
        summary[name] = med
        print(f"{name:<18}{med['cpu_s']:>8.2f}{med['import_s']:>8.2f}{med['build_s']:>8.2f}{med['train_and_state_s']:>13.2f}")
    print()
    paired, saved = {}, {}
    for other in (name for name in VARIANTS if name != "shipped"):
        pairs = list(zip(rows["shipped"], rows[other]))
        paired[other] = statistics.median(a["cpu_s"] / b["cpu_s"] for a, b in pairs)
        saved[other] = statistics.median(b["cpu_s"] - a["cpu_s"] for a, b in pairs)
        print(f"shipped / {other}, paired per round: {paired[other]:.3f} (median); "
              f"{saved[other]:.2f} CPU s saved per process")
    write_results(args.json, {"env": args.env, "rounds": args.rounds, "updates": args.updates, "medians": summary,
                              "paired_ratio": paired, "cpu_s_saved": saved, "rows": rows})


if __name__ == "__main__":
    main()
