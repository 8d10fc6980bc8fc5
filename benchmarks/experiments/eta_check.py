"""Does `salas status`'s ETA hold? The smoke pipeline run for real, its ETA sampled halfway.

Runs `salas run tune_configs/smoke.yaml` into a temporary folder as a subprocess, reads the folder
every `--poll` seconds with the same code as `salas status` (salas_ray.pipeline.progress), and at
the first reading where the training env steps done reach `--at` (default half) of the planned
ones, keeps the predicted end (that moment + the ETA). Once the run ends it prints the predicted
and the actual end and the ratio of the predicted remaining time to the actual (1.0: exact;
issue 30's goal: within about 30%). The run competes with whatever else the machine runs.

    python -m benchmarks.experiments.eta_check [--config smoke.yaml] [--json eta_check.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from benchmarks.common import REPO, add_json_option, tune_config, write_results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="smoke.yaml", help="a config in tune_configs/ (default smoke.yaml)")
    parser.add_argument("--at", type=float, default=0.5, help="sample the ETA at this fraction of the env steps")
    parser.add_argument("--poll", type=float, default=2.0, help="seconds between two readings of the folder")
    parser.add_argument("--keep", default=None, metavar="DIR", help="run into DIR (kept) instead of a temp folder")
    add_json_option(parser)
    args = parser.parse_args(argv)

    from salas_ray import layout
    from salas_ray.pipeline.plan import stage_costs
    from salas_ray.pipeline.progress import duration, progress
    from salas_ray.pipeline.reuse import source_config

    storage = args.keep or tempfile.mkdtemp(prefix="salas_eta_")
    name = os.path.splitext(os.path.basename(args.config))[0]
    root = os.path.join(storage, name)
    salas = os.path.join(os.path.dirname(sys.executable), "salas")
    log_path = os.path.join(storage, "run.log")
    start = time.time()
    with open(log_path, "w") as log:
        proc = subprocess.Popen([salas, "run", tune_config(args.config), "--storage-path", storage, "--name", name],
                                cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    exp = costs = sample = None
    readings = []
    while proc.poll() is None:
        time.sleep(args.poll)
        if not os.path.isfile(os.path.join(root, layout.CONFIG)):
            continue
        try:
            if exp is None:
                exp = source_config(root)
                costs = stage_costs(exp)
            p = progress(root, exp, costs=costs)
        except Exception as err:  # noqa: BLE001 - a reading mid-write: the next one
            print(f"reading failed ({err}); next one", file=sys.stderr)
            continue
        planned = sum(r.planned for r in p.stages)
        done = sum(min(r.done_steps, r.planned) if r.state != "done" else r.planned for r in p.stages)
        fraction = done / planned if planned else 0.0
        readings.append({"t": p.now - start, "fraction": fraction, "eta_s": p.eta_s})
        if sample is None and fraction >= args.at and p.eta_s is not None:
            sample = {"t": p.now - start, "fraction": fraction, "eta_s": p.eta_s,
                      "stages": {r.stage: r.state for r in p.stages},
                      "rate": p.rate, "startup_s": p.startup_s}
            print(f"[eta_check] at {duration(sample['t'])} ({fraction:.0%} of {planned:,} env steps): "
                  f"ETA {duration(p.eta_s)}")
    end = time.time() - start
    if proc.returncode != 0:
        print(f"[eta_check] salas run failed (exit {proc.returncode}); see {log_path}", file=sys.stderr)
        return 1
    if sample is None:
        print("[eta_check] the run ended before the ETA could be sampled", file=sys.stderr)
        return 1
    predicted_end = sample["t"] + sample["eta_s"]
    actual_left = end - sample["t"]
    ratio = sample["eta_s"] / actual_left if actual_left > 0 else None
    print(f"[eta_check] sampled at {sample['t']:.0f} s: predicted end {predicted_end:.0f} s, actual end {end:.0f} s; "
          f"remaining predicted {sample['eta_s']:.0f} s vs actual {actual_left:.0f} s: ratio {ratio:.2f}; "
          f"predicted / actual end {predicted_end / end:.2f}")
    write_results(args.json, {"config": args.config, "at": args.at, "sample": sample, "predicted_end_s": predicted_end,
                              "actual_end_s": end, "actual_remaining_s": actual_left, "ratio_remaining": ratio,
                              "ratio_end": predicted_end / end, "readings": readings, "folder": root,
                              "load_average": os.getloadavg()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
