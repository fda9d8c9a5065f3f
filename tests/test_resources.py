"""The resource guard: grid and staging estimates from the AOI bounds, nothing allocated."""

from __future__ import annotations

import json
import shutil
from collections import namedtuple
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapely
from affine import Affine

from geofire.aoi import load_aoi
from geofire.errors import ConfigError
from geofire.workflow.resources import (
    DEFAULT_MAX_GRID_PIXELS,
    MAX_GRID_PIXELS_ENV,
    check_resources,
    grid_shape,
    max_grid_pixels,
)
from geofire.workflow.schema import Workflow

REF = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)
#: A 100 km x 50 km rectangle in UTM 48N (EPSG:32648), written as a GeoJSON with that CRS.
BOX = (400_000.0, 3_300_000.0, 500_000.0, 3_350_000.0)


def _aoi(tmp_path: Path, bounds=BOX) -> Path:
    p = tmp_path / "box.geojson"
    geom = shapely.geometry.mapping(shapely.box(*bounds))
    p.write_text(json.dumps({"type": "FeatureCollection",
                             "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32648"}},
                             "features": [{"type": "Feature", "properties": {}, "geometry": geom}]}))
    return p


def _wf(tmp_path: Path, **fields) -> Workflow:
    data = {"name": "t", "aoi": str(_aoi(tmp_path)), "reference_time": REF.isoformat(), **fields}
    return Workflow.model_validate(data, context={"base_dir": str(tmp_path), "check_files": False})


@pytest.mark.parametrize(("bounds", "res", "margin"), [
    (BOX, 10.0, 0.0), (BOX, 30.0, 125.0), ((400_003.7, 3_300_001.2, 400_977.1, 3_301_503.9), 20.0, 7.5),
    ((-1234.5, -99.0, 5.0, 3.0), 0.7, 0.0), ((0.0, 0.0, 1.0, 1.0), 1000.0, 0.0),
])
def test_grid_shape_is_the_aoi_grid_shape(tmp_path, bounds, res, margin):
    aoi = load_aoi(shapely.box(*bounds), crs="EPSG:32648", source_crs="EPSG:32648")
    assert grid_shape(bounds, res, margin) == aoi.grid(res, margin).shape


def test_grid_shape_of_huge_grids_does_not_overflow():
    # 2e7 m square at 1 mm: 2e10 x 2e10, far beyond int64 products in numpy, fine in Python ints
    h, w = grid_shape((0.0, 0.0, 2e7, 2e7), 0.001)
    assert (h, w) == (20_000_000_000, 20_000_000_000) and h * w == 4 * 10**20


def test_grid_shape_rejects_empty_bounds():
    with pytest.raises(ValueError):
        grid_shape((5.0, 5.0, 5.0, 9.0), 10.0)


def test_limit_default_and_environment(monkeypatch):
    monkeypatch.delenv(MAX_GRID_PIXELS_ENV, raising=False)
    assert max_grid_pixels() == DEFAULT_MAX_GRID_PIXELS == 400_000_000
    monkeypatch.setenv(MAX_GRID_PIXELS_ENV, "2e9")
    assert max_grid_pixels() == 2_000_000_000
    monkeypatch.setenv(MAX_GRID_PIXELS_ENV, "1_000")
    assert max_grid_pixels() == 1000
    monkeypatch.setenv(MAX_GRID_PIXELS_ENV, "lots")
    with pytest.raises(ConfigError, match=MAX_GRID_PIXELS_ENV):
        max_grid_pixels()


def test_a_grid_that_fits_has_no_problem(tmp_path, monkeypatch):
    monkeypatch.delenv(MAX_GRID_PIXELS_ENV, raising=False)
    # 100 km x 50 km at 10 m = 10000 x 5000 = 50 M pixels
    assert check_resources(_wf(tmp_path, resolution_m=10.0), out_root=tmp_path) == []


def test_grid_over_the_limit_names_the_estimate_and_the_remedies(tmp_path, monkeypatch):
    monkeypatch.delenv(MAX_GRID_PIXELS_ENV, raising=False)
    # resolution 1 m: 100000 x 50000 = 5 G pixels
    (msg,) = check_resources(_wf(tmp_path, resolution_m=1.0), out_root=tmp_path)
    assert "the grid would be 100000 x 50000 = 5 G pixels at 1 m" in msg
    assert "the limit is 400 M" in msg
    for remedy in ("resolution_m", "margin_m", "smaller AOI", MAX_GRID_PIXELS_ENV):
        assert remedy in msg


def test_margin_counts_on_every_side(tmp_path):
    # margin 1e7 m at 10 m: (100 km + 2e4 km) x (50 km + 2e4 km) / 100 m^2
    (msg,) = check_resources(_wf(tmp_path, resolution_m=10.0, margin_m=1e7), out_root=tmp_path)
    assert "2010000 x 2005000 = 4.03 T pixels" in msg
    (msg,) = check_resources(_wf(tmp_path, resolution_m=0.001), out_root=tmp_path)
    assert "100000000 x 50000000 = 5e+15 pixels at 0.001 m" in msg


def test_raised_limit_lets_it_pass(tmp_path, monkeypatch):
    monkeypatch.setenv(MAX_GRID_PIXELS_ENV, "6e9")
    wf = _wf(tmp_path, resolution_m=1.0)
    assert not [p for p in check_resources(wf, out_root=tmp_path) if "the grid would be" in p]
    assert check_resources(wf, out_root=tmp_path, max_pixels=10**6)[0].startswith("the grid would be")


Usage = namedtuple("Usage", "total used free")


def test_staging_estimate_against_free_disk(tmp_path, monkeypatch):
    scene = tmp_path / "scene.tif"
    scene.write_bytes(b"")
    wf = _wf(tmp_path, resolution_m=10.0, satellite={"scene": str(scene), "bands": ["B04", "B08", "B12"]})
    # 10000 x 5000 pixels x (3 bands x 4 + 1) bytes = 650 MB
    need = 10000 * 5000 * 13
    seen = []

    def usage(p):
        seen.append(Path(p))
        return Usage(10**12, 0, free)

    monkeypatch.setattr(shutil, "disk_usage", usage)
    free = need
    assert check_resources(wf, out_root=tmp_path / "not" / "yet") == []
    assert seen[-1] == tmp_path  # the nearest existing folder
    free = need - 1
    (msg,) = check_resources(wf, out_root=tmp_path)
    assert "650 MB" in msg and "3 bands" in msg and str(tmp_path) in msg and "free" in msg


def test_staging_counts_all_bands_and_the_pre_fire_scene(tmp_path, monkeypatch):
    scene = tmp_path / "scene.tif"
    scene.write_bytes(b"")
    wf = _wf(tmp_path, resolution_m=10.0, satellite={"scene": str(scene), "pre_fire_scene": str(scene)})
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(1, 0, 10**9))
    (msg,) = check_resources(wf, out_root=tmp_path)
    # post-fire + pre-fire staged + their composite: 3 x 50 M pixels x (13 bands x 4 + 1) bytes = 7.95 GB
    assert "7.95 GB" in msg and "13 bands" in msg and "pre-fire" in msg


def _ortho(path: Path, width: int, height: int, count: int) -> Path:
    # a sparse file: only the header is ever read
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=count, dtype="uint8",
                       crs="EPSG:32648", transform=Affine(0.1, 0, 400_000, 0, -0.1, 3_301_000),
                       sparse_ok=True, tiled=True) as ds:
        ds.write(np.zeros((count, 16, 16), "uint8"), window=((0, 16), (0, 16)))
    return path


def test_roads_ortho_size_from_its_header(tmp_path, monkeypatch):
    ortho = _ortho(tmp_path / "ortho.tif", 30000, 20000, 4)
    wf = _wf(tmp_path, resolution_m=10.0, roads={"ortho": str(ortho), "model": "classical"})
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(1, 0, 10**9))
    msgs = check_resources(wf, out_root=tmp_path, max_pixels=500_000_000)
    # 600 M pixels x (4 + 1 + 4) bytes = 5.4 GB of road rasters; 600 M > the 500 M limit
    assert len(msgs) == 2
    assert "ortho.tif is 30000 x 20000 = 600 M pixels" in msgs[0] and "500 M" in msgs[0]
    assert "5.4 GB" in msgs[1] and "9 bytes" in msgs[1]


def test_unreadable_aoi_is_a_problem_not_an_exception(tmp_path):
    wf = _wf(tmp_path)
    wf = wf.model_copy(update={"aoi": tmp_path / "missing.geojson"})
    (msg,) = check_resources(wf, out_root=tmp_path)
    assert msg.startswith("cannot estimate the processing grid") and "missing.geojson" in msg
