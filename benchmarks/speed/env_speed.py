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
the ratio env/bare (median over the A/B pairs of a round, robust to drift of a noisy machine;
benchmarks/harness.py) and the overhead ``1 - ratio``; ``--json PATH`` writes them too.

    python -m benchmarks.speed.env_speed [--steps 1000] [--repeats 15] [--envs ID ...] [--json PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import salas_ray.envs  # noqa: F401  (registers the envs)
from benchmarks.common import add_json_option, write_results
from benchmarks.harness import Timed, alternate

ENVS = ("salas/ReacherTracker20-v3", "salas/ReacherTracker4-v3", "salas/Swimmer20-v3",
        "salas/Ant-v5")
MODES = ("source", "target")


def _env_steps(env, actions, episode_len, resets):
    """A variant stepping ``env`` through ``actions[:n]``; it records in ``resets`` (one bool per
    step) where it reset."""

    def run(n):
        env.reset(seed=0)
        resets.clear()
        k = 0
        t0 = time.perf_counter()
        for a in actions[:n]:
            _, _, term, trunc, _ = env.step(a)
            k += 1
            done = term or trunc or k % episode_len == 0
            if done:
                env.reset()
            resets.append(done)
        return Timed(k, time.perf_counter() - t0)

    return run


def _bare_steps(env, actions, resets):
    """A variant making the same mj_step calls on ``env``'s model and data, resetting where
    ``resets`` says (as the variant before it recorded)."""
    model, data, frame_skip = env.model, env.data, env.frame_skip

    def run(n):
        env.reset(seed=0)
        ctrl = data.ctrl
        step = mujoco.mj_step
        t0 = time.perf_counter()
        for a, done in zip(actions[:n], resets):
            ctrl[:] = a
            step(model, data, frame_skip)
            if done:
                env.reset()
        return Timed(min(n, len(resets)), time.perf_counter() - t0)

    return run


def bench(env_id, mode, steps, repeats, seed=0):
    made = gym.make(env_id, physics=mode)
    raw = gym.make(env_id, physics=mode).unwrapped
    episode_len = made.spec.max_episode_steps or 1000
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps,) + made.action_space.shape).astype(np.float32)
    resets: list[bool] = []
    bare = _bare_steps(raw, actions, resets)
    # Per round: env, bare (replaying env's resets), made, bare (replaying made's).
    timings = alternate({"env": _env_steps(raw, actions, episode_len, resets), "bare after env": bare,
                         "made": _env_steps(made, actions, episode_len, resets), "bare after made": bare},
                        chunk=steps, rounds=repeats, warmup=200)
    out = {k: timings.median(k) for k in ("env", "made")}
    out["bare"] = statistics.median(timings.rates["bare after env"] + timings.rates["bare after made"])
    out.update({f"ratio_{k}": timings.paired(k, f"bare after {k}") for k in ("env", "made")})
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="env steps per timed block")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--envs", nargs="*", default=list(ENVS))
    add_json_option(p)
    args = p.parse_args(argv)
    print(f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}; {args.steps} steps x "
          f"{args.repeats} repeats, medians (steps/s)")
    hdr = (f"{'env':27s} {'mode':7s} {'env':>8s} {'gym.make':>9s} {'bare':>8s} "
           f"{'ratio':>6s} {'overhead':>8s} {'ovh(make)':>9s}")
    print(hdr)
    print("-" * len(hdr))
    rows = []
    for env_id in args.envs:
        for mode in MODES:
            r = bench(env_id, mode, args.steps, args.repeats)
            rows.append({"env_id": env_id, "mode": mode, "steps_per_s": {k: r[k] for k in ("env", "made", "bare")},
                         "ratio_env": r["ratio_env"], "ratio_made": r["ratio_made"]})
            print(f"{env_id:27s} {mode:7s} {r['env']:8.0f} {r['made']:9.0f} {r['bare']:8.0f} "
                  f"{r['ratio_env']:6.3f} {1 - r['ratio_env']:8.1%} "
                  f"{1 - r['ratio_made']:9.1%}", flush=True)
    write_results(args.json, {"mujoco": mujoco.__version__, "gymnasium": gym.__version__, "steps": args.steps,
                              "repeats": args.repeats, "rows": rows})


if __name__ == "__main__":
    main()
