"""Minimum-travel-time (arrival-time) solver for elliptical fire spread on a raster.

Method: Dijkstra's algorithm on a large-stencil grid graph (Finney 2002, "Fire growth using
minimum travel time methods", Can. J. For. Res. 32: 1420-1424). Every cell links to all
cells ``(dr, dc)`` with ``max(|dr|, |dc|) <= stencil_radius`` and ``gcd(|dr|, |dc|) = 1``
(radius 3 = 32 neighbours, radius 4 = 48, radius 5 = 80). Along an edge the fire travels in
a straight line at the *ray* speed of the local fire ellipse with the ignition point at the
rear focus (Richards 1990; Anderson 1983):

    R(theta) = R_head (1 - e) / (1 - e cos(theta - theta_head)),   e = sqrt(1 - 1/LB^2)

so the slowness (min/m) along a unit direction ``u`` is linear in ``u``:
``s(u) = s0 - sx u_east - sy u_north`` with ``s0 = 1/(R_head (1 - e))``,
``(sx, sy) = s0 e (sin theta_head, cos theta_head)``. The edge cost is its length times the
mean slowness sampled at ``2 max(|dr|, |dc|)`` evenly spaced points (nearest cell); an edge
crossing a non-burnable cell is blocked, so long edges never jump fire breaks.

Any-angle anchors (Theta*-style; Daniel, Nash, Koenig & Felner 2010, JAIR 39: 533-579): every
cell remembers the cell its straight path started from. A neighbour can also be reached on a
straight line from that anchor when both are *smooth* (all 8 neighbours burnable and within
``homogeneity_tol`` = 1 % of their slowness) and similar to each other, and the segment stays
inside the obstacle-free disc around the anchor (Euclidean distance transform of the
non-smooth cells). In homogeneous regions this removes the stencil's direction error, which
the ellipse amplifies by ``1/(1 - e cos(theta))`` near the head; elsewhere (fuel boundaries,
obstacles, varying slope) the stencil result stands.

Accuracy of the stencil alone for uniform conditions: the computed arrival time exceeds the
exact one by at most ``1/cos(g/2) - 1`` (``g`` the largest angle between adjacent stencil
directions) times that amplification: 2.75 % for 16 neighbours, **1.3 %** for 32 (default),
0.75 % for 48 (isotropic; the burned area at time t is 1.0 % low with 32 neighbours against
2.8 % with 16). Time-varying wind: the slowness used on an edge is that of the wind period in
force when the fire leaves the cell (time-dependent Dijkstra); anchors do not cross periods.
"""

from __future__ import annotations

import logging
import math
from functools import lru_cache

import numpy as np

from geofire.errors import ConfigError

__all__ = ["stencil", "ellipse_slowness", "arrival_time", "stencil_error_bound"]

log = logging.getLogger(__name__)


@lru_cache(maxsize=8)
def stencil(radius: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stencil offsets ``(dr, dc)`` (int64, shape (K, 2)), the per-edge sample offsets
    (int64, shape (K, S, 2), padded by repeating the last) and sample counts (K,)."""
    if radius < 1 or radius > 8:
        raise ConfigError(f"stencil_radius must be 1..8, got {radius}")
    offs = [(dr, dc) for dr in range(-radius, radius + 1) for dc in range(-radius, radius + 1)
            if (dr, dc) != (0, 0) and math.gcd(abs(dr), abs(dc)) == 1]
    if radius == 1:
        offs = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    k = len(offs)
    smax = 2 * radius
    samples = np.zeros((k, smax, 2), dtype="int64")
    counts = np.zeros(k, dtype="int64")
    for i, (dr, dc) in enumerate(offs):
        n = 2 * max(abs(dr), abs(dc))
        counts[i] = n
        for j in range(smax):
            t = (min(j, n - 1) + 0.5) / n
            samples[i, j] = (int(math.floor(t * dr + 0.5)), int(math.floor(t * dc + 0.5)))
    return np.array(offs, dtype="int64"), samples, counts


def stencil_error_bound(radius: int = 3) -> float:
    """Largest relative over-estimate of arrival time for uniform spread with this stencil."""
    offs = stencil(radius)[0]
    ang = np.sort(np.arctan2(offs[:, 0], offs[:, 1]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    return float(1.0 / np.cos(gaps.max() / 2.0) - 1.0)


def ellipse_slowness(ros_head_m_min: np.ndarray, lb: np.ndarray, head_deg: np.ndarray,
                     adjustment: float | np.ndarray = 1.0) -> np.ndarray:
    """Per-cell slowness coefficients ``(3, H, W)`` float64 = (s0, sx, sy) in min/m (see the
    module docstring). Cells with ``ros <= 0`` (non-burnable) get ``s0 = inf``."""
    ros = np.asarray(ros_head_m_min, dtype="float64") * np.asarray(adjustment, dtype="float64")
    lbv = np.maximum(np.asarray(lb, dtype="float64"), 1.0)
    e = np.sqrt(1.0 - 1.0 / lbv**2)
    h = np.radians(np.asarray(head_deg, dtype="float64"))
    with np.errstate(divide="ignore", invalid="ignore"):
        s0 = np.where(ros > 0, 1.0 / (ros * (1.0 - e)), np.inf)
        se = np.where(ros > 0, s0 * e, 0.0)
    out = np.empty((3, *np.shape(s0)), dtype="float64")
    out[0] = s0
    out[1] = se * np.sin(h)
    out[2] = se * np.cos(h)
    return out


def _kernel():
    import numba as nb

    from geofire.heap import heap_pop, heap_push

    @nb.njit(cache=True)
    def similar(slow, p, r1, c1, r2, c2, tol):
        a = slow[p, 0, r1, c1]
        b = slow[p, 0, r2, c2]
        if a == math.inf or b == math.inf:
            return False
        lim = tol * a
        return (abs(a - b) <= lim and abs(slow[p, 1, r1, c1] - slow[p, 1, r2, c2]) <= lim
                and abs(slow[p, 2, r1, c1] - slow[p, 2, r2, c2]) <= lim)

    @nb.njit(cache=True)
    def solve(slow, period_start, t0, offs, samples, counts, cell, max_time, tol, any_angle, smooth, clear):
        # slow: (P, 3, H, W); period_start: (P,) ascending; t0: (H, W) start times (inf = none)
        n_per = slow.shape[0]
        h, w = t0.shape
        k = offs.shape[0]
        arr = t0.copy()
        done = np.zeros((h, w), dtype=np.bool_)
        anchor = np.full((h, w), -1, dtype=np.int32) if any_angle else np.full((1, 1), -1, dtype=np.int32)
        keys = np.empty(1 << 16, np.float64)
        vals = np.empty(1 << 16, np.int64)
        size = 0
        # edge geometry
        lens = np.empty(k)
        ue = np.empty(k)
        un = np.empty(k)
        for i in range(k):
            dr, dc = offs[i, 0], offs[i, 1]
            ln = math.sqrt(dr * dr + dc * dc)
            lens[i] = ln * cell
            ue[i] = dc / ln
            un[i] = -dr / ln
        for r in range(h):
            for c in range(w):
                if arr[r, c] < math.inf:
                    keys, vals, size = heap_push(keys, vals, size, arr[r, c], r * w + c)
                    if any_angle:
                        anchor[r, c] = r * w + c
        while size > 0:
            t, node, size = heap_pop(keys, vals, size)
            r = node // w
            c = node - r * w
            if done[r, c] or t > arr[r, c]:
                continue
            done[r, c] = True
            if t > max_time:
                break
            p = 0
            while p + 1 < n_per and period_start[p + 1] <= t:
                p += 1
            # any-angle: the straight line from this cell's anchor (Theta*-style)
            ar = -1
            ac = -1
            if any_angle:
                a_node = anchor[r, c]
                ar = a_node // w
                ac = a_node - ar * w
                ta = arr[ar, ac]
                pa = 0
                while pa + 1 < n_per and period_start[pa + 1] <= ta:
                    pa += 1
                if pa != p or not smooth[p, ar, ac]:
                    ar = -1
            for i in range(k):
                r2 = r + offs[i, 0]
                c2 = c + offs[i, 1]
                if r2 < 0 or r2 >= h or c2 < 0 or c2 >= w or done[r2, c2]:
                    continue
                n = counts[i]
                acc = 0.0
                blocked = False
                for j in range(n):
                    rs = r + samples[i, j, 0]
                    cs = c + samples[i, j, 1]
                    s0 = slow[p, 0, rs, cs]
                    if s0 == math.inf:
                        blocked = True
                        break
                    acc += s0 - slow[p, 1, rs, cs] * ue[i] - slow[p, 2, rs, cs] * un[i]
                if blocked:
                    continue
                tn = t + lens[i] * acc / n
                new_anchor = node
                if ar >= 0 and smooth[p, r2, c2] and similar(slow, p, r2, c2, ar, ac, tol):
                    dr = r2 - ar
                    dc = c2 - ac
                    ln = math.sqrt(dr * dr + dc * dc)
                    if ln <= clear[p, ar, ac]:
                        s0 = 0.5 * (slow[p, 0, ar, ac] + slow[p, 0, r2, c2])
                        sx = 0.5 * (slow[p, 1, ar, ac] + slow[p, 1, r2, c2])
                        sy = 0.5 * (slow[p, 2, ar, ac] + slow[p, 2, r2, c2])
                        t2 = arr[ar, ac] + cell * (ln * s0 - sx * dc + sy * dr)
                        if t2 <= tn:
                            tn = t2
                            new_anchor = ar * w + ac
                if tn < arr[r2, c2]:
                    arr[r2, c2] = tn
                    if any_angle:
                        anchor[r2, c2] = new_anchor
                    keys, vals, size = heap_push(keys, vals, size, tn, r2 * w + c2)
        for r in range(h):
            for c in range(w):
                if arr[r, c] > max_time:
                    arr[r, c] = math.inf
        return arr

    return solve


_SOLVE = None


def arrival_time(slowness: np.ndarray, start_time: np.ndarray, *, cell_size: float,
                 period_start: np.ndarray | None = None, max_time: float = math.inf,
                 stencil_radius: int = 3, any_angle: bool = True,
                 homogeneity_tol: float = 0.01) -> np.ndarray:
    """Arrival time (same unit as the slowness times metres: minutes with min/m) of every
    cell, by Dijkstra over the large stencil.

    Parameters
    ----------
    slowness
        ``(3, H, W)`` from :func:`ellipse_slowness`, or ``(P, 3, H, W)`` for ``P`` wind periods
        starting at ``period_start`` (ascending, first <= every start time).
    start_time
        ``(H, W)`` ignition times; ``inf`` where the cell is not ignited.
    cell_size
        Cell size in metres (square cells).
    max_time
        Stop once the front passes this time; later cells are ``inf``.

    Returns
    -------
    numpy.ndarray
        float64 arrival times, ``inf`` = not reached by ``max_time``.
    """
    global _SOLVE
    s = np.asarray(slowness, dtype="float32")  # float32 halves memory; 1e-7 relative precision
    if s.ndim == 3:
        s = s[np.newaxis]
    if s.ndim != 4 or s.shape[1] != 3:
        raise ConfigError(f"slowness must be (3, H, W) or (P, 3, H, W), got {s.shape}")
    t0 = np.asarray(start_time, dtype="float64")
    if t0.shape != s.shape[2:]:
        raise ConfigError(f"start_time shape {t0.shape} differs from the grid {s.shape[2:]}")
    if not np.isfinite(t0).any():
        raise ConfigError("no ignition: every start time is infinite (no active fire / ignition inside the grid)")
    if not (cell_size > 0):
        raise ConfigError(f"cell_size must be > 0, got {cell_size}")
    ps = np.zeros(1) if period_start is None else np.asarray(period_start, dtype="float64")
    if ps.shape != (s.shape[0],):
        raise ConfigError(f"{s.shape[0]} slowness periods but {ps.size} period start times")
    if np.any(np.diff(ps) < 0):
        raise ConfigError("wind period start times must be ascending")
    offs, samples, counts = stencil(int(stencil_radius))
    if any_angle:
        smooth, clear = _clearance(s, float(homogeneity_tol))
    else:
        smooth = np.zeros((1, 1, 1), dtype=bool)
        clear = np.zeros((1, 1, 1), dtype="float32")
    if _SOLVE is None:
        _SOLVE = _kernel()
    return _SOLVE(np.ascontiguousarray(s), ps, t0, offs, samples, counts, float(cell_size), float(max_time),
                  float(homogeneity_tol), bool(any_angle), smooth, clear)


def _clearance(s: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Per period: ``smooth`` = burnable cells whose existing 8 neighbours are burnable with
    slowness within ``tol`` (relative to s0); ``clear`` = distance (cells) from each cell to the
    nearest non-smooth cell, minus one cell (a straight segment from a cell shorter than this
    crosses only smooth cells), ``inf`` if there is none."""
    from scipy.ndimage import distance_transform_edt

    p_n, _, h, w = s.shape
    smooth = np.zeros((p_n, h, w), dtype=bool)
    clear = np.zeros((p_n, h, w), dtype="float32")
    for p in range(p_n):
        s0, sx, sy = s[p, 0], s[p, 1], s[p, 2]
        ok = np.isfinite(s0)
        lim = np.where(ok, tol * s0, 0.0)
        sm = ok.copy()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                # compare each cell with its neighbour (dr, dc) where that neighbour exists
                a = (slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc)))
                b = (slice(max(0, dr), h - max(0, -dr)), slice(max(0, dc), w - max(0, -dc)))
                with np.errstate(invalid="ignore"):
                    same = (np.isfinite(s0[b]) & (np.abs(s0[a] - s0[b]) <= lim[a])
                            & (np.abs(sx[a] - sx[b]) <= lim[a]) & (np.abs(sy[a] - sy[b]) <= lim[a]))
                sm[a] &= same
        smooth[p] = sm
        if sm.all():
            clear[p] = np.inf
        else:
            clear[p] = distance_transform_edt(sm).astype("float32") - 1.0
    return smooth, clear
