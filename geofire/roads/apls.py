"""APLS: Average Path Length Similarity between a proposed and a ground-truth road graph.

Definition (Van Etten, Lindenbaum & Bacastow 2018, arXiv:1807.01232, Sect. 4; CosmiQ reference
implementation github.com/CosmiQ/apls ``apls.py``):

1. Both graphs get *control points*: every node, plus points every ``spacing_m`` (50 m) along
   each edge.
2. Ground truth -> proposal: every ground-truth control point is snapped onto the nearest
   proposal edge within ``snap_m`` (4 m), which inserts a node there (points with no proposal
   edge that close are "missing").
3. For ordered pairs (a, b) of ground-truth control points connected in the ground truth with
   path length L >= ``min_path_m`` (10 m, the reference's ``min_path_length``): the proposal
   path length L' between their snapped nodes gives ``diff = min(1, |L - L'| / L)``; a missing
   node or no path gives 1. ``C(gt -> prop) = 1 - mean(diff)``.
4. The same with the roles swapped gives ``C(prop -> gt)``; APLS is their harmonic mean
   (0 if either is 0).

Shortest paths use the edge ``length`` (geometry length when absent), undirected. For large
graphs ``max_sources`` control points (seeded sample) serve as path sources; every control
point is a target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np
from shapely.ops import substring

__all__ = ["apls", "APLSResult"]


@dataclass
class APLSResult:
    """APLS score and its two one-way terms (all in 0-1, 1 = identical path lengths).

    Parameters
    ----------
    apls
        Harmonic mean of ``gt_to_prop`` and ``prop_to_gt`` (0 if either is 0).
    gt_to_prop
        ``C(gt -> prop)``: ground-truth paths measured on the proposal.
    prop_to_gt
        ``C(prop -> gt)``: proposal paths measured on the ground truth.
    n_pairs_gt
        Number of ground-truth control-point pairs scored.
    n_pairs_prop
        Number of proposal control-point pairs scored.
    """

    apls: float
    gt_to_prop: float
    prop_to_gt: float
    n_pairs_gt: int
    n_pairs_prop: int

    def as_dict(self) -> dict[str, float]:
        """The result as a flat dictionary for reports.

        Returns
        -------
        dict of str to float
            ``apls``, ``apls_gt_onto_prop``, ``apls_prop_onto_gt``, ``pairs_gt`` and
            ``pairs_prop``.
        """
        return {"apls": self.apls, "apls_gt_onto_prop": self.gt_to_prop, "apls_prop_onto_gt": self.prop_to_gt,
                "pairs_gt": self.n_pairs_gt, "pairs_prop": self.n_pairs_prop}


def _lines(G: nx.MultiDiGraph) -> list[Any]:
    """Undirected edge geometries (one per physical road)."""
    import shapely

    seen: set[tuple[Any, Any, Any]] = set()
    out = []
    for u, v, _k, d in G.edges(keys=True, data=True):
        if d.get("reversed", False):
            continue
        key = (min(u, v, key=repr), max(u, v, key=repr), round(float(d.get("length", 0.0)), 6))
        if G.is_directed() and not d.get("oneway", False) and (v, u) in G.edges and key in seen:
            continue
        seen.add(key)
        g = d.get("geometry")
        if g is None:
            g = shapely.linestrings([(G.nodes[u]["x"], G.nodes[u]["y"]), (G.nodes[v]["x"], G.nodes[v]["y"])])
        if g.length > 0:
            out.append(g)
    return out


class _LineGraph:
    """Undirected graph whose edges are polylines; nodes keyed by rounded coordinates."""

    def __init__(self, lines: list[Any], spacing: float, tol: float = 1e-6):
        import shapely

        self.tol = tol
        self.xy: list[tuple[float, float]] = []
        self.key: dict[tuple[int, int], int] = {}
        self.edges: list[tuple[int, int, Any]] = []
        for g in lines:
            L = g.length
            cuts = np.arange(spacing, L - 1e-9, spacing) if spacing > 0 else np.empty(0)
            ds = np.concatenate([[0.0], cuts, [L]])
            pieces = [substring(g, a, b) for a, b in zip(ds[:-1], ds[1:], strict=True)] if len(ds) > 2 else [g]
            for p in pieces:
                c = shapely.get_coordinates(p)
                i, j = self.node(c[0]), self.node(c[-1])
                if i != j or p.length > 0:
                    self.edges.append((i, j, p))

    def node(self, xy: Any) -> int:
        k = (int(round(xy[0] / self.tol)), int(round(xy[1] / self.tol)))
        n = self.key.get(k)
        if n is None:
            n = len(self.xy)
            self.key[k] = n
            self.xy.append((float(xy[0]), float(xy[1])))
        return n

    def insert(self, points: np.ndarray, snap: float) -> np.ndarray:
        """Snap points onto the nearest edge within ``snap`` (inserting nodes); returns the node
        index of each point or -1."""
        import shapely

        out = np.full(len(points), -1, dtype=np.int64)
        if not self.edges or len(points) == 0:
            return out
        geoms = np.array([e[2] for e in self.edges], dtype=object)
        tree = shapely.STRtree(geoms)
        pts = shapely.points(points)
        (pi, ei), dist = tree.query_nearest(pts, max_distance=snap, return_distance=True, all_matches=False)
        by_edge: dict[int, list[tuple[float, int]]] = {}
        for p, e in zip(pi.tolist(), ei.tolist(), strict=True):
            by_edge.setdefault(e, []).append((float(geoms[e].project(pts[p])), p))
        new_edges = []
        drop = set()
        for e, lst in by_edge.items():
            i, j, g = self.edges[e]
            L = g.length
            lst.sort()
            cuts: list[float] = []
            cut_nodes: list[int] = []
            for s, p in lst:
                if s <= 1e-6:
                    out[p] = i
                elif s >= L - 1e-6:
                    out[p] = j
                elif cuts and abs(s - cuts[-1]) <= 1e-6:
                    out[p] = cut_nodes[-1]
                else:
                    q = g.interpolate(s)
                    n = self.node((q.x, q.y))
                    cuts.append(s)
                    cut_nodes.append(n)
                    out[p] = n
            if cuts:
                drop.add(e)
                ds = [0.0, *cuts, L]
                ns = [i, *cut_nodes, j]
                for a in range(len(ds) - 1):
                    new_edges.append((ns[a], ns[a + 1], substring(g, ds[a], ds[a + 1])))
        if drop:
            self.edges = [e for k, e in enumerate(self.edges) if k not in drop] + new_edges
        return out

    def csr(self) -> Any:
        from scipy.sparse import coo_matrix

        n = len(self.xy)
        if not self.edges:
            return coo_matrix((n, n)).tocsr()
        i = np.array([e[0] for e in self.edges])
        j = np.array([e[1] for e in self.edges])
        w = np.array([max(e[2].length, 1e-9) for e in self.edges])
        # keep the shortest of parallel edges
        a = np.concatenate([i, j])
        b = np.concatenate([j, i])
        ww = np.concatenate([w, w])
        order = np.lexsort((ww, b, a))
        a, b, ww = a[order], b[order], ww[order]
        first = np.ones(len(a), bool)
        first[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
        return coo_matrix((ww[first], (a[first], b[first])), shape=(n, n)).tocsr()


def _one_way(gt_lines: list[Any], prop_lines: list[Any], *, spacing: float, snap: float,
             min_path: float, max_sources: int | None, rng: np.random.Generator) -> tuple[float, int]:
    from scipy.sparse.csgraph import dijkstra

    gt = _LineGraph(gt_lines, spacing)
    prop = _LineGraph(prop_lines, spacing)
    ctrl = np.array(gt.xy, dtype=np.float64)
    n_ctrl = len(ctrl)
    if n_ctrl < 2:
        return float("nan"), 0
    mapped = prop.insert(ctrl, snap)
    sources = np.arange(n_ctrl)
    if max_sources is not None and n_ctrl > max_sources:
        sources = np.sort(rng.choice(n_ctrl, size=max_sources, replace=False))
    d_gt = dijkstra(gt.csr(), directed=False, indices=sources)
    Pm = prop.csr()
    ok_src = mapped[sources] >= 0
    d_prop = np.full(d_gt.shape, np.inf)
    if ok_src.any() and Pm.shape[0]:
        dp = dijkstra(Pm, directed=False, indices=mapped[sources][ok_src])
        tgt_ok = mapped >= 0
        sub = np.full((int(ok_src.sum()), n_ctrl), np.inf)
        sub[:, tgt_ok] = dp[:, mapped[tgt_ok]]
        d_prop[ok_src] = sub
    valid = np.isfinite(d_gt) & (d_gt >= min_path)
    valid[np.arange(len(sources)), sources] = False
    n = int(valid.sum())
    if n == 0:
        return float("nan"), 0
    L = d_gt[valid]
    Lp = d_prop[valid]
    diff = np.where(np.isfinite(Lp), np.minimum(1.0, np.abs(L - Lp) / L), 1.0)
    return float(1.0 - diff.mean()), n


def apls(G_gt: nx.MultiDiGraph, G_prop: nx.MultiDiGraph, *, spacing_m: float = 50.0, snap_m: float = 4.0,
         min_path_m: float = 10.0, max_sources: int | None = 1000, seed: int = 0) -> APLSResult:
    """APLS of ``G_prop`` against ``G_gt`` (both in the same projected CRS, metres).

    Parameters
    ----------
    G_gt
        Ground-truth road graph.
    G_prop
        Proposed road graph.
    spacing_m
        Spacing of control points along edges, metres.
    snap_m
        Largest distance at which a control point is snapped onto the other graph, metres.
    min_path_m
        Shortest ground path length of a scored pair, metres.
    max_sources
        Number of control points sampled as path sources; None uses all.
    seed
        Seed of the source sample.

    Returns
    -------
    APLSResult
        The score and its one-way terms (NaN when the ground truth has no scorable pair and
        the proposal has no edge).

    Raises
    ------
    CRSError
        If both graphs name a CRS and they differ.
    """
    from pyproj import CRS

    from geofire.errors import CRSError

    c1, c2 = G_gt.graph.get("crs"), G_prop.graph.get("crs")
    if c1 is not None and c2 is not None and CRS.from_user_input(c1) != CRS.from_user_input(c2):
        raise CRSError(f"APLS needs both graphs in one CRS (got {c1} and {c2}); reproject one first")
    rng = np.random.default_rng(seed)
    gl, pl = _lines(G_gt), _lines(G_prop)
    a, na = _one_way(gl, pl, spacing=spacing_m, snap=snap_m, min_path=min_path_m, max_sources=max_sources, rng=rng)
    b, nb = _one_way(pl, gl, spacing=spacing_m, snap=snap_m, min_path=min_path_m, max_sources=max_sources, rng=rng)
    if math.isnan(a):
        a = 0.0 if not math.isnan(b) or pl else float("nan")
    if math.isnan(b):
        b = 0.0
    if math.isnan(a):
        score = float("nan")
    elif a <= 0 or b <= 0:
        score = 0.0
    else:
        score = 2.0 / (1.0 / a + 1.0 / b)
    return APLSResult(score, a, b, na, nb)
