#!/usr/bin/env python
"""Benchmarks for geofire watch and the Dask executor.

* ``watch_idle_round``: one ``geofire watch --once`` round over an inbox of N already
  processed ``.SAFE`` products (what a cron job costs when nothing new arrived: list, parse
  each product's metadata and manifest, look up the state). Baseline: a bare ``os.walk`` +
  ``stat`` of the same inbox, the least any watcher must do.
* ``run_many_dask``: K AOIs with a CPU-bound stand-in pipeline (smoothing + a COG write per
  AOI) on a 2-worker LocalCluster, against the serial executor. Includes the cluster start.

    python benchmarks/bench_watch.py [--quick]
"""

from __future__ import annotations

import json
import os
import shutil
import site
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))

AOI = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": {
    "type": "Polygon", "coordinates": [[[106.38, 29.83], [106.40, 29.83], [106.40, 29.85], [106.38, 29.85],
                                        [106.38, 29.83]]]}}]}


def _heavy(ctx):
    from scipy import ndimage

    from geofire.grid import write_raster

    grid = ctx.aoi.grid(ctx.settings.resolution_m)
    a = np.random.default_rng(7).random(grid.shape, dtype="float32")
    for s in (2, 4, 8):
        a = ndimage.gaussian_filter(a, s)
    p = ctx.path("rasters/smooth.tif")
    write_raster(p, a, grid)
    return {"smooth": p}


def install_heavy_steps() -> int:
    from geofire.stages.contract import Step
    from geofire.workflow import runner

    runner.ALL_STEPS = [Step("heavy", _heavy, may_produce=("*",))]
    return os.getpid()


def _watch_idle(n: int, tmp: Path) -> dict[str, Any]:
    from test_watch_support import age, load_stand_in, make_safe, stand_in_steps, write_workflow

    from geofire.workflow import runner
    from geofire.workflow.watch import Watcher

    tmp.mkdir(parents=True)
    (tmp / "aoi.geojson").write_text(json.dumps(AOI))
    inbox = tmp / "inbox"
    for day in range(n):
        make_safe(inbox, day=day)
    age(inbox)
    runner.ALL_STEPS = stand_in_steps(tmp / "calls.jsonl")
    wf = write_workflow(tmp / "wf", tmp / "aoi.geojson", inbox=inbox)
    w = Watcher([wf], state_path=tmp / "watch.sqlite", outputs_root=tmp / "out", loader=load_stand_in)
    w.run_once()  # processes all n scenes
    t0 = time.perf_counter()
    r = w.run_once()
    geofire_s = time.perf_counter() - t0
    assert r.runs == [], r
    t0 = time.perf_counter()
    for root, _dirs, files in os.walk(inbox):
        for f in files:
            os.stat(os.path.join(root, f))
    base_s = time.perf_counter() - t0
    return {"name": "watch_idle_round", "size": f"{n} products", "geofire_s": geofire_s,
            "baseline": "os.walk+stat", "baseline_s": base_s, "ratio": base_s / geofire_s,
            "per_product_ms": 1000 * geofire_s / n}


def _run_many(k: int, tmp: Path, res: float) -> dict[str, Any]:
    from distributed import Client

    from geofire.workflow import executors

    wfs = []
    for i in range(k):
        d = tmp / f"wf{i}"
        d.mkdir(parents=True)
        (d / "aoi.geojson").write_text(json.dumps(AOI))
        p = d / f"a{i}.yaml"
        p.write_text(f"name: a{i}\naoi: aoi.geojson\nreference_time: 2022-08-24T06:00:00Z\nresolution_m: {res}\n")
        wfs.append(p)
    install_heavy_steps()
    cwd = os.getcwd()
    try:
        os.chdir(tmp)
        t0 = time.perf_counter()
        serial = executors.run_many(wfs, executor="serial", force=True)
        serial_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        cluster = executors.local_cluster(2)
        with Client(cluster) as client:
            client.run(site.addsitedir, str(HERE))
            client.run(site.addsitedir, str(HERE.parent / "tests"))
            import bench_watch

            client.run(bench_watch.install_heavy_steps)
            start_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            dask = executors.run_many(wfs, executor="dask", client=client, force=True)
            warm_s = time.perf_counter() - t1
        cluster.close()
        dask_s = time.perf_counter() - t0
    finally:
        os.chdir(cwd)
    assert all(s.ok for s in serial + dask), [s.error for s in serial + dask if not s.ok]
    return {"name": "run_many_dask", "size": f"{k} AOIs, 2 workers", "geofire_s": dask_s,
            "baseline": "serial executor", "baseline_s": serial_s, "ratio": serial_s / dask_s,
            "cluster_start_s": start_s, "dask_tasks_s": warm_s, "cores": os.cpu_count()}


def cases(quick: bool) -> list[dict[str, Any]]:
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench-watch-"))
    try:
        rows.append(_watch_idle(10 if quick else 100, tmp / "idle"))
        rows.append(_run_many(4 if quick else 8, tmp / "many", 2.0 if quick else 1.0))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rows


if __name__ == "__main__":
    import bench_watch  # so Dask workers import the steps by module name, not from __main__

    for row in bench_watch.cases("--quick" in sys.argv):
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
