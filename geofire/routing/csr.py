"""A compressed-sparse-row (CSR) array view of a road graph, built once per graph.

The routing kernels (:mod:`geofire.routing.kernels`) work on this view; it keeps, for every
CSR slot (one directed edge), the index of the original edge so results map back to the
``nx.MultiDiGraph`` (osmnx conventions, docs/architecture.md) with their geometries and attributes.

A view may be built for one travel mode (:meth:`CSRGraph.from_networkx` ``mode``), from the
per-edge rules the road graph builders write (:mod:`geofire.roads.vector`): ``access_<mode>``
(may the mode use the edge) and, for the direction, ``oneway`` (the car rule) and
``oneway_bicycle``:

=========  ===========================  ==================================================
mode       edges used                   directions
=========  ===========================  ==================================================
drive      ``access_drive``             as digitised in the graph (the car one-way rule)
walk       ``access_walk``              both: a reverse slot is added to every walkable
                                        one-way edge (one-way does not bind walkers)
bicycle    ``access_bicycle``           as the car, plus the reverse slot where
                                        ``oneway_bicycle`` is false (``oneway:bicycle=no``)
=========  ===========================  ==================================================

An edge without the mode's ``access_<mode>`` attribute (graphs built before the rules
existed, segmentation roads) is used as it is, in its own direction only, as without a mode.

A reverse slot carries the edge's attributes, except the walking speed: ``walk_speed_mps`` of a
reverse slot is the edge's ``walk_speed_reverse_mps`` where it has one (walking speeds from
slope, :func:`geofire.roads.condition.apply_walk_slope`: uphill one way is downhill the other),
else its ``walk_speed_mps``. The two edges of a two-way road each keep their own.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np

from geofire.errors import CRSError, InputDataError

__all__ = ["CSRGraph", "CSR_MODES"]

#: Travel modes a mode-aware view can be built for.
CSR_MODES: tuple[str, ...] = ("drive", "walk", "bicycle")

log = logging.getLogger(__name__)

#: Edge attribute a reverse slot takes in place of the named one (the speed against the edge).
_REVERSE_ATTRS: dict[str, str] = {"walk_speed_mps": "walk_speed_reverse_mps"}


@dataclass
class CSRGraph:
    """CSR adjacency of a directed road graph.

    Build it with :meth:`from_networkx` or :meth:`from_arrays` rather than field by field.

    Parameters
    ----------
    indptr, heads
        CSR arrays; out-slots of node ``i`` are ``indptr[i]:indptr[i+1]``.
    tails
        (m,) the node each slot leaves from.
    length_m
        (m,) edge length in metres.
    edge_index
        (m,) position of the slot's edge in ``edges`` (the original edge list).
    x, y
        (n,) node coordinates (map units of ``crs``).
    node_ids
        Original node labels; :attr:`node_index` is the reverse mapping.
    edges_
        ``(u, v, key)`` of every edge in original order, or None to derive them on first use
        of :attr:`edges`.
    geometry
        LineString per slot, or None.
    crs
        CRS of the coordinates (projected, metres), or None.
    component
        (n,) weakly connected component label.
    chord_ratio
        Min over slots of length / straight-line distance (<= 1); keeps the A* heuristic a
        lower bound even when lengths are rounded.
    attrs
        Per-slot arrays of extra edge attributes (``condition``, ``speed_mps``, ``name``...).
    build_seconds
        Time taken to build the view, seconds.
    mode
        The travel mode the view was built for (:data:`CSR_MODES`), or None: every edge as
        it is in the graph.
    _reverse, _node_index
        Caches of the reverse CSR and of :attr:`node_index`; leave them None.
    """

    indptr: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    length_m: np.ndarray
    edge_index: np.ndarray
    x: np.ndarray
    y: np.ndarray
    node_ids: list[Any]
    edges_: list[tuple[Any, Any, Any]] | None
    geometry: list[Any] | None
    crs: Any
    component: np.ndarray
    chord_ratio: float
    attrs: dict[str, np.ndarray] = field(default_factory=dict)
    build_seconds: float = 0.0
    mode: str | None = None
    _reverse: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    _node_index: dict[Any, int] | None = None

    @property
    def edges(self) -> list[tuple[Any, Any, Any]]:
        """``(u, v, key)`` of every original edge (built on first use for array graphs)."""
        if self.edges_ is None:
            order = np.argsort(self.edge_index)
            self.edges_ = [(self.node_ids[int(a)], self.node_ids[int(b)], 0)
                           for a, b in zip(self.tails[order], self.heads[order], strict=True)]
        return self.edges_

    @property
    def n_nodes(self) -> int:
        return int(self.indptr.shape[0] - 1)

    @property
    def n_slots(self) -> int:
        return int(self.heads.shape[0])

    @property
    def node_index(self) -> dict[Any, int]:
        if self._node_index is None:
            self._node_index = {n: i for i, n in enumerate(self.node_ids)}
        return self._node_index

    # ---- constructors -------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, u: np.ndarray, v: np.ndarray, length_m: np.ndarray, x: np.ndarray,
                    y: np.ndarray, *, crs: Any = None, geometry: list[Any] | None = None,
                    attrs: dict[str, np.ndarray] | None = None, node_ids: list[Any] | None = None,
                    edges: list[tuple[Any, Any, Any]] | None = None) -> CSRGraph:
        """Build from edge arrays (``u``, ``v`` integer node positions ``0..n-1``)."""
        from geofire.routing.kernels import components

        t0 = time.perf_counter()
        u = np.asarray(u, dtype=np.int64)
        v = np.asarray(v, dtype=np.int64)
        length_m = np.asarray(length_m, dtype=np.float64)
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        n = x.shape[0]
        if u.shape != v.shape or u.shape != length_m.shape:
            raise InputDataError("edge arrays u, v, length_m must have the same length")
        if n == 0:
            raise InputDataError("the road graph has no nodes; check the road input covers the AOI")
        if u.size and (u.min() < 0 or v.min() < 0 or u.max() >= n or v.max() >= n):
            raise InputDataError("edge endpoints refer to nodes that do not exist")
        bad = ~np.isfinite(length_m) | (length_m < 0)
        if bad.any():
            raise InputDataError(f"{int(bad.sum())} road edges have a missing or negative 'length'; "
                                 "recompute lengths from the edge geometries")
        order = np.argsort(u, kind="stable")
        counts = np.bincount(u, minlength=n)
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        heads = v[order].astype(np.int32 if n < 2**31 - 1 else np.int64)
        tails = u[order]
        lens = length_m[order]
        chord = np.hypot(x[heads] - x[tails], y[heads] - y[tails])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(chord > 1e-9, lens / np.maximum(chord, 1e-300), np.inf)
        chord_ratio = float(min(1.0, ratio.min())) if ratio.size else 1.0
        chord_ratio *= 1.0 - 1e-9
        comp = components(indptr, heads)
        geom = [geometry[i] for i in order] if geometry is not None else None
        sattrs = {k: np.asarray(a)[order] for k, a in (attrs or {}).items()}
        g = cls(indptr=indptr, heads=heads, tails=tails, length_m=lens, edge_index=order.astype(np.int64),
                x=x, y=y, node_ids=list(range(n)) if node_ids is None else list(node_ids),
                edges_=edges,
                geometry=geom, crs=crs, component=comp, chord_ratio=chord_ratio, attrs=sattrs)
        g.build_seconds = time.perf_counter() - t0
        return g

    @classmethod
    def from_networkx(cls, G: nx.MultiDiGraph, *,
                      attrs: tuple[str, ...] = ("condition", "speed_mps", "walk_speed_mps", "bicycle_speed_mps",
                                                "name", "highway", "ndvi"),
                      mode: str | None = None) -> CSRGraph:
        """Build from an osmnx-convention graph. Requires a projected (metric) ``G.graph['crs']``
        and node ``x``/``y``; edges without ``length`` get their geometry length (or chord).

        Parameters
        ----------
        G : networkx.MultiDiGraph
            The road graph; edges without ``geometry`` get the straight line between their
            nodes.
        attrs : tuple of str, optional
            Edge attributes copied into :attr:`attrs` (those no edge carries are skipped).
        mode : str or None, optional
            Build the view of one travel mode (``"drive"``, ``"walk"``, ``"bicycle"``; the
            module docstring's table): edges closed to it are left out, walkers get every
            walkable edge both ways. None (default): every edge, in its own direction.

        Returns
        -------
        CSRGraph
            The CSR view: one slot per used edge and direction; a slot added against an
            edge's direction has the reversed geometry, the edge's length and attributes (its
            ``walk_speed_reverse_mps`` as ``walk_speed_mps`` where present), and
            :attr:`edge_index` of that edge.

        Raises
        ------
        CRSError
            If the graph has no CRS or it is not projected.
        InputDataError
            If the graph has no nodes, a node lacks ``x``/``y``, or ``mode`` is unknown.
        """
        import shapely
        from pyproj import CRS

        if mode is not None and mode not in CSR_MODES:
            raise InputDataError(f"unknown travel mode {mode!r}; use one of {', '.join(CSR_MODES)}")
        t0 = time.perf_counter()
        crs = G.graph.get("crs")
        if crs is None:
            raise CRSError("the road graph has no graph['crs']; routing needs map coordinates in metres")
        pcrs = CRS.from_user_input(crs)
        if not pcrs.is_projected:
            raise CRSError(f"the road graph is in {pcrs.to_string()} (not projected); reproject it to a "
                           "metric CRS (e.g. the AOI's UTM zone) before routing")
        if G.number_of_nodes() == 0:
            raise InputDataError("the road graph has no nodes; check that the road input covers the AOI")
        node_ids = list(G.nodes)
        index = {nid: i for i, nid in enumerate(node_ids)}
        try:
            x = np.fromiter((float(d["x"]) for _, d in G.nodes(data=True)), dtype=np.float64, count=len(node_ids))
            y = np.fromiter((float(d["y"]) for _, d in G.nodes(data=True)), dtype=np.float64, count=len(node_ids))
        except KeyError as exc:
            raise InputDataError("a road graph node lacks 'x'/'y' coordinates") from exc
        su: list[int] = []
        sv: list[int] = []
        slen: list[float] = []
        sedge: list[int] = []
        edges: list[tuple[Any, Any, Any]] = []
        geoms: list[Any] = []
        cols: dict[str, list[Any]] = {a: [] for a in attrs}
        n_closed = n_added = 0
        for i, (a, b, k, d) in enumerate(G.edges(keys=True, data=True)):
            edges.append((a, b, k))
            use, both = _mode_directions(d, mode)
            if not use:
                n_closed += 1
                continue
            ia, ib = index[a], index[b]
            geom = d.get("geometry")
            if geom is None:
                geom = shapely.LineString([(x[ia], y[ia]), (x[ib], y[ib])])
            ln = d.get("length")
            if ln is None or not math.isfinite(float(ln)):
                ln = geom.length
            for rev in ((False, True) if both else (False,)):
                su.append(ib if rev else ia)
                sv.append(ia if rev else ib)
                slen.append(float(ln))
                sedge.append(i)
                geoms.append(shapely.reverse(geom) if rev else geom)
                for c in attrs:
                    cols[c].append(d.get(_REVERSE_ATTRS.get(c, c), d.get(c)) if rev else d.get(c))
            n_added += both
        arr_attrs = {c: np.array(vals, dtype=object)
                     for c, vals in cols.items() if any(val is not None for val in vals)}
        g = cls.from_arrays(np.array(su, dtype=np.int64), np.array(sv, dtype=np.int64),
                            np.array(slen, dtype=np.float64), x, y, crs=pcrs, geometry=geoms,
                            attrs=arr_attrs, node_ids=node_ids, edges=edges)
        # from_arrays numbers slots by their position in the arrays above: map to the edges
        g.edge_index = np.asarray(sedge, dtype=np.int64)[g.edge_index]
        g.mode = mode
        g.build_seconds = time.perf_counter() - t0
        log.info("CSR view%s: %d nodes, %d slots (%d edges closed to the mode, %d reverse slots for it), "
                 "built in %.2f s", f" ({mode})" if mode else "", g.n_nodes, g.n_slots, n_closed, n_added,
                 g.build_seconds)
        return g

    # ---- derived ------------------------------------------------------------------------
    def reverse(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Transposed CSR: (r_indptr, r_tails, r_slot): in-slots of node ``v`` are
        ``r_slot[r_indptr[v]:r_indptr[v+1]]`` coming from ``r_tails``."""
        if self._reverse is None:
            n = self.n_nodes
            order = np.argsort(self.heads, kind="stable")
            counts = np.bincount(self.heads, minlength=n)
            rptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(counts, out=rptr[1:])
            self._reverse = (rptr, self.tails[order].astype(np.int64), order.astype(np.int64))
        return self._reverse

    def slot_of(self, u: int, v: int) -> int:
        """Shortest slot from node position ``u`` to ``v`` (-1 if none)."""
        lo, hi = self.indptr[u], self.indptr[u + 1]
        cand = np.nonzero(self.heads[lo:hi] == v)[0]
        if cand.size == 0:
            return -1
        return int(lo + cand[np.argmin(self.length_m[lo + cand])])

    def slot_geometries(self) -> list[Any]:
        """:meth:`slot_geometry` of every slot (straight lines built in one vectorised call)."""
        import shapely

        if self.geometry is not None:
            return list(self.geometry)
        a, b = self.tails, self.heads
        ends = np.stack([np.column_stack([self.x[a], self.y[a]]), np.column_stack([self.x[b], self.y[b]])], axis=1)
        return list(shapely.linestrings(ends))

    def slot_geometry(self, s: int) -> Any:
        import shapely

        if self.geometry is not None:
            return self.geometry[s]
        a, b = self.tails[s], self.heads[s]
        return shapely.LineString([(self.x[a], self.y[a]), (self.x[b], self.y[b])])


def _mode_directions(d: dict[str, Any], mode: str | None) -> tuple[bool, bool]:
    """(may ``mode`` use the edge with attributes ``d``, does it get the reverse slot too)."""
    if mode is None:
        return True, False
    access = d.get(f"access_{mode}")
    if access is None:  # no rules written for this edge: as it is
        return True, False
    if not bool(access):
        return False, False
    one_way = bool(d.get("oneway", False))
    if mode == "walk":
        return True, one_way
    if mode == "bicycle":
        bike_one_way = d.get("oneway_bicycle")
        return True, one_way and bike_one_way is not None and not bool(bike_one_way)
    return True, False
