"""Road benchmarks: D-LinkNet CPU inference throughput and mask -> graph time.

Cases (``--quick``: smaller images):

* ``dlinknet34_infer`` / ``dlinknet34_infer_tta`` / ``lite_infer``: tiled, blended inference
  (tile 512, overlap 64, batch 4) of a random 3-band ortho, megapixels per second in
  ``mp_per_s``; baseline: one untiled forward pass over the same image (the reference
  ``test.py`` way, memory-bound on big orthos), or for TTA the same run without TTA;
* ``lite_vs_torch`` / ``dlinknet34_vs_torch``: the same tiled inference on 2 torch threads
  against plain torch over the same tiles (a loop of ``model(batch)`` under
  ``torch.inference_mode()``, tiles cut and normalised beforehand: the framework's limit);
  ``overhead`` = geofire time / plain time (1.0: geofire adds nothing);
* ``ortho_infer_rss``: :func:`predict_raster` with the bundled model on a synthetic 3-band
  tiled, deflated GeoTIFF 8000 (quick) or 20000 (full) pixels wide, at two heights (a
  tenth and three tenths of the width: the bundled model runs at ~0.5 MPix/s on 2 loaded
  cores, a square 20000^2 ortho would take a quarter of an hour), each in a fresh process:
  peak RSS in MB, the same at both heights when memory does not grow with the ortho's
  height;
* ``road_graph_rss``: the road-graph step's mask -> graph (:func:`mask_file_to_graph`: the
  mask read, skeletonised and traced in strips of rows) on a road-grid mask GeoTIFF, 2000 x 8000
  and 8000^2 (and 20000^2 full), each in a fresh process: peak RSS in MB (``VmHWM``) and time;
  at 8000^2 against the whole-image way it replaced (the mask read whole, skeletonised and
  traced at once) on the same file, interleaved, best of 2, and whether both built the same
  graph (``same_graph``).
  ``--graph-memory`` runs only these;
* ``mask_to_graph``: a road-grid mask (8192^2 px full, 2048^2 quick) -> cleaned graph, vs
  scikit-image ``skeletonize`` alone (a lower bound: thinning is the first step).

Except where a case says 2 threads, torch uses the threads torch chooses (set
``OMP_NUM_THREADS`` to pin).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from _timing import best_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _infer_cases(quick: bool) -> list[dict]:
    import torch

    from geofire.roads.infer import TorchPredictor, predict_array
    from geofire.roads.networks import build_model

    rows = []
    side = 512 if quick else 1024
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (3, side, side)).astype(np.float32)
    mp = side * side / 1e6
    for arch, name in (("dlinknet34", "dlinknet34_infer"), ("dlinknet18_lite", "lite_infer")):
        model = build_model(arch).eval()
        pred = TorchPredictor(model, batch_size=4)
        g = best_of(lambda p=pred: predict_array(img, p, tile=512, overlap=64), repeat=2)

        def whole(m=model) -> None:
            with torch.inference_mode():
                x = torch.from_numpy(img[None]) / 255 * 3.2 - 1.6
                torch.sigmoid(m(x))

        b = best_of(whole, repeat=2)
        rows.append({"name": name, "size": f"{side}x{side}", "geofire_s": g, "baseline": "untiled forward",
                     "baseline_s": b, "ratio": b / g, "mp_per_s": mp / g, "threads": torch.get_num_threads()})
        if arch == "dlinknet34":
            pt = TorchPredictor(model, batch_size=4, tta=True)
            small = img[:, :512, :512] if not quick else img[:, :256, :256]
            mps = small.shape[1] * small.shape[2] / 1e6
            gt = best_of(lambda s=small, p=pt: predict_array(s, p, tile=256, overlap=32))
            gn = best_of(lambda s=small, p=pred: predict_array(s, p, tile=256, overlap=32))
            rows.append({"name": "dlinknet34_infer_tta", "size": f"{small.shape[1]}x{small.shape[2]}",
                         "geofire_s": gt, "baseline": "same without TTA", "baseline_s": gn, "ratio": gn / gt,
                         "mp_per_s": mps / gt, "threads": torch.get_num_threads()})
    return rows


def _torch_limit_cases(quick: bool) -> list[dict]:
    """geofire's tiled inference against plain torch over the same tiles, 2 threads."""
    import torch

    from geofire.roads.checkpoints import load_model
    from geofire.roads.infer import TorchPredictor, _pad_tile, _tiling, predict_array
    from geofire.roads.networks import build_model

    tile, overlap, batch = 512, 64, 4
    # a whole number of strides; each strip (a row of tiles, geofire's unit of batching) holds
    # whole batches, as on a real ortho's width: a strip of 2 tiles runs 2 batches of 2, which
    # cost the bundled model 1.7x one batch of 4
    hgt, side = ((tile - overlap) * k + overlap for k in ((2, 4) if quick else (4, 8)))
    rng = np.random.default_rng(1)
    img = rng.uniform(0, 255, (3, hgt, side)).astype(np.float32)
    rows0, cols0, _ = _tiling((hgt, side), tile, overlap)
    tiles = [_pad_tile(img[:, r0:r0 + tile, c0:c0 + tile], tile) for r0 in rows0 for c0 in cols0]
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    rows = []
    try:
        for name, model in (("lite_vs_torch", load_model("bundled")),
                            ("dlinknet34_vs_torch", build_model("dlinknet34").eval())):  # random weights
            pred = TorchPredictor(model, batch_size=batch)
            # normalised up front, like geofire's predictor does, so only the forward passes are timed
            xs = [torch.from_numpy(np.stack(tiles[i:i + batch])) / 255.0 * 3.2 - 1.6
                  for i in range(0, len(tiles), batch)]

            def plain(m: torch.nn.Module = model, xs: list = xs) -> None:
                with torch.inference_mode():
                    for x in xs:
                        torch.sigmoid(m(x))

            plain()  # warm-up (first-call allocations)
            # interleaved, best of each: the machine's load moves both alike
            b = g = float("inf")
            for _ in range(3 if name.startswith("lite") else 2):
                b = min(b, best_of(plain))
                g = min(g, best_of(lambda p=pred: predict_array(img, p, tile=tile, overlap=overlap)))
            mp = hgt * side / 1e6
            rows.append({"name": name, "size": f"{hgt}x{side} ({len(tiles)} tiles of {tile})", "geofire_s": g,
                         "baseline": "plain torch, same tiles", "baseline_s": b, "ratio": b / g,
                         "overhead": g / b, "mp_per_s": mp / g, "plain_mp_per_s": mp / b, "threads": 2})
    finally:
        torch.set_num_threads(threads)
    return rows


def _write_ortho(path: Path, height: int, width: int) -> None:
    """A synthetic 3-band uint8 ortho, tiled and deflated, written strip by strip."""
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    rng = np.random.default_rng(0)
    prof = {"driver": "GTiff", "width": width, "height": height, "count": 3, "dtype": "uint8",
            "crs": "EPSG:32631", "transform": from_origin(500000, 5000000, 0.1, 0.1), "tiled": True,
            "blockxsize": 256, "blockysize": 256, "compress": "deflate", "BIGTIFF": "IF_SAFER"}
    x = np.arange(width)
    with rasterio.open(path, "w", **prof) as ds:
        for r0 in range(0, height, 1024):
            n = min(1024, height - r0)
            y = np.arange(r0, r0 + n)[:, None]
            base = (96 + 64 * np.sin(x / 97.0) * np.cos(y / 61.0)).astype(np.uint8)
            a = np.stack([base + rng.integers(0, 16, base.shape, dtype=np.uint8) for _ in range(3)])
            ds.write(a, window=Window(0, r0, width, n))


def _hwm_mb() -> float:
    """Peak RSS of this process, MB (``VmHWM``: unlike ``ru_maxrss``, not inherited from the
    parent across ``fork`` + ``exec``)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024


def _child(kind: str, path: str) -> None:
    """Run one memory case in this (fresh) process and print its peak RSS as JSON."""
    import time

    t = time.perf_counter()
    if kind == "infer":
        import torch

        from geofire.roads.checkpoints import load_predictor
        from geofire.roads.infer import predict_raster

        torch.set_num_threads(2)

        pred = load_predictor("bundled", device="cpu")
        base = _hwm_mb()
        t = time.perf_counter()
        out = Path(path).with_name("prob.tif")
        predict_raster(path, pred, out, mask_path=out.with_name("mask.tif"))
    else:
        base = _hwm_mb()
        t = time.perf_counter()
        G = _graph_child(kind, path)
        base = {"base": base, "nodes": G.number_of_nodes(), "edges": G.number_of_edges(), "sig": _graph_sig(G)}
    peak = _hwm_mb()
    print(json.dumps({"peak_mb": peak, "base": base, "s": time.perf_counter() - t}))


def _graph_child(kind: str, path: str) -> Any:
    """The road-graph step's mask -> graph: strip by strip (``graph``, what the step runs) or the
    whole-image way it replaced (``graph_whole``: the mask read whole, skeletonised and traced at
    once)."""
    from geofire.roads.pipeline import mask_on_metric_grid
    from geofire.roads.skeleton import (
        GraphParams,
        _graph_of_trace,
        mask_file_to_graph,
        skeletonize_mask,
        trace_skeleton,
    )

    if kind == "graph":
        return mask_file_to_graph(path, "EPSG:32631")[0]
    m, grid = mask_on_metric_grid(path, "EPSG:32631")
    road = (m > 0) & (m != 255)
    del m
    return _graph_of_trace(*trace_skeleton(skeletonize_mask(road)), grid, GraphParams())


def _graph_sig(G: Any) -> str:
    """Digest of a graph's nodes, edges and geometry (equal graphs, equal digests)."""
    import hashlib

    h = hashlib.sha256()
    for n, d in G.nodes(data=True):
        h.update(f"{n} {d['x']!r} {d['y']!r}".encode())
    for u, v, k, d in G.edges(keys=True, data=True):
        h.update(f"{u} {v} {k} {d['length']!r}".encode())
        h.update(d["geometry"].wkb)
    return h.hexdigest()


def _in_child(kind: str, path: Path) -> dict:
    r = subprocess.run([sys.executable, __file__, "--child", kind, str(path)], capture_output=True, text=True,
                       check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _memory_cases(quick: bool) -> list[dict]:
    side = 8000 if quick else 20000
    rows = []
    with tempfile.TemporaryDirectory() as td:
        runs = {}
        for h in (side // 10, 3 * side // 10):
            p = Path(td) / "ortho.tif"
            _write_ortho(p, h, side)
            runs[h] = _in_child("infer", p)
            for f in Path(td).iterdir():
                f.unlink()
        (hs, small), (hb, big) = sorted(runs.items())
        rows.append({"name": "ortho_infer_rss", "size": f"{hb}x{side}", "geofire_s": big["s"],
                     "baseline": f"same at {hs}x{side}", "baseline_s": small["s"],
                     "ratio": small["s"] / big["s"], "peak_rss_mb": round(big["peak_mb"]),
                     "peak_rss_short_mb": round(small["peak_mb"]), "rss_after_model_load_mb": round(big["base"]),
                     "mp_per_s": hb * side / 1e6 / big["s"], "threads": 2})

    return rows


def _write_mask(path: Path, height: int, width: int) -> None:
    import rasterio
    from rasterio.transform import from_origin

    prof = {"driver": "GTiff", "width": width, "height": height, "count": 1, "dtype": "uint8", "nodata": 255,
            "crs": "EPSG:32631", "transform": from_origin(500000, 5000000, 0.5, 0.5), "tiled": True,
            "compress": "deflate", "BIGTIFF": "IF_SAFER"}
    with rasterio.open(path, "w", **prof) as ds:
        ds.write(road_grid_mask(max(height, width))[:height, :width], 1)


def _graph_memory_cases(quick: bool) -> list[dict]:
    """Peak RSS and time of the road-graph step's mask -> graph, each run in a fresh process."""
    rows = []
    with tempfile.TemporaryDirectory() as td:
        p = Path(td) / "mask.tif"
        _write_mask(p, 300, 300)  # numba compiles (and caches) both tracers before anything is timed
        for kind in ("graph", "graph_whole"):
            _in_child(kind, p)
        runs = {}
        for h, w in [(2000, 8000), (8000, 8000)] + ([] if quick else [(20000, 20000)]):
            _write_mask(p, h, w)
            runs[h, w] = _in_child("graph", p)
            if (h, w) == (8000, 8000):  # the whole-image way, on the same file; interleaved, best of 2
                runs["whole"] = _in_child("graph_whole", p)
                for kind, key in (("graph", (h, w)), ("graph_whole", "whole")):
                    again = _in_child(kind, p)
                    runs[key] = again if again["s"] < runs[key]["s"] else runs[key]
            p.unlink()
        old = runs.pop("whole")
        for (h, w), r in runs.items():
            row = {"name": "road_graph_rss", "size": f"{h}x{w}", "geofire_s": r["s"],
                   "baseline": None, "baseline_s": None, "ratio": None, "peak_rss_mb": round(r["peak_mb"]),
                   "mask_mb": round(h * w / 2**20), "rss_after_imports_mb": round(r["base"]["base"]),
                   "nodes": r["base"]["nodes"], "edges": r["base"]["edges"]}
            if (h, w) == (8000, 8000):
                row.update(baseline="whole-image mask -> graph", baseline_s=old["s"], ratio=old["s"] / r["s"],
                           baseline_peak_rss_mb=round(old["peak_mb"]),
                           same_graph=old["base"]["sig"] == r["base"]["sig"])
            rows.append(row)
    return rows


def road_grid_mask(side: int, spacing: int = 256, width: int = 9, seed: int = 0) -> np.ndarray:
    """A jittered grid of roads with gaps and crossings (uint8 0/1)."""
    import cv2

    rng = np.random.default_rng(seed)
    m = np.zeros((side, side), np.uint8)
    for k in range(spacing // 2, side, spacing):
        pts = np.array([[x, k + rng.integers(-20, 20)] for x in range(0, side + spacing, spacing)], np.int32)
        cv2.polylines(m, [pts], False, 1, width)
        pts = np.array([[k + rng.integers(-20, 20), y] for y in range(0, side + spacing, spacing)], np.int32)
        cv2.polylines(m, [pts], False, 1, width)
    # some occlusions (gaps) and diagonal tracks
    for _ in range(side // 128):
        x, y = rng.integers(0, side, 2)
        m[max(0, y - 6):y + 6, max(0, x - 6):x + 6] = 0
    for _ in range(side // 512):
        a, b = rng.integers(0, side, 2), rng.integers(0, side, 2)
        cv2.line(m, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, 5)
    return m


def _graph_cases(quick: bool) -> list[dict]:
    from skimage.morphology import skeletonize

    from geofire.grid import GeoGrid
    from geofire.roads.skeleton import mask_to_graph

    side = 2048 if quick else 8192
    m = road_grid_mask(side)
    grid = GeoGrid.from_bounds((0, 0, side * 0.5, side * 0.5), 0.5, "EPSG:32631")
    mask_to_graph(m[:256, :256], GeoGrid.from_bounds((0, 0, 128, 128), 0.5, "EPSG:32631"))  # numba warm-up
    out = {}

    def run() -> None:
        out["G"] = mask_to_graph(m, grid)

    g = best_of(run)
    b = best_of(lambda: skeletonize(m > 0))
    G = out["G"]
    return [{"name": "mask_to_graph", "size": f"{side}x{side}", "geofire_s": g, "baseline": "skimage skeletonize only",
             "baseline_s": b, "ratio": b / g, "nodes": G.number_of_nodes(), "edges": G.number_of_edges()}]


def scaling(sides: list[int], figure: Path, sweeps: int = 2) -> list[dict]:
    """Seconds and MPix/s of the bundled model per square image side, geofire's engine against
    plain torch over the same batches of the same tiles (2 threads); writes the log-log figure.

    Plain torch gets each strip's tiles cut, padded and normalised beforehand and batched as the
    engine batches them (per strip, ``batch_size`` at a time), so the gap is the engine's own
    work: cutting, padding, normalising and blending. The sizes are swept ``sweeps`` times, each
    size timed once per sweep with both interleaved, and the best of each kept: on a loaded
    machine a burst of load then spreads over the sizes instead of bending one end of the curve.
    """
    import torch
    from _scaling import loglog_figure

    from geofire.roads.checkpoints import load_model
    from geofire.roads.infer import TorchPredictor, _pad_tile, _tiling, predict_array

    tile, overlap, batch = 512, 64, 4
    model = load_model("bundled")
    pred = TorchPredictor(model, batch_size=batch)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    best = {side: [math.inf, math.inf] for side in sides}  # geofire, plain torch
    n_tiles = {}
    try:
        for sweep in range(sweeps):
            for side in sides:
                img = np.random.default_rng(side).uniform(0, 255, (3, side, side)).astype(np.float32)
                rows0, cols0, _ = _tiling((side, side), tile, overlap)
                n_tiles[side] = len(rows0) * len(cols0)
                xs = []
                for r0 in rows0:
                    strip = [_pad_tile(img[:, r0:r0 + tile, c0:c0 + tile], tile) for c0 in cols0]
                    xs += [torch.from_numpy(np.stack(strip[i:i + batch])) / 255.0 * 3.2 - 1.6
                           for i in range(0, len(strip), batch)]

                def plain(xs: list = xs) -> None:
                    with torch.inference_mode():
                        for x in xs:
                            torch.sigmoid(model(x))

                plain(xs[:1])  # warm-up (first-call allocations at this batch shape)
                b = best_of(plain)
                g = best_of(lambda im=img: predict_array(im, pred, tile=tile, overlap=overlap))
                best[side] = [min(best[side][0], g), min(best[side][1], b)]
                print(json.dumps({"sweep": sweep, "side": side, "geofire_s": round(g, 3), "plain_s": round(b, 3)}),
                      flush=True)
                del xs, img
    finally:
        torch.set_num_threads(threads)
    rows = []
    for side, (g, b) in best.items():
        mp = side * side / 1e6
        rows.append({"side": side, "mpix": round(mp, 3), "tiles": n_tiles[side], "geofire_s": round(g, 3),
                     "plain_s": round(b, 3), "geofire_mp_per_s": round(mp / g, 4), "plain_mp_per_s": round(mp / b, 4),
                     "overhead": round(g / b, 3)})
        print(json.dumps(rows[-1]), flush=True)
    mpix = [side * side / 1e6 for side in sides]
    loglog_figure(figure, {"geofire engine": (mpix, [best[s][0] for s in sides]),
                           "plain torch": (mpix, [best[s][1] for s in sides])}, xlabel="image size (MPix)",
                  title=f"Road inference, bundled model, tiles {tile} overlap {overlap}, batch {batch}, 2 threads, "
                        f"best of {sweeps}")
    return rows


def cases(quick: bool) -> list[dict]:
    return (_torch_limit_cases(quick) + _memory_cases(quick) + _graph_memory_cases(quick) + _infer_cases(quick)
            + _graph_cases(quick))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--graph-memory", action="store_true", help="only the road-graph memory cases")
    ap.add_argument("--child", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    ap.add_argument("--scaling", action="store_true",
                    help="inference seconds vs image size, geofire vs plain torch; writes the figure and stops")
    ap.add_argument("--sizes", type=int, nargs="*", help="image sides for --scaling (default 512 ... 4096)")
    ap.add_argument("--sweeps", type=int, default=2, help="--scaling: sweeps over the sizes, best of each kept")
    ap.add_argument("--figure", type=Path,
                    default=Path(__file__).resolve().parents[1] / "docs" / "img" / "benchmarks" / "road_inference.png")
    args = ap.parse_args(argv)
    if args.child:
        _child(*args.child)
        return 0
    if args.scaling:
        scaling(args.sizes or [512, 1024, 2048, 4096], args.figure, args.sweeps)
        return 0
    for row in (_graph_memory_cases(args.quick) if args.graph_memory else cases(args.quick)):
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
