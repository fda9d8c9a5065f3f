"""Readers for per-band COG folders, multi-band GeoTIFF/ENVI (real BC files), STAC items and
catalogs; block-wise ingest equals a whole-array read."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, write_raster
from geofire.sentinel2.bands import canonical_band
from geofire.sentinel2.ingest import ingest
from geofire.sentinel2.readers import open_source
from geofire.sentinel2.stack import load_stack, read_scene

DATA = Path(__file__).parent / "data" / "sentinel2"
BC_FIRE = DATA / "bc-2023-05-14-active-fire" / "G90292_20230514.tif"
C50929 = DATA / "bc-C50929-burn-scar" / "C50929_mrap_prepost.bin"
GRID = GeoGrid(40, 30, Affine(10, 0, 500000, 0, -10, 4000300), "EPSG:32633")


def _band(value: float, dtype: str = "uint16") -> np.ndarray:
    rng = np.random.default_rng(int(value * 1000))
    if dtype == "uint16":
        return (rng.integers(0, 200, GRID.shape) + value * 10000).astype("uint16")
    return (rng.uniform(0, 0.01, GRID.shape) + value).astype("float32")


@pytest.mark.parametrize("label, expected", [
    ("B2", "B02"), ("B02", "B02"), ("b8a", "B8A"), ("B8A_20m", "B8A"), ("swir22", "B12"), ("nir08", "B8A"),
    ("blue", "B02"), ("20230514 20m: B12 2190nm", "B12"), ("pst 20260810 20m: B9 945nm MRAP", "B09"),
    ("T48RYU_20220824T033541_B11_20m", "B11"), ("hint bcws_perimeter", None), ("B13", None), ("", None),
])
def test_canonical_band(label, expected):
    assert canonical_band(label) == expected


@pytest.mark.parametrize("naming", ["band", "stac", "tile"])
def test_cog_folder(tmp_path, naming):
    names = {"B02": ("B02", "blue"), "B04": ("B04", "red"), "B8A": ("B8A", "nir08"), "B12": ("B12", "swir22")}
    values = {"B02": 0.05, "B04": 0.07, "B8A": 0.3, "B12": 0.12}
    for b, (bn, stac) in names.items():
        stem = {"band": bn, "stac": stac, "tile": f"T33TVM_20230701T100000_{bn}_10m"}[naming]
        write_raster(tmp_path / f"{stem}.tif", _band(values[b]), GRID, nodata=0,
                     tags={"PROCESSING_BASELINE": "03.01"} if b == "B02" else None)
    (tmp_path / "readme.txt").write_text("not a raster")
    src = open_source(tmp_path)
    assert src.kind == "folder" and src.band_names == ["B02", "B04", "B8A", "B12"]
    s = read_scene(src, GRID)
    for b, v in values.items():
        assert np.nanmin(s[b]) >= v - 1e-6 and np.nanmax(s[b]) <= v + 0.02 + 1e-6


def test_cog_folder_with_baseline_offset(tmp_path):
    write_raster(tmp_path / "B12.tif", np.full(GRID.shape, 3000, "uint16"), GRID, nodata=0,
                 tags={"PROCESSING_BASELINE": "05.10", "SENSING_TIME": "2023-07-01T10:00:00Z"})
    src = open_source(tmp_path)
    assert src.bands["B12"].offset == -1000
    assert src.info.sensing_time == datetime(2023, 7, 1, 10, tzinfo=UTC)
    np.testing.assert_allclose(read_scene(src, GRID)["B12"], 0.2, atol=1e-6)
    # an explicit dn_offset overrides
    np.testing.assert_allclose(read_scene(open_source(tmp_path, dn_offset=0), GRID)["B12"], 0.3, atol=1e-6)


def test_float_reflectance_folder_is_not_rescaled(tmp_path):
    write_raster(tmp_path / "B11.tif", _band(0.2, "float32"), GRID)
    src = open_source(tmp_path)
    assert src.bands["B11"].scale == 1.0
    s = read_scene(src, GRID)
    assert 0.2 <= np.nanmin(s["B11"]) and np.nanmax(s["B11"]) <= 0.21


def test_folder_errors(tmp_path):
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(InputDataError, match="no band files"):
        open_source(tmp_path)
    write_raster(tmp_path / "B02.tif", _band(0.1), GRID)
    write_raster(tmp_path / "blue.tif", _band(0.1), GRID)
    with pytest.raises(InputDataError, match="two files for band B02"):
        open_source(tmp_path)


def test_real_multiband_geotiff_bc():
    src = open_source(BC_FIRE, dn_scale=10000, dn_offset=0)
    assert src.kind == "multiband" and src.band_names == ["B09", "B11", "B12"]
    assert src.info.sensing_time == datetime(2023, 5, 14, tzinfo=UTC)
    s = read_scene(src, GeoGrid.from_file(BC_FIRE))
    with rasterio.open(BC_FIRE) as ds:
        raw = ds.read(3)
    np.testing.assert_allclose(s["B12"], raw / 10000.0, rtol=1e-6)
    assert np.nanmax(s["B12"]) == pytest.approx(1.6112)  # the saturated flaming front is kept


def test_real_envi_c50929_and_band_name_override():
    src = open_source(C50929)
    assert src.band_names == ["B09", "B11", "B12"]  # from "pst 20260810 20m: B12 2190nm MRAP" etc.
    assert src.bands["B12"].index == 1 and src.bands["B09"].index == 3
    assert src.info.sensing_time == datetime(2026, 8, 10, tzinfo=UTC)
    assert src.bands["B12"].scale == 10000.0  # float DNs > 1.5 -> x 10000
    other = open_source(C50929, band_names=["B11", "B12", "B8A"])
    assert other.bands["B8A"].index == 3
    with pytest.raises(InputDataError, match="lists 2 names but the file has 3 bands"):
        open_source(C50929, band_names=["B11", "B12"])


def test_multiband_without_band_names_is_a_clear_error(tmp_path):
    p = write_raster(tmp_path / "x.tif", np.ones((2, *GRID.shape), "float32"), GRID, descriptions=["a", "b"])
    with pytest.raises(InputDataError, match="band_names"):
        open_source(p)


def _stac_item(tmp_path: Path, item_id: str, when: datetime, value: float, *, scale: bool) -> Path:
    import pystac

    folder = tmp_path / item_id
    folder.mkdir()
    item = pystac.Item(item_id, geometry=None, bbox=None, datetime=when,
                       properties={"platform": "sentinel-2b", "s2:mgrs_tile": "33TVM",
                                   "s2:processing_baseline": "05.09"})
    for key in ("blue", "swir22", "scl"):
        arr = np.full(GRID.shape, 9 if key == "scl" else int(value * 10000 + 1000),
                      "uint16" if key != "scl" else "uint8")
        write_raster(folder / f"{key}.tif", arr, GRID, nodata=0 if key != "scl" else None)
        extra = {"raster:bands": [{"scale": 0.0001, "offset": -0.1, "nodata": 0}]} if scale and key != "scl" else {}
        item.add_asset(key, pystac.Asset(f"./{key}.tif", media_type=pystac.MediaType.COG, extra_fields=extra))
    item.add_asset("thumbnail", pystac.Asset("./thumb.png", media_type=pystac.MediaType.PNG))
    p = folder / f"{item_id}.json"
    item.set_self_href(str(p))
    item.make_asset_hrefs_relative()
    item.save_object(include_self_link=False, dest_href=str(p))
    return p


@pytest.mark.parametrize("scale", [True, False])
def test_stac_item(tmp_path, scale):
    p = _stac_item(tmp_path, "S2B_33TVM_20230701_0_L2A", datetime(2023, 7, 1, 10, tzinfo=UTC), 0.2, scale=scale)
    src = open_source(p)
    assert src.kind == "stac" and src.band_names == ["B02", "B12"] and src.scl is not None
    assert src.info.platform == "Sentinel-2B" and src.info.tile == "T33TVM" and src.info.level == "L2A"
    s = read_scene(src, GRID)
    np.testing.assert_allclose(s["B12"], 0.2, atol=1e-6)  # (DN - 1000) / 10000 either way
    assert (s.masks == 1).all()  # SCL 9 = cloud high probability


def test_stac_catalog_picks_latest_or_named_item(tmp_path):
    import pystac

    cat = pystac.Catalog("s2", "test catalog")
    for iid, day, v in [("S2A_A_L2A", 1, 0.1), ("S2A_B_L2A", 11, 0.3)]:
        p = _stac_item(tmp_path, iid, datetime(2023, 7, day, 10, tzinfo=UTC), v, scale=True)
        cat.add_item(pystac.Item.from_file(str(p)))
    cat.normalize_hrefs(str(tmp_path / "catalog"))
    cat.save(catalog_type=pystac.CatalogType.SELF_CONTAINED)
    cpath = tmp_path / "catalog" / "catalog.json"
    latest = read_scene(open_source(cpath), GRID)
    np.testing.assert_allclose(latest["B12"], 0.3, atol=1e-6)
    first = read_scene(open_source(cpath, item_id="S2A_A_L2A"), GRID)
    np.testing.assert_allclose(first["B12"], 0.1, atol=1e-6)
    with pytest.raises(InputDataError, match="no item"):
        open_source(cpath, item_id="nope")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"type": "Feature"}))
    with pytest.raises(InputDataError, match="STAC"):
        open_source(bad)


def test_blockwise_ingest_equals_whole_read(tmp_path):
    """Ingest in 64-px blocks gives the same stack as one whole-grid read (bilinear, 20 -> 10 m)."""
    src = open_source(BC_FIRE, dn_scale=10000, dn_offset=0)
    g = GeoGrid.from_bounds((480000, 6434000, 482300, 6436100), 10, "EPSG:32610")  # 230 x 210 px, 10 m
    whole = read_scene(src, g)
    ingest(src, g, tmp_path / "stack.tif", tmp_path / "masks.tif", block=64)
    back = load_stack(tmp_path / "stack.tif", tmp_path / "masks.tif")
    assert back.grid.same_as(g)
    for b in whole.bands:
        np.testing.assert_allclose(back[b], whole[b], rtol=1e-6, atol=1e-7)
    with rasterio.open(tmp_path / "stack.tif") as ds:
        assert ds.descriptions == ("B09", "B11", "B12")
        assert ds.tags()["SENSING_TIME"] == "2023-05-14T00:00:00Z"
        assert np.isnan(ds.nodata)
    assert back.masks is not None and (back.masks == 0).all()
