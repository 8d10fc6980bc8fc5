"""Learning parity of `resources.mkl_kernels`: MKL's generic kernels vs its kernels for the CPU.

On a CPU that is not Intel's, torch's MKL runs generic kernels unless the switch's preload
answers its vendor check (salas_ray.mkl_kernels). The two round differently, so the same seed
learns a different agent; whether the switch could be a default depends on the final returns
staying within seed noise. Both run the same env, budget and seeds (`precision_parity`'s
settings, fp32), as two parallel processes (one core each, 1 torch thread); the "mkl" worker
re-executes itself with the preload. The table prints per-seed returns, medians and the gap next
to the spread of the generic kernels over seeds, and the wall time ratio.

    python -m benchmarks.parity.kernels_parity                        # 3 seeds, both envs
    python -m benchmarks.parity.kernels_parity --seeds 0 1 2 3 4 --envs salas/ReacherTracker4-v3
"""

from __future__ import annotations

import os
import sys

from benchmarks.common import write_results
from benchmarks.parity.precision_parity import EVAL_EPISODES, SETTINGS, run
from benchmarks.parity.side_by_side import compare_pair, seed_runs_main

VARIANTS = ("generic", "mkl")


def _with_kernels(variant: str, env_id: str, seed: int):
    from salas_ray import mkl_kernels

    if (variant == "mkl") != mkl_kernels.active():
        raise RuntimeError(f"the {variant} worker runs with the preload {'off' if variant == 'mkl' else 'on'}")
    return {**run(env_id, seed, "fp32"), "kernels": variant}


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--worker" in argv and argv[argv.index("--worker") + 1] == "mkl":
        from salas_ray import mkl_kernels

        if not mkl_kernels.active():  # MKL reads the answer once, at start: start again with it
            env = mkl_kernels.with_preload(dict(os.environ), mkl_kernels.library())
            os.execve(sys.executable, [sys.executable, "-m", __spec__.name, *argv], env)
    parsed = seed_runs_main(__spec__.name, __doc__, VARIANTS, SETTINGS, _with_kernels, ray_for=VARIANTS, argv=argv)
    if parsed is None:
        return
    args, rows = parsed
    from salas_ray import mkl_kernels

    print(f"CPU vendor {mkl_kernels.cpu_vendor()}; MKL picks generic kernels without the preload: "
          f"{mkl_kernels.needed()}")
    print(f"\nfinal deterministic return ({EVAL_EPISODES} episodes), seeds {args.seeds}")
    summary = compare_pair(rows, args.envs, "kernels", "generic", "mkl")
    write_results(args.json, {"settings": {e: SETTINGS[e] for e in args.envs}, "eval_episodes": EVAL_EPISODES,
                              "seeds": args.seeds, "cpu_vendor": mkl_kernels.cpu_vendor(),
                              "kernels_differ_here": mkl_kernels.needed(), "envs": summary, "runs": rows})


if __name__ == "__main__":
    main()
