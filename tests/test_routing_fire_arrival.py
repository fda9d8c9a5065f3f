"""fire_front_distance: the min-pyramid index against the windowed search it replaced and a
brute-force scan (the same floats), edge cases and index reuse."""

from __future__ import annotations

import numpy as np
import pytest
from affine import Affine
from pyproj import CRS

from geofire.grid import GeoGrid
from geofire.routing import fire_arrival as fa
from geofire.routing.fire_arrival import FireFrontIndex, fire_front_distance

UTM = CRS.from_epsg(32633)
X0, Y0 = 500000.0, 6700000.0


def _brute(a: np.ndarray, grid: GeoGrid, x: np.ndarray, y: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Distance to every burnt pixel centre, the same arithmetic as the kernels."""
    t = grid.transform
    out = np.full(x.size, np.inf)
    rows, cols = np.mgrid[0:a.shape[0], 0:a.shape[1]]
    py = t.f + t.e * (rows + 0.5)
    px = t.c + t.a * (cols + 0.5)
    for k in range(x.size):
        burnt = a <= t_s[k] / 60.0
        if burnt.any():
            out[k] = np.sqrt(np.min((px[burnt] - x[k]) ** 2 + (py[burnt] - y[k]) ** 2))
    return out


def _spreading(shape: tuple[int, int], seed: int) -> np.ndarray:
    """A fire spreading from an off-centre ignition, faster downwind, stopped after 90 min."""
    rng = np.random.default_rng(seed)
    r, c = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    dr, dc = r - 0.4 * shape[0], c - 0.7 * shape[1]
    speed = 0.5 + np.exp(np.cos(np.arctan2(dr, dc) - 1.0) - 1.0)
    a = (np.hypot(dr, dc) / speed * rng.uniform(0.8, 1.2, shape)).astype("float32")
    a[a > 90.0] = np.nan
    return a


def _points(grid: GeoGrid, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = grid.bounds
    pad = 0.3 * (maxx - minx)
    x = rng.uniform(minx - pad, maxx + pad, n)
    y = rng.uniform(miny - pad, maxy + pad, n)
    return x, y, rng.uniform(-5.0, 100.0, n) * 60.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_scattered_fire_identical_to_window_search_and_brute_force(seed):
    rng = np.random.default_rng(seed)
    grid = GeoGrid.from_bounds((X0, Y0, X0 + 3100, Y0 + 1950), 50.0, UTM)  # 62 x 39, not powers of two
    a = np.where(rng.random(grid.shape) < 0.02, rng.uniform(0, 100, grid.shape), np.nan).astype("float32")
    x, y, t = _points(grid, 300, seed + 10)
    got = fire_front_distance(a, grid, x, y, t)
    np.testing.assert_array_equal(got, fa._fire_front_distance_window(a, grid, x, y, t, start_radius_m=100.0))
    np.testing.assert_array_equal(got, _brute(a, grid, x, y, t))


@pytest.mark.parametrize(("shape", "dtype"), [((97, 131), "float32"), ((64, 64), "float64"), ((5, 300), "float32")])
def test_spreading_fire_identical_to_window_search(shape, dtype):
    grid = GeoGrid(shape[1], shape[0], Affine(30.0, 0.0, X0, 0.0, -30.0, Y0 + 30.0 * shape[0]), UTM)
    a = _spreading(shape, 3).astype(dtype)
    x, y, t = _points(grid, 500, 4)
    # points at pixel centres and on pixel edges (ties between neighbours)
    x[:50] = X0 + 30.0 * (np.arange(50) % shape[1] + 0.5)
    y[:50] = Y0 + 30.0 * (np.arange(50) % shape[0])
    got = fire_front_distance(a, grid, x, y, t)
    np.testing.assert_array_equal(got, fa._fire_front_distance_window(a, grid, x, y, t))
    np.testing.assert_array_equal(got, _brute(a, grid, x, y, t))
    assert np.isfinite(got).any() and np.isinf(got).any()


def test_south_up_grid_and_arrival_equal_to_time_counts():
    grid = GeoGrid(40, 25, Affine(20.0, 0.0, X0, 0.0, 20.0, Y0), UTM)  # rows grow northwards
    a = _spreading(grid.shape, 5)
    x, y, t = _points(grid, 200, 6)
    i, j = np.unravel_index(np.nanargmax(a), a.shape)
    t[0] = float(a[i, j]) * 60.0  # exactly the arrival of the last pixel to burn
    got = fire_front_distance(a, grid, x, y, t)
    np.testing.assert_array_equal(got, _brute(a, grid, x, y, t))


def test_nothing_burnt_tiny_rasters_and_rotation():
    grid = GeoGrid.from_bounds((X0, Y0, X0 + 500, Y0 + 500), 50.0, UTM)
    x, y, t = _points(grid, 20, 7)
    assert np.isinf(fire_front_distance(np.full(grid.shape, np.nan, "float32"), grid, x, y, t)).all()
    early = np.full(grid.shape, 1e6, "float32")
    assert np.isinf(fire_front_distance(early, grid, x, y, t)).all()
    for w, h in [(1, 1), (3, 1), (1, 5), (2, 2), (5, 3)]:
        g = GeoGrid(w, h, Affine(10.0, 0.0, X0, 0.0, -10.0, Y0), UTM)
        a = np.arange(w * h, dtype="float32").reshape(h, w)
        xs, ys, ts = _points(g, 30, w * 10 + h)
        np.testing.assert_array_equal(fire_front_distance(a, g, xs, ys, ts), _brute(a, g, xs, ys, ts))
    rotated = GeoGrid(10, 10, Affine(10.0, 1.0, X0, 0.0, -10.0, Y0), UTM)
    with pytest.raises(ValueError, match="north-up"):
        fire_front_distance(np.zeros((10, 10), "float32"), rotated, x, y, t)
    assert fire_front_distance(early, grid, np.empty(0), np.empty(0), np.empty(0)).shape == (0,)


def test_index_built_once_per_array_and_rebuilt_after_an_edit():
    grid = GeoGrid.from_bounds((X0, Y0, X0 + 2000, Y0 + 2000), 20.0, UTM)
    a = _spreading(grid.shape, 8)
    x, y, t = _points(grid, 100, 9)
    first = fire_front_distance(a, grid, x, y, t)
    index = fa._INDEXES[id(a)][2]
    np.testing.assert_array_equal(fire_front_distance(a, grid, x, y, t), first)
    assert fa._INDEXES[id(a)][2] is index  # reused
    a[:] = np.where(np.isfinite(a), a + 30.0, np.nan)  # the same array, edited in place
    later = fire_front_distance(a, grid, x, y, t)
    assert fa._INDEXES[id(a)][2] is not index
    np.testing.assert_array_equal(later, _brute(a, grid, x, y, t))
    explicit = FireFrontIndex(a, grid)
    np.testing.assert_array_equal(fire_front_distance(a, grid, x, y, t, index=explicit), later)
    key = id(a)
    del a, index
    assert key not in fa._INDEXES  # dropped with its array
