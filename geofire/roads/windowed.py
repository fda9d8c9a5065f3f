"""A road mask's skeleton and its trace, strip by strip, in bounded memory.

The road-graph step turns a road mask (20000 x 20000 pixels and more) into a graph. Done on the
whole image at once that costs ~40 bytes a pixel (component labels, the skeleton, node labels,
...). Here the mask is read in full-width strips of rows, so memory follows the strip, not the
mask's height:

1. **Skeleton, strip by strip.** Each strip's core rows are cleaned (holes and specks under
   ``min_blob_px`` pixels: scikit-image ``remove_small_holes`` / ``remove_small_objects``) and
   thinned (scikit-image ``skeletonize``, Zhang & Suen 1984) on a window of ``halo`` rows above
   and below the core, plus ``2 * min_blob_px`` rows more for the cleaning. The cleaning is then
   exact on the thinning window: a hole or speck under ``min_blob_px`` pixels spans fewer rows
   than that, so whether a component that reaches a core pixel is small is decided inside the
   window (twice the margin because specks are removed after holes are filled). Thinning is a
   cellular automaton over 3x3 neighbourhoods that peels one layer per sub-iteration, two per
   iteration: a cut edge changes the result only as far as the thinning runs from it, and it
   runs about twice the depth of the deepest road pixel (chessboard distance to the background)
   of the structures crossing it. So the halo is at least ``2 * depth + 8`` rows, the depth
   measured on the strip's window (widened until it holds, up to ``max_halo``): a wide blob
   costs a wider window where it is and nothing elsewhere. Every seam is then checked: the
   ``check_rows`` rows on both sides of it, thinned by both strips beside it, must agree; where
   they do not, both strips are thinned again with the halo doubled. This is a rule measured,
   not proven, for scikit-image's thinning: the tests and the benchmark compare the strips'
   graph with the whole image's on real and synthetic masks (identical on all of them).
   The core rows go to a temporary file at 1 bit a pixel.
2. **Trace, strip by strip.** Each strip of the skeleton is read with two rows above and below,
   enough to class every pixel of the core and of the rows beside it as a node pixel (1 or 3+
   skeleton neighbours) or a chain pixel (2). Node pixels are labelled (8-connected) per strip
   and labels that meet across a seam are joined. Chain pixels are cut into pieces at the seams;
   a piece ends at a node pixel or at the chain pixel across the seam, and pieces are joined
   across seams by those pixel pairs.
3. **Stitch.** The joined pieces give the same nodes, edges, pixel chains and order as
   :func:`geofire.roads.skeleton.trace_skeleton` on the whole skeleton: nodes in raster order of
   their first pixel at the centroid of their pixels, each chain traced from the end whose node
   pixel (then neighbour direction) comes first in raster order, closed loops without a node
   after them with a node at their first pixel.

A mask that fits one strip is one window: the same code, no seams.
"""

from __future__ import annotations

import logging
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from geofire.errors import ConfigError, InputDataError

__all__ = ["StripParams", "clean_mask", "skeleton_to_file", "trace_strips", "trace_mask", "array_reader",
           "raster_reader"]

log = logging.getLogger(__name__)

# neighbour offsets (row, col) in the order the whole-image tracer walks them
_OFFS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


@dataclass(frozen=True)
class StripParams:
    """How the mask is cut into strips.

    Attributes
    ----------
    strip_px : int
        Target pixels per strip core (rows = ``strip_px // width``, at least ``min_rows``).
    min_rows : int
        Fewest core rows a strip has.
    halo : int
        Fewest rows thinned above and below a strip's core (widened to twice the depth of the
        deepest road pixel plus 8, and doubled at a seam whose strips disagree).
    max_halo : int
        Widest halo tried at a seam before its disagreement is only reported.
    check_rows : int
        Rows on each side of a seam that the strips beside it must thin alike.
    """

    strip_px: int = 1 << 24
    min_rows: int = 64
    halo: int = 64
    max_halo: int = 1024
    check_rows: int = 8

    def __post_init__(self) -> None:
        bad = [f"{k}={v!r}" for k, v in vars(self).items() if not (isinstance(v, int) and v >= 1)]
        if bad:
            raise ConfigError(f"strip parameters must be whole numbers >= 1, got {', '.join(bad)}")
        if self.check_rows >= self.halo:
            raise ConfigError(f"check_rows ({self.check_rows}) must be below halo ({self.halo})")
        if self.max_halo < self.halo:
            raise ConfigError(f"max_halo ({self.max_halo}) must be at least halo ({self.halo})")

    def rows(self, width: int) -> int:
        """Core rows per strip for a mask ``width`` pixels wide."""
        return max(self.min_rows, self.strip_px // max(width, 1))


Reader = Callable[[int, int], np.ndarray]


def array_reader(mask: np.ndarray, valid: np.ndarray | None = None) -> tuple[Reader, tuple[int, int]]:
    """Road pixels of an in-memory mask, by rows.

    Parameters
    ----------
    mask : numpy.ndarray
        2-D; nonzero = road, and for uint8 255 = no data.
    valid : numpy.ndarray, optional
        Boolean, same shape: pixels outside it are not road.

    Returns
    -------
    tuple of (callable, tuple of int)
        ``read(r0, r1)`` -> bool rows ``r0..r1-1`` and the mask's shape.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputDataError(f"road mask must be 2-D, got shape {m.shape}")
    if valid is not None and np.shape(valid) != m.shape:
        raise InputDataError(f"valid mask shape {np.shape(valid)} does not match the road mask {m.shape}")

    def read(r0: int, r1: int) -> np.ndarray:
        road = _road(m[r0:r1])
        if valid is not None:
            road &= np.asarray(valid[r0:r1], dtype=bool)
        return road

    return read, (int(m.shape[0]), int(m.shape[1]))


def _road(m: np.ndarray) -> np.ndarray:
    return (m > 0) & (m != 255) if m.dtype == np.uint8 else m > 0


def raster_reader(ds: Any) -> tuple[Reader, tuple[int, int]]:
    """Road pixels of band 1 of an open rasterio dataset (or ``WarpedVRT``), by row windows.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader or rasterio.vrt.WarpedVRT
        The road mask; nonzero = road, and for uint8 255 = no data.

    Returns
    -------
    tuple of (callable, tuple of int)
        ``read(r0, r1)`` -> bool rows ``r0..r1-1`` and the mask's shape.
    """
    from rasterio.windows import Window

    def read(r0: int, r1: int) -> np.ndarray:
        return _road(ds.read(1, window=Window(0, r0, ds.width, r1 - r0)))

    return read, (int(ds.height), int(ds.width))


# ---- 1. skeleton, strip by strip ----------------------------------------------------------------


def clean_mask(road: np.ndarray, min_blob_px: int) -> np.ndarray:
    """Road pixels with holes filled and specks removed (both under ``min_blob_px`` pixels,
    4-connected; scikit-image ``remove_small_holes`` / ``remove_small_objects``).

    Parameters
    ----------
    road : numpy.ndarray
        Boolean road pixels.
    min_blob_px : int
        Holes and specks of fewer pixels go; 0 or less: none.

    Returns
    -------
    numpy.ndarray
        Boolean, same shape.
    """
    from skimage.morphology import remove_small_holes, remove_small_objects

    if min_blob_px <= 0:
        return road
    try:  # scikit-image >= 0.26: max_size removes objects <= max_size
        road = remove_small_holes(road, max_size=min_blob_px - 1)
        return remove_small_objects(road, max_size=min_blob_px - 1)
    except TypeError:
        road = remove_small_holes(road, area_threshold=min_blob_px)
        return remove_small_objects(road, min_size=min_blob_px)


class _BitRows:
    """A boolean image of ``width`` columns on a temporary file, 1 bit a pixel, by rows."""

    def __init__(self, height: int, width: int) -> None:
        self.height, self.width = height, width
        self.row_bytes = (width + 7) // 8
        self.f = tempfile.TemporaryFile(prefix="geofire-skeleton-")

    def write(self, r0: int, rows: np.ndarray) -> None:
        self.f.seek(r0 * self.row_bytes)
        self.f.write(np.packbits(rows, axis=1).tobytes())

    def read(self, r0: int, r1: int) -> np.ndarray:
        """Rows ``r0..r1-1``; rows outside the image are zero."""
        out = np.zeros((r1 - r0, self.width), dtype=bool)
        a, b = max(r0, 0), min(r1, self.height)
        if b > a:
            self.f.seek(a * self.row_bytes)
            buf = np.frombuffer(self.f.read((b - a) * self.row_bytes), dtype=np.uint8)
            out[a - r0:b - r0] = np.unpackbits(buf.reshape(b - a, self.row_bytes), axis=1,
                                               count=self.width).astype(bool)
        return out

    def close(self) -> None:
        self.f.close()


def _strips(height: int, rows: int) -> list[tuple[int, int]]:
    n = max(1, math.ceil(height / rows))
    step = math.ceil(height / n)  # equal strips, so none is a sliver
    return [(r, min(r + step, height)) for r in range(0, height, step)] or [(0, 0)]


def _depth(clean: np.ndarray) -> int:
    """Deepest road pixel: chessboard distance to the nearest background pixel."""
    from scipy import ndimage

    if not clean.any():
        return 0
    if clean.all():
        return max(clean.shape)
    return int(ndimage.distance_transform_cdt(clean, metric="chessboard").max())


def _skeleton_window(read: Reader, height: int, r0: int, r1: int, halo: int, min_blob_px: int,
                     max_halo: int) -> tuple[np.ndarray, int, int]:
    """Skeleton of rows ``r0 - halo .. r1 + halo`` (clipped to the image), its first row and
    the halo used: at least twice the depth of the deepest road pixel in the window plus 8 rows
    (up to ``max_halo``), as far as thinning runs in from a cut edge."""
    from skimage.morphology import skeletonize

    margin = 2 * max(min_blob_px, 0)
    while True:
        sa, sb = max(0, r0 - halo), min(height, r1 + halo)
        ra, rb = max(0, sa - margin), min(height, sb + margin)
        clean = clean_mask(read(ra, rb), min_blob_px)[sa - ra:sb - ra]
        need = 2 * _depth(clean) + 8
        if need <= halo or halo >= max_halo or (sa == 0 and sb == height):
            return skeletonize(clean), sa, halo
        halo = min(max_halo, max(need, 2 * halo))


def skeleton_to_file(read: Reader, shape: tuple[int, int], min_blob_px: int,
                     prm: StripParams | None = None) -> tuple[_BitRows, list[tuple[int, int]]]:
    """Clean and thin a road mask strip by strip into a 1-bit temporary file.

    Parameters
    ----------
    read : callable
        ``read(r0, r1)`` -> bool road pixels of rows ``r0..r1-1`` (:func:`array_reader`,
        :func:`raster_reader`).
    shape : tuple of int
        (height, width) of the mask.
    min_blob_px : int
        Holes and specks of fewer pixels are filled / removed before thinning.
    prm : StripParams, optional
        Strip size and halo.

    Returns
    -------
    tuple
        The skeleton file (``read(r0, r1)``, ``close()``) and the strips (core row ranges).
    """
    prm = prm or StripParams()
    H, W = shape
    strips = _strips(H, prm.rows(W))
    out = _BitRows(H, W)
    b = prm.check_rows
    prev: tuple[int, np.ndarray, int] | None = None  # the strip above: (halo, skeleton window, its first row)
    widened = failed = widest = 0
    for i, (r0, r1) in enumerate(strips):
        sk, sa, halo = _skeleton_window(read, H, r0, r1, prm.halo, min_blob_px, prm.max_halo)
        while prev is not None:
            ph, psk, psa = prev
            # the rows r0-b..r0+b, thinned by both strips beside the seam at r0
            a0, a1 = max(r0 - b, psa, sa), min(r0 + b, psa + len(psk), sa + len(sk))
            if np.array_equal(psk[a0 - psa:a1 - psa], sk[a0 - sa:a1 - sa]):
                break
            if max(halo, ph) >= prm.max_halo:
                failed += 1
                log.warning("skeleton strips disagree at row %d even with a %d-row halo", r0, max(halo, ph))
                break
            halo = 2 * max(halo, ph)
            widened += 1
            p0, p1 = strips[i - 1]
            psk, psa, ph = _skeleton_window(read, H, p0, p1, halo, min_blob_px, prm.max_halo)
            out.write(p0, psk[p0 - psa:p1 - psa])
            prev = (ph, psk, psa)
            sk, sa, halo = _skeleton_window(read, H, r0, r1, halo, min_blob_px, prm.max_halo)
        out.write(r0, sk[r0 - sa:r1 - sa])
        prev = (halo, sk, sa)
        widest = max(widest, halo)
    if widest > prm.halo:
        log.info("skeleton: a wider halo where roads or blobs are wide (up to %d rows; %d seam(s) thinned again, "
                 "%d still disagree)", widest, widened, failed)
    return out, strips


# ---- 2. trace, strip by strip ------------------------------------------------------------------


def _kernels() -> Any:
    from geofire.roads import strip_kernels  # numba compiles on first use only

    return strip_kernels


@dataclass
class _Pieces:
    """Everything the strips found, in global pixel coordinates (flat = row * width + col)."""

    pix: list[np.ndarray]          # per strip: flat pixels of its pieces, concatenated
    start: list[np.ndarray]        # per strip: piece start / stop into the whole pixel store
    stop: list[np.ndarray]
    beyond: list[np.ndarray]       # per strip: (n, 2) flat pixel beyond each end (-1: none)
    beyond_lab: list[np.ndarray]   # per strip: (n, 2) global node label beyond each end (-1: chain / none)
    lab_count: list[np.ndarray]    # per strip, per label: core pixels, sum of rows+1, of cols+1, first pixel
    joins: list[np.ndarray]        # (k, 2) global labels of the same node pixel in two strips
    n_lab: int = 0
    n_pix: int = 0


def _trace_strip(sk: np.ndarray, r0: int, width: int, acc: _Pieces, above: np.ndarray | None
                 ) -> np.ndarray:
    """Pieces and node labels of one strip; ``sk`` holds rows ``r0-2 .. r1+1`` (unpadded
    columns). ``above``: the previous strip's global labels on its last core row and on its
    bottom halo row (2, width). Returns this strip's labels on the same two rows at its bottom."""
    from scipy import ndimage

    R = sk.shape[0]
    W2 = width + 2
    pad = np.zeros((R, W2), dtype=np.uint8)
    pad[:, 1:-1] = sk
    k = np.ones((3, 3), dtype=np.uint8)
    k[1, 1] = 0
    nb = ndimage.convolve(pad, k, mode="constant")
    is_node = (pad > 0) & (nb != 2)
    is_node[0] = is_node[-1] = False  # the outermost rows only give their neighbours' counts
    lab, n = ndimage.label(is_node, structure=np.ones((3, 3), dtype=bool))
    del nb, is_node
    base = acc.n_lab
    lo, hi = 2, R - 2
    # node statistics from core pixels only (each pixel in exactly one core)
    core = lab[lo:hi]
    rr, cc = np.nonzero(core)
    ids = core[rr, cc].astype(np.int64) - 1
    grow = (rr + r0).astype(np.int64)
    gcol = (cc - 1).astype(np.int64)
    stats = np.zeros((n, 4), dtype=np.int64)
    if n:
        stats[:, 0] = np.bincount(ids, minlength=n)
        stats[:, 1] = np.bincount(ids, grow + 1, minlength=n).astype(np.int64)
        stats[:, 2] = np.bincount(ids, gcol + 1, minlength=n).astype(np.int64)
        first = np.full(n, -1, dtype=np.int64)
        u, idx = np.unique(ids, return_index=True)
        first[u] = grow[idx] * width + gcol[idx]  # nonzero scans in raster order
        stats[:, 3] = first
    acc.lab_count.append(stats)
    def glob(la: np.ndarray) -> np.ndarray:  # strip labels -> global labels, -1: not a node pixel
        return np.where(la > 0, la.astype(np.int64) - 1 + base, -1)

    if above is not None:  # rows r0-1 and r0: this strip's top halo / first core row
        mine = glob(lab[lo - 1:lo + 1, 1:-1])
        both = (mine >= 0) & (above >= 0)
        acc.joins.append(np.stack([mine[both], above[both]], axis=1))
    below = glob(lab[hi - 1:hi + 1, 1:-1])
    flat_lab = lab.ravel()
    pix, rec = _kernels().pieces(pad.ravel(), flat_lab, np.int64(W2), np.int64(lo), np.int64(hi))

    def to_global(x: np.ndarray) -> np.ndarray:
        r, c = np.divmod(x, W2)
        return (r + (r0 - 2)) * width + (c - 1)

    acc.pix.append(to_global(pix))
    acc.start.append(rec[:, 0] + acc.n_pix)
    acc.stop.append(rec[:, 1] + acc.n_pix)
    bey = rec[:, 2:4]
    ok = bey >= 0
    at = np.where(ok, bey, 0)
    acc.beyond.append(np.where(ok, to_global(at), -1))
    acc.beyond_lab.append(np.where(ok, glob(flat_lab[at]), -1))
    acc.n_pix += len(pix)
    acc.n_lab += n
    return below


def _oi(frm: int, to: int, width: int) -> int:
    """Index into ``_OFFS`` of pixel ``to`` seen from its neighbour ``frm`` (flat indices)."""
    fr, fc = divmod(frm, width)
    tr, tc = divmod(to, width)
    return _OFFS.index((tr - fr, tc - fc))


def trace_strips(skel: _BitRows, strips: list[tuple[int, int]]
                 ) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
    """Nodes and pixel chains of a skeleton on file, strip by strip.

    Parameters
    ----------
    skel : object
        The skeleton (:func:`skeleton_to_file`).
    strips : list of tuple of int
        Core row ranges, top to bottom, covering the image.

    Returns
    -------
    tuple
        ``nodes`` (N, 2) float (row, col) and edges ``(u, v, rows_cols)``, equal to
        :func:`geofire.roads.skeleton.trace_skeleton` on the whole skeleton.
    """
    W = skel.width
    acc = _Pieces([], [], [], [], [], [], [])
    above = None
    for r0, r1 in strips:
        above = _trace_strip(skel.read(r0 - 2, r1 + 2), r0, W, acc, above)
    return _stitch(acc, W)


def _node_ids(acc: _Pieces) -> tuple[np.ndarray, np.ndarray, int]:
    """Per global label its node id, and the node centroids (row, col)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = acc.n_lab
    stats = np.concatenate(acc.lab_count) if acc.lab_count else np.zeros((0, 4), np.int64)
    j = np.concatenate(acc.joins) if acc.joins else np.zeros((0, 2), np.int64)
    g = coo_matrix((np.ones(len(j)), (j[:, 0], j[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(g, directed=False)
    cnt = np.bincount(comp, stats[:, 0], minlength=n_comp)
    sr = np.bincount(comp, stats[:, 1], minlength=n_comp)
    sc = np.bincount(comp, stats[:, 2], minlength=n_comp)
    first = np.full(n_comp, np.iinfo(np.int64).max, dtype=np.int64)
    has = stats[:, 0] > 0
    np.minimum.at(first, comp[has], stats[has, 3])
    order = np.argsort(first, kind="stable")  # node ids in raster order of their first pixel
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    c = np.maximum(cnt[order], 1)
    nodes = np.stack([sr[order] / c - 1, sc[order] / c - 1], axis=1) if n_comp else np.zeros((0, 2))
    return rank[comp], nodes, n_comp


def _chains(acc: _Pieces) -> tuple[np.ndarray, list[list[tuple[int, int]]], list[list[tuple[int, int]]]]:
    """Join pieces across seams: chains (node to node) and loops, as lists of (piece, entry end)."""
    beyond = np.concatenate(acc.beyond) if acc.beyond else np.zeros((0, 2), np.int64)
    blab = np.concatenate(acc.beyond_lab) if acc.beyond_lab else np.zeros((0, 2), np.int64)
    start = np.concatenate(acc.start) if acc.start else np.zeros(0, np.int64)
    stop = np.concatenate(acc.stop) if acc.stop else np.zeros(0, np.int64)
    pix = np.concatenate(acc.pix) if acc.pix else np.zeros(0, np.int64)
    n = len(start)
    ends = np.stack([pix[start], pix[np.maximum(stop - 1, 0)]], axis=1) if n else np.zeros((0, 2), np.int64)
    # a chain end across a seam: (its pixel, the pixel beyond) matches (beyond, pixel) there
    link = (beyond >= 0) & (blab < 0)
    li, le = np.nonzero(link)
    mine = [(int(a), int(b)) for a, b in zip(ends[li, le], beyond[li, le], strict=True)]
    where = {k: (int(i), int(e)) for k, i, e in zip(mine, li, le, strict=True)}
    partner: dict[tuple[int, int], tuple[int, int]] = {}
    for (a, b), pi, pe in zip(mine, li.tolist(), le.tolist(), strict=True):
        other = where.get((b, a))
        if other is None:
            raise RuntimeError(f"skeleton pixel {a} continues at {b} across a seam, but no piece starts there")
        partner[(pi, pe)] = other
    used = np.zeros(n, dtype=bool)
    chains: list[list[tuple[int, int]]] = []
    node_end = blab >= 0
    for i in np.flatnonzero(node_end.any(axis=1)).tolist():
        if used[i]:
            continue
        seq: list[tuple[int, int]] = []
        cur: int = i
        ein: int = 0 if node_end[i, 0] else 1
        while True:
            used[cur] = True
            seq.append((cur, ein))
            eout = 1 - ein
            if node_end[cur, eout]:
                break
            cur, ein = partner[(cur, eout)]
        chains.append(seq)
    loops: list[list[tuple[int, int]]] = []
    for i in np.flatnonzero(~used).tolist():
        if used[i]:
            continue
        seq = []
        cur, ein = i, 0
        while not used[cur]:
            used[cur] = True
            seq.append((cur, ein))
            if beyond[cur, 0] < 0:  # a loop inside one strip
                break
            cur, ein = partner[(cur, 1 - ein)]
        loops.append(seq)
    return pix, chains, loops


def _stitch(acc: _Pieces, width: int) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
    node_of_label, nodes, n_lab = _node_ids(acc)
    pix, chains, loops = _chains(acc)
    start = np.concatenate(acc.start) if acc.start else np.zeros(0, np.int64)
    stop = np.concatenate(acc.stop) if acc.stop else np.zeros(0, np.int64)
    beyond = np.concatenate(acc.beyond) if acc.beyond else np.zeros((0, 2), np.int64)
    blab = np.concatenate(acc.beyond_lab) if acc.beyond_lab else np.zeros((0, 2), np.int64)

    def pixels(seq: list[tuple[int, int]]) -> np.ndarray:
        parts = [pix[start[i]:stop[i]] if e == 0 else pix[start[i]:stop[i]][::-1] for i, e in seq]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    def rc(p: np.ndarray) -> np.ndarray:
        r, c = np.divmod(p, width)
        return np.stack([r, c], axis=1).astype(np.int64)

    edges: list[tuple[int, int, int, np.ndarray]] = []  # (sort key, u, v, pixels)
    extra: list[tuple[int, list[tuple[int, int, np.ndarray]], tuple[float, float]]] = []  # nodes after the rest
    for seq in chains:
        (i0, e0), (i1, e1) = seq[0], seq[-1]
        na, la = int(beyond[i0, e0]), int(blab[i0, e0])
        nb_, lb = int(beyond[i1, 1 - e1]), int(blab[i1, 1 - e1])
        p = pixels(seq)
        ua, ub = int(node_of_label[la]), int(node_of_label[lb])
        if len(p) == 1 and ua == ub:
            # one pixel between two pixels of one node: the whole-image tracer drops the chain and
            # makes the pixel a node of its own, linked to the node pixels after it in raster order
            d = int(p[0])
            links = sorted((_oi(d, x, width), x) for x in (na, nb_) if x > d)
            extra.append((d, [(-1, ua, rc(np.zeros(0, np.int64)))] * len(links), divmod(d, width)))
            continue
        ka = na * 8 + _oi(na, int(p[0]), width)
        kb = nb_ * 8 + _oi(nb_, int(p[-1]), width)
        if kb < ka:
            ua, ub, p, ka = ub, ua, p[::-1], kb
        edges.append((ka, ua, ub, p))
    for seq in loops:
        p = pixels(seq)
        f = int(np.argmin(p))
        p = np.concatenate([p[f:], p[:f]])
        head = int(p[0])
        inner = p[1:] if len(p) < 2 or _oi(head, int(p[1]), width) < _oi(head, int(p[-1]), width) else p[:0:-1]
        extra.append((head, [(-1, -1, rc(inner))], divmod(head, width)))
    edges.sort(key=lambda t: t[0])
    out: list[tuple[int, int, np.ndarray]] = [(u, v, rc(p)) for _, u, v, p in edges]
    extra.sort(key=lambda t: t[0])
    more = []
    for k, (_, es, (r, c)) in enumerate(extra):
        nid = n_lab + k
        more.append((float(r), float(c)))
        for _, v, inner in es:
            out.append((nid, nid if v < 0 else v, inner))
    if more:
        nodes = np.vstack([nodes, np.array(more, dtype=np.float64)])
    return nodes, out


def trace_mask(read: Reader, shape: tuple[int, int], min_blob_px: int, prm: StripParams | None = None
               ) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
    """Clean, thin and trace a road mask strip by strip.

    Parameters
    ----------
    read : callable
        ``read(r0, r1)`` -> bool road pixels of rows ``r0..r1-1``.
    shape : tuple of int
        (height, width).
    min_blob_px : int
        Holes and specks of fewer pixels are filled / removed first.
    prm : StripParams, optional
        Strip size and halo.

    Returns
    -------
    tuple
        ``nodes`` (N, 2) float (row, col) and edges ``(u, v, rows_cols)`` as
        :func:`geofire.roads.skeleton.trace_skeleton` returns them.
    """
    H, W = shape
    if H == 0 or W == 0:
        return np.zeros((0, 2)), []
    skel, strips = skeleton_to_file(read, shape, min_blob_px, prm)
    try:
        return trace_strips(skel, strips)
    finally:
        skel.close()

