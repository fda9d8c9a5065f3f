#!/usr/bin/env python
"""Mosaic of two tiles of one pass (one in the neighbouring UTM zone) against reading the uncut
scene onto the same grid, in the same run.

A smooth synthetic 4-band scene of ``size`` x ``size`` pixels at 20 m in UTM 10N is written
whole and as two tiles overlapping by a fifth of its width; the eastern tile is warped into
UTM 9N. ``geofire_s``: :func:`geofire.sentinel2.mosaic.mosaic_tiles` of the two tiles;
``baseline_s``: :func:`geofire.sentinel2.ingest.ingest` of the uncut scene. ratio =
baseline_s / geofire_s (below 1: the mosaic costs more, by the warp of the second tile, the
staging and the per-pixel pick).

    python benchmarks/bench_mosaic.py [--quick] [--size N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

QUICK_SIZE, FULL_SIZE = 1024, 4096
BANDS = ("B04", "B08", "B11", "B12")


def _folder(folder: Path, data: np.ndarray, transform: Any, crs: str) -> Path:
    import rasterio

    folder.mkdir(parents=True)
    for name, band in zip(BANDS, data, strict=True):
        with rasterio.open(folder / f"{name}.tif", "w", driver="GTiff", width=band.shape[1], height=band.shape[0],
                           count=1, dtype="float32", crs=crs, transform=transform, nodata=0, tiled=True,
                           blockxsize=256, blockysize=256, compress="deflate") as ds:
            ds.write(band, 1)
    return folder


def _scene(tmp: Path, size: int) -> tuple[Path, Path, Path]:
    from rasterio.transform import Affine
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:size, 0:size] / size
    base = (1500 + 800 * np.sin(6 * xx) * np.cos(5 * yy)).astype("float32")
    data = np.stack([base * (1 + 0.1 * k) + rng.normal(0, 20, base.shape).astype("float32")
                     for k in range(len(BANDS))])
    t = Affine(20, 0, 400000, 0, -20, 6500000)
    crs = "EPSG:32610"
    whole = _folder(tmp / "S2_20230514_whole", data, t, crs)
    cut_a, cut_b = int(size * 0.6), int(size * 0.4)
    a = _folder(tmp / "tiles" / "S2_20230514_A", np.ascontiguousarray(data[:, :, :cut_a]), t, crs)
    part = np.ascontiguousarray(data[:, :, cut_b:])
    tp = t * Affine.translation(cut_b, 0)
    h, w = part.shape[1:]
    dst_t, dw, dh = calculate_default_transform(crs, "EPSG:32609", w, h, tp.c, tp.f - 20 * h, tp.c + 20 * w, tp.f,
                                                resolution=20)
    out = np.zeros((len(BANDS), dh, dw), dtype="float32")
    reproject(part, out, src_transform=tp, src_crs=crs, dst_transform=dst_t, dst_crs="EPSG:32609",
              resampling=Resampling.bilinear, src_nodata=0, dst_nodata=0, num_threads=2)
    b = _folder(tmp / "tiles" / "S2_20230514_B", out, dst_t, "EPSG:32609")
    return whole, a, b


def bench(size: int) -> list[dict[str, Any]]:
    from geofire.grid import GeoGrid
    from geofire.sentinel2.ingest import ingest
    from geofire.sentinel2.mosaic import MosaicTile, mosaic_tiles
    from geofire.sentinel2.readers import open_source, scene_extents

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        whole, a, b = _scene(tmp, size)
        grid = GeoGrid.from_file(str(whole / "B12.tif"))
        t0 = time.perf_counter()
        ingest(open_source(whole), grid, tmp / "ref.tif", tmp / "ref_m.tif")
        base_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        tiles = [MosaicTile(p.name, open_source(p), scene_extents(p)) for p in (a, b)]
        res = mosaic_tiles(tiles, grid, tmp / "m.tif", tmp / "m_m.tif", tmp / "tile.tif")
        geo_s = time.perf_counter() - t0
    return [{"name": "mosaic_two_tiles_two_zones", "size": f"{size}x{size} px x {len(BANDS)} bands",
             "geofire_s": round(geo_s, 3), "baseline": "ingest of the uncut scene", "baseline_s": round(base_s, 3),
             "ratio": round(base_s / geo_s, 3), "note": f"taken {res.taken}"}]


def cases(quick: bool) -> list[dict[str, Any]]:
    return bench(QUICK_SIZE if quick else FULL_SIZE)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_SIZE} px instead of {FULL_SIZE} px")
    ap.add_argument("--size", type=int, help="scene size in pixels")
    args = ap.parse_args()
    for r in bench(args.size or (QUICK_SIZE if args.quick else FULL_SIZE)):
        print("  ".join(f"{k}={v}" for k, v in r.items()))
    sys.exit(0)
