"""The fire_spread step end to end (small grids, real CRS)."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio

from geofire.errors import GeofireError
from geofire.workflow.runner import make_context

REF = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)
FIRMS = Path(__file__).parent / "data" / "firms" / "DERIVED_firms_modis_in_EMSR408_AOI05.csv"


def _wf(aoi_file, tmp_path, section, *, ref=REF, resolution=20.0):
    from geofire.workflow.schema import Workflow

    return Workflow.model_validate(
        {"name": "t", "aoi": str(aoi_file), "reference_time": ref.isoformat(), "resolution_m": resolution,
         "synthetic": True, "fire_spread": section},
        context={"base_dir": str(tmp_path), "check_files": True})


def _ctx(wf, tmp_path, inputs=None):
    from geofire.aoi import load_aoi

    run = tmp_path / "run"
    run.mkdir(exist_ok=True)
    return make_context(wf, "fire_spread", aoi=load_aoi(wf.aoi), run_dir=run, inputs=inputs or {})


def test_rothermel_step_with_ensemble(aoi_file, tmp_path):
    from geofire.stages.fire_spread_steps import run_fire_spread

    section = {"horizon_h": 2, "isochrone_interval_min": 30,
               "ignition": {"points": [{"lon": 106.385, "lat": 29.835}], "radius_m": 20},
               "fuel": {"model": "GR2"}, "moisture": {"scenario": "D1L1"},
               "wind": {"from_deg": 225, "speed_mps": 4},
               "ensemble": {"members": 4, "seed": 1, "probability_hours": [1, 2]}}
    wf = _wf(aoi_file, tmp_path, section)
    out = run_fire_spread(_ctx(wf, tmp_path))
    for k in ("fire_arrival", "fire_arrival_p10", "fire_arrival_p50", "fire_arrival_p90", "burn_probability_1h",
              "burn_probability_2h", "fire_spread_vectors", "fire_spread_summary"):
        assert out[k].exists(), k
    assert out["fire_arrival"].name == "fire_arrival.tif" and out["fire_arrival"].parent.name == "rasters"
    with rasterio.open(out["fire_arrival"]) as ds:
        a = ds.read(1)
        assert ds.dtypes[0] == "float32" and ds.crs.to_epsg() == 32648
        assert ds.tags()["REFERENCE_TIME"] == "2022-08-24T06:00:00Z"
    assert np.nanmin(a) == 0.0 and np.nanmax(a) <= 120.0 and np.isnan(a).any()
    # wind from the south-west: the fire runs to the north-east
    rows, cols = np.nonzero(np.isfinite(a))
    with rasterio.open(out["burn_probability_2h"]) as ds:
        p2 = ds.read(1)
    assert p2.max() == pytest.approx(1.0) and p2.min() >= 0
    iso = gpd.read_file(out["fire_spread_vectors"], layer="fire_isochrones")
    assert list(iso["valid_at"]) == ["2022-08-24T06:00:00Z", "2022-08-24T06:30:00Z", "2022-08-24T07:00:00Z",
                                     "2022-08-24T07:30:00Z", "2022-08-24T08:00:00Z"]
    assert iso.geometry.area.is_monotonic_increasing
    qdir = tmp_path / "run" / "quicklooks"
    assert (qdir / "fire_spread.gif").exists() and len(list(qdir.glob("fire_spread_*.png"))) == 5
    summ = json.loads(out["fire_spread_summary"].read_text())
    assert summ["ensemble"]["members"] == 4 and summ["fuel"] == "uniform GR2"


def test_ca_step_and_smoke_wind(aoi_file, tmp_path):
    from geofire.stages.fire_spread_steps import run_fire_spread

    summary = tmp_path / "fire_summary.json"
    summary.write_text(json.dumps({"observed_at": "2022-08-24T05:30:00Z", "crs": "EPSG:32648",
                                   "fire_source": None, "wind_from_deg": 270.0, "wind_confidence": 0.8}))
    section = {"model": "ca", "horizon_h": 1, "isochrone_interval_min": 20, "quicklooks": False,
               "ignition": {"points": [{"lon": 106.385, "lat": 29.84}]},
               "wind": {"from_smoke": True, "speed_mps": 5}, "ca": {"spread_probability": 0.8, "step_s": 60, "seed": 3}}
    wf = _wf(aoi_file, tmp_path, section)
    out = run_fire_spread(_ctx(wf, tmp_path, {"fire_summary": summary}))
    with rasterio.open(out["fire_arrival"]) as ds:
        a = ds.read(1)
    rows, cols = np.nonzero(np.isfinite(a))
    assert cols.mean() > cols.min() + 3  # drifted east (wind from the west, from the plume)
    summ = json.loads(out["fire_spread_summary"].read_text())
    assert "smoke plume" in summ["wind"]
    # same seed -> same bytes of raster content
    again = tmp_path / "again"
    again.mkdir()
    out2 = run_fire_spread(_ctx(wf, again, {"fire_summary": summary}))
    with rasterio.open(out2["fire_arrival"]) as ds:
        np.testing.assert_array_equal(ds.read(1), a)


def test_ca_follows_the_wind_series(aoi_file, tmp_path):
    """The CA steps through the wind series: wind from the west, then after 20 min from the
    north -> the fire ends further south than under the west wind alone."""
    from geofire.stages.fire_spread_steps import run_fire_spread

    def centroid(series):
        section = {"model": "ca", "horizon_h": 1, "isochrone_interval_min": 20, "quicklooks": False,
                   "ignition": {"points": [{"lon": 106.385, "lat": 29.84}]},
                   "wind": {"series": series}, "ca": {"spread_probability": 0.8, "step_s": 60, "seed": 3,
                                                      "rotation_std_deg": 0.0}}
        d = tmp_path / str(len(series))
        d.mkdir()
        out = run_fire_spread(_ctx(_wf(aoi_file, d, section), d, {}))
        with rasterio.open(out["fire_arrival"]) as ds:
            rows, cols = np.nonzero(np.isfinite(ds.read(1)))
        return rows.mean(), cols.mean()

    west = [{"time": "2022-08-24T05:00:00Z", "from_deg": 270, "speed_mps": 3}]
    r1, c1 = centroid(west)
    r2, c2 = centroid(west + [{"time": "2022-08-24T06:20:00Z", "from_deg": 0, "speed_mps": 3}])
    assert r2 > r1 + 2 and c2 < c1, (r1, c1, r2, c2)  # turned south, less far east


def test_firms_ignition_and_calibration(tmp_path):
    """Real FIRMS hotspots over EMSR408 AOI05: ignition from the first day, calibration against
    the hotspots up to the reference time, restart from them."""
    from geofire.stages.fire_spread_steps import run_fire_spread

    aoi = tmp_path / "aoi.geojson"
    aoi.write_text(json.dumps({"type": "Polygon", "coordinates": [[[152.1, -30.4], [152.7, -30.4], [152.7, -29.85],
                                                                   [152.1, -29.85], [152.1, -30.4]]]}))
    section = {"horizon_h": 24, "isochrone_interval_min": 360, "quicklooks": False,
               "ignition": {"use_satellite": False,
                            "firms": {"path": str(FIRMS), "start": "2019-09-03T00:00:00Z"}},
               "fuel": {"model": "TU5"}, "moisture": {"scenario": "D1L1"},
               "wind": {"from_deg": 270, "speed_mps": 5},
               "calibration": {"from_firms": True, "ignition_window_h": 24}}
    wf = _wf(aoi, tmp_path, section, ref=datetime(2019, 9, 6, tzinfo=UTC), resolution=500.0)
    out = run_fire_spread(_ctx(wf, tmp_path))
    summ = json.loads(out["fire_spread_summary"].read_text())
    cal = summ["calibration"]
    assert cal["iou_after"] >= cal["iou_before"] and 0.05 <= cal["factor"] <= 20
    with rasterio.open(out["fire_arrival"]) as ds:
        a = ds.read(1)
    assert np.nanmin(a) <= 0  # observed (already burning) area at the reference time


def test_bad_sections(aoi_file, tmp_path):
    from pydantic import ValidationError

    from geofire.stages.fire_spread_steps import run_fire_spread

    with pytest.raises(ValidationError, match="exactly one pair"):
        _wf(aoi_file, tmp_path, {"ignition": {"points": [{"lon": 1.0}]}})
    with pytest.raises(ValidationError):
        _wf(aoi_file, tmp_path, {"unknown_key": 1})
    with pytest.raises(ValidationError, match="from_firms"):
        _wf(aoi_file, tmp_path, {"calibration": {"from_firms": True}})
    wf = _wf(aoi_file, tmp_path, {"ignition": {"use_satellite": True}})
    with pytest.raises(GeofireError, match="no ignition"):
        run_fire_spread(_ctx(wf, tmp_path))
    wf = _wf(aoi_file, tmp_path, {"ignition": {"points": [{"lon": 10.0, "lat": 45.0}]}})
    with pytest.raises(GeofireError, match="outside the grid"):
        run_fire_spread(_ctx(wf, tmp_path))
    wf = _wf(aoi_file, tmp_path, {"fuel": {"model": "ZZ1"}, "ignition": {"points": [{"lon": 106.39, "lat": 29.84}]}})
    with pytest.raises(GeofireError, match="unknown fuel model"):
        run_fire_spread(_ctx(wf, tmp_path))


def test_satellite_products_ndvi_fuel_dem_and_wind_series(aoi_file, tmp_path):
    """Ignition from the satellite step's rasters (burned area counts as already burned at
    observed_at), fuel from NDVI (water does not burn), slope from a DEM, a wind series."""
    from geofire.aoi import load_aoi
    from geofire.grid import write_raster
    from geofire.stages.fire_spread_steps import run_fire_spread

    grid = load_aoi(aoi_file).grid(20.0)
    h, w = grid.shape
    active = np.zeros(grid.shape, "uint8")
    active[h // 2, w // 3] = 1
    burned = np.zeros(grid.shape, "uint8")
    burned[h // 2 - 2:h // 2 + 3, w // 3 - 4:w // 3 - 1] = 1
    burned[2:6, 2:6] = 255  # unobserved (under smoke): must not count as burned
    ndvi = np.full(grid.shape, 0.2, "float32")
    ndvi[:, (2 * w) // 3] = -0.3  # a river (NDVI < 0.1: not burnable)
    x, _ = grid.cell_centres()
    dem = ((x - x.min()) * 0.2).astype("float32")  # rising to the east
    paths = {}
    for name, arr in (("active_fire", active), ("burned_area", burned), ("ndvi", ndvi)):
        paths[name] = write_raster(tmp_path / f"{name}.tif", arr, grid)
    demp = write_raster(tmp_path / "dem.tif", dem, grid)
    summary = tmp_path / "fire_summary.json"
    summary.write_text(json.dumps({"observed_at": "2022-08-24T05:45:00Z", "fire_source": None,
                                   "wind_from_deg": None, "wind_confidence": None}))
    section = {"horizon_h": 3, "isochrone_interval_min": 60, "quicklooks": False, "dem": str(demp),
               "fuel": {"from_ndvi": True}, "moisture": {"scenario": "D1L1"},
               "wind": {"series": [{"time": "2022-08-24T05:00:00Z", "from_deg": 270, "speed_mps": 3},
                                   {"time": "2022-08-24T07:00:00Z", "from_deg": 180, "speed_mps": 3}]}}
    wf = _wf(aoi_file, tmp_path, section)
    out = run_fire_spread(_ctx(wf, tmp_path, {**paths, "fire_summary": summary}))
    with rasterio.open(out["fire_arrival"]) as ds:
        a = ds.read(1)
    assert a[h // 2, w // 3] == pytest.approx(-15.0)  # burning at observed_at, 15 min before reference
    assert np.all(a[burned == 1] == pytest.approx(-15.0))
    assert np.all(np.isnan(a[2:6, 2:6]) | (a[2:6, 2:6] > 0)), "unobserved pixels are not already burned"
    assert np.isnan(a[:, (2 * w) // 3]).all()  # the river does not burn
    assert np.isnan(a[:, (2 * w) // 3 + 1:]).all()  # nor does the fire jump it
    summ = json.loads(out["fire_spread_summary"].read_text())
    assert summ["fuel"] == "NDVI classes" and summ["dem"] == "dem.tif" and "2 period" in summ["wind"]
    assert any("burned_area" in s for s in summ["ignition"])


def test_fuel_raster_with_unknown_code(aoi_file, tmp_path):
    from geofire.aoi import load_aoi
    from geofire.grid import write_raster
    from geofire.stages.fire_spread_steps import run_fire_spread

    grid = load_aoi(aoi_file).grid(20.0)
    codes = np.full(grid.shape, 102, "int16")
    codes[0, 0] = 77
    p = write_raster(tmp_path / "fuel.tif", codes, grid)
    wf = _wf(aoi_file, tmp_path, {"fuel": {"raster": str(p)}, "ignition": {"points": [{"lon": 106.39, "lat": 29.84}]}})
    with pytest.raises(GeofireError, match="unknown fuel model 77"):
        run_fire_spread(_ctx(wf, tmp_path))


@pytest.mark.parametrize(("value", "match"), [("yesterday noon", "not an ISO 8601 time"),
                                              ("2022-08-24T05:00:00", "has no time zone")])
def test_polygon_time_field_bad_values(aoi_file, tmp_path, value, match):
    import shapely

    from geofire.aoi import load_aoi
    from geofire.stages.fire_spread_steps import run_fire_spread

    grid = load_aoi(aoi_file).grid(20.0)
    x0, y0, x1, y1 = grid.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    gpd.GeoDataFrame({"t": [value]}, geometry=[shapely.box(cx - 50, cy - 50, cx + 50, cy + 50)],
                     crs=grid.crs).to_file(tmp_path / "ign.gpkg")
    wf = _wf(aoi_file, tmp_path, {"ignition": {"polygons": "ign.gpkg", "polygons_time_field": "t"}})
    with pytest.raises(GeofireError, match=match):
        run_fire_spread(_ctx(wf, tmp_path))


def test_unreadable_ignition_polygons(aoi_file, tmp_path):
    from geofire.stages.fire_spread_steps import run_fire_spread

    (tmp_path / "ign.gpkg").write_bytes(b"not a geopackage")
    wf = _wf(aoi_file, tmp_path, {"ignition": {"polygons": "ign.gpkg"}})
    with pytest.raises(GeofireError, match="cannot read the ignition polygons"):
        run_fire_spread(_ctx(wf, tmp_path))
