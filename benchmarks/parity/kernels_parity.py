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
import statistics
import sys

from benchmarks.common import write_results
from benchmarks.parity.precision_parity import EVAL_EPISODES, SETTINGS, run
from benchmarks.parity.side_by_side import seed_runs_main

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
    print(f"{'env':<26}{'generic median':>15}{'mkl median':>12}{'gap':>9}{'generic range':>15}"
          f"{'wall generic/mkl':>18}   per seed generic / mkl")
    summary = {}
    for env_id in args.envs:
        get = lambda v, k="final_return": [r[k] for r in rows if r["env"] == env_id and r["kernels"] == v]  # noqa: E731
        generic, mkl = get("generic"), get("mkl")
        wall = statistics.median(get("generic", "wall_s")) / statistics.median(get("mkl", "wall_s"))
        gap = statistics.median(mkl) - statistics.median(generic)
        print(f"{env_id:<26}{statistics.median(generic):>15.1f}{statistics.median(mkl):>12.1f}{gap:>9.1f}"
              f"{max(generic) - min(generic):>15.1f}{wall:>18.2f}   "
              f"{[round(x, 1) for x in generic]} / {[round(x, 1) for x in mkl]}")
        summary[env_id] = {"generic_median": statistics.median(generic), "mkl_median": statistics.median(mkl),
                           "gap": gap, "generic_range": max(generic) - min(generic), "wall_generic_over_mkl": wall,
                           "same_bits": generic == mkl}
    write_results(args.json, {"settings": {e: SETTINGS[e] for e in args.envs}, "eval_episodes": EVAL_EPISODES,
                              "seeds": args.seeds, "cpu_vendor": mkl_kernels.cpu_vendor(),
                              "kernels_differ_here": mkl_kernels.needed(), "envs": summary, "runs": rows})


if __name__ == "__main__":
    main()
