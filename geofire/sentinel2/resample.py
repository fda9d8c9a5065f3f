"""Resampling of a band onto a grid that is aligned with it, without GDAL's warper.

A Sentinel-2 tile read onto its own 10 m footprint (or any sub-grid of it in the same CRS) is
*aligned*: the band's pixel size is a whole multiple ``k`` of the grid's (1, 2 or 6) and the
grid's origin lies on a grid-pixel corner of the band's. Every output pixel centre then sits
at a fixed fraction of a band pixel, so bilinear / nearest resampling is a small kernel over a
plain window of the band: no per-block warper set-up, no coordinate transformer, each source
tile decoded once. The kernels reproduce GDAL's warper (``gdalwarpkernel.cpp``):

* bilinear: weights ``1.5 - (x - floor(x - 0.5))`` on the two neighbouring pixel centres per
  axis; source pixels that are no data or outside the band get no weight and the rest are
  renormalised; an output pixel whose *containing* source pixel is no data is no data;
* nearest: the containing source pixel.

Any other case (another CRS, rotation, a non-integer ratio or offset) is left to the warper
(:func:`geofire.sentinel2.stack.read_band`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

__all__ = ["Alignment", "alignment", "source_window", "resample_aligned"]


@dataclass(frozen=True)
class Alignment:
    """How a grid sits on a band: band pixel = ``(grid pixel + offset) / factor``.

    ``factor``: band pixel size / grid pixel size (a whole number); ``row_off``/``col_off``:
    the grid's origin in grid pixels from the band's origin; ``height``/``width``: the band's size.
    """

    factor: int
    row_off: int
    col_off: int
    height: int
    width: int


def _whole(x: float, tol: float = 1e-6) -> int | None:
    r = round(x)
    return int(r) if abs(x - r) <= tol else None


def alignment(src_transform: Any, src_crs: Any, src_shape: tuple[int, int], grid: Any) -> Alignment | None:
    """The :class:`Alignment` of ``grid`` on a band, or None when the warper is needed.

    Parameters
    ----------
    src_transform, src_crs, src_shape
        The band file's affine transform, CRS and (rows, cols).
    grid
        The target :class:`geofire.grid.GeoGrid`.

    Returns
    -------
    Alignment or None
        None for another CRS, a rotated or flipped transform, a pixel-size ratio that is not a
        whole number, or an origin off the grid's pixel corners.
    """
    st, gt = src_transform, grid.transform
    if src_crs is None or st.b or st.d or gt.b or gt.d or st.a <= 0 or st.e >= 0 or gt.a <= 0 or gt.e >= 0:
        return None
    if not math.isclose(gt.a, -gt.e, rel_tol=1e-9) or not math.isclose(st.a, -st.e, rel_tol=1e-9):
        return None
    k = _whole(st.a / gt.a)
    if k is None or k < 1:
        return None
    col_off = _whole((gt.c - st.c) / gt.a)
    row_off = _whole((st.f - gt.f) / gt.a)
    if col_off is None or row_off is None:
        return None
    from pyproj import CRS

    if not CRS.from_user_input(src_crs.to_wkt()).equals(grid.crs, ignore_axis_order=True):
        return None
    return Alignment(k, row_off, col_off, int(src_shape[0]), int(src_shape[1]))


def _span(first: int, count: int, k: int, size: int, bilinear: bool) -> tuple[int, int] | None:
    """Band pixels [lo, hi) that grid pixels first .. first + count - 1 (band-relative) touch."""
    c0 = (first + 0.5) / k
    c1 = (first + count - 0.5) / k
    if bilinear and k > 1:
        lo, hi = math.floor(c0 - 0.5), math.floor(c1 - 0.5) + 2
    else:  # k == 1: the neighbour has weight 0; nearest: the containing pixel only
        lo, hi = math.floor(c0), math.floor(c1) + 1
    lo, hi = max(lo, 0), min(hi, size)
    return (lo, hi) if hi > lo else None


def source_window(al: Alignment, row0: int, col0: int, height: int, width: int,
                  bilinear: bool) -> tuple[int, int, int, int] | None:
    """The band window ``(row, col, rows, cols)`` that a grid window needs, or None when the
    grid window lies outside the band."""
    rs = _span(al.row_off + row0, height, al.factor, al.height, bilinear)
    cs = _span(al.col_off + col0, width, al.factor, al.width, bilinear)
    if rs is None or cs is None:
        return None
    return rs[0], cs[0], rs[1] - rs[0], cs[1] - cs[0]


@njit(cache=True, nogil=True)
def _columns(nc, col0, inv, W):  # pragma: no cover - numba
    """Per output column: inside the band, the containing pixel, the left neighbour, its weight."""
    inside = np.empty(nc, dtype=np.bool_)
    cxs = np.zeros(nc, dtype=np.int64)
    ixs = np.zeros(nc, dtype=np.int64)
    rxs = np.zeros(nc, dtype=np.float64)
    for j in range(nc):
        u = (col0 + j + 0.5) * inv
        inside[j] = not (u < 0.0 or u >= W)
        if inside[j]:
            cxs[j] = int(np.floor(u))
            ix = int(np.floor(u - 0.5))
            rx = 1.5 - (u - ix)
            if ix == -1:
                ix = 0
                rx = 1.0
            ixs[j] = ix
            rxs[j] = rx
    return inside, cxs, ixs, rxs


@njit(cache=True, nogil=True)
def _bilinear(src, sr0, sc0, H, W, k, row0, col0, nodata, has_nodata, out):  # pragma: no cover - numba
    nr, nc = out.shape
    inv = 1.0 / k
    # a column's containing pixel, left neighbour and weight are the same on every row: computed once
    inside, cxs, ixs, rxs = _columns(nc, col0, inv, W)
    for i in range(nr):
        v = (row0 + i + 0.5) * inv
        if v < 0.0 or v >= H:
            out[i, :] = np.nan
            continue
        cy = int(np.floor(v))
        iy = int(np.floor(v - 0.5))
        ry = 1.5 - (v - iy)
        if iy == -1:
            iy = 0
            ry = 1.0
        for j in range(nc):
            if not inside[j]:
                out[i, j] = np.nan
                continue
            cx = cxs[j]
            if has_nodata and src[cy - sr0, cx - sc0] == nodata:
                out[i, j] = np.nan
                continue
            ix = ixs[j]
            rx = rxs[j]
            acc = 0.0
            div = 0.0
            for dy in range(2):
                yy = iy + dy
                wy = ry if dy == 0 else 1.0 - ry
                if yy < 0 or yy >= H or wy == 0.0:
                    continue
                for dx in range(2):
                    xx = ix + dx
                    wx = rx if dx == 0 else 1.0 - rx
                    if xx < 0 or xx >= W or wx == 0.0:
                        continue
                    s = src[yy - sr0, xx - sc0]
                    if has_nodata and s == nodata:
                        continue
                    w = wy * wx
                    div += w
                    acc += s * w
            if div < 0.00001:
                out[i, j] = np.nan
            elif div == 1.0:
                out[i, j] = acc
            else:
                out[i, j] = acc / div


@njit(cache=True, nogil=True)
def _nearest(src, sr0, sc0, H, W, k, row0, col0, nodata, has_nodata, out):  # pragma: no cover - numba
    nr, nc = out.shape
    for i in range(nr):
        r = row0 + i
        if r < 0 or r >= H * k:
            out[i, :] = np.nan
            continue
        cy = r // k - sr0
        for j in range(nc):
            c = col0 + j
            if c < 0 or c >= W * k:
                out[i, j] = np.nan
                continue
            s = src[cy, c // k - sc0]
            out[i, j] = np.nan if has_nodata and s == nodata else s


def resample_aligned(src: np.ndarray, src_window: tuple[int, int, int, int], al: Alignment, row0: int, col0: int,
                     out: np.ndarray, *, bilinear: bool, nodata: float | None) -> np.ndarray:
    """Resample a band window onto the grid window at ``(row0, col0)`` of ``out``'s shape.

    Parameters
    ----------
    src
        The band's pixels in ``src_window`` (:func:`source_window`).
    src_window
        ``(row, col, rows, cols)`` of ``src`` in the band.
    al
        The grid's :class:`Alignment` on the band.
    row0, col0
        The grid window's first row and column (grid pixels).
    out
        float32 output (filled in place; NaN where no data or outside the band).
    bilinear
        Bilinear (True) or nearest (False), as GDAL's warper computes them.
    nodata
        The band's no-data value (None: every value is data).

    Returns
    -------
    numpy.ndarray
        ``out``.
    """
    fn = _bilinear if bilinear else _nearest
    fn(src, src_window[0], src_window[1], al.height, al.width, al.factor, al.row_off + row0, al.col_off + col0,
       0.0 if nodata is None else float(nodata), nodata is not None, out)
    return out
