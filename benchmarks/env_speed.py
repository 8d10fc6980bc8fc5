"""Env steps/s next to the bare ``mujoco.mj_step`` loop on the same model.

For each env and physics mode, in one process, interleaved A B A' B ... for ``--repeats``
rounds:

* A ``env``:  ``env.step(a)`` through the env class (``env.unwrapped``), with
  ``env.reset()`` whenever the episode ends (``max_episode_steps`` of the gym spec, or
  termination), so target-mode resets (physics draws, ``mj_setConst``) are included.
* A' ``made``: the same through ``gym.make``'s wrappers (TimeLimit, OrderEnforcing,
  PassiveEnvChecker), as RLlib's env runner sees it.
* B ``bare``: ``data.ctrl[:] = a; mujoco.mj_step(model, data, frame_skip)`` on the env's own
  model and data, calling the same ``env.reset()`` at the same steps as the A run did (same
  seed, same actions: the bare loop replays A's trajectory, so both simulate the same
  states, contacts and physics draws; only the env's per-step Python work differs).

Actions are uniform in [-1, 1], generated before timing. Prints the median steps/s of each,
the ratio env/bare (median over the A/B pairs of a round, robust to drift of a noisy machine)
and the overhead ``1 - ratio``.

    python benchmarks/env_speed.py [--steps 1000] [--repeats 15] [--envs ID ...]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import salas_ray.envs  # noqa: F401  (registers the envs)

ENVS = ("salas/ReacherTracker20-v3", "salas/ReacherTracker4-v3", "salas/Swimmer20-v3",
        "salas/Ant-v5")
MODES = ("source", "target")


def _time_env(env, actions, episode_len, resets):
    """Step ``env``; record in ``resets`` (one bool per step) where it reset."""
    env.reset(seed=0)
    resets.clear()
    n = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        n += 1
        done = term or trunc or n % episode_len == 0
        if done:
            env.reset()
        resets.append(done)
    return len(actions) / (time.perf_counter() - t0)


def _time_bare(env, actions, resets):
    """The same mj_step calls on ``env``'s model and data, resetting where ``resets`` says."""
    model, data, frame_skip = env.model, env.data, env.frame_skip
    env.reset(seed=0)
    ctrl = data.ctrl
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for a, done in zip(actions, resets):
        ctrl[:] = a
        step(model, data, frame_skip)
        if done:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def bench(env_id, mode, steps, repeats, seed=0):
    made = gym.make(env_id, physics=mode)
    raw = gym.make(env_id, physics=mode).unwrapped
    episode_len = made.spec.max_episode_steps or 1000
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps,) + made.action_space.shape).astype(np.float32)
    resets: list[bool] = []
    _time_env(raw, actions[:200], episode_len, resets)  # warm-up
    _time_bare(raw, actions[:200], resets)
    sps = {"env": [], "made": [], "bare": []}
    ratio = {"env": [], "made": []}
    for _ in range(repeats):
        for kind, env in (("env", raw), ("made", made)):
            a = _time_env(env, actions, episode_len, resets)
            b = _time_bare(raw, actions, resets)
            sps[kind].append(a)
            sps["bare"].append(b)
            ratio[kind].append(a / b)
    out = {k: statistics.median(v) for k, v in sps.items()}
    out.update({f"ratio_{k}": statistics.median(v) for k, v in ratio.items()})
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="env steps per timed block")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--envs", nargs="*", default=list(ENVS))
    args = p.parse_args(argv)
    print(f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}; {args.steps} steps x "
          f"{args.repeats} repeats, medians (steps/s)")
    hdr = (f"{'env':27s} {'mode':7s} {'env':>8s} {'gym.make':>9s} {'bare':>8s} "
           f"{'ratio':>6s} {'overhead':>8s} {'ovh(make)':>9s}")
    print(hdr)
    print("-" * len(hdr))
    for env_id in args.envs:
        for mode in MODES:
            r = bench(env_id, mode, args.steps, args.repeats)
            print(f"{env_id:27s} {mode:7s} {r['env']:8.0f} {r['made']:9.0f} {r['bare']:8.0f} "
                  f"{r['ratio_env']:6.3f} {1 - r['ratio_env']:8.1%} "
                  f"{1 - r['ratio_made']:9.1%}", flush=True)


if __name__ == "__main__":
    main()
