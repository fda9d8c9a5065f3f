#!/usr/bin/env python
"""Demo-scenario generation: wall time and peak memory of ``generate_demo`` (cold), of the
reuse path (warm, stamp check only), and the total size written, against the issue's budget
(under 60 s on one core, under 30 MB on disk).

    python benchmarks/bench_synth.py [--quick]
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from geofire.synth.demo import generate_demo
out = Path(sys.argv[1])
t0 = time.perf_counter(); generate_demo(out); cold = time.perf_counter() - t0
t0 = time.perf_counter(); generate_demo(out); warm = time.perf_counter() - t0
print(json.dumps({"cold": cold, "warm": warm,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def cases(quick: bool) -> list[dict[str, Any]]:
    del quick  # one size: the demo scenario is fixed
    tmp = Path(tempfile.mkdtemp(prefix="bench-synth-"))
    try:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "GDAL_NUM_THREADS": "1"}
        res = subprocess.run([sys.executable, "-c", _CHILD, str(tmp / "demo")], capture_output=True, text=True,
                             env=env, check=True)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        size = sum(p.stat().st_size for p in (tmp / "demo").rglob("*") if p.is_file())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [
        {"name": "generate_demo_cold", "size": f"{size / 1e6:.1f} MB written", "geofire_s": round(r["cold"], 2),
         "baseline": "budget (< 60 s, one core)", "baseline_s": 60.0, "ratio": round(60.0 / r["cold"], 2),
         "peak_rss_mb": round(r["rss_mb"], 1), "size_budget_mb": 30.0},
        {"name": "generate_demo_reuse", "size": "stamp check", "geofire_s": round(r["warm"], 4),
         "baseline": "cold generation", "baseline_s": round(r["cold"], 2),
         "ratio": round(r["cold"] / max(r["warm"], 1e-6), 1)},
    ]


if __name__ == "__main__":
    t = time.perf_counter()
    for row in cases("--quick" in sys.argv):
        print("  ".join(f"{k}={v}" for k, v in row.items()))
    print(f"({time.perf_counter() - t:.1f} s, peak RSS of this process "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)")
