"""The aligned read path (a band on a grid that shares its pixel corners) gives GDAL's warper
values: bilinear and nearest, with no-data holes, at the band's edges and outside it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.enums import Resampling
from rasterio.windows import Window

from geofire.grid import GeoGrid
from geofire.sentinel2.readers import BandRef
from geofire.sentinel2.resample import alignment
from geofire.sentinel2.stack import BandReader, read_band

ORIGIN = Affine(10, 0, 600000, 0, -10, 3500000)


def _band(tmp_path: Path, name: str, factor: int, shape: tuple[int, int], seed: int) -> BandRef:
    rng = np.random.default_rng(seed)
    a = rng.integers(1000, 5000, shape).astype("uint16")
    a[rng.random(shape) < 0.05] = 0  # scattered no data
    a[: shape[0] // 3, : shape[1] // 4] = 0  # a no-data corner (swath edge)
    p = tmp_path / f"{name}.tif"
    with rasterio.open(p, "w", driver="GTiff", width=shape[1], height=shape[0], count=1, dtype="uint16",
                       crs="EPSG:32648", transform=ORIGIN @ Affine.scale(factor), nodata=0) as ds:
        ds.write(a, 1)
    return BandRef(str(p), 1, 10000.0, -1000.0, 0.0)


GRIDS = {
    "footprint": lambda: GeoGrid(103, 97, ORIGIN, "EPSG:32648"),
    "inner": lambda: GeoGrid(61, 50, ORIGIN * Affine.translation(7, 13), "EPSG:32648"),
    "beyond": lambda: GeoGrid(90, 80, ORIGIN * Affine.translation(-5, 40), "EPSG:32648"),
}


@pytest.mark.parametrize("factor", [1, 2, 6])
@pytest.mark.parametrize("which", sorted(GRIDS))
@pytest.mark.parametrize("resampling", [Resampling.bilinear, Resampling.nearest])
def test_aligned_read_matches_the_warper(tmp_path: Path, factor: int, which: str, resampling: Resampling) -> None:
    shape = (-(-97 // factor), -(-103 // factor))
    ref = _band(tmp_path, f"b{factor}", factor, shape, seed=factor)
    grid = GRIDS[which]()
    windows = [Window(0, 0, grid.width, grid.height), Window(3, 11, 17, 29),
               Window(0, grid.height - 9, grid.width, 9)]
    with BandReader(ref, grid, resampling=resampling) as r:
        assert r.aligned is not None
        for win in windows:
            fast = r.read(win)
            warped = read_band(ref, grid.window_grid(win), resampling=resampling)
            assert fast.shape == warped.shape
            np.testing.assert_array_equal(np.isnan(fast), np.isnan(warped))
            np.testing.assert_allclose(fast, warped, rtol=0, atol=1e-6, equal_nan=True)


def test_unaligned_grids_use_the_warper(tmp_path: Path) -> None:
    ref = _band(tmp_path, "b", 2, (50, 52), seed=3)
    with rasterio.open(ref.path) as ds:
        t, crs, shape = ds.transform, ds.crs, ds.shape
    half = GeoGrid(40, 40, ORIGIN * Affine.translation(0.5, 0), "EPSG:32648")  # origin off a pixel corner
    coarse = GeoGrid(30, 30, ORIGIN @ Affine.scale(3), "EPSG:32648")  # 30 m: 20 m is not a whole multiple
    other = GeoGrid(40, 40, Affine(10, 0, 100000, 0, -10, 3500000), "EPSG:32647")
    for g in (half, coarse, other):
        assert alignment(t, crs, shape, g) is None
    with BandReader(ref, half) as r:
        assert r.aligned is None
        np.testing.assert_array_equal(r.read(Window(0, 0, 40, 40)), read_band(ref, half))


@pytest.mark.parametrize("factor", [1, 2, 6])
def test_strips_top_to_bottom_equal_one_read(tmp_path: Path, factor: int) -> None:
    """The rows kept between strips (whole block rows per file read) change no value."""
    ref = _band(tmp_path, f"s{factor}", factor, (-(-97 // factor), -(-103 // factor)), seed=10 + factor)
    grid = GRIDS["footprint"]()
    with BandReader(ref, grid) as r:
        r._block_rows = 4  # several block rows per strip and strips cutting block rows
        whole = r.read(Window(0, 0, grid.width, grid.height))
        strips = [r.read(Window(0, r0, grid.width, min(7, grid.height - r0))) for r0 in range(0, grid.height, 7)]
    np.testing.assert_array_equal(np.vstack(strips), whole)
