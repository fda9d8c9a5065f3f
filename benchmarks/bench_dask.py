"""Road inference fanned out on a real Dask cluster: serial vs 1 and 2 worker processes.

The ortho is the SpaceNet Vegas tile (real roads, RGB), mirrored out to 4544 x 4544 px
(``--quick``: 3648 x 1408), segmented with the bundled model, tile 512, overlap 64, batch 4:
10 x 10 tiles in 10 strips (quick: 8 strips of 3). The cluster is ``dask scheduler`` + ``dask
worker`` processes (:func:`geofire.testing.dask_cluster.dask_cluster`), one thread each.

Cases ``roads_dask_1w`` and ``roads_dask_2w``: ``geofire_s`` is a warm run (the workers have
loaded the model once), the baseline the serial run with torch's default thread count. Extras:
``serial_1t_s`` (serial with one torch thread: what each worker runs, and the run the fan-out
reproduces byte for byte), ``speedup_vs_1t`` and ``per_worker`` (= speedup / workers),
``overhead_ms_per_tile`` ((1-worker run - serial 1-thread run) / tiles: shipping, scheduling,
the client's wait), ``cold_s`` (first run: workers import torch and load the model),
``start_s`` (cluster start), ``strip_task_s`` (mean compute time of one strip task on a
worker, from Dask's task stream), ``busy`` (workers' compute time / (workers x wall time)),
``serial_part_s`` (wall time - compute time / workers: what does not shrink with more
workers -- the client's model load, stretch sample, last blend and COG copy, and the waits),
``same_bytes`` (probability and mask rasters equal the serial 1-thread run's).
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import best_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
VEGAS = ROOT / "tests" / "data" / "roads" / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"
TILE, OVERLAP = 512, 64


def _ortho(path: Path, height: int, width: int) -> Path:
    """The Vegas tile's RGB bands, mirrored out to ``height`` x ``width`` (tiled GeoTIFF)."""
    import rasterio

    with rasterio.open(VEGAS) as ds:
        rgb = ds.read([1, 2, 3])
        prof = ds.profile
    reps = (-(-height // rgb.shape[1]), -(-width // rgb.shape[2]))
    tiles = [[rgb[:, ::(-1) ** i, ::(-1) ** j] for j in range(reps[1])] for i in range(reps[0])]
    img = np.concatenate([np.concatenate(row, axis=2) for row in tiles], axis=1)[:, :height, :width]
    prof.update(count=3, height=height, width=width, tiled=True, blockxsize=512, blockysize=512,
                compress="deflate", interleave="pixel")
    with rasterio.open(path, "w", **prof) as out:
        out.write(np.ascontiguousarray(img))
    return path


def _sha(paths: dict) -> str:
    h = hashlib.sha256()
    for k in ("road_probability", "road_mask"):
        h.update(Path(paths[k]).read_bytes())
    return h.hexdigest()


def cases(quick: bool) -> list[dict]:
    import torch
    from distributed import Client, get_task_stream

    from geofire.roads.infer import _starts
    from geofire.roads.pipeline import segment_ortho
    from geofire.testing.dask_cluster import dask_cluster
    from geofire.workflow.executors import WorkerSettings

    height, width = (3648, 1408) if quick else (4544, 4544)
    n_strips = len(_starts(height, TILE, TILE - OVERLAP))
    n_tiles = n_strips * len(_starts(width, TILE, TILE - OVERLAP))
    default_threads = torch.get_num_threads()
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        ortho = _ortho(tmp / "ortho.tif", height, width)
        opts = {"model": "bundled", "device": "cpu", "tile": TILE, "overlap": OVERLAP, "batch_size": 4}
        out: dict[str, dict] = {}

        def run(tag: str, **kw) -> None:
            out[tag] = segment_ortho(ortho, tmp / tag / "p.tif", tmp / tag / "m.tif", **opts, **kw)

        try:
            serial = best_of(lambda: run("serial", threads=default_threads, fan_out=False))
            serial_1t = best_of(lambda: run("serial_1t", threads=1, fan_out=False))
        finally:
            torch.set_num_threads(default_threads)
        reference = _sha(out["serial_1t"])
        one_worker = None
        for n in (1, 2):
            t0 = time.perf_counter()
            with dask_cluster(tmp / f"cluster{n}", n, env=WorkerSettings().env()) as cluster:
                start = time.perf_counter() - t0
                with Client(cluster.address, timeout=60) as client:
                    cold = best_of(lambda c=client: run("dask", fan_out=c))
                    with get_task_stream(client) as stream:
                        warm = best_of(lambda c=client: run("dask", fan_out=c))
            compute = [ss["stop"] - ss["start"] for t in stream.data for ss in t["startstops"]
                       if ss["action"] == "compute"]
            one_worker = one_worker or warm
            rows.append({
                "name": f"roads_dask_{n}w", "size": f"{height}x{width}", "geofire_s": warm,
                "baseline": f"serial, {default_threads} torch threads", "baseline_s": serial,
                "ratio": serial / warm, "serial_1t_s": serial_1t, "speedup_vs_1t": serial_1t / warm,
                "per_worker": serial_1t / warm / n, "strips": n_strips, "tiles": n_tiles,
                "overhead_ms_per_tile": 1000 * (one_worker - serial_1t) / n_tiles,
                "strip_task_s": float(np.mean(compute)), "busy": sum(compute) / (n * warm),
                "serial_part_s": warm - sum(compute) / n,
                "cold_s": cold, "start_s": start, "same_bytes": _sha(out["dask"]) == reference,
            })
    return rows


if __name__ == "__main__":  # the runner's table for this module alone: bench_dask.py [--quick]
    from run import main

    raise SystemExit(main(["--only", "dask", *sys.argv[1:]]))
