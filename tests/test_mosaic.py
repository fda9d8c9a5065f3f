"""Several tiles of one pass mosaicked into one scene, against the uncut scene they were cut from.

The real BC active-fire subset (400 x 400 pixels at 20 m, UTM 10N, bands B09/B11/B12) is cut
into two overlapping tiles; the eastern one is reprojected into the neighbouring UTM zone
(9N), as the tiles of a pass straddling a zone boundary are delivered.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine
from rasterio.warp import Resampling, calculate_default_transform, reproject, transform_bounds

from geofire.aoi import load_aoi
from geofire.cli.main import main
from geofire.errors import InputDataError
from geofire.grid import GeoGrid
from geofire.processing_grid import processing_grid
from geofire.sentinel2.ingest import ingest
from geofire.sentinel2.mosaic import MosaicTile, mosaic_tiles, one_pass_time, scene_tiles
from geofire.sentinel2.readers import open_source, scene_extents

BC = Path(__file__).parent / "data" / "sentinel2" / "bc-2023-05-14-active-fire" / "G90292_20230514.tif"
BANDS = ("B09", "B11", "B12")
#: tile A: columns [0, CUT_A) in the scene's own zone; tile B: columns [CUT_B, 400) in zone 9N
CUT_A, CUT_B = 260, 200


def _band_folder(folder: Path, data: np.ndarray, transform: Affine, crs: str) -> Path:
    folder.mkdir(parents=True)
    for name, band in zip(BANDS, data, strict=True):
        with rasterio.open(folder / f"{name}.tif", "w", driver="GTiff", width=band.shape[1], height=band.shape[0],
                           count=1, dtype="float32", crs=crs, transform=transform, nodata=0) as ds:
            ds.write(band.astype("float32"), 1)
    return folder


def _scene_and_tiles(tmp: Path, date_b: str = "20230514", shift_b_m: float = 0.0) -> tuple[Path, Path, Path]:
    """(whole scene, tile A, tile B) as band folders named with their sensing date."""
    with rasterio.open(BC) as ds:
        data, t, crs = ds.read(), ds.transform, ds.crs.to_string()
    whole = _band_folder(tmp / "whole" / "S2_20230514_whole", data, t, crs)
    a = _band_folder(tmp / "tiles" / "S2_20230514_A", data[:, :, :CUT_A], t, crs)
    part = data[:, :, CUT_B:]
    t_part = t * Affine.translation(CUT_B, 0)
    h, w = part.shape[1:]
    left, top = t_part.c, t_part.f
    dst_t, dw, dh = calculate_default_transform(crs, "EPSG:32609", w, h, left, top - 20 * h, left + 20 * w, top,
                                                resolution=20)
    out = np.zeros((len(BANDS), dh, dw), dtype="float32")
    reproject(part, out, src_transform=t_part, src_crs=crs, dst_transform=dst_t, dst_crs="EPSG:32609",
              resampling=Resampling.bilinear, src_nodata=0, dst_nodata=0)
    b = _band_folder(tmp / "tiles" / f"S2_{date_b}_B", out, dst_t * Affine.translation(shift_b_m / 20, 0),
                     "EPSG:32609")
    return whole, a, b


def _read(path: Path) -> np.ndarray:
    with rasterio.open(path) as ds:
        return ds.read()


def _tile(path: Path) -> MosaicTile:
    return MosaicTile(path.name, open_source(path), scene_extents(path))


def test_two_tiles_in_two_utm_zones_mosaic_to_the_uncut_scene(tmp_path):
    whole, a, b = _scene_and_tiles(tmp_path)
    grid = GeoGrid.from_file(str(whole / "B12.tif"))
    ingest(open_source(whole), grid, tmp_path / "ref_stack.tif", tmp_path / "ref_masks.tif", block=128)
    # tile B first in the list: tile A still wins where both have data, since it needs no reprojection
    res = mosaic_tiles([_tile(b), _tile(a)], grid, tmp_path / "stack.tif", tmp_path / "masks.tif",
                       tmp_path / "tile.tif", block=128)
    ref, got = _read(tmp_path / "ref_stack.tif"), _read(tmp_path / "stack.tif")
    tile = _read(tmp_path / "tile.tif")[0]
    assert (tile[:, :CUT_A] == 2).all()  # tile A (listed second): exact copy, no resampling
    np.testing.assert_array_equal(got[:, :, :CUT_A], ref[:, :, :CUT_A])
    east = tile[:, CUT_A:] == 1  # tile B: warped into zone 9N and back
    assert east.mean() > 0.99
    rel = np.abs(got[:, :, CUT_A:][:, east] - ref[:, :, CUT_A:][:, east]) / ref[:, :, CUT_A:][:, east]
    assert np.median(rel) < 0.02 and np.quantile(rel, 0.99) < 0.25  # two bilinear warps smooth the texture
    assert res.taken == {"S2_20230514_A": pytest.approx(CUT_A / 400, abs=1e-3),
                         "S2_20230514_B": pytest.approx(east.sum() / 160000, abs=1e-4)}
    assert res.covers["S2_20230514_A"] == pytest.approx(CUT_A / 400, abs=1e-3)
    assert res.covers["S2_20230514_B"] == pytest.approx((400 - CUT_B) / 400, abs=0.01)
    assert res.unfilled < 0.01 and res.dropped == []
    with rasterio.open(tmp_path / "stack.tif") as ds:
        assert list(ds.descriptions) == list(BANDS)
        assert ds.tags()["SENSING_TIME"] == "2023-05-14T00:00:00Z"
        assert json.loads(ds.tags()["MOSAIC_TILES"]) == ["S2_20230514_B", "S2_20230514_A"]  # as listed


def test_a_clear_pixel_wins_over_a_cloudy_or_empty_one_and_a_cloud_is_kept_where_no_tile_is_clear(tmp_path):
    grid = GeoGrid(20, 10, Affine(20, 0, 500000, 0, -20, 5000000), "EPSG:32610")
    clear = np.full((3, 10, 20), 2000.0, "float32")
    first = clear.copy()
    first[:, :, 15:] = 0  # no data on the right
    # the Sentinel Hub cloud test (B02 > 0.5) marks the cloud: add the blue bands to both tiles
    blue = np.full((10, 20), 800.0, "float32")
    blue_cloudy = blue.copy()
    blue_cloudy[:, :5] = 6000.0  # tile 1 cloudy on the left
    blue2 = blue.copy()
    blue2[:, :2] = 6000.0  # tile 2 cloudy on the two leftmost columns
    second = clear * 1.5
    paths = []
    for k, (vals, b2) in enumerate(((first, blue_cloudy), (second, blue2)), start=1):
        f = tmp_path / f"S2_20230514_{k}"
        f.mkdir()
        for name, band in (("B02", b2), ("B03", blue), *zip(BANDS, vals, strict=True)):
            with rasterio.open(f / f"{name}.tif", "w", driver="GTiff", width=20, height=10, count=1,
                               dtype="float32", crs="EPSG:32610", transform=grid.transform, nodata=0) as ds:
                ds.write(band, 1)
        paths.append(f)
    mosaic_tiles([_tile(p) for p in paths], grid, tmp_path / "s.tif", tmp_path / "m.tif", tmp_path / "t.tif")
    tile, masks, b12 = _read(tmp_path / "t.tif")[0], _read(tmp_path / "m.tif")[0], _read(tmp_path / "s.tif")[-1]
    assert (tile[:, 5:15] == 1).all()  # both clear: the first listed
    assert (tile[:, 2:5] == 2).all() and (tile[:, 15:] == 2).all()  # tile 1 cloudy or empty there
    assert (tile[:, :2] == 1).all() and (masks[:, :2] == 1).all()  # cloudy in both: the first, as cloud
    np.testing.assert_allclose(b12[:, 2:5], 0.3)
    np.testing.assert_allclose(b12[:, 5:15], 0.2)


def test_tiles_of_different_passes_are_refused_with_what_to_do(tmp_path):
    _, a, b = _scene_and_tiles(tmp_path, date_b="20230517")
    grid = GeoGrid.from_file(str(a / "B12.tif"))
    with pytest.raises(InputDataError, match=r"not one satellite pass.*3\.0 days.*satellite\.pre_fire.*separately"):
        mosaic_tiles([_tile(a), _tile(b)], grid, tmp_path / "s.tif", tmp_path / "m.tif")
    t0 = datetime(2023, 5, 14, 19, 3, tzinfo=UTC)
    assert one_pass_time([("a", t0 + timedelta(seconds=5)), ("b", t0), ("c", None)]) == t0
    with pytest.raises(InputDataError, match="within 30 minutes"):
        one_pass_time([("a", t0), ("b", t0 + timedelta(minutes=31))])
    assert not (tmp_path / "s.tif").exists()


def test_the_grid_is_clipped_to_the_union_of_the_tiles_footprints(tmp_path):
    whole, a, b = _scene_and_tiles(tmp_path)
    far = _scene_and_tiles(tmp_path / "far", shift_b_m=200_000)[2]  # a tile beside the AOI
    with rasterio.open(BC) as ds:
        x0, y0, x1, y1 = ds.bounds
    aoi_file = tmp_path / "aoi.geojson"
    ring = [[x0 - 3000, y0 - 3000], [x1 + 3000, y0 - 3000], [x1 + 3000, y1 + 3000], [x0 - 3000, y1 + 3000],
            [x0 - 3000, y0 - 3000]]
    aoi_file.write_text(json.dumps({"type": "FeatureCollection",
                                    "crs": {"type": "name", "properties": {"name": "EPSG:32610"}},
                                    "features": [{"type": "Feature", "properties": {},
                                                  "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    aoi = load_aoi(aoi_file, crs="EPSG:32610")
    one = processing_grid(aoi, 20, scene=whole)
    assert one.window == (150, 150, 400, 400)
    # tile B's own extent (a square in zone 9N) is a tilted square in 10N: its corners widen the union
    with rasterio.open(b / "B12.tif") as ds:
        bx0, by0, bx1, by1 = transform_bounds(ds.crs, "EPSG:32610", *ds.bounds, densify_pts=21)
    gx0, gy1 = x0 - 3000, y1 + 3000  # the AOI grid's corner (no margin, edges on multiples of 20 m)
    c0, r0 = 150, math.floor((gy1 - by1) / 20)
    c1, r1 = math.ceil((bx1 - gx0) / 20), math.ceil((gy1 - by0) / 20)
    union = (c0, r0, c1 - c0, r1 - r0)
    assert r0 < 150 and c1 > 550 and r1 > 550  # wider than the scene on three sides
    assert processing_grid(aoi, 20, scene=[a, b]).window == union
    assert processing_grid(aoi, 20, scene=[a, b, far]).window == union  # the far tile does not widen it
    assert processing_grid(aoi, 20, scene=a.parent).window == union  # a folder of tiles
    assert processing_grid(aoi, 20, scene=[a]).window == (150, 150, CUT_A, 400)
    assert scene_tiles(a.parent) == [a, b] and scene_tiles(a) == [a]
    # the far tile has no data on the grid: said and dropped
    far_tile = MosaicTile("far", open_source(far), scene_extents(far))
    res = mosaic_tiles([_tile(a), _tile(b), far_tile], one.grid, tmp_path / "s.tif", tmp_path / "m.tif")
    assert res.dropped == ["far"] and set(res.covers) == {"S2_20230514_A", "S2_20230514_B"}


def _workflow(tmp: Path, scene: str, name: str) -> Path:
    wf = tmp / f"{name}.yaml"
    wf.write_text(f"name: {name}\naoi: {Path(__file__).parents[1] / 'aoi' / 'bc-2023-05-14-active-fire.geojson'}\n"
                  "crs: EPSG:32610\nreference_time: 2023-05-14T00:00:00Z\nresolution_m: 20\nmargin_m: 0\n"
                  f"satellite:\n  scene: {scene}\n  dn_scale: 10000\n  dn_offset: 0\n  quicklooks: false\n"
                  "  active_fire: {min_votes: 2, biome: boreal_forest, nir_band: B09}\n"
                  "  burned_area: {method: nbr2}\n")
    return wf


def test_the_satellite_step_on_two_tiles_gives_the_fire_products_of_the_whole_scene(tmp_path):
    from geofire.stages.satellite_steps import run_fire_products, run_satellite
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    whole, a, b = _scene_and_tiles(tmp_path)
    runs, notices = {}, {}
    for name, scene in (("whole", str(whole)), ("tiles", f"[{a}, {b}]"), ("folder", str(a.parent))):
        run_dir = tmp_path / f"run_{name}"
        ctx = make_context(load_workflow(_workflow(tmp_path, scene, name)), "satellite", run_dir=run_dir)
        ctx.inputs.update(run_satellite(ctx))
        ctx.inputs.update(run_fire_products(ctx))
        runs[name], notices[name] = ctx.inputs, [n.message for n in ctx.notices]
    said = [m for m in notices["tiles"] if "mosaic of 2 tiles" in m]
    assert len(said) == 1 and "S2_20230514_A covers 65% of the grid (65% taken from it)" in said[0]
    assert "S2_20230514_B covers 50% of the grid (35% taken from it)" in said[0]
    fire = {k: _read(r["active_fire"])[0] for k, r in runs.items()}
    burned = {k: _read(r["burned_area"])[0] for k, r in runs.items()}
    assert fire["whole"].sum() > 40  # the real flaming front, on both sides of the seam
    assert fire["whole"][:, :CUT_A].sum() > 10 and fire["whole"][:, CUT_A:].sum() > 10
    np.testing.assert_array_equal(fire["tiles"], fire["folder"])
    # where tile A gives the pixels (no resampling): the same fire and burned area, pixel for pixel
    np.testing.assert_array_equal(fire["tiles"][:, :CUT_A], fire["whole"][:, :CUT_A])
    np.testing.assert_array_equal(burned["tiles"][:, :CUT_A], burned["whole"][:, :CUT_A])
    # east of the seam the reflectance was warped twice (into zone 9N and back): the same fire
    # and scar up to edge pixels
    f_w, f_t = fire["whole"] == 1, fire["tiles"] == 1
    assert f_t.sum() == pytest.approx(f_w.sum(), rel=0.15) and (f_w & f_t).sum() / (f_w | f_t).sum() > 0.7
    assert (burned["tiles"] == 1).sum() == pytest.approx((burned["whole"] == 1).sum(), rel=0.1)
    with rasterio.open(runs["tiles"]["scene_tile"]) as ds:
        tile = ds.read(1)
    assert set(np.unique(tile)) <= {0, 1, 2} and (tile[:, :CUT_A] == 1).all() and (tile[:, CUT_A:] == 2).mean() > 0.99
    assert "scene_tile" not in runs["whole"]
    assert not list((tmp_path / "run_tiles" / "work").glob("mosaic_tile_*"))  # staging removed


def test_a_list_of_tiles_of_different_passes_fails_the_run_with_what_to_do(tmp_path, capsys):
    _, a, b = _scene_and_tiles(tmp_path, date_b="20230517")
    assert main(["-q", "run", str(_workflow(tmp_path, f"[{a}, {b}]", "passes")), "--out", str(tmp_path / "o")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "not one satellite pass" in err and "satellite.pre_fire" in err


def test_the_resource_guard_counts_the_staged_tiles(tmp_path, monkeypatch):
    import shutil

    from test_resources import Usage, _wf

    from geofire.workflow.resources import check_resources

    tiles = [tmp_path / "a.tif", tmp_path / "b.tif"]
    for t in tiles:
        t.write_bytes(b"")
    wf = _wf(tmp_path, resolution_m=10.0, satellite={"scene": [str(t) for t in tiles]})
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(1, 0, 10**9))
    (msg,) = check_resources(wf, out_root=tmp_path)
    # the mosaic + 2 staged tiles: 3 x 50 M pixels x (13 bands x 4 + 1) bytes = 7.95 GB
    assert "7.95 GB" in msg and "plus 2 mosaic tiles at most" in msg


def test_a_tile_given_as_a_stac_item_mosaics_like_its_band_folder(tmp_path):
    _, a, b = _scene_and_tiles(tmp_path)
    item = tmp_path / "tiles" / "S2_B.json"
    item.write_text(json.dumps({
        "type": "Feature", "stac_version": "1.0.0", "id": "S2_B", "geometry": None,
        "properties": {"datetime": "2023-05-14T00:00:00Z"}, "links": [],
        "assets": {n: {"href": f"./{b.name}/{n}.tif", "type": "image/tiff"} for n in BANDS}}))
    grid = GeoGrid.from_file(str(BC))
    for name, tile_b in (("folder", b), ("item", item)):
        mosaic_tiles([_tile(a), _tile(tile_b)], grid, tmp_path / f"{name}.tif", tmp_path / f"{name}_m.tif")
    np.testing.assert_array_equal(_read(tmp_path / "item.tif"), _read(tmp_path / "folder.tif"))
    assert scene_tiles(a.parent) == [a, b, item]


def test_pre_fire_auto_with_a_mosaic_takes_the_older_pass_beside_the_first_tile(tmp_path):
    from geofire.stages.satellite_steps import run_satellite
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    whole, a, b = _scene_and_tiles(tmp_path)
    older = a.parent / "S2_20230510_older"
    whole.rename(older)  # an earlier pass of the whole place, beside the tiles
    wf = _workflow(tmp_path, f"[{a}, {b}]", "prepost").read_text() + "  pre_fire: auto\n"
    (tmp_path / "prepost.yaml").write_text(wf)
    ctx = make_context(load_workflow(tmp_path / "prepost.yaml"), "satellite", run_dir=tmp_path / "run")
    out = run_satellite(ctx)
    with rasterio.open(out["pre_fire_date"]) as ds:
        dates = np.unique(ds.read(1))
    assert dates.tolist() == [20230510]  # the tiles themselves are the post-fire pass, not its reference
    assert "scene_tile" in out


def test_two_safe_tiles_of_one_datatake_a_cloud_in_one_scl_is_filled_from_the_other(tmp_path):
    """Two L2A .SAFE tiles (synthetic, written in the ESA layout) overlapping by 48 columns: the
    first tile's SCL says cloud over part of the overlap, the second sees the ground there."""
    from geofire.synth.safe import reflectance_to_dn, write_safe
    from geofire.testing.sentinel2 import scl_native, synthetic_scene, to_native

    cloud = (slice(60, 120), slice(108, 138))
    cloudy = synthetic_scene((240, 240), fire=[(slice(20, 30), slice(20, 30))], cloud=[cloud], seed=1)
    clear = synthetic_scene((240, 240), fire=[(slice(20, 30), slice(20, 30))], seed=1)
    t0 = datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC)
    crs, t10 = "EPSG:32648", Affine(10, 0, 600000, 0, -10, 3300000)

    def safe(scene, cols: slice, tile: str, dt: float) -> Path:
        bands = {b: a[:, cols] for b, a in scene.bands.items()}
        dn = {b: reflectance_to_dn(a, "05.10") for b, a in to_native(bands).items()}
        return write_safe(tmp_path / tile, level="L2A", baseline="05.10", sensing_time=t0 + timedelta(seconds=dt),
                          bands=dn, crs=crs, transform_10m=t10 * Affine.translation(cols.start, 0), tile=tile,
                          scl=scl_native(scene.scl[:, cols]))

    first, second = safe(cloudy, slice(0, 144), "T48RXU", 0), safe(clear, slice(96, 240), "T48RYU", 4)
    whole = safe(clear, slice(0, 240), "T48RZU", 0)
    grid = GeoGrid(240, 240, t10, crs)
    bands = ["B04", "B08", "B11", "B12"]
    ingest(open_source(whole), grid, tmp_path / "ref.tif", tmp_path / "ref_m.tif", bands=bands)
    res = mosaic_tiles([_tile(first), _tile(second)], grid, tmp_path / "s.tif", tmp_path / "m.tif",
                       tmp_path / "t.tif", bands=bands)
    tile, masks = _read(tmp_path / "t.tif")[0], _read(tmp_path / "m.tif")[0]
    got, ref = _read(tmp_path / "s.tif"), _read(tmp_path / "ref.tif")
    inner = (slice(62, 118), slice(110, 136))  # the cloud, off its 20 m SCL pixels' edge
    assert (tile[inner] == 2).all() and (masks[inner] == 0).all()  # clear from the second tile
    np.testing.assert_array_equal(got[(slice(None), *inner)], ref[(slice(None), *inner)])
    assert (tile[:, :96] == 1).all() and (tile[:, 150:] == 2).all()
    np.testing.assert_array_equal(got[:2, :, :90], ref[:2, :, :90])  # the 10 m bands of the first tile
    assert res.info.tile == "T48RXU+T48RYU" and res.info.sensing_time == t0
    assert res.covers == {first.name: 0.6, second.name: 0.6}
