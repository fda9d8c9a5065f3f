"""Fire arrival rasters in routing: reading one onto the graph CRS, closing times of road edges,
distances to the fire front."""

from __future__ import annotations

import math
import os
import weakref
from typing import Any

import numpy as np
from numba import njit

from geofire.grid import GeoGrid, open_raster, reproject_array, sample_along_line

__all__ = ["read_arrival_minutes", "slot_closing_times", "closing_time", "fire_front_distance", "point_arrival_s",
           "FireFrontIndex"]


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


class FireFrontIndex:
    """Burnt pixel centres of one arrival raster, indexed for :meth:`distance` queries.

    A min-pyramid of the arrival times (level ``L`` holds the earliest arrival of each
    ``2**L`` x ``2**L`` block of pixels) is built once, in one pass over the raster. A query
    descends it depth first, nearest block first, skipping blocks that have not started to burn
    by the query time or that lie farther than the best distance found so far. The answer is
    exact (the same float as comparing against every pixel centre); the work grows with the
    number of query points and the pyramid depth, not with the raster size.

    Parameters
    ----------
    arrival_min : numpy.ndarray
        Fire arrival, minutes since the reference time (NaN or ``inf`` = never), on ``grid``.
        The index keeps its own copy.
    grid : geofire.grid.GeoGrid
        The raster's grid; must be north-up (no rotation terms).
    """

    def __init__(self, arrival_min: np.ndarray, grid: GeoGrid) -> None:
        t = grid.transform
        if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
            raise ValueError("fire_front_distance needs a north-up grid")
        a = np.asarray(arrival_min)
        if a.shape != grid.shape:
            raise ValueError(f"arrival raster shape {a.shape} differs from its grid {grid.shape}")
        # float32 stays float32 (its comparisons against float64 times are exact); others go to float64
        dtype = np.float32 if a.dtype == np.float32 else np.float64
        self.leaf = np.array(a, dtype=dtype, order="C", copy=True)
        self.grid = grid
        self.pyramid, self.offsets, self.widths = _min_pyramid(self.leaf)
        self._affine = (float(t.a), float(t.e), float(t.c), float(t.f))

    def distance(self, x: np.ndarray, y: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """Distance (m, map units) from each point to the nearest pixel centre burnt at its time.

        Parameters
        ----------
        x, y : numpy.ndarray
            Point coordinates in the grid's CRS (points may lie outside the raster).
        t_s : numpy.ndarray
            Time of each point, seconds since the reference time; a pixel counts as burnt when
            its arrival (minutes) is ``<= t_s / 60``.

        Returns
        -------
        numpy.ndarray
            float64 distances; ``inf`` where no pixel has burnt by then.
        """
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        t_min = np.ascontiguousarray(t_s, dtype=np.float64) / 60.0
        sx, sy, ox, oy = self._affine
        return _pyramid_distance(self.leaf, self.pyramid, self.offsets, self.widths, sx, sy, ox, oy, x, y, t_min)


# the last few indexes built by fire_front_distance, by arrival array object (not by content)
_INDEXES: dict[int, tuple[weakref.ref[np.ndarray], tuple[Any, ...], FireFrontIndex]] = {}
_INDEXES_MAX = 4


def _index_key(arrival_min: np.ndarray, grid: GeoGrid) -> tuple[Any, ...]:
    """What a cached index must still match: grid, layout and a strided sample of the values."""
    flat = arrival_min.reshape(-1)
    step = max(1, flat.size // 4096)
    return (tuple(grid.transform), grid.shape, arrival_min.dtype.str, arrival_min.strides,
            arrival_min.__array_interface__["data"][0], flat[::step].tobytes())


def _cached_index(arrival_min: np.ndarray, grid: GeoGrid) -> FireFrontIndex:
    key = _index_key(arrival_min, grid)
    hit = _INDEXES.get(id(arrival_min))
    if hit is not None and hit[0]() is arrival_min and hit[1] == key:
        return hit[2]
    index = FireFrontIndex(arrival_min, grid)
    while len(_INDEXES) >= _INDEXES_MAX:
        _INDEXES.pop(next(iter(_INDEXES)), None)
    ident = id(arrival_min)

    def forget(_ref: weakref.ref[np.ndarray]) -> None:
        _INDEXES.pop(ident, None)

    _INDEXES[ident] = (weakref.ref(arrival_min, forget), key, index)
    return index


def fire_front_distance(arrival_min: np.ndarray, grid: GeoGrid, x: np.ndarray, y: np.ndarray,
                        t_s: np.ndarray, *, start_radius_m: float = 2000.0,
                        index: FireFrontIndex | None = None) -> np.ndarray:
    """Distance (m) from each point ``(x_i, y_i)`` to the nearest pixel centre already burnt at
    time ``t_i`` (arrival <= t_i); ``inf`` if no pixel has burnt by then.

    Exact (north-up grids), by a :class:`FireFrontIndex` of the raster: built once per arrival
    array and reused while the same array object comes back unchanged (an array edited in place
    is recognised by its layout and a sample of its values; pass ``index=`` to be explicit).

    Parameters
    ----------
    arrival_min : numpy.ndarray
        Fire arrival, minutes since the reference time (NaN = never), on ``grid``.
    grid : geofire.grid.GeoGrid
        The raster's grid (north-up).
    x, y : numpy.ndarray
        Point coordinates in the grid's CRS.
    t_s : numpy.ndarray
        Time at each point, seconds since the reference time.
    start_radius_m : float
        Unused (the index needs no search radius); kept for compatibility.
    index : FireFrontIndex, optional
        A prebuilt index of ``arrival_min`` on ``grid``.

    Returns
    -------
    numpy.ndarray
        float64 distances in map units (m); ``inf`` where nothing has burnt by then.
    """
    del start_radius_m
    if index is None:
        index = _cached_index(np.asarray(arrival_min), grid)
    return index.distance(x, y, t_s)


@njit(cache=True)
def _min_pyramid(a):
    """Flat min-pyramid of ``a`` (NaN ignored): level 0 is ``a``; level ``L`` holds the minimum of
    each 2x2 block of level ``L-1`` (edges padded); up to a single cell. Returns the flat
    levels 1.. (level 0 is ``a`` itself), each level's offset into it and its width."""
    H, W = a.shape
    heights = [H]
    widths = [W]
    while heights[-1] > 1 or widths[-1] > 1:
        heights.append((heights[-1] + 1) // 2)
        widths.append((widths[-1] + 1) // 2)
    n_lev = len(heights)
    offsets = np.zeros(n_lev + 1, dtype=np.int64)
    for L in range(1, n_lev):
        offsets[L + 1] = offsets[L] + heights[L] * widths[L]
    pyr = np.full(offsets[n_lev], np.inf, dtype=a.dtype)
    w_arr = np.empty(n_lev, dtype=np.int64)
    for L in range(n_lev):
        w_arr[L] = widths[L]
    # level 1 from the raster
    if n_lev > 1:
        w1 = widths[1]
        for i in range(H):
            for j in range(W):
                v = a[i, j]
                p = offsets[1] + (i >> 1) * w1 + (j >> 1)
                if v < pyr[p]:
                    pyr[p] = v
    for L in range(2, n_lev):
        hp, wp = heights[L - 1], widths[L - 1]
        wl = widths[L]
        for i in range(hp):
            for j in range(wp):
                v = pyr[offsets[L - 1] + i * wp + j]
                p = offsets[L] + (i >> 1) * wl + (j >> 1)
                if v < pyr[p]:
                    pyr[p] = v
    return pyr, offsets, w_arr


@njit(cache=True)
def _axis_gap(q, o, s, lo, hi):
    """Distance along one axis from ``q`` to the pixel centres ``lo..hi`` (``o + s*(k + 0.5)``)."""
    a = o + s * (lo + 0.5)
    b = o + s * (hi + 0.5)
    if a > b:
        a, b = b, a
    if q < a:
        return a - q
    if q > b:
        return q - b
    return 0.0


@njit(cache=True)
def _pyramid_distance(a, pyr, offsets, widths, sx, sy, ox, oy, x, y, t_min):
    """Exact :meth:`FireFrontIndex.distance` of every point (see :func:`_nearest_d2`)."""
    n_lev = widths.shape[0]
    n = x.shape[0]
    out = np.full(n, np.inf)
    top = n_lev - 1
    first = a[0, 0] if top == 0 else pyr[offsets[top]]
    cap = 4 * n_lev + 8
    stack = np.empty((cap, 3), dtype=np.int64)
    stack_lb = np.empty(cap)
    for k in range(n):
        if first <= t_min[k]:
            best = _nearest_d2(a, pyr, offsets, widths, sx, sy, ox, oy, x[k], y[k], t_min[k], stack, stack_lb)
            if best < np.inf:
                out[k] = np.sqrt(best)
    return out


@njit(cache=True)
def _nearest_d2(a, pyr, offsets, widths, sx, sy, ox, oy, xk, yk, tk, stack, stack_lb):
    """Squared distance from ``(xk, yk)`` to the nearest pixel centre with arrival ``<= tk``
    (``inf`` if none): depth-first down the pyramid, nearest child first, blocks of at most
    4x4 pixels compared pixel by pixel."""
    top = widths.shape[0] - 1
    best = np.inf
    stack[0, 0] = top
    stack[0, 1] = 0
    stack[0, 2] = 0
    stack_lb[0] = 0.0
    sp = 1
    while sp > 0:
        sp -= 1
        if stack_lb[sp] >= best:
            continue  # pushed before a nearer burnt centre was found
        L, bi, bj = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        if L <= 2:
            best = _scan_block(a, bi << L, bj << L, L, sx, sy, ox, oy, xk, yk, tk, best)
        else:
            sp = _push_children(a, pyr, offsets, widths, L, bi, bj, sx, sy, ox, oy, xk, yk, tk, best,
                                stack, stack_lb, sp)
    return best


@njit(cache=True)
def _scan_block(a, r0, c0, L, sx, sy, ox, oy, xk, yk, tk, best):
    """``best`` lowered by the burnt pixel centres of the ``2**L`` block at ``(r0, c0)``; the
    same float arithmetic as comparing against every pixel."""
    H, W = a.shape
    for i in range(r0, min(H, r0 + (1 << L))):
        py = oy + sy * (i + 0.5)
        dy2 = (py - yk) ** 2
        if dy2 >= best:
            continue
        for j in range(c0, min(W, c0 + (1 << L))):
            if a[i, j] <= tk:
                px = ox + sx * (j + 0.5)
                d2 = (px - xk) ** 2 + dy2
                if d2 < best:
                    best = d2
    return best


@njit(cache=True)
def _push_children(a, pyr, offsets, widths, L, bi, bj, sx, sy, ox, oy, xk, yk, tk, best, stack, stack_lb, sp):
    """Push the children of block ``(L, bi, bj)`` that have burnt by ``tk`` and may hold a centre
    nearer than ``best``, the nearest last (popped first). Returns the new stack size."""
    H, W = a.shape
    Lc = L - 1
    wc = widths[Lc]
    hc = (H + (1 << Lc) - 1) >> Lc
    shrink = 1.0 - 1e-12  # keeps a block's bound below any rounded pixel distance in it
    first = sp
    for ci in range(2 * bi, min(2 * bi + 2, hc)):
        gy = _axis_gap(yk, oy, sy, ci << Lc, min(H, (ci + 1) << Lc) - 1)
        for cj in range(2 * bj, min(2 * bj + 2, wc)):
            m = a[ci, cj] if Lc == 0 else pyr[offsets[Lc] + ci * wc + cj]
            gx = _axis_gap(xk, ox, sx, cj << Lc, min(W, (cj + 1) << Lc) - 1)
            lb = (gx * gx + gy * gy) * shrink
            if m <= tk and lb < best:
                # insertion by decreasing bound among this block's children
                p = sp
                while p > first and stack_lb[p - 1] < lb:
                    stack[p, :] = stack[p - 1, :]
                    stack_lb[p] = stack_lb[p - 1]
                    p -= 1
                stack[p, 0] = Lc
                stack[p, 1] = ci
                stack[p, 2] = cj
                stack_lb[p] = lb
                sp += 1
    return sp


def _fire_front_distance_window(arrival_min: np.ndarray, grid: GeoGrid, x: np.ndarray, y: np.ndarray,
                                t_s: np.ndarray, *, start_radius_m: float = 2000.0) -> np.ndarray:
    """Reference for :func:`fire_front_distance` (same results, cost grows with the raster size
    where little has burnt near the points): a square window of half-size ``r`` is searched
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
