"""Run variants of a benchmark side by side: one process per variant, one core and torch thread each.

`run_variants(script, variants, args)` starts `script --worker VARIANT --out FILE ARGS` for every
variant at once and returns all the rows they wrote; `write_rows(out, rows)` is what a worker
calls after each run (atomically, so a killed run leaves the rows it finished).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from typing import Dict, List, Sequence


def write_rows(out: str, rows: List[Dict]) -> None:
    print(json.dumps(rows[-1]), flush=True)
    with open(out + ".tmp", "w") as f:
        json.dump(rows, f)
    os.replace(out + ".tmp", out)


def run_variants(script: str, variants: Sequence[str], args: Sequence[str]) -> List[Dict]:
    tmp = tempfile.mkdtemp(prefix=os.path.splitext(os.path.basename(script))[0] + "_")
    procs = {}
    for variant in variants:
        out = os.path.join(tmp, f"{variant}.json")
        cmd = [sys.executable, script, "--worker", variant, "--out", out, *args]
        procs[variant] = (subprocess.Popen(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}), out)
    for variant, (proc, _) in procs.items():
        if proc.wait() != 0:
            sys.exit(f"{variant} runs failed (exit {proc.returncode})")
    return [row for _, out in procs.values() for row in json.load(open(out))]
