"""The generated demo scenario on disk: files, CRS, labels, determinism, idempotency, and
agreement between the layers (UAV roads vs road network, truth vs pixels)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import geopandas as gpd
import networkx as nx
import numpy as np
import pytest
import rasterio
from shapely.geometry import Point, box

from geofire.aoi import load_aoi
from geofire.errors import InputDataError
from geofire.synth import world as S
from geofire.synth.demo import GENERATOR_VERSION, STAMP, _stamp_ok, generate_demo, write_aoi

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
KEYS = {"aoi", "safe", "uav_ortho", "uav_road_mask", "uav_road_lines", "roads", "dem", "shelters",
        "evacuees", "truth"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> dict[str, Path]:
    return generate_demo(tmp_path_factory.mktemp("demo") / "demo")


@pytest.fixture(scope="module")
def stamp(demo) -> dict:
    return json.loads(demo["truth"].read_text())


def _hashes(root: Path) -> dict[str, str]:
    import hashlib

    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_keys_and_files_exist(demo):
    assert KEYS <= set(demo)
    for k, p in demo.items():
        assert p.exists(), k
    assert demo["safe"].is_dir() and demo["safe"].name.startswith("S2A_MSIL2A_20220824T033541_N0510_")
    total = sum(p.stat().st_size for p in demo["truth"].parent.rglob("*") if p.is_file())
    assert total < 30e6


def test_reuse_repair_determinism_and_atomic_failure(demo, tmp_path, monkeypatch):
    import shutil

    import geofire.synth.demo as D

    out = tmp_path / "d"
    shutil.copytree(demo["truth"].parent, out)
    first = generate_demo(out)
    assert first == {k: out / p.relative_to(demo["truth"].parent) for k, p in demo.items()}
    mtime = first["uav_ortho"].stat().st_mtime_ns
    first_ino = first["uav_ortho"].stat().st_ino
    again = generate_demo(out)
    assert again == first and first["uav_ortho"].stat().st_mtime_ns == mtime   # reused, not rewritten
    # a damaged generation (missing file) is regenerated from scratch: same seed -> same bytes
    first["dem"].unlink()
    repaired = generate_demo(out)
    assert repaired["dem"].is_file() and repaired["uav_ortho"].stat().st_ino != first_ino
    assert _hashes(out) == _hashes(demo["truth"].parent)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".d.lock", "d"]    # no temp folders left
    # a stamp for another seed or generator version is not reused
    assert _stamp_ok(out, 20220824) is not None and _stamp_ok(out, 5) is None
    # force regenerates; a generation that fails leaves the previous one intact
    calls = []

    def boom(root, seed):
        calls.append(seed)
        (root / "partial.tif").write_bytes(b"x")
        raise RuntimeError("disk full")

    monkeypatch.setattr(D, "_generate_into", boom)
    assert generate_demo(out) == repaired and calls == []                      # up to date: no call
    with pytest.raises(RuntimeError, match="disk full"):
        generate_demo(out, force=True)
    assert calls == [20220824]
    assert _hashes(out) == _hashes(demo["truth"].parent)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".d.lock", "d"]
    doc = json.loads((out / STAMP).read_text())
    doc["generator_version"] = "0"
    (out / STAMP).write_text(json.dumps(doc))
    assert _stamp_ok(out, 20220824) is None


def test_bad_inputs(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputDataError, match="not a folder"):
        generate_demo(f)
    with pytest.raises(InputDataError, match="seed"):
        generate_demo(tmp_path / "x", seed=-1)


def test_stamp_and_labels(demo, stamp):
    assert stamp["synthetic"] is True and stamp["generator_version"] == GENERATOR_VERSION
    assert stamp["seed"] == 20220824 and stamp["complete"] is True
    assert stamp["scene"]["sensing_time"] == "2022-08-24T03:35:41Z"
    assert stamp["truth"]["wind_from_deg"] == 225.0
    for k in ("uav_ortho", "uav_road_mask", "dem", "truth_landcover"):
        with rasterio.open(demo[k]) as ds:
            assert ds.tags()["SYNTHETIC"] == "true", k
    for k in ("roads", "shelters", "evacuees", "uav_road_lines", "aoi"):
        doc = json.loads(demo[k].read_text())
        assert all(f["properties"]["synthetic"] is True for f in doc["features"]), k
    # the stamp lists every file with its hash
    files = {p.relative_to(demo["truth"].parent).as_posix() for p in demo["truth"].parent.rglob("*")
             if p.is_file() and p.name != STAMP}
    assert files == set(stamp["files"])


def test_committed_aoi_matches_generator(tmp_path, demo):
    committed = REPO / "aoi" / "demo.geojson"
    assert committed.read_bytes() == write_aoi(tmp_path / "a.geojson").read_bytes() == demo["aoi"].read_bytes()
    aoi = load_aoi(committed)
    assert aoi.crs.to_epsg() == 32648
    lon, lat = aoi.lonlat().centroid.x, aoi.lonlat().centroid.y
    assert 106.38 < lon < 106.42 and 29.82 < lat < 29.86


def test_rasters_crs_and_coverage(demo):
    aoi = load_aoi(demo["aoi"]).geometry
    with rasterio.open(demo["dem"]) as ds:
        assert ds.crs.to_epsg() == 32648 and ds.res == (30.0, 30.0)
        assert box(*ds.bounds).contains(aoi)
        z = ds.read(1)
        assert 200 < z.min() and z.max() < 1050
    with rasterio.open(demo["uav_ortho"]) as ds:
        assert ds.crs.to_epsg() == 32648 and ds.res == (0.5, 0.5) and ds.count == 4
        assert ds.dtypes[0] == "uint8" and ds.profile["compress"].lower() == "deflate" and ds.profile["tiled"]
        assert [d for d in ds.descriptions] == ["red", "green", "blue", "nir"]
        assert aoi.contains(box(*ds.bounds))
        uav_bounds = ds.bounds
    with rasterio.open(demo["uav_road_mask"]) as ds:
        assert ds.bounds == uav_bounds and ds.shape == (2000, 2000)
    b12 = next(demo["safe"].rglob("*_B12_20m.jp2"))
    with rasterio.open(b12) as ds:
        assert ds.crs.to_epsg() == 32648 and ds.res == (20.0, 20.0)
        assert box(*ds.bounds).contains(aoi)


def test_vectors_crs_and_places(demo, stamp):
    aoi = load_aoi(demo["aoi"])
    roads = gpd.read_file(demo["roads"])
    assert roads.crs.to_epsg() == 4326 and set(roads.geom_type) == {"LineString"}
    assert {"highway", "name", "condition", "surface"} <= set(roads.columns)
    shelters, evac = gpd.read_file(demo["shelters"]), gpd.read_file(demo["evacuees"])
    assert len(shelters) >= 3 and len(evac) >= 3
    assert shelters["name"].is_unique and evac["name"].notna().all()
    r_utm = roads.to_crs(32648)
    for df in (shelters, evac):
        for p in df.to_crs(32648).geometry:
            assert aoi.geometry.contains(p)
            assert r_utm.distance(p).min() < 0.05       # on a road (GeoJSON keeps ~1 cm)
    # routing graph: connected by shared end points
    G = nx.Graph()
    for ln in r_utm.geometry:
        a, b = ln.coords[0], ln.coords[-1]
        G.add_edge((round(a[0], 1), round(a[1], 1)), (round(b[0], 1), round(b[1], 1)))
    assert nx.is_connected(G)
    # fire truth: source inside the AOI, inside the UAV footprint; evacuees near it, shelters far
    fs = stamp["truth"]["fire_source"]
    src = Point(fs["x"], fs["y"])
    assert aoi.geometry.contains(src) and box(*stamp["truth"]["uav_footprint"]).contains(src)
    d_evac = [src.distance(p) for p in evac.to_crs(32648).geometry]
    d_shel = [src.distance(p) for p in shelters.to_crs(32648).geometry]
    assert min(d_evac) < 400 and min(d_shel) > 1500


def test_uav_roads_agree_with_network_and_mask(demo):
    lines = gpd.read_file(demo["uav_road_lines"]).to_crs(32648)
    roads = gpd.read_file(demo["roads"]).to_crs(32648)
    assert set(lines["condition"]) == {"good", "poor"}
    network = roads.geometry.union_all()
    for ln in lines.geometry:                        # every UAV centreline is part of the network
        assert ln.difference(network.buffer(0.05)).length < 0.5
    with rasterio.open(demo["uav_road_mask"]) as ds:
        mask = ds.read(1).astype(bool)
        tr = ds.transform
    with rasterio.open(demo["uav_ortho"]) as ds:
        img = ds.read().astype(float) / 255
    ndvi = (img[3] - img[0]) / (img[3] + img[0] + 1e-9)
    for cond, lo, hi in (("good", -1, 0.2), ("poor", 0.3, 1)):
        pts = []
        for ln in lines[lines["condition"] == cond].geometry:
            pts += [ln.interpolate(d) for d in np.arange(0, ln.length, 2.0)]
        rc = [~tr * (p.x, p.y) for p in pts]
        rows = np.clip(np.array([int(r[1]) for r in rc]), 0, 1999)
        cols = np.clip(np.array([int(r[0]) for r in rc]), 0, 1999)
        assert mask[rows, cols].mean() > 0.99, cond      # centrelines lie inside the mask
        assert lo < np.median(ndvi[rows, cols]) < hi, cond   # paved low NDVI, overgrown tracks higher
    assert 0.005 < mask.mean() < 0.1
    assert np.median(ndvi[~mask]) > 0.5                    # mostly vegetated around the roads


def test_safe_reflectance_matches_truth(demo, stamp):
    from geofire.sentinel2.readers import open_source

    src = open_source(demo["safe"])
    assert src.info.level == "L2A" and src.info.baseline == "05.10" and src.info.tile == "T48RXU"
    assert src.bands["B04"].offset == -1000 and src.scl is not None
    with rasterio.open(src.bands["B12"].path) as ds:
        b12 = ds.read(1)
    with rasterio.open(demo["truth_active_fire"]) as ds:
        fire = ds.read(1)
    assert np.array_equal(b12 == 65535, fire == 2)
    assert (fire > 0).sum() == stamp["truth"]["active_fire_pixels_20m"]
    with rasterio.open(src.bands["B08"].path) as a, rasterio.open(src.bands["B04"].path) as b:
        nir = (a.read(1).astype(float) - 1000) / 1e4
        red = (b.read(1).astype(float) - 1000) / 1e4
    with rasterio.open(demo["truth_landcover"]) as ds:
        cover = ds.read(1)
    with rasterio.open(demo["truth_smoke"]) as ds:
        smoke = ds.read(1)
    ndvi = (nir - red) / (nir + red)
    assert np.median(ndvi[(cover == 1) & (smoke == 0)]) > 0.7
    assert np.median(ndvi[(cover == 4) & (smoke == 0)]) < 0
    # wind truth agrees with the geometry: the plume lies downwind of the fire source
    g = S.scene_grid(10)
    X, Y = g.cell_centres()
    w = smoke.astype(float)
    fs = stamp["truth"]["fire_source"]
    brg = math.degrees(math.atan2((X * w).sum() / w.sum() - fs["x"], (Y * w).sum() / w.sum() - fs["y"])) % 360
    assert abs(brg - stamp["truth"]["plume_towards_deg"]) < 10


def test_cli(demo, tmp_path, capsys):
    import shutil

    from geofire.cli import main

    out = tmp_path / "cli"
    shutil.copytree(demo["truth"].parent, out)
    assert main(["synth", "demo", "--out", str(out)]) == 0   # up to date: reused
    printed = capsys.readouterr().out
    assert "uav_ortho" in printed and str(out) in printed
    bad = tmp_path / "file.txt"
    bad.write_text("x")
    assert main(["synth", "demo", "--out", str(bad)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_pre_fire_passes_drive_the_change_detection(demo, tmp_path):
    """The two pre-fire passes (no fire; one with the cloud moved, one clear) through the
    bundled change-detection workflow: dNBR burned area against the truth, per-pixel dates
    from both passes, USGS severity of the scar."""
    import rasterio

    from geofire.aoi import load_aoi
    from geofire.stages.satellite_steps import run_fire_products, run_satellite
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    repo = Path(__file__).resolve().parents[1]
    text = (repo / "workflows" / "demo-burn-severity.yaml").read_text()
    text = text.replace("../data/demo", str(demo["aoi"].parent)).replace("../aoi/", str(repo / "aoi") + "/")
    wf_path = tmp_path / "w.yaml"
    wf_path.write_text(text)
    wf = load_workflow(wf_path)
    ctx = make_context(wf, "satellite", run_dir=tmp_path / "run", aoi=load_aoi(wf.aoi, crs=wf.crs), inputs={})
    ctx.inputs.update(run_satellite(ctx))
    out = run_fire_products(ctx)
    summary = json.loads(out["fire_summary"].read_text())
    assert summary["burned_area"]["method"] == "dnbr"
    assert summary["validation"]["f1"] >= 0.93, summary["validation"]
    assert [c["date"] for c in summary["pre_fire"]["composite"]] == ["20220814", "20220804"]
    with rasterio.open(ctx.inputs["pre_fire_date"]) as ds:
        dates = ds.read(1)
    share = {d: float((dates == d).mean()) for d in (20220814, 20220804)}
    assert share[20220814] > 0.5 and share[20220804] > 0.005  # the older pass fills the newer one's cloud (~1 %)
    sev = summary["burn_severity_ha"]
    assert sev["high severity"] > 0.8 * sum(sev.values())  # the demo scar is fully charred
