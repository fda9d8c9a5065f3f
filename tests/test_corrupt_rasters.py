"""A truncated or corrupt DEM, fuel or NDVI raster: an error naming the file, GDAL's reason and
what to do (GDAL itself says only "Chunk and warp failed"), exit 2 -- never a crash."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from geofire.aoi import load_aoi
from geofire.errors import InputDataError
from geofire.grid import GeoGrid, read_to_grid, write_raster
from geofire.roads.pipeline import dem_elevation
from geofire.spread.config import FireSpreadConfig
from geofire.spread.forecast import forecast

REF = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)


@pytest.fixture
def grid(aoi_file) -> GeoGrid:
    return load_aoi(aoi_file).grid(20.0)


def _damaged(path: Path, how: str) -> Path:
    """Cut the file to 60 % (an interrupted copy) or overwrite its second half with noise."""
    data = path.read_bytes()
    cut = int(len(data) * 0.6) if how == "truncated" else len(data) // 2
    noise = b"" if how == "truncated" else np.random.default_rng(0).bytes(len(data) - cut)
    path.write_bytes(data[:cut] + noise)
    return path


def _raster(tmp_path: Path, grid: GeoGrid, name: str, arr: np.ndarray, how: str) -> Path:
    return _damaged(write_raster(tmp_path / name, arr, grid), how)


def _noise(grid: GeoGrid, dtype: str = "float32", lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    # incompressible values: the pixels fill most of the file, so the damage hits them, not the header
    return np.random.default_rng(1).uniform(lo, hi, grid.shape).astype(dtype)


def _says_what_to_do(exc: pytest.ExceptionInfo[InputDataError], path: Path) -> None:
    msg = str(exc.value)
    assert str(path) in msg and "truncated or corrupt" in msg and "gdalinfo -checksum" in msg
    assert "Chunk and warp failed" not in msg


@pytest.mark.parametrize("how", ["truncated", "corrupt"])
def test_read_to_grid_names_the_file(tmp_path, grid, how):
    p = _raster(tmp_path, grid, "dem.tif", _noise(grid, lo=200, hi=900), how)
    with pytest.raises(InputDataError) as exc:
        read_to_grid(p, grid, bands=[1])
    _says_what_to_do(exc, p)


@pytest.mark.parametrize("how", ["truncated", "corrupt"])
def test_roads_dem_names_the_file(tmp_path, grid, how):
    p = _raster(tmp_path, grid, "roads_dem.tif", _noise(grid, lo=200, hi=900), how)
    with pytest.raises(InputDataError) as exc:
        dem_elevation(p, grid.crs, grid.bounds)
    _says_what_to_do(exc, p)


@pytest.mark.parametrize(("section", "name", "inputs"), [
    ({"dem": "dem.tif"}, "dem.tif", False),
    ({"fuel": {"raster": "fuel.tif"}}, "fuel.tif", False),
    ({"fuel": {"from_ndvi": True}}, "ndvi.tif", True),
])
def test_fire_spread_inputs_name_the_file(tmp_path, grid, section, name, inputs):
    arr = (np.random.default_rng(2).integers(101, 110, grid.shape).astype("int16") if name == "fuel.tif"
           else _noise(grid, lo=-1 if name == "ndvi.tif" else 200, hi=1 if name == "ndvi.tif" else 900))
    p = _raster(tmp_path, grid, name, arr, "truncated")
    fuel = {"model": "GR2"} if "fuel" not in section else {}
    cfg = FireSpreadConfig.model_validate(
        {"horizon_h": 1, "isochrone_interval_min": 30, "quicklooks": False,
         "ignition": {"points": [{"lon": 106.39, "lat": 29.84}], "radius_m": 20},
         "wind": {"from_deg": 225, "speed_mps": 3}, **({"fuel": fuel} if fuel else {}), **section},
        context={"base_dir": str(tmp_path), "check_files": True})
    with pytest.raises(InputDataError) as exc:
        forecast(cfg, grid=grid, reference_time=REF, out_dir=tmp_path / "run", inputs={"ndvi": p} if inputs else {})
    _says_what_to_do(exc, p)
