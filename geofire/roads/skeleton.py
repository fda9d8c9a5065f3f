"""Road mask -> skeleton -> georeferenced, cleaned road graph.

1. **Skeleton**: small holes filled and specks removed (``min_blob_px``), then the mask is
   thinned to a one-pixel, 8-connected centreline (Zhang & Suen 1984 thinning, scikit-image
   ``skeletonize``).
2. **Tracing** (numba): skeleton pixels with one neighbour are ends, with three or more are
   junctions; 8-adjacent junction pixels form one node (its centroid). Every run of degree-2
   pixels between two nodes is an edge; pixel chains are flat ``int64`` indices, so masks over
   2^31 pixels work. Closed loops without any node get one.
3. **Georeferencing**: pixel centres (``transform * (col + 0.5, row + 0.5)``).
4. **Cleanup** (in metres):
   spur pruning (dangling edges shorter than ``spur_m`` off a junction; skeleton "hairs" from
   the road edge), gap bridging (two dead ends within ``gap_m`` whose directions line up within
   ``gap_angle_deg`` get a straight edge: occlusions by trees or cars break a road), merging of
   nodes closer than ``merge_m`` (a junction smeared over several skeleton pixels), removal of
   pass-through (degree-2) nodes, removal of components shorter than ``min_component_m``, and
   Douglas-Peucker simplification with tolerance ``simplify_m`` (Douglas & Peucker 1973).
   Defaults (spur 6 m, gap 15 m / 30 deg, merge 3 m, component 20 m, simplify 1 m) are in
   metres for 0.3-1 m imagery: a spur shorter than a road width is a skeleton artefact, a gap of
   one or two tree crowns is an occlusion, 1 m simplification is below the APLS 4 m snapping
   radius (Van Etten et al. 2018).

The graph follows osmnx conventions (``nx.MultiDiGraph``, both directions per road,
``graph["crs"]``, node ``x``/``y``/``street_count``, edge ``geometry``/``length``/``reversed``/
``highway`` = ``"road"``/``speed_mps``/``travel_time_s``, and osmnx's ``speed_kph``/``travel_time``).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np

from geofire.errors import ConfigError, InputDataError

__all__ = ["GraphParams", "skeletonize_mask", "trace_skeleton", "mask_to_graph", "mask_file_to_graph", "clean_graph"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GraphParams:
    """Cleanup parameters of :func:`mask_to_graph` (metres / degrees)."""

    spur_m: float = 6.0
    gap_m: float = 15.0
    gap_angle_deg: float = 30.0
    join_m: float = 15.0
    merge_m: float = 3.0
    min_component_m: float = 20.0
    simplify_m: float = 1.0
    min_blob_px: int = 20
    speed_mps: float = 25.0 / 3.6

    def __post_init__(self) -> None:
        for name in ("spur_m", "gap_m", "join_m", "merge_m", "min_component_m", "simplify_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and math.isfinite(v)):
                raise ConfigError(f"graph cleanup parameter {name} must be a finite number >= 0, got {v!r}")
        if not 0 <= self.gap_angle_deg <= 90:
            raise ConfigError(f"gap_angle_deg must be within 0..90, got {self.gap_angle_deg}")
        if self.speed_mps <= 0:
            raise ConfigError(f"speed_mps must be > 0, got {self.speed_mps}")


# ---- skeleton -------------------------------------------------------------------------------


def skeletonize_mask(mask: np.ndarray, *, min_blob_px: int = 20) -> np.ndarray:
    """Boolean one-pixel skeleton of a whole road mask (holes < ``min_blob_px`` filled, blobs <
    ``min_blob_px`` removed first): the reference the strip-wise skeleton of
    :mod:`geofire.roads.windowed` reproduces."""
    from skimage.morphology import skeletonize

    from geofire.roads.windowed import clean_mask

    return skeletonize(clean_mask(np.asarray(mask) > 0, min_blob_px))


def _numba_trace() -> Any:
    from numba import njit

    @njit(cache=True)
    def trace(skel: np.ndarray, node: np.ndarray, W: np.int64) -> tuple[np.ndarray, np.ndarray]:
        # skel: flat uint8 of the padded image; node: flat int64 node id (-1 = chain pixel)
        offs = np.array([-W - 1, -W, -W + 1, -1, 1, W - 1, W, W + 1], dtype=np.int64)
        n = skel.shape[0]
        visited = np.zeros(n, dtype=np.uint8)
        # output: edge records (u, v, start, stop) into a path buffer of flat pixel indices
        edges = np.empty((1024, 4), dtype=np.int64)
        path = np.empty(4096, dtype=np.int64)
        ne = 0
        npth = 0
        node_pixels = np.flatnonzero(node >= 0)
        for p in node_pixels:
            for o in offs:
                q = p + o
                if skel[q] == 0:
                    continue
                if node[q] >= 0:
                    # adjacent pixels of two different nodes: a direct edge (once per pair)
                    if node[q] != node[p] and p < q:
                        if ne >= edges.shape[0]:
                            edges = np.concatenate((edges, np.empty_like(edges)))
                        if npth + 2 > path.shape[0]:
                            path = np.concatenate((path, np.empty_like(path)))
                        path[npth] = p
                        path[npth + 1] = q
                        edges[ne, 0] = node[p]
                        edges[ne, 1] = node[q]
                        edges[ne, 2] = npth
                        edges[ne, 3] = npth + 2
                        ne += 1
                        npth += 2
                    continue
                if visited[q]:
                    continue
                start = npth
                if npth + 2 > path.shape[0]:
                    path = np.concatenate((path, np.empty_like(path)))
                path[npth] = p
                path[npth + 1] = q
                npth += 2
                visited[q] = 1
                prev = p
                cur = q
                end_node = -1
                while True:
                    nxt = -1
                    # a node neighbour ends the chain (not the start node right after leaving it)
                    for o2 in offs:
                        r = cur + o2
                        if r == prev or skel[r] == 0:
                            continue
                        if node[r] >= 0 and not (node[r] == node[p] and npth - start <= 2):
                            nxt = r
                            end_node = node[r]
                            break
                    if nxt < 0:
                        for o2 in offs:
                            r = cur + o2
                            if r == prev or skel[r] == 0 or node[r] >= 0:
                                continue
                            if visited[r] == 0:
                                nxt = r
                                break
                    if nxt < 0:
                        break  # dead end without a node (should not happen): drop the chain
                    if npth + 1 > path.shape[0]:
                        path = np.concatenate((path, np.empty_like(path)))
                    path[npth] = nxt
                    npth += 1
                    if end_node >= 0:
                        break
                    visited[nxt] = 1
                    prev = cur
                    cur = nxt
                if end_node < 0:
                    npth = start
                    continue
                if ne >= edges.shape[0]:
                    edges = np.concatenate((edges, np.empty_like(edges)))
                edges[ne, 0] = node[p]
                edges[ne, 1] = end_node
                edges[ne, 2] = start
                edges[ne, 3] = npth
                ne += 1
        return edges[:ne], path[:npth]

    return trace


_TRACE = None


def trace_skeleton(skel: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
    """Nodes and pixel chains of a boolean skeleton.

    Returns ``nodes`` (N, 2) float (row, col) centroids and a list of edges
    ``(u, v, rows_cols)`` where ``rows_cols`` is an (n, 2) int64 array of the chain's pixels
    from the pixel next to node ``u`` to the pixel next to node ``v``.
    """
    global _TRACE
    from scipy import ndimage

    if _TRACE is None:
        _TRACE = _numba_trace()
    s = np.asarray(skel, dtype=bool)
    H, W = s.shape
    pad = np.zeros((H + 2, W + 2), dtype=np.uint8)
    pad[1:-1, 1:-1] = s
    k = np.ones((3, 3), dtype=np.uint8)
    k[1, 1] = 0
    nb = ndimage.convolve(pad, k, mode="constant") * pad
    is_node = (pad > 0) & (nb != 2)
    lab, n_lab = ndimage.label(is_node, structure=np.ones((3, 3)))
    node = (lab.astype(np.int64) - 1).ravel()
    W2 = np.int64(W + 2)
    flat = pad.ravel()
    edges, path = _TRACE(flat, node, W2)
    # closed loops (all degree 2, no node): one pixel per loop becomes a node, trace again and
    # keep only the new nodes' (self-loop) edges
    traced = np.zeros(flat.shape[0], dtype=bool)
    traced[path] = True
    left = (flat > 0) & (node < 0) & ~traced
    if left.any():
        llab, n_loops = ndimage.label(left.reshape(pad.shape), structure=np.ones((3, 3)))
        first = np.unique(llab.ravel(), return_index=True)[1][1:]  # first pixel of each loop
        node[first] = n_lab + np.arange(len(first))
        e2, p2 = _TRACE(flat, node, W2)
        sel = e2[:, 0] >= n_lab
        segs = [p2[a:b] for _, _, a, b in e2[sel]]
        new_edges = []
        off = len(path)
        for (u, v, _, _), seg in zip(e2[sel], segs, strict=True):
            new_edges.append([u, v, off, off + len(seg)])
            off += len(seg)
        if new_edges:
            edges = np.vstack([edges, np.array(new_edges, dtype=np.int64)])
            path = np.concatenate([path, *segs])
        n_lab += len(first)
    # node centroids (unpadded row/col)
    rows, cols = np.divmod(np.flatnonzero(node >= 0), W2)
    ids = node[node >= 0]
    cnt = np.bincount(ids, minlength=n_lab).astype(np.float64)
    nodes = np.stack([np.bincount(ids, rows, minlength=n_lab) / np.maximum(cnt, 1) - 1,
                      np.bincount(ids, cols, minlength=n_lab) / np.maximum(cnt, 1) - 1], axis=1)
    out = []
    for u, v, a, b in edges:
        pr, pc = np.divmod(path[a:b], W2)
        rc = np.stack([pr - 1, pc - 1], axis=1)
        inner = rc[1:-1] if len(rc) > 2 else rc[:0]
        out.append((int(u), int(v), inner))
    return nodes, out


# ---- graph + cleanup --------------------------------------------------------------------


def mask_to_graph(mask: np.ndarray, grid: Any, params: GraphParams | None = None, *,
                  valid: np.ndarray | None = None, strips: Any = None) -> nx.MultiDiGraph:
    """Road mask on ``grid`` -> cleaned road graph in ``grid.crs``.

    The mask is skeletonised and traced in strips of rows (:mod:`geofire.roads.windowed`), the
    same graph as one pass over the whole image; a mask that fits one strip is one window.

    Parameters
    ----------
    mask : numpy.ndarray
        2-D, nonzero = road; for uint8 255 = no data.
    grid : GeoGrid
        The mask's grid.
    params : GraphParams, optional
        Cleanup parameters.
    valid : numpy.ndarray, optional
        Boolean, same shape: pixels outside it are not road.
    strips : StripParams, optional
        Strip size and halo (:class:`geofire.roads.windowed.StripParams`).

    Returns
    -------
    networkx.MultiDiGraph
        The road graph (osmnx conventions).
    """
    from geofire.roads.windowed import array_reader, trace_mask

    prm = params or GraphParams()
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputDataError(f"road mask must be 2-D, got shape {m.shape}")
    if m.shape != grid.shape:
        raise InputDataError(f"road mask shape {m.shape} does not match its grid {grid.shape}")
    read, shape = array_reader(m, valid)
    return _graph_of_trace(*trace_mask(read, shape, prm.min_blob_px, strips), grid, prm)


def mask_file_to_graph(mask_path: str | os.PathLike[str], crs: Any, params: GraphParams | None = None, *,
                       strips: Any = None) -> tuple[nx.MultiDiGraph, Any]:
    """Road mask GeoTIFF -> cleaned road graph, reading the mask a strip of rows at a time.

    A mask in another CRS than ``crs`` (e.g. a lon/lat ortho) is read through a warped view
    (nearest) onto :func:`geofire.roads.pipeline.metric_grid`:
    ``crs`` at the same pixel size in metres.

    Parameters
    ----------
    mask_path : str or os.PathLike
        Road mask raster, band 1 (nonzero = road; for uint8 255 = no data).
    crs : Any
        Processing CRS (projected, metres).
    params : GraphParams, optional
        Cleanup parameters.
    strips : StripParams, optional
        Strip size and halo (:class:`geofire.roads.windowed.StripParams`).

    Returns
    -------
    tuple of (networkx.MultiDiGraph, GeoGrid)
        The road graph in the mask's metric grid CRS, and that grid.

    Raises
    ------
    InputDataError
        If the file is not a readable raster.
    """
    from contextlib import ExitStack

    from rasterio.enums import Resampling
    from rasterio.vrt import WarpedVRT

    from geofire.grid import GeoGrid, open_raster, reading_pixels
    from geofire.roads.pipeline import metric_grid
    from geofire.roads.windowed import raster_reader, trace_mask

    prm = params or GraphParams()
    with ExitStack() as stack:
        ds = stack.enter_context(open_raster(mask_path))
        stack.enter_context(reading_pixels(mask_path))
        own = GeoGrid.from_dataset(ds)
        grid = metric_grid(own, crs)
        if grid is not own:
            ds = stack.enter_context(WarpedVRT(ds, crs=grid.crs, transform=grid.transform, width=grid.width,
                                               height=grid.height, resampling=Resampling.nearest,
                                               src_nodata=255, nodata=255))
        read, shape = raster_reader(ds)
        traced = trace_mask(read, shape, prm.min_blob_px, strips)
    return _graph_of_trace(*traced, grid, prm), grid


def _graph_of_trace(nodes_rc: np.ndarray, edges: list[tuple[int, int, np.ndarray]], grid: Any,
                    prm: GraphParams) -> nx.MultiDiGraph:
    """Traced pixel graph -> georeferenced (pixel centres), cleaned graph."""
    G = nx.MultiGraph()
    nx_, ny_ = grid.pixel_to_map(nodes_rc[:, 0], nodes_rc[:, 1])
    for i in range(len(nodes_rc)):
        G.add_node(i, x=float(nx_[i]), y=float(ny_[i]))
    for u, v, rc in edges:
        xs, ys = grid.pixel_to_map(rc[:, 0], rc[:, 1]) if len(rc) else (np.empty(0), np.empty(0))
        xy = np.vstack([[nx_[u], ny_[u]], np.stack([xs, ys], axis=1), [nx_[v], ny_[v]]])
        G.add_edge(u, v, coords=xy)
    log.info("skeleton: %d nodes, %d edges before cleanup", G.number_of_nodes(), G.number_of_edges())
    return clean_graph(G, crs=grid.crs, params=prm)


def _len(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0


def _oriented(G: nx.MultiGraph, u: Any, v: Any, k: Any) -> np.ndarray:
    """Edge coords running from u to v."""
    xy = G.edges[u, v, k]["coords"]
    ux, uy = G.nodes[u]["x"], G.nodes[u]["y"]
    if u == v:
        return xy
    d0 = (xy[0, 0] - ux) ** 2 + (xy[0, 1] - uy) ** 2
    d1 = (xy[-1, 0] - ux) ** 2 + (xy[-1, 1] - uy) ** 2
    return xy if d0 <= d1 else xy[::-1]


def _merge_degree2(G: nx.MultiGraph) -> None:
    for n in list(G.nodes):
        if n not in G or G.degree(n) != 2:
            continue
        inc = list(G.edges(n, keys=True))
        if len(inc) != 2:
            continue
        (a, b, k1), (c, d, k2) = inc
        if a == b or c == d:  # self loop
            continue
        o1 = b if a == n else a
        o2 = d if c == n else c
        x1 = _oriented(G, o1, n, k1)
        x2 = _oriented(G, n, o2, k2)
        G.remove_node(n)
        G.add_edge(o1, o2, coords=np.vstack([x1, x2[1:]]))


def _prune_spurs(G: nx.MultiGraph, spur_m: float) -> int:
    removed = 0
    changed = True
    while changed:
        changed = False
        for u, v, k, d in list(G.edges(keys=True, data=True)):
            if not G.has_edge(u, v, k):
                continue
            du, dv = G.degree(u), G.degree(v)
            leaf = (du == 1 and dv >= 3) or (dv == 1 and du >= 3)
            if leaf and _len(d["coords"]) < spur_m:
                G.remove_edge(u, v, k)
                for n in (u, v):
                    if G.degree(n) == 0:
                        G.remove_node(n)
                removed += 1
                changed = True
        if changed:
            _merge_degree2(G)
    return removed


def _end_direction(G: nx.MultiGraph, n: Any, look_m: float) -> np.ndarray | None:
    """Unit vector pointing out of dead end ``n`` along its edge (from ``look_m`` inside)."""
    (u, v, k), = G.edges(n, keys=True)
    other = v if u == n else u
    xy = _oriented(G, other, n, k)  # ends at n
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0], np.cumsum(seg[::-1])])
    j = int(np.searchsorted(cum, look_m))
    j = min(max(j, 1), len(xy) - 1)
    vec = xy[-1] - xy[-1 - j]
    nrm = float(np.hypot(*vec))
    return vec / nrm if nrm > 0 else None


def _bridge_gaps(G: nx.MultiGraph, gap_m: float, angle_deg: float) -> int:
    if gap_m <= 0:
        return 0
    from scipy.spatial import cKDTree

    ends = [n for n in G.nodes if G.degree(n) == 1]
    if len(ends) < 2:
        return 0
    xy = np.array([[G.nodes[n]["x"], G.nodes[n]["y"]] for n in ends])
    dirs = [_end_direction(G, n, max(gap_m, 10.0)) for n in ends]
    cos_max = math.cos(math.radians(angle_deg))
    pairs = sorted(cKDTree(xy).query_pairs(gap_m, output_type="ndarray").tolist(),
                   key=lambda p: float(np.hypot(*(xy[p[0]] - xy[p[1]]))))
    used: set[int] = set()
    comp = {n: i for i, c in enumerate(nx.connected_components(G)) for n in c}
    added = 0
    for i, j in pairs:
        if i in used or j in used:
            continue
        a, b = ends[i], ends[j]
        da, db = dirs[i], dirs[j]
        if da is None or db is None:
            continue
        gap = xy[j] - xy[i]
        L = float(np.hypot(*gap))
        if L == 0:
            continue
        g = gap / L
        # a's outward direction points at b, b's points at a, and the two roads line up
        if da @ g < cos_max or -(db @ g) < cos_max:
            continue
        if comp[a] == comp[b] and nx.has_path(G, a, b):
            # same component: bridge only if it closes a real gap (path much longer than gap)
            try:
                if nx.shortest_path_length(G, a, b,
                                           weight=lambda u, v, d: min(_len(e["coords"]) for e in d.values())) < 3 * L:
                    continue
            except nx.NetworkXNoPath:
                pass
        G.add_edge(a, b, coords=np.vstack([xy[i], xy[j]]), bridged=True)
        used.update((i, j))
        added += 1
    return added


def _ray_meets(line: Any, ray: Any, p: np.ndarray, d: np.ndarray, join_m: float,
               cos_max: float) -> np.ndarray | None:
    """Where the dead end at ``p`` (outward unit direction ``d``) meets ``line``: the nearest
    crossing of the ``ray``, else the nearest point of the line when within ``join_m`` and within
    the angle of cosine ``cos_max`` of the ray; None otherwise."""
    from shapely.geometry import Point
    from shapely.ops import nearest_points

    hit = line.intersection(ray)
    if not hit.is_empty:
        return min((np.asarray(g.coords[0]) for g in getattr(hit, "geoms", [hit])),
                   key=lambda c: float(np.hypot(*(c - p))))
    q = np.asarray(nearest_points(line, Point(p))[0].coords[0])
    off = q - p
    L0 = float(np.hypot(*off))
    if L0 == 0 or L0 > join_m or (off / L0) @ d < cos_max:
        return None
    return q


def _nearest_join(G: nx.MultiGraph, n: Any, keys: list[tuple[Any, Any, Any]], lines: list[Any], tree: Any,
                  join_m: float, cos_max: float) -> tuple[float, int, np.ndarray, np.ndarray] | None:
    """The closest road the dead end ``n`` can be joined to: (gap length, index into ``keys``,
    meeting point, end point), or None."""
    import shapely
    from shapely.geometry import Point

    d = _end_direction(G, n, max(join_m, 10.0))
    if d is None:
        return None
    p = np.array([G.nodes[n]["x"], G.nodes[n]["y"]])
    (eu, ev, ek), = G.edges(n, keys=True)
    ray = shapely.linestrings([p, p + d * join_m])
    best: tuple[float, int, np.ndarray] | None = None
    for i in tree.query(Point(p).buffer(join_m)):
        u, v, k = keys[i]
        if {u, v} == {eu, ev} and k == ek:
            continue
        q = _ray_meets(lines[i], ray, p, d, join_m, cos_max)
        if q is None:
            continue
        L = float(np.hypot(*(q - p)))
        if L > 0 and (best is None or L < best[0]):
            best = (L, int(i), q)
    if best is None:
        return None
    return (*best, p)


def _split_at_joins(G: nx.MultiGraph, key: tuple[Any, Any, Any], line: Any,
                    todo: list[tuple[float, Any, np.ndarray]]) -> None:
    """Join the dead ends ``todo`` ((position along the line, node, point)) to the edge ``key``
    (geometry ``line``), splitting it where they meet it between its nodes."""
    from shapely.ops import substring

    u, v, k = key
    cut = [0.0]
    ends_at: list[Any] = [u]
    for s_at, n, p in sorted(todo, key=lambda t: t[0]):
        # meets the road at one of its nodes, or where an earlier join already put one
        at_node = (u if s_at <= 1e-6 else v if s_at >= line.length - 1e-6
                   else ends_at[-1] if len(cut) > 1 and s_at - cut[-1] < 1e-6 else None)
        if at_node is not None:
            G.add_edge(n, at_node, coords=np.vstack([p, [G.nodes[at_node]["x"], G.nodes[at_node]["y"]]]),
                       bridged=True)
            continue
        new = ("join", n)
        q = line.interpolate(s_at)
        G.add_node(new, x=float(q.x), y=float(q.y))
        G.add_edge(n, new, coords=np.array([p, [q.x, q.y]]), bridged=True)
        cut.append(s_at)
        ends_at.append(new)
    if len(cut) == 1:
        return
    G.remove_edge(u, v, k)
    cut.append(float(line.length))
    ends_at.append(v)
    for j in range(len(cut) - 1):
        G.add_edge(ends_at[j], ends_at[j + 1], coords=np.asarray(substring(line, cut[j], cut[j + 1]).coords))


def _join_dead_ends(G: nx.MultiGraph, join_m: float, angle_deg: float) -> int:
    """T-junction gaps: a dead end whose outward direction meets another road within
    ``join_m`` (the ray itself, or the nearest point of that road when it lies within
    ``angle_deg`` of the ray) is joined to that road, which is split there. Not when the two
    are already linked by a path under 3x the gap (a road bending back on itself). Every dead
    end is matched against the graph as it was before any join."""
    if join_m <= 0:
        return 0
    import shapely
    from shapely.geometry import Point

    ends = [n for n in G.nodes if G.degree(n) == 1]
    if not ends:
        return 0
    keys = list(G.edges(keys=True))
    lines = [shapely.linestrings(_oriented(G, u, v, k)) for u, v, k in keys]
    tree = shapely.STRtree(lines)
    for (u, v, k), ln in zip(keys, lines, strict=True):
        G.edges[u, v, k]["_w"] = float(ln.length)
    cos_max = math.cos(math.radians(angle_deg))
    joins: dict[int, list[tuple[float, Any, np.ndarray]]] = {}
    for n in ends:
        best = _nearest_join(G, n, keys, lines, tree, join_m, cos_max)
        if best is None:
            continue
        L, i, q, p = best
        near = nx.single_source_dijkstra_path_length(G, n, cutoff=3 * L, weight="_w")
        if keys[i][0] in near or keys[i][1] in near:
            continue
        joins.setdefault(i, []).append((float(lines[i].project(Point(q))), n, p))
    for i, todo in joins.items():
        _split_at_joins(G, keys[i], lines[i], todo)
    for *_, d in G.edges(data=True):
        d.pop("_w", None)
    return sum(len(t) for t in joins.values())


def _merge_close_nodes(G: nx.MultiGraph, merge_m: float) -> int:
    """Contract edges shorter than ``merge_m`` between two junctions (one pass over the edges
    per round, rounds until nothing changes: O(E) per round)."""
    if merge_m <= 0:
        return 0
    merged = 0
    changed = True
    while changed:
        changed = False
        for u, v, k, d in list(G.edges(keys=True, data=True)):
            if u == v or u not in G or v not in G or not G.has_edge(u, v, k):
                continue
            if _len(d["coords"]) >= merge_m:
                continue
            if G.degree(u) == 1 or G.degree(v) == 1:
                continue  # a short dead end is a spur, not a junction pair
            # contract v into u at their midpoint
            mx = 0.5 * (G.nodes[u]["x"] + G.nodes[v]["x"])
            my = 0.5 * (G.nodes[u]["y"] + G.nodes[v]["y"])
            G.remove_edge(u, v, k)
            moved = []
            for a, b, kk in list(G.edges(v, keys=True)):
                other = b if a == v else a
                moved.append((other, _oriented(G, v, other, kk).copy()))
                G.remove_edge(a, b, kk)
            G.remove_node(v)
            for other, xy in moved:
                G.add_edge(u, u if other == v else other, coords=xy)
            G.nodes[u]["x"], G.nodes[u]["y"] = mx, my
            for a, b, kk in list(G.edges(u, keys=True)):
                other = b if a == u else a
                xy = _oriented(G, u, other, kk).copy() if other != u else G.edges[a, b, kk]["coords"].copy()
                xy[0] = (mx, my)
                if other == u:
                    xy[-1] = (mx, my)
                G.edges[a, b, kk]["coords"] = xy
            merged += 1
            changed = True
    return merged


def clean_graph(G: nx.MultiGraph, *, crs: Any, params: GraphParams | None = None) -> nx.MultiDiGraph:
    """Cleanup of an undirected pixel-traced graph (edges carry ``coords`` (n, 2) in map
    units, ends at their nodes) -> osmnx-style MultiDiGraph."""
    import shapely

    prm = params or GraphParams()
    G = G.copy()
    G.remove_edges_from([(u, v, k) for u, v, k, d in G.edges(keys=True, data=True)
                         if u == v and _len(d["coords"]) < max(prm.merge_m, 1e-9)])
    _merge_degree2(G)
    n_spur = _prune_spurs(G, prm.spur_m)
    n_merge = _merge_close_nodes(G, prm.merge_m)
    _merge_degree2(G)
    n_spur += _prune_spurs(G, prm.spur_m)
    n_gap = _bridge_gaps(G, prm.gap_m, prm.gap_angle_deg)
    n_join = _join_dead_ends(G, prm.join_m, prm.gap_angle_deg)
    _merge_degree2(G)
    small = 0
    for comp in list(nx.connected_components(G)):
        L = sum(_len(d["coords"]) for _, _, d in G.subgraph(comp).edges(data=True))
        if L < prm.min_component_m:
            G.remove_nodes_from(comp)
            small += 1
    log.info("cleanup: %d spurs pruned, %d node merges, %d gaps bridged, %d dead ends joined, "
             "%d small components dropped", n_spur, n_merge, n_gap, n_join, small)
    crs_s = crs.to_string() if hasattr(crs, "to_string") else str(crs)
    D = nx.MultiDiGraph(crs=crs_s, simplified=True, source="segmentation")
    ids = {n: i for i, n in enumerate(G.nodes)}
    for n, d in G.nodes(data=True):
        D.add_node(ids[n], x=float(d["x"]), y=float(d["y"]), street_count=int(G.degree(n)))
    for u, v, k, d in G.edges(keys=True, data=True):
        xy = _oriented(G, u, v, k)
        line = shapely.linestrings(xy)
        if prm.simplify_m > 0:
            line = shapely.simplify(line, prm.simplify_m, preserve_topology=False)
            if line.is_empty or len(line.coords) < 2:
                line = shapely.linestrings(xy[[0, -1]])
        length = float(line.length)
        if length <= 0:
            continue
        base = {"length": length, "highway": "road", "oneway": False,
                "speed_mps": prm.speed_mps, "travel_time_s": length / prm.speed_mps,
                "speed_kph": prm.speed_mps * 3.6, "travel_time": length / prm.speed_mps,
                "source": "segmentation"}
        if d.get("bridged"):
            base["gap_bridged"] = True
        D.add_edge(ids[u], ids[v], geometry=line, reversed=False, **base)
        D.add_edge(ids[v], ids[u], geometry=shapely.reverse(line), reversed=True, **base)
    return D
