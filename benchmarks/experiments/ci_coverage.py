"""Coverage of the final-performance intervals at the seed counts SALAS runs (5, 10, 20).

SPEC section 9: an interval says what it is. This draws many synthetic "seed sets" from
distributions shaped like RL final returns (normal; skewed, a lognormal tail of bad seeds;
bimodal, 20% of seeds failing) and counts how often each 90% interval covers the true median
or mean. It prints the coverage and the median width of each method, so the report's choice
(salas_ray.analysis.stats.median_ci and mean_ci) rests on a measurement, not a habit.

    python -m benchmarks.experiments.ci_coverage --reps 1000 [--json ci_coverage.json]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from scipy import stats as st

from benchmarks.common import add_json_option, write_results
from salas_ray.analysis.stats import bootstrap_ci, mean_ci, median_ci

DISTRIBUTIONS = {
    "normal": (lambda rng, n: rng.normal(0.0, 1.0, n), 0.0, 0.0),
    "skewed": (lambda rng, n: -rng.lognormal(0.0, 1.0, n), -1.0, -float(np.exp(0.5))),
    "bimodal": (lambda rng, n: np.where(rng.random(n) < 0.2, rng.normal(-10, 1, n), rng.normal(0, 1, n)),
                None, -2.0),
}


def _bimodal_median() -> float:
    # the 0.5 quantile of 0.2 N(-10, 1) + 0.8 N(0, 1), solved numerically
    from scipy.optimize import brentq

    cdf = lambda x: 0.2 * st.norm.cdf(x, -10, 1) + 0.8 * st.norm.cdf(x, 0, 1) - 0.5  # noqa: E731
    return brentq(cdf, -5, 5)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=1000)
    parser.add_argument("--boot", type=int, default=2000)
    parser.add_argument("--ns", type=int, nargs="+", default=[5, 10, 20])
    add_json_option(parser)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(0)
    rows = []
    for name, (draw, true_median, true_mean) in DISTRIBUTIONS.items():
        true_median = _bimodal_median() if true_median is None else true_median
        for n in args.ns:
            methods = {
                "median, BCa bootstrap": lambda x: bootstrap_ci(x, "median", 0.9, args.boot, rng, "BCa")[1:],
                "median, percentile bootstrap": lambda x: bootstrap_ci(x, "median", 0.9, args.boot, rng,
                                                                       "percentile")[1:],
                "median, order statistics": lambda x: median_ci(x, 0.9)[1:3],
                "mean, BCa bootstrap": lambda x: bootstrap_ci(x, "mean", 0.9, args.boot, rng, "BCa")[1:],
                "mean, Student t": lambda x: mean_ci(x, 0.9)[1:],
            }
            for method, ci in methods.items():
                truth = true_median if method.startswith("median") else true_mean
                hits, widths = 0, []
                for _ in range(args.reps):
                    lo, hi = ci(draw(rng, n))
                    hits += lo <= truth <= hi
                    widths.append(hi - lo)
                rows.append({"distribution": name, "n": n, "method": method, "coverage": hits / args.reps,
                             "median_width": float(np.median(widths))})
                print(f"{name:8s} n={n:<3d} {method:30s} coverage {hits / args.reps:6.1%}   "
                      f"median width {np.median(widths):7.3f}", flush=True)
    write_results(args.json, rows)


if __name__ == "__main__":
    main()
