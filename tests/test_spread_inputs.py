"""Fire-spread inputs that are empty where values are needed: an error or a warning, never a
silent default (synthetic rasters on the Jinyun test AOI, UTM 48N)."""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime

import numpy as np
import pytest
import rasterio
from affine import Affine

from geofire.aoi import load_aoi
from geofire.errors import InputDataError
from geofire.grid import GeoGrid, write_raster
from geofire.spread.config import FireSpreadConfig
from geofire.spread.forecast import forecast

REF = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)
IGNITION = {"points": [{"lon": 106.39, "lat": 29.84}], "radius_m": 20}


@pytest.fixture
def grid(aoi_file) -> GeoGrid:
    return load_aoi(aoi_file).grid(20.0)


def _run(tmp_path, grid, section, inputs=None):
    cfg = FireSpreadConfig.model_validate(
        {"horizon_h": 1, "isochrone_interval_min": 30, "quicklooks": False, "ignition": IGNITION,
         "fuel": {"model": "GR2"}, "wind": {"from_deg": 225, "speed_mps": 3}, **section},
        context={"base_dir": str(tmp_path), "check_files": True})
    out = forecast(cfg, grid=grid, reference_time=REF, out_dir=tmp_path / "run", inputs=inputs or {})
    return json.loads(out["fire_spread_summary"].read_text())


def _dem(grid: GeoGrid) -> np.ndarray:
    x, _ = grid.cell_centres()
    return ((x - x.min()) * 0.2 + 300.0).astype("float32")  # rising to the east


def _shifted(path, arr, grid: GeoGrid, dx: float, nodata=None):
    """``arr`` written on ``grid`` moved ``dx`` metres east."""
    t = grid.transform
    with rasterio.open(path, "w", driver="GTiff", width=grid.width, height=grid.height, count=1, dtype=arr.dtype,
                       crs=grid.crs, transform=Affine(t.a, t.b, t.c + dx, t.d, t.e, t.f), nodata=nodata) as ds:
        ds.write(arr, 1)
    return path


def test_full_dem_is_used_and_its_coverage_reported(tmp_path, grid, caplog):
    demp = write_raster(tmp_path / "dem.tif", _dem(grid), grid)
    with caplog.at_level(logging.WARNING, logger="geofire.spread.forecast"):
        summ = _run(tmp_path, grid, {"dem": str(demp)})
    assert summ["dem"] == "dem.tif" and summ["dem_coverage"] == 1.0
    assert not [r for r in caplog.records if "dem" in r.getMessage()]
    assert "fuel_coverage" not in summ  # a uniform fuel model covers everything


def test_dem_200_km_away_is_an_error_with_both_footprints(tmp_path, grid):
    demp = _shifted(tmp_path / "far_dem.tif", _dem(grid), grid, 200_000.0)
    with pytest.raises(InputDataError) as exc:
        _run(tmp_path, grid, {"dem": str(demp)})
    msg = str(exc.value)
    assert "fire_spread.dem" in msg and str(demp) in msg and "does not overlap" in msg
    # the grid's lon/lat (the AOI is lon 106.38..106.40, lat 29.83..29.85) and the file's, ~2 degrees east
    assert "lon 106.3" in msg and "lat 29.8" in msg and "lon 108." in msg


def test_all_nan_dem_is_an_error(tmp_path, grid):
    demp = write_raster(tmp_path / "nan_dem.tif", np.full(grid.shape, np.nan, "float32"), grid)
    with pytest.raises(InputDataError, match="has only nodata on the forecast grid") as exc:
        _run(tmp_path, grid, {"dem": str(demp)})
    assert "nan_dem.tif" in str(exc.value)


def test_all_nodata_dem_is_an_error(tmp_path, grid):
    demp = _shifted(tmp_path / "void_dem.tif", np.full(grid.shape, -32768, "int16"), grid, 0.0, nodata=-32768)
    with pytest.raises(InputDataError, match="only nodata"):
        _run(tmp_path, grid, {"dem": str(demp)})


def test_half_covering_dem_warns_and_reports_its_coverage(tmp_path, grid, caplog):
    shift = (grid.width // 2) * grid.cell_size
    demp = _shifted(tmp_path / "half_dem.tif", _dem(grid), grid, shift)
    with caplog.at_level(logging.WARNING, logger="geofire.spread.forecast"):
        summ = _run(tmp_path, grid, {"dem": str(demp)})
    expected = (grid.width - grid.width // 2) / grid.width
    assert summ["dem_coverage"] == pytest.approx(expected, abs=1e-4)
    (rec,) = [r for r in caplog.records if "half_dem.tif" in r.getMessage()]
    assert rec.levelno == logging.WARNING and "flat ground" in rec.getMessage()
    assert f"{100 * expected:.0f} %" in rec.getMessage()


def test_fuel_raster_all_zero_is_an_error(tmp_path, grid):
    fuelp = write_raster(tmp_path / "fuel.tif", np.zeros(grid.shape, "int16"), grid)
    with pytest.raises(InputDataError, match=r"fire_spread\.fuel\.raster .*fuel\.tif has only nodata"):
        _run(tmp_path, grid, {"fuel": {"raster": str(fuelp)}})


def test_fuel_raster_partly_covering_warns(tmp_path, grid, caplog):
    codes = np.full(grid.shape, 102, "int16")
    codes[:, : grid.width // 4] = 0
    fuelp = write_raster(tmp_path / "fuel.tif", codes, grid)
    with caplog.at_level(logging.WARNING, logger="geofire.spread.forecast"):
        summ = _run(tmp_path, grid, {"fuel": {"raster": str(fuelp)}})
    assert summ["fuel_coverage"] == pytest.approx(1 - (grid.width // 4) / grid.width, abs=1e-4)
    assert any("not burnable" in r.getMessage() for r in caplog.records)


def test_landcover_elsewhere_is_an_error(tmp_path, grid):
    lcp = _shifted(tmp_path / "worldcover.tif", np.full(grid.shape, 30, "uint8"), grid, -200_000.0)
    with pytest.raises(InputDataError, match=r"fire_spread\.fuel\.landcover .*does not overlap"):
        _run(tmp_path, grid, {"fuel": {"landcover": str(lcp)}})


def test_landcover_covering_the_grid_is_used(tmp_path, grid):
    lcp = write_raster(tmp_path / "worldcover.tif", np.full(grid.shape, 30, "uint8"), grid)
    summ = _run(tmp_path, grid, {"fuel": {"landcover": str(lcp)}})
    assert summ["fuel"] == "land cover worldcover.tif" and summ["fuel_coverage"] == 1.0


def test_all_nan_ndvi_is_an_error(tmp_path, grid):
    ndvip = write_raster(tmp_path / "ndvi.tif", np.full(grid.shape, np.nan, "float32"), grid)
    with pytest.raises(InputDataError, match=r"from_ndvi.*ndvi\.tif has only nodata"):
        _run(tmp_path, grid, {"fuel": {"from_ndvi": True}}, {"ndvi": ndvip})


def test_stack_without_valid_ndvi_is_an_error(tmp_path, grid):
    stack = write_raster(tmp_path / "s2_stack.tif", np.zeros((2, *grid.shape), "float32"), grid,
                         descriptions=["B04", "B08"])  # NIR + red = 0 everywhere: NDVI NaN
    with pytest.raises(InputDataError, match=r"s2_stack\.tif has only nodata"):
        _run(tmp_path, grid, {"fuel": {"from_ndvi": True}}, {"s2_stack": stack})
