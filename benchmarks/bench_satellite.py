#!/usr/bin/env python
"""Sentinel-2 ingest + every fire product on a synthetic tile: geofire's block-wise pipeline
vs a naive whole-array numpy pipeline computing the same products.

The scene is a folder of per-band uint16 DN GeoTIFFs at native resolutions (12 L2A bands +
SCL, baseline 05.10 offsets), size x size pixels at 10 m (full tile: 10980), with a burn
scar, fire fronts, a smoke plume and clouds. Both pipelines read it onto the 10 m grid
(bilinear) and produce the stack, masks, indices, four active-fire masks + vote, smoke,
burned area (MMU-cleaned), clusters and polygons.

* geofire: :func:`geofire.fire.onepass.ingest_with_fire_products` (the ingest with the per-pixel
  products computed from its strips, then the whole-scene products; 1024-px blocks, COG outputs;
  quicklooks off in both pipelines);
* naive: every band read whole onto the grid, the same library functions applied to the
  whole arrays, outputs written with ``geofire.grid.write_raster``.

Each pipeline runs in a fresh process; its peak RSS is that process's ``ru_maxrss``. The
naive run is skipped (reported with its estimated need) when the machine has less free
memory than it would take.

A second case reads the same tile from a real-layout Level-2A ``.SAFE`` product (JPEG 2000
bands, :func:`geofire.synth.safe.write_safe`) and compares geofire's ingest + every product
with the bare GDAL decode of exactly the band files geofire reads (each read whole at its
native resolution with rasterio, in a fresh process); both use the same ``GDAL_NUM_THREADS``
(``--threads``, default: the machine's cores). Its ratio is ``decode_s / geofire_s``; the
product target is geofire within 1.5x the decode (``target_ratio`` >= 1 meets it).
``--two-pass`` also runs, in the same run, the ingest followed by
:func:`geofire.fire.products.compute_fire_products` on the written stack (``two_pass_*``) and
says whether both wrote the same raster bytes (``same_rasters``).

``--scaling`` runs the folder case at 512, 1024, 2048 and 4096 px sides (``--sizes`` overrides),
fits the exponent of seconds against pixels (log-log least squares) for geofire and the naive
pipeline (where it fits in memory) and draws ``docs/img/benchmarks/satellite.png``.

    python benchmarks/bench_satellite.py [--quick] [--size N] [--case folder|safe|all] [--two-pass] [--scaling]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import shutil
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

QUICK_SIZE = 2048
FULL_SIZE = 10980


def _mem_available_mb() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("inf")


def make_scene(folder: Path, size: int, seed: int = 0) -> Path:
    """Write the synthetic tile band by band, row strip by row strip (bounded memory)."""
    import rasterio
    from affine import Affine

    from geofire.sentinel2.bands import BY_NAME, L2A_BANDS
    from geofire.testing.sentinel2 import SPECTRA

    folder.mkdir(parents=True, exist_ok=True)
    origin = Affine(10, 0, 600000, 0, -10, 3500000)
    for name in [*L2A_BANDS, "SCL"]:
        res = 20 if name == "SCL" else BY_NAME[name].resolution_m
        f = res // 10
        n = -(-size // f)
        prof = {"driver": "GTiff", "width": n, "height": n, "count": 1, "dtype": "uint8" if name == "SCL" else "uint16",
                "crs": "EPSG:32648", "transform": origin @ Affine.scale(f), "nodata": None if name == "SCL" else 0,
                "tiled": True, "blockxsize": 512, "blockysize": 512, "compress": "deflate", "zlevel": 1,
                "BIGTIFF": "IF_SAFER"}
        rng = np.random.default_rng(seed + zlib.crc32(name.encode()) % 1000)
        with rasterio.open(folder / f"{name}.tif", "w", **prof) as ds:
            strip = 512
            for r0 in range(0, n, strip):
                h = min(strip, n - r0)
                rows = (np.arange(r0, r0 + h) * f)[:, None]
                cols = (np.arange(n) * f)[None, :]
                kind = np.zeros((h, n), dtype="uint8")  # 0 vegetation
                u, v = rows / size, cols / size
                kind[((u - 0.4) ** 2 + (v - 0.4) ** 2) < 0.03] = 1                       # burn scar
                kind[(np.abs(u - 0.7) < 0.002) & (np.abs(v - 0.6) < 0.05)] = 2           # fire front
                kind[(np.abs(u - 0.25) < 0.001) & (np.abs(v - 0.8) < 0.01)] = 2          # a second fire
                plume = (v - 0.6 > 0.0) & (v - 0.6 < 0.3) & (np.abs((0.7 - u) - (v - 0.6)) < 0.02 + 0.1 * (v - 0.6))
                kind[plume & (kind == 0)] = 3                                              # smoke
                kind[((u - 0.85) ** 2 + (v - 0.15) ** 2) < 0.004] = 4                     # cloud
                if name == "SCL":
                    ds.write(np.choose(kind, [4, 5, 1, 7, 9]).astype("uint8"), 1,
                             window=rasterio.windows.Window(0, r0, n, h))
                    continue
                refl = np.choose(kind, [SPECTRA[k][name] for k in ("vegetation", "burned", "fire", "smoke", "cloud")])
                refl = refl + rng.normal(0, 0.003, refl.shape)
                dn = np.where(refl >= 6.0, 65535, np.clip(np.round(refl * 10000 + 1000), 1, 65534)).astype("uint16")
                ds.write(dn, 1, window=rasterio.windows.Window(0, r0, n, h))
            ds.update_tags(PROCESSING_BASELINE="05.10", SENSING_TIME="2022-08-24T03:35:41Z")
    return folder


def make_safe(folder: Path, size: int, seed: int = 0) -> Path:
    """The same tile as :func:`make_scene`, as a real-layout Level-2A ``.SAFE`` (JPEG 2000 bands,
    1024 px tiles, the SCL at 20 m). Bands are read back one at a time from a GeoTIFF scene;
    :func:`geofire.synth.safe.write_safe` takes them all at once (~1.4 GB at 10980 px)."""
    import datetime as dt

    import rasterio

    from geofire.synth.safe import write_safe

    done = sorted(folder.glob("*.SAFE"))
    if done:
        return done[0]
    tifs = make_scene(folder / "tif", size, seed)
    bands: dict[str, np.ndarray] = {}
    for f in sorted(tifs.glob("*.tif")):
        with rasterio.open(f) as ds:
            bands[f.stem] = ds.read(1)
            crs, transform = ds.crs, ds.transform
        if f.stem == "B02":
            t10 = transform
    scl = bands.pop("SCL")
    safe = write_safe(folder, level="L2A", baseline="05.10", sensing_time=dt.datetime(2022, 8, 24, 3, 35, 41,
                                                                                    tzinfo=dt.UTC),
                      bands=bands, crs=crs, transform_10m=t10, scl=scl)
    del bands, scl
    shutil.rmtree(tifs)
    return safe


def _decode(scene: Path, out: Path, q: Any) -> None:
    """The bare GDAL decode: every band file geofire reads, whole, at its native resolution."""
    import rasterio

    from geofire.sentinel2.readers import open_source

    src = open_source(scene)
    refs = [*src.bands.values(), *([src.scl] if src.scl is not None else [])]
    t0, c0 = time.perf_counter(), time.process_time()
    px = 0
    with rasterio.Env(GDAL_NUM_THREADS=os.environ.get("GDAL_NUM_THREADS", "ALL_CPUS")):
        for ref in refs:
            with rasterio.open(ref.path) as ds:
                px += ds.read(ref.index).size
    q.put({"seconds": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "peak_rss_mb": _rss_mb(),
           "files": len(refs), "px": px})


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _geofire_two_pass(scene: Path, out: Path, q: Any) -> None:
    """The ingest, then the products from the written stack (the path of a workflow whose
    products need a pre-fire composite made after the ingest)."""
    from geofire.fire.products import FireParams, compute_fire_products
    from geofire.sentinel2.ingest import ingest
    from geofire.sentinel2.readers import open_source
    from geofire.sentinel2.stack import grid_for_source

    t0, c0 = time.perf_counter(), time.process_time()
    src = open_source(scene)
    grid = grid_for_source(src, 10.0)
    ingest(src, grid, out / "s2_stack.tif", out / "s2_masks.tif", block=1024)
    t1, c1 = time.perf_counter(), time.process_time()
    res = compute_fire_products(out / "s2_stack.tif", out / "s2_masks.tif", out / "rasters",
                                FireParams(block=1024, quicklooks=False))
    _report(q, res, out, (t0, c0), (t1, c1))


def _geofire(scene: Path, out: Path, q: Any) -> None:
    """The ingest with every per-pixel product computed from its strips (one pass), then the
    whole-scene products (:func:`geofire.fire.onepass.ingest_with_fire_products`)."""
    from geofire.fire.onepass import ingest_with_fire_products
    from geofire.fire.products import FireParams
    from geofire.sentinel2.readers import open_source
    from geofire.sentinel2.stack import grid_for_source

    t0, c0 = time.perf_counter(), time.process_time()
    src = open_source(scene)
    grid = grid_for_source(src, 10.0)
    _, res = ingest_with_fire_products(src, grid, out / "s2_stack.tif", out / "s2_masks.tif", out / "rasters",
                                       FireParams(block=1024, quicklooks=False))
    _report(q, res, out, (t0, c0), None)


def _report(q: Any, res: Any, out: Path, start: tuple[float, float], split: tuple[float, float] | None) -> None:
    """Write the vector layers and summary of ``res``, then put geofire's row on ``q``:
    wall and CPU seconds since ``start``, split into ingest and products at ``split`` (the
    two-pass path; None for the one pass, whose phases overlap)."""
    from geofire.fire.products import write_summary, write_vectors

    write_vectors(out / "fire.gpkg", res.vectors)
    write_summary(out / "fire_summary.json", res.summary)
    t2, c2 = time.perf_counter(), time.process_time()
    t0, c0 = start
    row: dict[str, Any] = {
        "seconds": t2 - t0, "ingest_s": None, "products_s": None, "peak_rss_mb": _rss_mb(),
        "cpu_s": c2 - c0, "ingest_cpu_s": None, "products_cpu_s": None,
        "fire_px": res.summary["active_fire"]["n_pixels"], "burned_ha": res.summary["burned_area"]["area_ha"],
        "digest": _digest(out / "rasters")}
    if split is not None:
        t1, c1 = split
        row.update(ingest_s=t1 - t0, products_s=t2 - t1, ingest_cpu_s=c1 - c0, products_cpu_s=c2 - c1)
    q.put(row)


def _digest(folder: Path) -> str:
    """One hash of every product raster's bytes (the two paths must write the same files)."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted(folder.glob("*.tif")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _round(v: float | None, n: int = 2) -> float | None:
    return None if v is None else round(v, n)


def _naive(scene: Path, out: Path, q: Any) -> None:
    """The same products, every array whole in memory."""
    from geofire.fire import active, burned, indices, smoke
    from geofire.fire.clusters import fire_clusters
    from geofire.fire.polygons import mask_to_polygons
    from geofire.grid import write_raster
    from geofire.sentinel2.readers import open_source
    from geofire.sentinel2.stack import grid_for_source, masks_from_scl, read_scene

    t0 = time.perf_counter()
    src = open_source(scene)
    grid = grid_for_source(src, 10.0)
    sc = read_scene(src, grid)  # every band whole
    b = sc.bands
    names = sc.band_names
    write_raster(out / "s2_stack.tif", np.stack([b[n] for n in names]), grid, descriptions=names)
    masks = masks_from_scl(sc.scl, sc.valid())
    write_raster(out / "s2_masks.tif", masks, grid, overview_resampling="nearest")
    t1 = time.perf_counter()
    res = active.run_algorithms(b, list(active.ALGORITHMS), min_votes=2)
    for a, m in res.masks.items():
        write_raster(out / f"active_fire_{a}.tif", m.astype("uint8"), grid, nodata=255, overview_resampling="nearest")
    write_raster(out / "active_fire.tif", res.primary.astype("uint8"), grid, nodata=255, overview_resampling="nearest")
    write_raster(out / "active_fire_agreement.tif", res.agreement, grid)
    sm = smoke.smoke_mask(b, fire=res.primary)
    write_raster(out / "smoke.tif", sm.astype("uint8"), grid, overview_resampling="nearest")
    unobs = np.isin(masks, (1, 2, 255)) | sm
    for name, fn in (("ndvi", indices.ndvi), ("nbr", indices.nbr), ("nbr2", indices.nbr2), ("bais2", indices.bais2)):
        write_raster(out / f"{name}.tif", np.where(unobs, np.nan, fn(b)).astype("float32"), grid)
    ba = burned.burned_area(b, unobserved=unobs, pixel_area_m2=100.0, mmu_m2=10000.0)
    write_raster(out / "burned_area.tif", ba.codes, grid, overview_resampling="nearest")
    cl, _ = fire_clusters(res.primary, grid, b["B12"], agreement=res.agreement)
    if cl:
        smoke.plume_direction(sm, grid, (cl[0].x, cl[0].y))
    for m in (res.primary, ba.codes == 1, sm):
        mask_to_polygons(m, grid, observed_at=None, algorithm="naive")
    t2 = time.perf_counter()
    q.put({"seconds": t2 - t0, "ingest_s": t1 - t0, "products_s": t2 - t1, "peak_rss_mb": _rss_mb(),
           "fire_px": int(res.primary.sum()), "burned_ha": float((ba.codes == 1).sum()) / 100})


def _in_process(fn: Any, scene: Path, out: Path) -> dict[str, Any]:
    """Run ``fn(scene, out, queue)`` in a fresh interpreter (it inherits ``GDAL_NUM_THREADS``)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=fn, args=(scene, out, q))
    p.start()
    p.join()
    if p.exitcode != 0:
        raise RuntimeError(f"{fn.__name__} failed with exit code {p.exitcode}")
    return q.get(timeout=5)


def bench(size: int, *, naive: bool | None = None, scene_dir: Path | None = None) -> list[dict[str, Any]]:
    """One row. ``scene_dir``: reuse (or create and keep) the synthetic scene there."""
    work = Path(tempfile.mkdtemp(prefix="bench-s2-", dir="/tmp"))
    try:
        if scene_dir is not None and (scene_dir / "SCL.tif").exists():
            scene = scene_dir
        else:
            scene = make_scene(scene_dir or work / "scene", size)
        (work / "gf").mkdir()
        (work / "naive").mkdir()
        g = _in_process(_geofire, scene, work / "gf")
        # naive: 12 bands x 4 B + whole-array temporaries, measured 165 B/px at 4096^2 (2765 MB)
        need_mb = size * size * 170 / 2**20
        run_naive = naive if naive is not None else _mem_available_mb() > need_mb * 1.3
        row: dict[str, Any] = {
            "name": "s2_ingest_and_fire_products", "size": f"{size}x{size} px, 12 bands",
            "geofire_s": round(g["seconds"], 2), "baseline": "naive whole-array numpy",
            "peak_rss_mb": round(g["peak_rss_mb"], 1), "ingest_s": round(g["ingest_s"], 2),
            "products_s": round(g["products_s"], 2), "fire_px": g["fire_px"],
        }
        if run_naive:
            n = _in_process(_naive, scene, work / "naive")
            row.update(baseline_s=round(n["seconds"], 2), ratio=round(n["seconds"] / g["seconds"], 3),
                       baseline_peak_rss_mb=round(n["peak_rss_mb"], 1),
                       rss_ratio=round(n["peak_rss_mb"] / g["peak_rss_mb"], 2), baseline_fire_px=n["fire_px"])
        else:
            row.update(baseline_s=None, ratio=None,
                       note=f"naive skipped: needs ~{need_mb:.0f} MB, {_mem_available_mb():.0f} MB available")
        return [row]
    finally:
        shutil.rmtree(work, ignore_errors=True)


def bench_safe(size: int, *, scene_dir: Path | None = None, threads: int | None = None,
               two_pass: bool = False) -> list[dict[str, Any]]:
    """One row: geofire (one pass) on a .SAFE (JP2) tile vs the bare decode of its band files;
    ``two_pass``: the ingest followed by the products from the stack in the same run, against
    a second decode run right before it (``two_pass_*``), and whether both wrote the same
    raster bytes."""
    threads = threads or os.cpu_count() or 1
    os.environ["GDAL_NUM_THREADS"] = str(threads)  # the decode and geofire alike (spawned children inherit it)
    work = Path(tempfile.mkdtemp(prefix="bench-s2safe-", dir="/tmp"))
    try:
        scene = make_safe(scene_dir or work / "scene", size)
        (work / "gf").mkdir()
        d = _in_process(_decode, scene, work)
        g = _in_process(_geofire, scene, work / "gf")
        ratio = d["seconds"] / g["seconds"]
        row = {
            "name": "s2_safe_jp2_vs_decode", "size": f"{size}x{size} px, 12 bands + SCL, .SAFE JP2",
            "geofire_s": round(g["seconds"], 2), "baseline": f"bare GDAL decode of the {d['files']} band files",
            "baseline_s": round(d["seconds"], 2), "ratio": round(ratio, 3),
            "target_ratio": round(ratio * 1.5, 3),  # >= 1: geofire within 1.5x the decode
            # CPU seconds (all threads): steadier than wall time on a shared machine
            "cpu_ratio": round(d["cpu_s"] / g["cpu_s"], 3), "geofire_cpu_s": round(g["cpu_s"], 2),
            "baseline_cpu_s": round(d["cpu_s"], 2),
            "ingest_s": _round(g["ingest_s"]), "products_s": _round(g["products_s"]),
            "ingest_cpu_s": _round(g["ingest_cpu_s"]), "products_cpu_s": _round(g["products_cpu_s"]),
            "peak_rss_mb": round(g["peak_rss_mb"], 1), "baseline_peak_rss_mb": round(d["peak_rss_mb"], 1),
            "gdal_num_threads": threads, "fire_px": g["fire_px"],
        }
        row["load_avg"] = round(os.getloadavg()[0], 1)  # the shared machine's load after the one pass
        if two_pass:
            shutil.rmtree(work / "gf")
            (work / "gf").mkdir()
            # the decode again, right before: the machine's load moves between the runs of a full tile
            d = _in_process(_decode, scene, work)
            t = _in_process(_geofire_two_pass, scene, work / "gf")
            row.update(two_pass_baseline_s=round(d["seconds"], 2), two_pass_baseline_cpu_s=round(d["cpu_s"], 2),
                       two_pass_s=round(t["seconds"], 2), two_pass_ratio=round(d["seconds"] / t["seconds"], 3),
                       two_pass_target_ratio=round(1.5 * d["seconds"] / t["seconds"], 3),
                       two_pass_cpu_ratio=round(d["cpu_s"] / t["cpu_s"], 3), two_pass_cpu_s=round(t["cpu_s"], 2),
                       two_pass_ingest_s=round(t["ingest_s"], 2), two_pass_products_s=round(t["products_s"], 2),
                       two_pass_peak_rss_mb=round(t["peak_rss_mb"], 1), two_pass_fire_px=t["fire_px"],
                       same_rasters=t["digest"] == g["digest"], two_pass_load_avg=round(os.getloadavg()[0], 1))
        return [row]
    finally:
        shutil.rmtree(work, ignore_errors=True)


def scaling(sizes: list[int], figure: Path) -> list[dict[str, Any]]:
    """The folder case per tile side; seconds of both pipelines against pixels, log-log figure."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _scaling import loglog_figure

    rows: list[dict[str, Any]] = []
    series: dict[str, tuple[list[float], list[float]]] = {"geofire (1024-px blocks)": ([], []),
                                                          "naive whole-array numpy": ([], [])}
    for size in sizes:
        row = bench(size)[0]
        rows.append(row)
        print("  ".join(f"{k}={v}" for k, v in row.items()), flush=True)
        for label, key in zip(series, ("geofire_s", "baseline_s"), strict=True):
            if row.get(key) is not None:
                series[label][0].append(size * size)
                series[label][1].append(row[key])
    loglog_figure(figure, series, xlabel="pixels (10 m grid, 12 bands)",
                  title="Sentinel-2 ingest + fire products, folder of GeoTIFFs (fitted exponent in the legend)")
    return rows


def cases(quick: bool) -> list[dict[str, Any]]:
    size = QUICK_SIZE if quick else FULL_SIZE
    return bench(size) + bench_safe(size)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_SIZE} px instead of a full {FULL_SIZE} px tile")
    ap.add_argument("--size", type=int, help="tile size in 10 m pixels")
    ap.add_argument("--no-naive", action="store_true", help="skip the naive baseline")
    ap.add_argument("--scene", type=Path, help="keep/reuse the synthetic scene in this folder")
    ap.add_argument("--case", choices=("folder", "safe", "all"), default="all",
                    help="folder of GeoTIFFs vs naive numpy, .SAFE (JP2) vs the bare decode, or both")
    ap.add_argument("--threads", type=int, help="GDAL_NUM_THREADS of the .SAFE case (default: the machine's cores)")
    ap.add_argument("--two-pass", action="store_true",
                    help=".SAFE case: also the ingest followed by the products from the stack, in the same run")
    ap.add_argument("--profile", action="store_true",
                    help="profile geofire on the .SAFE scene in this process (cProfile) instead of timing")
    ap.add_argument("--scaling", action="store_true",
                    help="folder case at several sides vs naive; writes docs/img/benchmarks/satellite.png and stops")
    ap.add_argument("--sizes", type=int, nargs="*", help="tile sides of --scaling")
    args = ap.parse_args()
    if args.scaling:
        scaling(args.sizes or [512, 1024, 2048, 4096],
                Path(__file__).resolve().parents[1] / "docs" / "img" / "benchmarks" / "satellite.png")
        sys.exit(0)
    size = args.size or (QUICK_SIZE if args.quick else FULL_SIZE)
    if args.profile:
        import cProfile
        import pstats
        import queue

        os.environ["GDAL_NUM_THREADS"] = str(args.threads or os.cpu_count() or 1)
        scene_dir = args.scene / "safe" if args.scene else Path(tempfile.mkdtemp(prefix="bench-s2safe-"))
        out = Path(tempfile.mkdtemp(prefix="bench-s2prof-", dir="/tmp"))
        q: Any = queue.Queue()
        prof = cProfile.Profile()
        prof.runcall(_geofire, make_safe(scene_dir, size), out, q)
        shutil.rmtree(out, ignore_errors=True)
        print(q.get())
        pstats.Stats(prof).sort_stats("cumulative").print_stats(45)
        pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        sys.exit(0)
    rows = []
    if args.case in ("folder", "all"):
        rows += bench(size, naive=False if args.no_naive else None,
                      scene_dir=args.scene / "folder" if args.scene else None)
    if args.case in ("safe", "all"):
        rows += bench_safe(size, scene_dir=args.scene / "safe" if args.scene else None, threads=args.threads,
                           two_pass=args.two_pass)
    for r in rows:
        print("  ".join(f"{k}={v}" for k, v in r.items()), flush=True)
    sys.exit(0)
