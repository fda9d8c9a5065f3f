"""run_many: serial and Dask executors give identical outputs on three small AOIs; one failing
AOI never stops the others; per-worker settings; no output folder shared by two workflows."""

from __future__ import annotations

import hashlib
import json
import os
import site
from pathlib import Path

import numpy as np
import pytest

from geofire.errors import InputDataError
from geofire.stages.contract import Step
from geofire.workflow import executors, runner

TESTS = Path(__file__).resolve().parent


# ---- stand-in steps with real raster / vector work (importable on the workers) ---------------


def _satellite(ctx):
    from geofire.grid import write_raster

    if ctx.config == "broken":  # the workflow description
        raise InputDataError(f"{ctx.name}: scene.tif: cannot read (simulated corrupt scene)")
    grid = ctx.aoi.grid(ctx.settings.resolution_m)
    seed = int(abs(grid.transform.c) + abs(grid.transform.f)) % (2 ** 32)
    refl = np.random.default_rng(seed).random((3, *grid.shape), dtype="float32") * 0.4
    p = ctx.path("work/s2_stack.tif")
    write_raster(p, refl, grid, descriptions=["B04", "B08", "B12"], tags={"PRODUCT_ID": "stand-in"})
    _note(ctx, "satellite")
    return {"s2_stack": p}


def _road_tile(args):
    """One tile of the road step: writes its own file, returns its path (runs as a sub-task)."""
    out, i, x0, y0, y1 = args
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps({"i": i, "coords": [[x0 + i * 100.0, y0], [x0 + i * 100.0, y1]]}))
    try:
        from distributed.worker import thread_state

        key = str(getattr(thread_state, "key", ""))
    except ImportError:
        key = ""
    return out, os.getpid(), key


def _road_graph(ctx):
    import geopandas as gpd
    from shapely.geometry import LineString

    minx, miny, maxx, maxy = ctx.aoi.bounds
    tiles = [(str(ctx.path(f"work/tiles/road_{i}.json")), i, minx, miny, maxy) for i in range(4)]
    done = executors.map_tasks(_road_tile, tiles)
    parts = [json.loads(Path(p).read_text()) for p, _, _ in done]
    _note(ctx, "road_tiles", tile_pids=sorted({pid for _, pid, _ in done}), tile_keys=[k for _, _, k in done])
    lines = [LineString(part["coords"]) for part in parts]
    df = gpd.GeoDataFrame({"length": [ln.length for ln in lines]}, geometry=lines, crs=ctx.aoi.crs)
    p = ctx.path("work/road_graph.gpkg")  # one writer merges the tiles
    df.to_file(p, layer="road_edges", driver="GPKG")
    _note(ctx, "road_graph")
    return {"road_graph": p}


def _fire_spread(ctx):
    import rasterio
    from scipy import ndimage

    from geofire.grid import GeoGrid, write_raster

    with rasterio.open(ctx.inputs["s2_stack"], sharing=False) as ds:
        b12 = ds.read(3)
        grid = GeoGrid.from_dataset(ds)
    arrival = ndimage.distance_transform_edt(b12 < 0.35).astype("float32") * ctx.settings.resolution_m / 0.5 / 60
    p = ctx.path("rasters/fire_arrival.tif")
    write_raster(p, arrival, grid)
    q = ctx.path("work/fire_summary.json")
    q.write_text(json.dumps({"max_min": round(float(arrival.max()), 4), "cells": int(arrival.size)}))
    _note(ctx, "fire_spread")
    return {"fire_arrival": p, "fire_summary": q}


def _note(ctx, step, **extra):
    """Record where a step ran (outside the run folder, so output hashes are unaffected)."""
    log = ctx.run_dir.parent.parent / "calls.jsonl"
    with open(log, "a") as fh:
        fh.write(json.dumps({"step": step, "wf": ctx.name, "pid": os.getpid(), **extra,
                             "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
                             "GDAL_CACHEMAX": os.environ.get("GDAL_CACHEMAX")}) + "\n")


STEPS = [
    Step("satellite", _satellite, section="description", sections=(), enabled=lambda cfg: True,
         satellite_dependent=True, may_produce=("*",)),
    Step("road_graph", _road_graph, may_produce=("*",)),
    Step("fire_spread", _fire_spread, needs=("s2_stack",), optional=("road_graph",), satellite_dependent=True,
         may_produce=("*",)),
]


def install_steps():
    """Run on each worker: the stand-in steps replace the real ones there too."""
    runner.ALL_STEPS = STEPS
    return os.getpid()


# ---- helpers ---------------------------------------------------------------------------------


def _aoi(folder: Path, dlon: float) -> Path:
    lon0, lat0 = 106.38 + dlon, 29.83
    p = folder / f"aoi_{int(dlon * 100)}.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[
            [lon0, lat0], [lon0 + 0.015, lat0], [lon0 + 0.015, lat0 + 0.012], [lon0, lat0 + 0.012], [lon0, lat0]]]}}]}))
    return p


def _workflows(folder: Path, n: int = 3, broken: str | None = None) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(n):
        name = f"aoi{i}"
        p = folder / f"{name}.yaml"
        desc = "broken" if name == broken else f"AOI {i}"
        p.write_text(f"name: {name}\ndescription: {desc}\naoi: {_aoi(folder, 0.05 * i).name}\n"
                     "reference_time: 2022-08-24T06:00:00Z\nresolution_m: 20\n")
        out.append(p)
    return out


def _gpkg_digest(path: Path) -> str:
    """GeoPackages store a last-change timestamp: compare layers, geometries and attributes."""
    import pyogrio

    h = hashlib.sha256()
    for layer, _ in pyogrio.list_layers(path):
        df = pyogrio.read_dataframe(path, layer=layer)
        h.update(layer.encode())
        h.update(str(df.crs).encode())
        h.update(df.drop(columns="geometry").to_json().encode())
        for g in df.geometry:
            h.update(g.wkb)
    return h.hexdigest()


#: Run records at the top of a run folder: they name the run id and its write time by design.
RUN_RECORDS = {"manifest.json", "run.log", "catalog.json", "item.json"}


def _output_hashes(run_dir: Path) -> dict[str, str]:
    out = {}
    for p in sorted(q for q in run_dir.rglob("*") if q.is_file()
                    and not (q.parent == run_dir and q.name in RUN_RECORDS)):
        rel = p.relative_to(run_dir).as_posix()
        out[rel] = _gpkg_digest(p) if p.suffix == ".gpkg" else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ---- tests -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_serial_and_dask_give_identical_outputs(tmp_path, monkeypatch):
    wfs = _workflows(tmp_path / "wf", n=4, broken="aoi3")  # three AOIs + one whose scene is corrupt
    monkeypatch.setattr(runner, "ALL_STEPS", STEPS)
    serial_cwd = tmp_path / "serial_cwd"
    serial_cwd.mkdir()
    monkeypatch.chdir(serial_cwd)
    serial = executors.run_many(wfs, executor="serial")
    assert [s.status for s in serial] == ["succeeded"] * 3 + ["failed"]

    dask_cwd = tmp_path / "dask_cwd"
    dask_cwd.mkdir()
    monkeypatch.chdir(dask_cwd)
    cluster = executors.local_cluster(2)
    try:
        from distributed import Client

        with Client(cluster) as client:
            client.run(site.addsitedir, str(TESTS))
            worker_pids = set(client.run(install_steps).values())
            summaries = executors.run_many(wfs, executor="dask", client=client)
    finally:
        cluster.close()

    assert [s.name for s in summaries] == ["aoi0", "aoi1", "aoi2", "aoi3"]
    assert [s.status for s in summaries] == ["succeeded"] * 3 + ["failed"]
    bad = summaries[3]
    assert bad.error_kind == "input" and "simulated corrupt scene" in bad.error
    assert "FAILED" in str(bad) and "succeeded" in str(summaries[0])
    for s, d in zip(serial[:3], summaries[:3], strict=True):
        assert Path(d.run_dir).is_relative_to(dask_cwd / "outputs" / d.name)
        assert d.steps == {"satellite": "ran", "road_graph": "ran", "fire_spread": "ran"}
        hs, hd = _output_hashes(Path(s.run_dir)), _output_hashes(Path(d.run_dir))
        assert {"work/s2_stack.tif", "work/road_graph.gpkg", "rasters/fire_arrival.tif",
                "work/fire_summary.json", *(f"work/tiles/road_{i}.json" for i in range(4))} <= set(hs)
        assert hs == hd, s.name
    # the AOIs differ from each other (the hash comparison is not trivially true)
    assert len({_output_hashes(Path(s.run_dir))["rasters/fire_arrival.tif"] for s in summaries[:3]}) == 3

    # every step ran in a worker process, with the per-worker limits in its environment
    notes = [json.loads(x) for x in (dask_cwd / "outputs" / "calls.jsonl").read_text().splitlines()]
    assert sorted(n["step"] for n in notes) == sorted(["satellite", "road_tiles", "road_graph", "fire_spread"] * 3)
    # the road tiles ran as Dask sub-tasks on the workers (serially in-process for the serial run)
    tile_pids = {p for n in notes if n["step"] == "road_tiles" for p in n["tile_pids"]}
    assert tile_pids <= worker_pids
    tile_keys = [k for n in notes if n["step"] == "road_tiles" for k in n["tile_keys"]]
    assert len(tile_keys) == 12 and all(k.startswith("geofire-part-") for k in tile_keys)
    serial_notes = [json.loads(x) for x in (serial_cwd / "outputs" / "calls.jsonl").read_text().splitlines()]
    assert {p for n in serial_notes if n["step"] == "road_tiles" for p in n["tile_pids"]} == {os.getpid()}
    assert notes and {n["pid"] for n in notes} <= worker_pids and os.getpid() not in {n["pid"] for n in notes}
    assert {n["OMP_NUM_THREADS"] for n in notes} == {"1"} and {n["GDAL_CACHEMAX"] for n in notes} == {"256"}


def test_serial_bad_and_duplicate_workflows(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "ALL_STEPS", STEPS)
    monkeypatch.chdir(tmp_path)
    wfs = _workflows(tmp_path / "wf", n=2)
    dup = tmp_path / "wf2" / "copy.yaml"
    dup.parent.mkdir()
    dup.write_text(wfs[0].read_text().replace("aoi: ", f"aoi: {tmp_path / 'wf'}/"))
    missing = tmp_path / "wf" / "missing.yaml"
    missing.write_text("name: m\naoi: nowhere.geojson\nreference_time: 2022-08-24T06:00:00Z\n")
    out = executors.run_many([*wfs, dup, missing], executor="serial")
    assert [s.status for s in out] == ["succeeded", "succeeded", "failed", "failed"]
    assert "same name 'aoi0'" in out[2].error and "GeoPackage" in out[2].error
    assert "file not found" in out[3].error and out[3].error_kind == "input"
    # cached: a second serial run reuses every step
    again = executors.run_many(wfs, executor="serial")
    assert all(set(s.steps.values()) == {"skipped"} for s in again)
    assert executors.run_many(wfs[:1], executor="serial", force=True)[0].steps["road_graph"] == "ran"


def test_usage_errors(tmp_path):
    from geofire.errors import ConfigError

    with pytest.raises(ConfigError, match="executor"):
        executors.run_many([], executor="ray")
    with pytest.raises(ConfigError, match="one workflow"):
        executors.run_many(["a.yaml", "b.yaml"], out_root=tmp_path)


def test_worker_settings_env():
    s = executors.WorkerSettings(gdal_cachemax_mb=128, compute_threads=2)
    env = s.env()
    assert env["GDAL_CACHEMAX"] == "128" and env["OMP_NUM_THREADS"] == "2" and env["NUMBA_NUM_THREADS"] == "2"


@pytest.mark.slow
def test_dask_executor_starts_its_own_local_cluster(tmp_path, monkeypatch, aoi_file):
    """The path `geofire run --executor dask` takes: no client, no scheduler -> a LocalCluster."""
    monkeypatch.chdir(tmp_path)
    wf = tmp_path / "plain.yaml"
    wf.write_text(f"name: plain\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n")
    [s] = executors.run_many([wf], executor="dask", n_workers=1)
    assert s.ok, s.error
    assert s.worker and int(s.worker.rsplit(":", 1)[1]) != os.getpid()
    manifest = json.loads((Path(s.run_dir) / "manifest.json").read_text())
    assert manifest["status"] == "succeeded" and Path(s.run_dir).parent == tmp_path / "outputs" / "plain"
