from __future__ import annotations

import numpy as np
import pytest
import rasterio
import shapely
from affine import Affine
from hypothesis import given, settings
from hypothesis import strategies as st

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, read_to_grid, reproject_array, sample_along_line, write_raster

UTM48N = "EPSG:32648"


def test_pixel_centre_convention():
    g = GeoGrid(4, 3, Affine(10, 0, 600000, 0, -10, 3300000), UTM48N)
    x, y = g.pixel_to_map(0, 0)
    assert (float(x), float(y)) == (600005.0, 3299995.0)
    x, y = g.pixel_to_map(2, 3)
    assert (float(x), float(y)) == (600035.0, 3299975.0)
    assert g.bounds == (600000.0, 3299970.0, 600040.0, 3300000.0)


@settings(max_examples=200, deadline=None)
@given(
    rows=st.lists(st.integers(0, 999), min_size=1, max_size=20),
    cols=st.lists(st.integers(0, 999), min_size=1, max_size=20),
    res=st.floats(0.1, 100.0),
    rot=st.floats(-0.5, 0.5),
)
def test_pixel_map_round_trip(rows, cols, res, rot):
    n = min(len(rows), len(cols))
    t = Affine(res, rot, 500000.0, rot, -res, 4000000.0)
    g = GeoGrid(1000, 1000, t, UTM48N)
    x, y = g.pixel_to_map(rows[:n], cols[:n])
    r, c = g.map_to_pixel(x, y)
    np.testing.assert_allclose(r, rows[:n], atol=1e-6)
    np.testing.assert_allclose(c, cols[:n], atol=1e-6)
    ri, ci = g.index(x, y)
    assert list(ri) == rows[:n] and list(ci) == cols[:n]


@settings(max_examples=100, deadline=None)
@given(x=st.floats(0, 999.999), y=st.floats(0, 999.999))
def test_index_contains_point(x, y):
    g = GeoGrid(100, 100, Affine(10, 0, 0, 0, -10, 1000), UTM48N)
    r, c = g.index(x, y)
    # the pixel found must contain the point
    minx, maxy = c * 10.0, 1000 - r * 10.0
    assert minx - 1e-9 <= x <= minx + 10 + 1e-9 and maxy - 10 - 1e-9 <= y <= maxy + 1e-9


def test_from_bounds_snaps():
    g = GeoGrid.from_bounds((603.0, 1007.0, 1998.0, 2001.0), 10, UTM48N)
    assert g.bounds == (600.0, 1000.0, 2000.0, 2010.0)
    assert g.shape == (101, 140)


def test_write_read_cog_round_trip(tmp_path):
    g = GeoGrid.from_bounds((600000, 3300000, 603000, 3302000), 10, UTM48N)
    data = np.random.default_rng(0).random(g.shape, dtype="float32")
    data[0, 0] = np.nan
    p = write_raster(tmp_path / "x.tif", data, g, descriptions=["B12"], tags={"A": 1})
    with rasterio.open(p) as ds:
        assert ds.crs.to_epsg() == 32648
        assert ds.transform == g.transform
        assert ds.descriptions == ("B12",)
        assert ds.tags()["A"] == "1"
        assert ds.overviews(1), "COG must have internal overviews"
        assert ds.profile["tiled"]
        back = ds.read(1)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(data))
    np.testing.assert_allclose(back[~np.isnan(back)], data[~np.isnan(data)])
    assert list(tmp_path.iterdir()) == [p], "no temp files left behind"


def test_read_to_grid_resamples_and_reprojects(tmp_path):
    g = GeoGrid.from_bounds((600000, 3300000, 600400, 3300400), 10, UTM48N)
    rows, cols = np.mgrid[0:40, 0:40]
    data = (cols * 1.0).astype("float32")  # linear ramp in x
    write_raster(tmp_path / "ramp.tif", data, g)
    coarse = g.resampled(20)
    out = read_to_grid(tmp_path / "ramp.tif", coarse, resampling="average")[0]
    # a 20 m pixel averages two 10 m columns: (2c + 2c+1)/2
    np.testing.assert_allclose(out[5, :], np.arange(20) * 2 + 0.5, atol=1e-5)
    # reprojection to lon/lat and back keeps the ramp (bilinear, interior pixels)
    from rasterio.warp import transform_bounds

    ll = GeoGrid.from_bounds(transform_bounds(UTM48N, "EPSG:4326", *g.bounds), 0.00005, "EPSG:4326", snap=False)
    warped = reproject_array(data, g, ll)
    back = reproject_array(warped, ll, g)
    np.testing.assert_allclose(back[5:-5, 5:-5], data[5:-5, 5:-5], atol=0.15)


def test_open_missing_file_is_clear(tmp_path):
    with pytest.raises(InputDataError, match="file not found"):
        GeoGrid.from_file(tmp_path / "nope.tif")


def test_sample_along_line():
    g = GeoGrid(10, 10, Affine(1, 0, 0, 0, -1, 10), UTM48N)
    arr = np.arange(100, dtype="float64").reshape(10, 10)
    line = shapely.LineString([(0.5, 9.5), (9.5, 9.5)])  # along the top row centres
    vals = sample_along_line(arr, g, line)
    assert set(np.unique(vals)) == set(range(10))
    assert sample_along_line(arr, g, line, reducer="min") == 0
    assert sample_along_line(arr, g, line, reducer="max") == 9
    outside = shapely.LineString([(20, 20), (30, 30)])
    assert np.isnan(sample_along_line(arr, g, outside, reducer="min"))


def test_window_for_bounds_outside_raises():
    g = GeoGrid(10, 10, Affine(1, 0, 0, 0, -1, 10), UTM48N)
    with pytest.raises(InputDataError, match="does not overlap"):
        g.window_for_bounds((100, 100, 200, 200))
    w = g.window_for_bounds((2.2, 2.2, 4.8, 4.8), margin=1)
    assert (w.col_off, w.row_off, w.width, w.height) == (1, 4, 5, 5)


def test_read_strided_equals_slicing_the_whole_raster(tmp_path):
    import rasterio

    from geofire.grid import read_strided

    rng = np.random.default_rng(0)
    a = rng.random((3, 203, 157)).astype("float32")
    p = tmp_path / "s.tif"
    with rasterio.open(p, "w", driver="GTiff", width=157, height=203, count=3, dtype="float32", tiled=True,
                       blockxsize=64, blockysize=64, compress="deflate") as ds:
        ds.write(a)
    with rasterio.open(p) as ds:
        for step in (1, 2, 3, 7):
            for rows in (5, 64, 1000):
                got = read_strided(ds, step, rows_per_read=rows)
                assert np.array_equal(got, a[:, ::step, ::step]), (step, rows)
        assert np.array_equal(read_strided(ds, 4, [2]), a[1:2, ::4, ::4])
