"""Fire arrival rasters in routing: reading one onto the graph CRS, closing times of road edges,
distances to the fire front."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from numba import njit

from geofire.grid import GeoGrid, open_raster, reproject_array, sample_along_line

__all__ = ["read_arrival_minutes", "slot_closing_times", "closing_time", "fire_front_distance", "point_arrival_s"]


def read_arrival_minutes(path: str | os.PathLike[str], crs: Any) -> tuple[np.ndarray, GeoGrid]:
    """A fire arrival raster as float32 minutes (NaN = never), on a grid in ``crs``.

    Parameters
    ----------
    path
        Arrival-time raster (minutes since the reference time; nodata or NaN = never).
    crs
        The road graph's CRS; a raster in another CRS is reprojected (nearest neighbour,
        same cell size) onto a grid covering its extent.

    Returns
    -------
    arrival : numpy.ndarray
        float32 minutes, NaN where the fire never arrives.
    grid : geofire.grid.GeoGrid
        The grid of ``arrival``, in ``crs``.
    """
    from pyproj import CRS
    from rasterio.warp import transform_bounds

    with open_raster(path) as ds:
        arrival = ds.read(1).astype("float32")
        if ds.nodata is not None and not math.isnan(ds.nodata):
            arrival[arrival == ds.nodata] = np.nan
        grid = GeoGrid.from_dataset(ds)
    target = CRS.from_user_input(crs)
    if grid.crs == target:
        return arrival, grid
    # the arrival raster's extent, expressed in the graph's CRS
    bounds = transform_bounds(grid.crs, target, *grid.bounds, densify_pts=21)
    dst = GeoGrid.from_bounds(bounds, grid.cell_size, target)
    return reproject_array(arrival, grid, dst, resampling="nearest"), dst


def closing_time(arrival_min: np.ndarray, grid: GeoGrid, line: Any, *, spacing: float | None = None) -> float:
    """Earliest fire arrival (seconds since the reference time) sampled densely along ``line``
    (:func:`geofire.grid.sample_along_line`, default every half pixel); ``inf`` = never."""
    v = sample_along_line(arrival_min, grid, line, spacing=spacing, reducer="min")
    return math.inf if not math.isfinite(v) else float(v) * 60.0


def slot_closing_times(arrival_min: np.ndarray, grid: GeoGrid, geometries: list[Any], *,
                       spacing: float | None = None) -> np.ndarray:
    """:func:`closing_time` for many lines at once (vectorised; identical samples to
    ``sample_along_line``: ``max(2, ceil(length/spacing)+1)`` evenly spaced points, ends
    included, nearest pixel, points outside the grid ignored). Returns float64 seconds."""
    import shapely

    n = len(geometries)
    out = np.full(n, np.inf)
    if n == 0:
        return out
    geoms = np.asarray(geometries, dtype=object)
    step = spacing or grid.cell_size / 2.0
    lengths = shapely.length(geoms)
    counts = np.maximum(2, np.ceil(lengths / step).astype(np.int64) + 1)
    # process in chunks to bound memory on big graphs
    a = np.where(np.isfinite(arrival_min), arrival_min, np.inf).astype(np.float64)
    start = 0
    chunk = 2_000_000
    offsets = np.concatenate([[0], np.cumsum(counts)])
    while start < n:
        stop = int(np.searchsorted(offsets, offsets[start] + chunk, side="right"))
        stop = max(stop - 1, start + 1)
        stop = min(stop, n)
        c = counts[start:stop]
        idx = np.repeat(np.arange(start, stop), c)
        first = np.repeat(offsets[start:stop] - offsets[start], c)
        k = np.arange(idx.size) - first
        denom = np.repeat(c - 1, c).astype(np.float64)
        # same floats as np.linspace(0, length, n): i * (length / (n - 1))
        d = k * np.repeat(lengths[start:stop] / (c - 1), c)
        last = k == (denom.astype(np.int64))
        d[last] = np.repeat(lengths[start:stop], c)[last]
        pts = shapely.line_interpolate_point(geoms[idx], d)
        xy = shapely.get_coordinates(pts)
        rows, cols = grid.index(xy[:, 0], xy[:, 1])
        inside = grid.contains_pixel(rows, cols)
        vals = np.full(idx.size, np.inf)
        vals[inside] = a[rows[inside], cols[inside]]
        seg_min = np.minimum.reduceat(vals, offsets[start:stop] - offsets[start])
        out[start:stop] = seg_min
        start = stop
    return np.where(np.isfinite(out), out * 60.0, np.inf)


def point_arrival_s(arrival_min: np.ndarray, grid: GeoGrid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fire arrival (s) at points (nearest pixel); ``inf`` = never or outside the raster."""
    rows, cols = grid.index(np.asarray(x), np.asarray(y))
    inside = grid.contains_pixel(rows, cols)
    out = np.full(rows.shape, np.inf)
    v = arrival_min[rows[inside], cols[inside]].astype(np.float64)
    out[inside] = np.where(np.isfinite(v), v * 60.0, np.inf)
    return out


def fire_front_distance(arrival_min: np.ndarray, grid: GeoGrid, x: np.ndarray, y: np.ndarray,
                        t_s: np.ndarray, *, start_radius_m: float = 2000.0) -> np.ndarray:
    """Distance (m) from each point ``(x_i, y_i)`` to the nearest pixel centre already burnt at
    time ``t_i`` (arrival <= t_i); ``inf`` if no pixel has burnt by then.

    Exact up to the pixel grid (north-up grids): a square window of half-size ``r`` is searched
    and grown (doubling) until it holds a burnt pixel within ``r`` (any pixel outside the window
    is farther than ``r``) or covers the whole raster. Compiled (numba)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    t_min = np.ascontiguousarray(t_s, dtype=np.float64) / 60.0
    a = np.where(np.isfinite(arrival_min), arrival_min, np.inf).astype(np.float64)
    t = grid.transform
    if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
        raise ValueError("fire_front_distance needs a north-up grid")
    rows, cols = grid.map_to_pixel(x, y)
    return _front_distance(a, float(t.a), float(t.e), float(t.c), float(t.f), rows, cols, x, y, t_min,
                           float(start_radius_m))


@njit(cache=True)
def _front_distance(a, sx, sy, ox, oy, rows, cols, x, y, t_min, start_r):
    H, W = a.shape
    n = x.shape[0]
    out = np.full(n, np.inf)
    first = np.inf
    for i in range(H):
        for j in range(W):
            if a[i, j] < first:
                first = a[i, j]
    res = min(abs(sx), abs(sy))
    for k in range(n):
        if t_min[k] < first:
            continue
        r = max(start_r, 2.0 * res)
        rc = int(np.floor(rows[k] + 0.5))
        cc = int(np.floor(cols[k] + 0.5))
        while True:
            half = int(np.ceil(r / res)) + 1
            r0 = max(0, rc - half)
            r1 = min(H, rc + half + 1)
            c0 = max(0, cc - half)
            c1 = min(W, cc + half + 1)
            best = np.inf
            for i in range(r0, r1):
                py = oy + sy * (i + 0.5)
                dy2 = (py - y[k]) ** 2
                if dy2 >= best:
                    continue
                for j in range(c0, c1):
                    if a[i, j] <= t_min[k]:
                        px = ox + sx * (j + 0.5)
                        d2 = (px - x[k]) ** 2 + dy2
                        if d2 < best:
                            best = d2
            whole = r0 == 0 and c0 == 0 and r1 == H and c1 == W
            if best < np.inf:
                d = np.sqrt(best)
                if d <= r or whole:
                    out[k] = d
                    break
            if whole:
                break
            r *= 2.0
    return out
