"""The processing grid clipped to the satellite scene: an exact sub-window of the AOI grid over
the scene's extent (from its headers), the same in every step, said on the terminal and in the
manifest; no overlap is an error naming both bounds; a scene over the whole AOI changes nothing."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapely
from affine import Affine
from rasterio.warp import transform_bounds

from geofire.aoi import load_aoi
from geofire.errors import InputDataError
from geofire.processing_grid import processing_grid, workflow_grid
from geofire.sentinel2.readers import scene_extents
from geofire.workflow.resources import MAX_GRID_PIXELS_ENV, check_resources
from geofire.workflow.schema import Workflow

UTM = "EPSG:32648"
REF = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)
#: The scene: 1.2 km x 0.9 km of 10 m pixels (120 x 90), off the 10 m lattice by (3.7, 6.1) m.
SCENE_ORIGIN = (700_003.7, 3_400_006.1)
SCENE_SHAPE = (90, 120)  # rows, cols
BANDS = ("B02", "B03", "B04", "B08", "B8A", "B11", "B12")


def _scene_bounds() -> tuple[float, float, float, float]:
    x0, y1 = SCENE_ORIGIN
    return (x0, y1 - 10 * SCENE_SHAPE[0], x0 + 10 * SCENE_SHAPE[1], y1)


def _write_scene(path: Path, *, crs: str = UTM, transform: Affine | None = None,
                 shape: tuple[int, int] = SCENE_SHAPE, seed: int = 0) -> Path:
    """A multi-band GeoTIFF named by band (uint16 DN): vegetation with a charred patch."""
    h, w = shape
    rng = np.random.default_rng(seed)
    veg = {"B02": 0.04, "B03": 0.07, "B04": 0.05, "B08": 0.35, "B8A": 0.36, "B11": 0.18, "B12": 0.09}
    burn = {"B02": 0.05, "B03": 0.06, "B04": 0.08, "B08": 0.10, "B8A": 0.11, "B11": 0.22, "B12": 0.25}
    scar = np.zeros(shape, bool)
    scar[h // 3: h // 3 + h // 4, w // 3: w // 3 + w // 4] = True
    data = np.stack([np.where(scar, burn[b], veg[b]) + rng.normal(0, 0.003, shape) for b in BANDS])
    dn = np.clip(data * 10000, 1, 65534).astype("uint16")
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=len(BANDS), dtype="uint16", crs=crs,
                       transform=transform or Affine(10, 0, SCENE_ORIGIN[0], 0, -10, SCENE_ORIGIN[1]),
                       nodata=0) as ds:
        ds.write(dn)
        for i, b in enumerate(BANDS, start=1):
            ds.set_band_description(i, b)
        ds.update_tags(SENSING_TIME="2022-08-24T03:35:41Z")
    return path


def _aoi_file(tmp_path: Path, bounds: tuple[float, float, float, float], crs: str = UTM) -> Path:
    p = tmp_path / "aoi.geojson"
    epsg = crs.split(":")[1]
    p.write_text(json.dumps({"type": "FeatureCollection",
                             "crs": {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{epsg}"}},
                             "features": [{"type": "Feature", "properties": {},
                                           "geometry": shapely.geometry.mapping(shapely.box(*bounds))}]}))
    return p


def _big_aoi_bounds(factor: float = 10.0) -> tuple[float, float, float, float]:
    """A box ``factor`` times the scene's width and height, the scene off its centre."""
    x0, y0, x1, y1 = _scene_bounds()
    w, h = x1 - x0, y1 - y0
    return (x0 - 3.3 * w, y0 - 5.1 * h, x0 - 3.3 * w + factor * w, y0 - 5.1 * h + factor * h)


def _aoi(bounds: tuple[float, float, float, float]):
    return load_aoi(shapely.box(*bounds), crs=UTM, source_crs=UTM, name="big")


def _on_lattice(value: float, origin: float, res: float) -> bool:
    k = (value - origin) / res
    return abs(k - round(k)) < 1e-6


def _assert_sub_window(pg) -> None:
    """The clipped grid is a window of the AOI grid: same resolution, same pixel edges."""
    g, a = pg.grid, pg.aoi_grid
    assert g.res == a.res and g.crs == a.crs
    assert _on_lattice(g.transform.c, a.transform.c, a.res[0]) and _on_lattice(g.transform.f, a.transform.f, a.res[1])
    col, row, w, h = pg.window
    assert (w, h) == (g.width, g.height)
    assert math.isclose(g.transform.c, a.transform.c + col * a.res[0])
    assert math.isclose(g.transform.f, a.transform.f - row * a.res[1])
    gb, ab = g.bounds, a.bounds
    assert ab[0] <= gb[0] and ab[1] <= gb[1] and gb[2] <= ab[2] and gb[3] <= ab[3]


def test_clipped_grid_is_the_scene_window_on_the_aoi_lattice(tmp_path):
    scene = _write_scene(tmp_path / "scene.tif")
    aoi = _aoi(_big_aoi_bounds())
    pg = processing_grid(aoi, 10.0, scene=scene)
    assert pg.clipped
    _assert_sub_window(pg)
    a = pg.aoi_grid
    sx0, sy0, sx1, sy1 = _scene_bounds()
    # expected by hand: the AOI lattice's edges just outside the scene's
    col0 = math.floor((sx0 - a.transform.c) / 10)
    row0 = math.floor((a.transform.f - sy1) / 10)
    col1 = math.ceil((sx1 - a.transform.c) / 10)
    row1 = math.ceil((a.transform.f - sy0) / 10)
    assert pg.window == (col0, row0, col1 - col0, row1 - row0)
    assert pg.grid.shape == (SCENE_SHAPE[0] + 1, SCENE_SHAPE[1] + 1)  # off the lattice: one more each way
    gx0, gy0, gx1, gy1 = pg.grid.bounds
    assert gx0 <= sx0 < gx0 + 10 and gy0 <= sy0 < gy0 + 10 and gx1 - 10 < sx1 <= gx1 and gy1 - 10 < sy1 <= gy1
    # 10x the scene each way: about 99 % of the AOI is outside it, said with the extent in km
    share = pg.share_outside()
    assert 0.985 < share < 0.995
    note = pg.notice()
    assert "extends beyond the satellite scene scene.tif" in note
    assert "1.21 x 0.91 km (121 x 91 pixels at 10 m)" in note
    assert "instead of the 12.01 x 9.01 km of the AOI plus margin_m" in note
    assert f"{100 * share:.1f}% of the AOI lies outside" in note
    assert "fire arrival times there are unknown" in note


def test_a_scene_on_the_lattice_gives_exactly_its_extent(tmp_path):
    scene = _write_scene(tmp_path / "scene.tif", transform=Affine(10, 0, 700_000, 0, -10, 3_400_000))
    pg = processing_grid(_aoi((690_000.0, 3_390_000.0, 720_000.0, 3_410_000.0)), 10.0, scene=scene)
    assert pg.grid.bounds == pytest.approx((700_000, 3_399_100, 701_200, 3_400_000))
    # at 30 m the scene's edges are not on the lattice: snapped outwards
    pg30 = processing_grid(_aoi((690_000.0, 3_390_000.0, 720_000.0, 3_410_000.0)), 30.0, scene=scene)
    _assert_sub_window(pg30)
    assert pg30.grid.bounds == pytest.approx((699_990, 3_399_090, 701_220, 3_400_020))


def test_scene_in_lonlat_with_a_utm_processing_crs(tmp_path):
    # the scene in EPSG:4326 near 106.4 E, 29.8 N (UTM 48N), the AOI 10x larger around it in UTM
    lon0, lat1, step = 106.38, 29.85, 1e-4
    scene = _write_scene(tmp_path / "scene_4326.tif", crs="EPSG:4326",
                         transform=Affine(step, 0, lon0, 0, -step, lat1), shape=(150, 200))
    lonlat = (lon0, lat1 - 150 * step, lon0 + 200 * step, lat1)
    utm = transform_bounds("EPSG:4326", UTM, *lonlat, densify_pts=21)
    w, h = utm[2] - utm[0], utm[3] - utm[1]
    aoi = _aoi((utm[0] - 4 * w, utm[1] - 4 * h, utm[0] + 6 * w, utm[1] + 6 * h))
    pg = processing_grid(aoi, 10.0, scene=scene)
    assert pg.clipped
    _assert_sub_window(pg)
    gb = pg.grid.bounds
    for i in range(2):  # the grid holds the reprojected scene, and is within one pixel of it
        assert gb[i] <= utm[i] < gb[i] + 10 + 1e-6
        assert gb[i + 2] - 10 - 1e-6 < utm[i + 2] <= gb[i + 2]
    # every point of the scene's outline (densified, so the curved edges count) is on the grid
    from pyproj import Transformer

    t = np.linspace(0, 1, 101)
    ring_lon = np.concatenate([lon0 + t * 200 * step, np.full(101, lonlat[2]), lon0 + t * 200 * step,
                               np.full(101, lon0)])
    ring_lat = np.concatenate([np.full(101, lonlat[1]), lonlat[1] + t * 150 * step, np.full(101, lat1),
                               lonlat[1] + t * 150 * step])
    x, y = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(ring_lon, ring_lat)
    assert (x >= gb[0]).all() and (x <= gb[2]).all() and (y >= gb[1]).all() and (y <= gb[3]).all()


def test_no_overlap_is_an_error_naming_both_bounds(tmp_path):
    scene = _write_scene(tmp_path / "scene.tif")
    aoi = _aoi((600_000.0, 3_300_000.0, 610_000.0, 3_310_000.0))  # 100 km away
    with pytest.raises(InputDataError) as info:
        processing_grid(aoi, 10.0, scene=scene)
    msg = str(info.value)
    assert "scene.tif does not overlap the AOI 'big'" in msg
    sx0, sy0, sx1, sy1 = _scene_bounds()
    assert f"({sx0:.0f}, {sy0:.0f}, {sx1:.0f}, {sy1:.0f})" in msg  # the scene, in the processing CRS
    assert "(600000, 3300000, 610000, 3310000)" in msg  # the AOI grid
    assert "EPSG:32648" in msg and "lon/lat" in msg and "satellite.scene" in msg


def test_no_overlap_stops_run_and_validate_before_anything_is_written(tmp_path, capsys):
    from geofire.cli.main import main

    scene = _write_scene(tmp_path / "scene.tif")
    aoi = _aoi_file(tmp_path, (600_000.0, 3_300_000.0, 610_000.0, 3_310_000.0))
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: far\naoi: {aoi}\ncrs: {UTM}\nreference_time: 2022-08-24T06:00:00Z\n"
                  f"resolution_m: 10\nsatellite:\n  scene: {scene}\n")
    assert main(["validate", str(wf)]) == 2
    assert "does not overlap the AOI" in capsys.readouterr().err
    out = tmp_path / "out"
    assert main(["run", str(wf), "--out", str(out)]) == 2
    assert "does not overlap the AOI" in capsys.readouterr().err
    assert not out.exists()


def test_a_scene_covering_the_aoi_changes_nothing(tmp_path):
    scene = _write_scene(tmp_path / "scene.tif")
    sx0, sy0, sx1, sy1 = _scene_bounds()
    aoi = _aoi((sx0 + 100, sy0 + 100, sx1 - 100, sy1 - 100))
    for margin in (0.0, 95.0):  # the margin still inside the scene
        pg = processing_grid(aoi, 10.0, margin, scene=scene)
        assert not pg.clipped and pg.window is None and pg.notice() is None and pg.share_outside() == 0.0
        assert pg.grid == aoi.grid(10.0, margin)
    # a scene exactly on the AOI grid's edges is no clipping either
    exact = _write_scene(tmp_path / "exact.tif", transform=Affine(10, 0, 700_000, 0, -10, 3_400_000))
    pg = processing_grid(_aoi((700_000.0, 3_399_100.0, 701_200.0, 3_400_000.0)), 10.0, scene=exact)
    assert not pg.clipped


def test_without_a_satellite_section_the_grid_is_the_aoi_grid(tmp_path):
    wf = _workflow(tmp_path, _big_aoi_bounds())
    pg = workflow_grid(wf)
    assert not pg.clipped and pg.grid == load_aoi(wf.aoi, crs=wf.crs).grid(10.0)


def test_an_unreadable_scene_leaves_the_aoi_grid_to_the_satellite_step(tmp_path):
    bad = tmp_path / "scene.tif"
    bad.write_bytes(b"not a raster")
    pg = processing_grid(_aoi(_big_aoi_bounds()), 10.0, scene=bad)
    assert not pg.clipped


def _workflow(tmp_path: Path, aoi_bounds, **fields) -> Workflow:
    data = {"name": "clip", "aoi": str(_aoi_file(tmp_path, aoi_bounds)), "crs": UTM,
            "reference_time": REF.isoformat(), "resolution_m": 10.0, **fields}
    return Workflow.model_validate(data, context={"base_dir": str(tmp_path)})


def test_resource_guard_counts_the_clipped_grid_and_says_so(tmp_path, monkeypatch):
    monkeypatch.delenv(MAX_GRID_PIXELS_ENV, raising=False)
    scene = _write_scene(tmp_path / "scene.tif")
    # one small scene under a continent-sized AOI: 4000 km x 3000 km at 10 m = 120 G pixels
    sx0, sy0, _, _ = _scene_bounds()
    huge = (sx0 - 2_000_000, sy0 - 1_500_000, sx0 + 2_000_000, sy0 + 1_500_000)
    refused = check_resources(_workflow(tmp_path, huge), out_root=tmp_path)
    assert len(refused) == 1 and refused[0].startswith("the grid would be 400001 x 300001 = 120 G pixels")
    notes: list[str] = []
    wf = _workflow(tmp_path, huge, satellite={"scene": str(scene)})
    assert check_resources(wf, out_root=tmp_path, notices=notes) == []
    (note,) = notes
    assert "clipped to the scene" in note and "121 x 91 pixels" in note and "4000 x 3000 km" in note
    assert "over 99.9% of the AOI lies outside" in note
    # clipped but still over a (small) limit: said with the clipped size
    (msg,) = check_resources(wf, out_root=tmp_path, max_pixels=1000)
    assert "the grid would be 121 x 91 = 11 k pixels" in msg and "clipped to the satellite scene" in msg


def test_validate_prints_the_clipping(tmp_path, capsys):
    from geofire.cli.main import main

    scene = _write_scene(tmp_path / "scene.tif")
    aoi = _aoi_file(tmp_path, _big_aoi_bounds())
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: clip\naoi: {aoi}\ncrs: {UTM}\nreference_time: 2022-08-24T06:00:00Z\n"
                  f"resolution_m: 10\nsatellite:\n  scene: {scene}\n")
    assert main(["validate", str(wf)]) == 0
    captured = capsys.readouterr()
    assert f"{wf}: OK" in captured.out
    assert f"{wf}: note: the AOI 'clip' extends beyond the satellite scene scene.tif" in captured.err


def test_extents_of_a_safe_a_band_folder_and_stac_items(tmp_path):
    from geofire.synth.safe import write_safe
    from geofire.testing.sentinel2 import synthetic_scene, to_native

    t10 = Affine(10, 0, 700_000, 0, -10, 3_400_000)
    sc = synthetic_scene((60, 60))
    dn = {b: np.clip(a * 10000 + 1000, 1, 65534).astype("uint16") for b, a in to_native(sc.bands).items()}
    safe = write_safe(tmp_path / "safe", level="L1C", baseline="05.10", sensing_time=REF, bands=dn, crs=UTM,
                      transform_10m=t10)
    (ext,) = scene_extents(safe)  # every band of the tile shares the one extent
    assert ext.bounds == pytest.approx((700_000, 3_399_400, 700_600, 3_400_000))
    assert rasterio.crs.CRS.from_wkt(ext.crs).to_epsg() == 32648
    # a folder of per-band files
    folder = tmp_path / "cogs"
    folder.mkdir()
    for b in ("B04", "B08", "B12"):
        _write_scene(folder / f"{b}.tif")
    (ext,) = scene_extents(folder)
    assert ext.bounds == pytest.approx(_scene_bounds())
    # a STAC item: its local asset's header; a remote asset's proj:bbox; else the item's bbox
    item = {"type": "Feature", "stac_version": "1.0.0", "id": "S2A_T48RYU_20220824", "bbox": [106.0, 29.0, 107.0, 30.0],
            "geometry": shapely.geometry.mapping(shapely.box(106.0, 29.0, 107.0, 30.0)),
            "properties": {"datetime": "2022-08-24T03:35:41Z"}, "links": [],
            "assets": {"B04": {"href": str(folder / "B04.tif"), "type": "image/tiff"}}}
    p = tmp_path / "local.json"
    p.write_text(json.dumps(item))
    assert scene_extents(p)[0].bounds == pytest.approx(_scene_bounds())
    item["assets"] = {"red": {"href": "https://example.invalid/B04.tif", "proj:code": UTM,
                              "proj:bbox": [699_960, 3_290_220, 809_760, 3_400_020]}}
    p.write_text(json.dumps(item))
    (ext,) = scene_extents(p)
    assert ext.bounds == (699_960, 3_290_220, 809_760, 3_400_020) and ext.crs == UTM
    item["assets"] = {"red": {"href": "https://example.invalid/B04.tif"}}
    p.write_text(json.dumps(item))
    (ext,) = scene_extents(p)
    assert ext.bounds == (106.0, 29.0, 107.0, 30.0) and ext.crs == "EPSG:4326"


def test_end_to_end_products_on_the_clipped_grid_and_the_notice_in_the_manifest(tmp_path, capsys):
    from geofire.cli.main import main

    scene = _write_scene(tmp_path / "scene.tif")
    aoi_bounds = _big_aoi_bounds()
    aoi = _aoi_file(tmp_path, aoi_bounds)
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: clip\naoi: {aoi}\ncrs: {UTM}\nreference_time: 2022-08-24T06:00:00Z\n"
                  f"resolution_m: 10\nsatellite:\n  scene: {scene}\n  quicklooks: false\n"
                  "  burned_area: {method: nbr2, min_mapping_unit_m2: 0}\n"
                  "  active_fire: {algorithms: [sentinel_hub], primary: sentinel_hub}\n  smoke: {enabled: false}\n"
                  "outputs: {qgis_project: false, quicklooks: false, animation: false, print_map: false, "
                  "web_map: false, sld: false}\n")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "extends beyond the satellite scene scene.tif" in err
    expected = processing_grid(_aoi(aoi_bounds), 10.0, scene=scene).grid
    assert expected.shape == (91, 121)
    rasters = sorted((out / "latest" / "rasters").glob("*.tif"))
    assert rasters
    for path in [*rasters, out / "latest/work/s2_stack.tif", out / "latest/work/s2_masks.tif"]:
        with rasterio.open(path) as ds:
            assert (ds.height, ds.width) == expected.shape, path.name
            assert ds.transform.almost_equals(expected.transform), path.name
    with rasterio.open(out / "latest/rasters/burned_area.tif") as ds:
        codes = ds.read(1)
    assert (codes == 1).sum() > 0 and (codes != 255).mean() > 0.95  # the clipped grid is the scene
    manifest = json.loads((out / "latest/manifest.json").read_text())
    sat = next(s for s in manifest["steps"] if s["name"] == "satellite")
    (clip_note,) = [n for n in sat["notices"] if "extends beyond" in n["message"]]
    assert clip_note["kind"] == "partial" and "lies outside the scene" in clip_note["message"]
    # a rerun reuses every step and says the notice again
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    assert "extends beyond the satellite scene" in capsys.readouterr().err
    manifest = json.loads((out / "latest/manifest.json").read_text())
    assert {s["status"] for s in manifest["steps"]} == {"skipped"}


def test_every_step_gets_the_same_grid_and_the_cache_key_holds_it(tmp_path):
    from geofire.workflow.fingerprint import FingerprintCache
    from geofire.workflow.runner import _shared_key, make_context

    scene = _write_scene(tmp_path / "scene.tif")
    wf = _workflow(tmp_path, _big_aoi_bounds(), satellite={"scene": str(scene)})
    pg = workflow_grid(wf)
    grids = {name: make_context(wf, name, run_dir=tmp_path / "run").grid()
             for name in ("satellite", "fire_products", "export")}
    assert all(g == pg.grid for g in grids.values())
    fps = FingerprintCache()
    assert _shared_key(wf, wf.to_json(), fps, pg.window)["grid_window"] == list(pg.window)
    assert "grid_window" not in _shared_key(wf, wf.to_json(), fps, None)  # unclipped runs: the key as before
