"""Time-dependent escape routes on the road graph: earliest arrival ahead of the fire.

Model (docs/architecture.md, "edge cost = travel time(length, condition); edge closes at fire
arrival - safety margin"):

* the travel time of an edge is ``length / speed`` with the speed of the travel mode for the
  edge's condition (:class:`TravelModel`);
* an edge closes at the earliest fire arrival sampled densely along its geometry
  (:func:`geofire.routing.fire_arrival.slot_closing_times`, from the chosen ensemble quantile raster);
* an edge may be used only if the traveller leaves it early enough:
  ``t_exit + safety_margin <= closes_at``;
* a shelter is a destination only while the fire has not reached its own position (arrival +
  margin before the fire there), and a start can be left only before the fire reaches it: a
  zero-length step into each shelter and out of each start, closed by that place's fire
  arrival, like any road (``shelters_may_burn`` keeps fire-rated refuges open).

Travel times do not depend on the entry time and closing times are deadlines, so the network is
FIFO and a label-setting earliest-arrival A* is exact (see :mod:`geofire.routing.kernels`).
Points (start positions, shelters) are snapped onto the nearest edge joined to the road network
(:meth:`RoutePlanner.snap_reachable`), which is split at the snap point (the traveller neither
jumps to a far node nor ignores the fire on the part of the edge it actually drives).

Beyond the fastest route: ``k`` diverse fire-valid alternatives (penalty method, Akgun,
Erkut & Batta 2000, "On finding dissimilar paths", EJOR 121), per-route slack and closest
approach to the fire front, the latest safe departure of every node (a reverse search from
the shelters: the evacuation *trigger* time, after Cova et al. 2005, "Setting wildfire
evacuation trigger points using fire spread modeling and GIS", Transactions in GIS 9), many
evacuees per call, replanning with a newer raster, and a diagnosis when nothing is safe.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from geofire.errors import ConfigError, InputDataError
from geofire.grid import GeoGrid
from geofire.routing.csr import CSRGraph
from geofire.routing.fire_arrival import (
    closing_time,
    fire_front_distance,
    point_arrival_s,
    slot_closing_times,
)
from geofire.routing.search import _h_scale
from geofire.routing.wording import Clock

__all__ = ["TravelModel", "Place", "Snap", "Segment", "Route", "EvacuationResult", "RoutePlanner",
           "DEFAULT_SPEEDS"]

log = logging.getLogger(__name__)

#: Default speeds (m/s) per mode and road condition. Walking: 1.34 m/s is the mean free walking
#: speed of adults (Bosina & Weidmann 2017, "Estimating pedestrian speed using aggregated
#: literature data", Physica A 468); 0.9 m/s on poor tracks (rough-terrain reduction ~1/3,
#: Tobler-style). Driving: 60 km/h on good roads, 25 km/h on poor (unsealed / overgrown)
#: tracks, 40 km/h when the condition is unknown (rural evacuation speeds, e.g. Cova & Johnson
#: 2002). Cycling: 4.2 m/s (15 km/h, the default speed of the OSRM bicycle profile,
#: ``profiles/bicycle.lua``) on good and unknown roads, 2.8 m/s on poor ones (the walking
#: reduction of ~1/3). Override them in the workflow.
DEFAULT_SPEEDS: dict[str, dict[str, float]] = {
    "walk": {"good": 1.34, "poor": 0.9, "unknown": 1.2},
    "drive": {"good": 16.7, "poor": 6.9, "unknown": 11.1},
    "bicycle": {"good": 4.2, "poor": 2.8, "unknown": 4.2},
}


#: Edge attribute holding each mode's own speed (written by the roads stage, already adjusted
#: for the edge's condition: ``geofire.roads.condition``).
EDGE_SPEED_ATTR = {"drive": "speed_mps", "walk": "walk_speed_mps", "bicycle": "bicycle_speed_mps"}


@dataclass(frozen=True)
class TravelModel:
    """Speed of a travel mode on every edge.

    With ``use_edge_speed`` (default) an edge's own speed for the mode is used as is
    (``speed_mps`` for drive, ``walk_speed_mps`` for walk, ``bicycle_speed_mps`` for bicycle:
    road class / speed limit, already
    adjusted for the NDVI condition by the roads stage). Edges without one get
    ``speeds[condition]`` (condition label ``good``/``poor``/..., case-insensitive;
    ``unknown`` for edges without a condition). ``use_edge_speed=False`` uses the table for
    every edge.

    Parameters
    ----------
    mode
        ``"drive"``, ``"walk"`` or ``"bicycle"``.
    speeds
        ``{condition: speed}``, m/s.
    use_edge_speed
        Prefer each edge's own speed attribute for the mode.
    """

    mode: str = "drive"
    speeds: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SPEEDS["drive"]))
    use_edge_speed: bool = True

    @classmethod
    def for_mode(cls, mode: str, speeds: dict[str, float] | None = None, *,
                 use_edge_speed: bool | None = None) -> TravelModel:
        """The travel model of a mode, its default speeds (:data:`DEFAULT_SPEEDS`) updated.

        Parameters
        ----------
        mode
            ``"drive"``, ``"walk"`` or ``"bicycle"``.
        speeds
            ``{condition: speed}`` overrides, m/s (conditions case-insensitive).
        use_edge_speed
            Prefer each edge's own speed attribute; default True.

        Returns
        -------
        TravelModel
            The model with the merged speed table.

        Raises
        ------
        ConfigError
            If the mode is unknown or a speed is not a finite number > 0.
        """
        if mode not in DEFAULT_SPEEDS:
            raise ConfigError(f"unknown travel mode {mode!r}; use one of {', '.join(DEFAULT_SPEEDS)}")
        sp = dict(DEFAULT_SPEEDS[mode])
        sp.update({str(k).lower(): float(v) for k, v in (speeds or {}).items()})
        for k, v in sp.items():
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"speed for condition {k!r} in mode {mode!r} must be > 0 m/s, got {v}")
        return cls(mode=mode, speeds=sp, use_edge_speed=True if use_edge_speed is None else use_edge_speed)

    def slot_speeds(self, csr: CSRGraph) -> np.ndarray:
        """Speed (m/s) of every CSR slot."""
        m = csr.n_slots
        out = np.full(m, self.speeds.get("unknown", min(self.speeds.values())))
        cond = csr.attrs.get("condition")
        if cond is not None:
            labels = np.array([str(c).lower() if c is not None else "unknown" for c in cond], dtype=object)
            for lab, sp in self.speeds.items():
                out[labels == lab] = sp
        attr = EDGE_SPEED_ATTR[self.mode]
        if self.use_edge_speed and attr in csr.attrs:
            es = np.array([float(s) if s is not None else np.nan for s in csr.attrs[attr]])
            ok = np.isfinite(es) & (es > 0)
            out[ok] = es[ok]
        return out

    def travel_times(self, csr: CSRGraph) -> np.ndarray:
        """Travel time (s) of every CSR slot: length / speed."""
        return csr.length_m / self.slot_speeds(csr)


@dataclass(frozen=True)
class Place:
    """A named point in map coordinates (start position or shelter).

    Parameters
    ----------
    id
        Identifier used in results and messages.
    x, y
        Position in the road graph's CRS, map units (metres).
    name
        Human-readable name.
    """

    id: str
    x: float
    y: float
    name: str = ""


@dataclass(frozen=True)
class Snap:
    """A point snapped onto an edge: slot ``slot`` (a->b) at ``frac`` of its geometry.

    Parameters
    ----------
    x, y
        The snapped point on the edge, map units (metres).
    distance_m
        Distance from the point to ``(x, y)``, metres.
    slot, twin
        The CSR slot snapped to and its reverse slot (-1 if none).
    frac
        Fraction (0-1) along the slot's geometry.
    node
        Node position if the point falls on an end node (within 1 cm), else -1.
    nearest_m
        Distance to the plain nearest edge, metres (``distance_m`` unless ``moved``; NaN if
        not recorded).
    moved
        The point was snapped past its nearest edge onto one joined to the main network
        (:meth:`RoutePlanner.snap_reachable`).
    component_nodes
        Nodes in the strongly connected component of the snapped edge (the smaller one of its
        two end nodes' components); 0 if not recorded.
    small_component
        The snapped edge lies outside the main network and every component of at least
        :attr:`RoutePlanner.min_component_nodes` nodes (no such edge was near enough).
    reachable_m
        Distance to the nearest edge joined to the main network, metres (``inf`` if none; NaN if
        not recorded).
    """

    x: float
    y: float
    distance_m: float
    slot: int
    twin: int
    frac: float
    node: int  # node position if the point falls on an end node, else -1
    nearest_m: float = math.nan
    moved: bool = False
    component_nodes: int = 0
    small_component: bool = False
    reachable_m: float = math.nan


@dataclass
class Segment:
    """One piece of a route (a whole edge, or part of a split one)."""

    slot: int  # CSR slot, -1 for a partial edge
    geometry: Any
    t_enter: float
    t_exit: float
    closes_at: float
    length_m: float
    extra: int = -1  # index of the partial edge in the query (slot == -1)
    base: int = -1  # the physical road piece: min(slot, twin slot) of the (split) edge


@dataclass
class Route:
    start_id: str
    shelter_id: str
    rank: int
    mode: str
    depart_s: float
    eta_s: float
    length_m: float
    min_slack_s: float  # inf = never threatened
    min_fire_distance_m: float  # inf = no fire near it while travelling
    geometry: Any
    vertex_times_s: list[float]
    nodes: list[Any]
    segments: list[Segment]

    @property
    def travel_time_s(self) -> float:
        return self.eta_s - self.depart_s

    def physical_edges(self) -> dict[int, float]:
        """Slot (>= 0) or ``-2 - extra`` -> length of each piece."""
        return {(s.slot if s.slot >= 0 else -2 - s.extra): s.length_m for s in self.segments}


@dataclass
class EvacuationResult:
    """What one evacuee receives."""

    start: Place
    snap: Snap
    depart_s: float
    status: str  # "ok" | "no_safe_route"
    routes: list[Route]
    latest_departure_s: float  # -inf: no safe departure at any time; inf: never threatened
    blocked: dict[str, str] = field(default_factory=dict)
    shelter_in_place: dict[str, Any] | None = None
    message: str = ""
    settled: int = 0


@dataclass
class _Query:
    """Virtual nodes and extra edges for one set of starts and shelters."""

    n: int
    vx: list[float]
    vy: list[float]
    ex_src: np.ndarray
    ex_dst: np.ndarray
    ex_tt: np.ndarray
    ex_closes: np.ndarray
    ex_geom: list[Any]
    ex_len: np.ndarray
    ex_base: np.ndarray
    start_nodes: list[int]
    shelter_nodes: list[int]
    start_snaps: list[Snap]
    shelter_snaps: list[Snap]
    x: np.ndarray  # coordinates of the real nodes, then the virtual ones
    y: np.ndarray
    #: fire arrival (s) at each start / shelter's own position (``inf``: never or no fire)
    start_fire_s: list[float] = field(default_factory=list)
    shelter_fire_s: list[float] = field(default_factory=list)
    #: virtual node of a place's fire deadline -> the node it hangs on (its snap node)
    anchor: dict[int, int] = field(default_factory=dict)

    @property
    def n_virtual(self) -> int:
        return len(self.vx)


class RoutePlanner:
    """Escape-route queries on one road graph and one fire arrival raster.

    Parameters
    ----------
    csr
        The graph's CSR view (:meth:`CSRGraph.from_networkx`), best the view of the travel
        mode (``from_networkx(G, mode=travel.mode)``: only the edges the mode may use, walkers
        both ways); a view without a mode is used as it is.
    travel
        The travel mode (:class:`TravelModel`).
    arrival_min, grid
        Fire arrival raster (float32 minutes since the reference time, NaN = never) and its
        grid; ``None`` = no fire.
    safety_margin_s
        Required time between leaving an edge and the fire reaching it.
    sample_spacing_m
        Sampling step along edges for closing times (default: half a pixel).
    travel_time_s
        Travel time of every CSR slot, seconds, instead of ``travel``'s ``length / speed``.
    closes_s
        Closing time of every CSR slot, seconds since the reference time (``inf`` = never),
        used unless ``arrival_min`` is given.
    landmarks
        Number of ALT landmarks (0 = straight-line bound only); worth it on big graphs with many
        queries (:mod:`geofire.routing.landmarks`).
    shelters_may_burn
        Keep a shelter usable after the fire reaches its position (a fire-rated refuge). By
        default a shelter is a destination only until then: the last step into it closes at the
        fire arrival at the shelter's own position, like any road (arrival + margin < fire), so
        a shelter the fire reaches before a group can be there is not a destination for it.
        A start point is always closed by the fire arrival at its own position (leaving it
        needs departure + margin < fire: a group the fire reaches at departure is in it).

    Raises
    ------
    ConfigError
        If ``safety_margin_s`` is negative, ``travel_time_s`` does not have one value per
        slot, ``arrival_min`` comes without ``grid``, or ``csr`` is the view of another mode.
    InputDataError
        If the arrival raster does not match its grid or is in another CRS than the graph.
    """

    #: How times and places are worded in messages (set by the caller that knows the reference
    #: time and the area); None: seconds since the reference time and map x/y.
    clock: Clock | None = None

    def __init__(self, csr: CSRGraph, travel: TravelModel, *, arrival_min: np.ndarray | None = None,
                 grid: GeoGrid | None = None, safety_margin_s: float = 0.0,
                 sample_spacing_m: float | None = None, travel_time_s: np.ndarray | None = None,
                 closes_s: np.ndarray | None = None, landmarks: int = 0, shelters_may_burn: bool = False) -> None:
        if not (math.isfinite(safety_margin_s) and safety_margin_s >= 0):
            raise ConfigError(f"safety_margin_s must be >= 0, got {safety_margin_s}")
        if csr.mode is not None and csr.mode != travel.mode:
            raise ConfigError(f"the road graph view is built for {csr.mode!r} but the travel mode is "
                              f"{travel.mode!r}; build it with CSRGraph.from_networkx(G, mode={travel.mode!r})")
        self.csr = csr
        self.travel = travel
        self.margin = float(safety_margin_s)
        self.spacing = sample_spacing_m
        self.shelters_may_burn = bool(shelters_may_burn)
        self.tt = np.ascontiguousarray(travel.travel_times(csr) if travel_time_s is None else travel_time_s,
                                       dtype=np.float64)
        if self.tt.shape != (csr.n_slots,):
            raise ConfigError("travel_time_s must have one value per CSR slot")
        # A* lower bound: straight line at the top speed, scaled by the smallest length/chord
        # (0 with zero-time edges: plain Dijkstra)
        self.h_scale = _h_scale(csr, self.tt)
        self._no_fire = np.full(csr.n_slots, np.inf)
        self._tails = np.ascontiguousarray(csr.tails, dtype=np.int64)
        self.landmarks = None
        if landmarks:
            from geofire.routing.landmarks import build_landmarks

            self.landmarks = build_landmarks(csr, self.tt, landmarks)
        self._tree: Any = None
        self._geoms: list[Any] | None = None
        self._twin: np.ndarray | None = None
        self.arrival_min: np.ndarray | None = None
        self.grid: GeoGrid | None = None
        self.closes = self._no_fire
        self.node_fire_s = np.full(csr.n_nodes, np.inf)
        if closes_s is not None:
            self.closes = np.ascontiguousarray(closes_s, dtype=np.float64)
        if arrival_min is not None:
            self.set_fire(arrival_min, grid)

    # ---- fire -----------------------------------------------------------------------------
    def set_fire(self, arrival_min: np.ndarray, grid: GeoGrid | None) -> None:
        """Use a (newer) arrival raster: recompute every edge's closing time."""
        if grid is None:
            raise ConfigError("a fire arrival raster needs its GeoGrid")
        a = np.asarray(arrival_min, dtype=np.float32)
        if a.shape != grid.shape:
            raise InputDataError(f"arrival raster shape {a.shape} differs from its grid {grid.shape}")
        if self.csr.crs is not None and grid.crs != self.csr.crs:
            from pyproj import CRS

            if CRS.from_user_input(self.csr.crs) != grid.crs:
                raise InputDataError(
                    f"the fire arrival raster is in {grid.crs.to_string()} but the road graph in "
                    f"{CRS.from_user_input(self.csr.crs).to_string()}; reproject one of them")
        self.arrival_min = a
        self.grid = grid
        self.closes = slot_closing_times(a, grid, self.csr.slot_geometries(), spacing=self.spacing)
        self.node_fire_s = point_arrival_s(a, grid, self.csr.x, self.csr.y)
        log.info("closing times: %d of %d edges reached by the fire", int(np.isfinite(self.closes).sum()),
                 self.csr.n_slots)

    def _part_closes(self, geom: Any) -> float:
        if self.arrival_min is None or self.grid is None:
            return math.inf
        return closing_time(self.arrival_min, self.grid, geom, spacing=self.spacing)

    # ---- snapping -------------------------------------------------------------------------
    @property
    def twin(self) -> np.ndarray:
        """For each slot a->b the slot b->a of the same road (same length within 1 %), or -1."""
        if self._twin is None:
            from geofire.routing.kernels import twin_slots

            csr = self.csr
            self._twin = twin_slots(csr.tails, csr.heads, np.ascontiguousarray(csr.length_m, dtype=np.float64),
                                    csr.n_nodes)
        return self._twin

    #: Strongly connected components of at least this many nodes count as joined to the road
    #: network for :meth:`snap_reachable` (as does the largest one, whatever its size).
    min_component_nodes: int = 10
    #: :meth:`snap_reachable` goes past the nearest edge (``d0`` m away) only to an edge at most
    #: ``max(snap_detour_factor * d0, d0 + snap_detour_m)`` metres away.
    snap_detour_factor: float = 2.0
    snap_detour_m: float = 200.0
    _scc: tuple[np.ndarray, np.ndarray] | None = None
    _reach_tree: tuple[int, Any, np.ndarray, np.ndarray] | None = None

    def snap(self, x: float, y: float) -> Snap:
        """Snap a map point onto the nearest edge (its projection on the edge geometry).

        Parameters
        ----------
        x, y
            Map coordinates in the graph's CRS.

        Returns
        -------
        Snap
            The projected point, its distance to ``(x, y)`` in metres, the slot and its twin,
            the fraction along the slot and, within 1 cm of an end, that node (else -1).

        Raises
        ------
        InputDataError
            If the graph has no edges.
        """
        import shapely

        csr = self.csr
        if csr.n_slots == 0:
            raise InputDataError("the road graph has no edges to snap to")
        if self._tree is None:
            self._tree = shapely.STRtree(self._oriented_geoms())
        return self._snap_on(int(self._tree.nearest(shapely.Point(x, y))), x, y)

    def _snap_on(self, s: int, x: float, y: float) -> Snap:
        """Project map point ``(x, y)`` onto slot ``s``."""
        import shapely

        csr = self.csr
        p = shapely.Point(x, y)
        g = self._geom(s)
        L = g.length
        d_along = g.project(p)
        q = g.interpolate(d_along)
        frac = d_along / L if L > 0 else 0.0
        node = -1
        if d_along <= 0.01 or L <= 0.01:
            node, frac = int(csr.tails[s]), 0.0
        elif L - d_along <= 0.01:
            node, frac = int(csr.heads[s]), 1.0
        return Snap(x=float(q.x), y=float(q.y), distance_m=float(p.distance(q)), slot=s,
                    twin=int(self.twin[s]), frac=float(frac), node=node)

    def strong_components(self) -> tuple[np.ndarray, np.ndarray]:
        """Strongly connected components of the graph view (along the allowed directions).

        Returns
        -------
        label : numpy.ndarray
            (n,) component of every node.
        size : numpy.ndarray
            Number of nodes of every component.
        """
        if self._scc is None:
            from scipy.sparse import csr_matrix
            from scipy.sparse.csgraph import connected_components

            csr = self.csr
            n = csr.n_nodes
            g = csr_matrix((np.ones(csr.n_slots, dtype=np.int8),
                            (np.asarray(csr.tails, dtype=np.int64), np.asarray(csr.heads, dtype=np.int64))),
                           shape=(n, n))
            _, label = connected_components(g, directed=True, connection="strong")
            self._scc = label, np.bincount(label)
        return self._scc

    def _joined_nodes(self) -> np.ndarray:
        """bool per node: in the largest strong component or one of >= min_component_nodes nodes."""
        label, size = self.strong_components()
        big = size >= self.min_component_nodes
        big[int(np.argmax(size))] = True
        return big[label]

    def _reachable_index(self) -> tuple[Any, np.ndarray, np.ndarray]:
        """(STRtree of the slots whose both ends are joined, those slots, joined per node)."""
        if self._reach_tree is None or self._reach_tree[0] != self.min_component_nodes:
            import shapely

            csr = self.csr
            joined = self._joined_nodes()
            slots = np.flatnonzero(joined[csr.tails] & joined[csr.heads])
            geoms = self._oriented_geoms()
            tree = shapely.STRtree([geoms[i] for i in slots])
            self._reach_tree = (self.min_component_nodes, tree, slots, joined)
        return self._reach_tree[1], self._reach_tree[2], self._reach_tree[3]

    def snap_reachable(self, x: float, y: float) -> Snap:
        """Snap a map point onto the nearest edge joined to the road network (starts and shelters).

        The rule: the nearest edge whose two end nodes both lie in the largest strongly
        connected component of the view or in one of at least :attr:`min_component_nodes`
        nodes, so that a start can leave it and a shelter be arrived at along the allowed
        directions (no 2-node island, no one-way road into a dead end or out of nowhere). When
        that edge is more than ``max(snap_detour_factor * d0, d0 + snap_detour_m)`` metres away
        (``d0``: the plain nearest edge, :meth:`snap`), the nearest edge is kept and the snap
        says ``small_component``.

        Parameters
        ----------
        x, y
            Map coordinates in the graph's CRS.

        Returns
        -------
        Snap
            As :meth:`snap`, with ``nearest_m``, ``moved``, ``component_nodes``,
            ``small_component`` and ``reachable_m`` filled in.

        Raises
        ------
        InputDataError
            If the graph has no edges.
        """
        from dataclasses import replace

        import shapely

        csr = self.csr
        near = self.snap(x, y)
        tree, slots, joined = self._reachable_index()
        label, size = self.strong_components()

        def comp_nodes(sn: Snap) -> int:
            if sn.node >= 0:
                return int(size[label[sn.node]])
            return int(min(size[label[csr.tails[sn.slot]]], size[label[csr.heads[sn.slot]]]))

        d0 = near.distance_m
        ok = joined[near.node] if near.node >= 0 else joined[csr.tails[near.slot]] and joined[csr.heads[near.slot]]
        if ok:
            return replace(near, nearest_m=d0, component_nodes=comp_nodes(near), reachable_m=d0)
        if slots.size == 0:
            return replace(near, nearest_m=d0, component_nodes=comp_nodes(near), small_component=True,
                           reachable_m=math.inf)
        alt = self._snap_on(int(slots[int(tree.nearest(shapely.Point(x, y)))]), x, y)
        limit = max(self.snap_detour_factor * d0, d0 + self.snap_detour_m)
        if alt.distance_m > limit:
            return replace(near, nearest_m=d0, component_nodes=comp_nodes(near), small_component=True,
                           reachable_m=alt.distance_m)
        return replace(alt, nearest_m=d0, moved=True, component_nodes=comp_nodes(alt), reachable_m=alt.distance_m)

    def _base(self, s: int) -> int:
        """The physical road piece of slot ``s``: the smaller of it and its twin slot."""
        tw = int(self.twin[s])
        return min(s, tw) if tw >= 0 else s

    def _oriented_geoms(self) -> list[Any]:
        """Every slot's geometry oriented from its tail node, built once (the snapping index,
        the query's partial edges and the routes all use them)."""
        if self._geoms is None:
            import shapely

            csr = self.csr
            geoms = np.empty(csr.n_slots, dtype=object)
            geoms[:] = csr.slot_geometries()
            # reverse a geometry where its last vertex is nearer the tail node than its first
            c, gi = shapely.get_coordinates(geoms, return_index=True)
            first = np.searchsorted(gi, np.arange(csr.n_slots), side="left")
            last = np.searchsorted(gi, np.arange(csr.n_slots), side="right") - 1
            if np.any(last < first):
                raise InputDataError(f"{int(np.sum(last < first))} road edges have an empty geometry")
            ax, ay = csr.x[csr.tails], csr.y[csr.tails]
            flip = ((c[first, 0] - ax) ** 2 + (c[first, 1] - ay) ** 2
                    > (c[last, 0] - ax) ** 2 + (c[last, 1] - ay) ** 2)
            geoms[flip] = shapely.reverse(geoms[flip])
            self._geoms = list(geoms)
        return self._geoms

    def _geom(self, s: int) -> Any:
        return self._oriented_geoms()[s]

    # ---- queries --------------------------------------------------------------------------
    def _extra_edge(self, src: int, dst: int, s: int, d0: float, d1: float,
                    reverse: bool) -> tuple[int, int, float, float, Any, float, int]:
        """Edge from src to dst along slot s between distances d0 < d1 (m) of its geometry;
        ``reverse``: travel from d1 to d0 along the twin slot. Returns (src, dst, travel time s,
        closing time s, geometry, length m, base slot)."""
        import shapely
        from shapely.ops import substring

        L = self._geom(s).length
        seg = substring(self._geom(s), d0, d1)
        if seg.geom_type == "Point":  # a start and a shelter at the same place
            seg = shapely.LineString([seg, seg])
        if reverse:
            seg = shapely.reverse(seg)
        tt = self.tt[int(self.twin[s]) if reverse else s] * (d1 - d0) / L if L > 0 else 0.0
        return (src, dst, float(tt), self._part_closes(seg), seg, float(seg.length), self._base(s))

    def _same_piece_extras(self, sv: int, sn: Snap, L: float, d: float, shelter_snaps: Sequence[Snap],
                           shelter_nodes: Sequence[int]) -> list[tuple[int, int, float, float, Any, float, int]]:
        """Direct edges from the virtual start ``sv`` (snapped at ``d`` m along a slot of length ``L``)
        to the shelters snapped on the same road piece."""
        out = []
        for gi, gs in enumerate(shelter_snaps):
            if gs.node >= 0:
                continue
            if gs.slot == sn.slot:
                dg = gs.frac * L
            elif gs.slot == sn.twin:
                dg = (1.0 - gs.frac) * L
            else:
                continue
            if dg >= d:
                out.append(self._extra_edge(sv, shelter_nodes[gi], sn.slot, d, dg, reverse=False))
            elif sn.twin >= 0:
                out.append(self._extra_edge(sv, shelter_nodes[gi], sn.slot, dg, d, reverse=True))
        return out

    def _prepare(self, starts: Sequence[Place], shelters: Sequence[Place]) -> _Query:
        import shapely

        csr = self.csr
        n = csr.n_nodes
        vx: list[float] = []
        vy: list[float] = []
        ex: list[tuple[int, int, float, float, Any, float, int]] = []

        def add_virtual(sn: Snap) -> tuple[int, float, float]:
            """A virtual node at a snapped point: its index, its slot's length and its distance
            along the slot."""
            v = n + len(vx)
            vx.append(sn.x)
            vy.append(sn.y)
            L = self._geom(sn.slot).length
            return v, L, sn.frac * L

        shelter_snaps = [self.snap_reachable(p.x, p.y) for p in shelters]
        start_snaps = [self.snap_reachable(p.x, p.y) for p in starts]
        shelter_nodes: list[int] = []
        for sn in shelter_snaps:
            if sn.node >= 0:
                shelter_nodes.append(sn.node)
                continue
            g, L, d = add_virtual(sn)
            ex.append(self._extra_edge(int(csr.tails[sn.slot]), g, sn.slot, 0.0, d, reverse=False))
            if sn.twin >= 0:
                ex.append(self._extra_edge(int(csr.heads[sn.slot]), g, sn.slot, d, L, reverse=True))
            shelter_nodes.append(g)
        start_nodes: list[int] = []
        for sn in start_snaps:
            if sn.node >= 0:
                start_nodes.append(sn.node)
                continue
            sv, L, d = add_virtual(sn)
            ex.append(self._extra_edge(sv, int(csr.heads[sn.slot]), sn.slot, d, L, reverse=False))
            if sn.twin >= 0:
                ex.append(self._extra_edge(sv, int(csr.tails[sn.slot]), sn.slot, 0.0, d, reverse=True))
            # a shelter on the same road piece: go there directly
            ex += self._same_piece_extras(sv, sn, L, d, shelter_snaps, shelter_nodes)
            start_nodes.append(sv)
        # the places' own fire deadlines: a zero-length step out of a start and into a shelter,
        # closed just before the fire arrival at the place itself (being there when the fire
        # arrives is being in the fire: a place is open while t + margin < its fire arrival)
        start_fire = self._place_fire_s(starts)
        shelter_fire = [math.inf] * len(shelters) if self.shelters_may_burn else self._place_fire_s(shelters)
        anchor: dict[int, int] = {}

        def add_deadline(node: int, closes: float, leaving: bool) -> int:
            v = n + len(vx)
            px, py = (float(csr.x[node]), float(csr.y[node])) if node < n else (vx[node - n], vy[node - n])
            vx.append(px)
            vy.append(py)
            anchor[v] = node
            step = shapely.LineString([(px, py), (px, py)])
            closes = float(np.nextafter(closes, -math.inf))
            ex.append((v, node, 0.0, closes, step, 0.0, -1) if leaving else (node, v, 0.0, closes, step, 0.0, -1))
            return v

        start_nodes = [add_deadline(s, t, leaving=True) if math.isfinite(t) else s
                       for s, t in zip(start_nodes, start_fire, strict=True)]
        shelter_nodes = [add_deadline(g, t, leaving=False) if math.isfinite(t) else g
                         for g, t in zip(shelter_nodes, shelter_fire, strict=True)]
        order = sorted(range(len(ex)), key=lambda k: ex[k][0])
        ex = [ex[k] for k in order]
        return _Query(
            n=n, vx=vx, vy=vy,
            ex_src=np.array([e[0] for e in ex], dtype=np.int64),
            ex_dst=np.array([e[1] for e in ex], dtype=np.int64),
            ex_tt=np.array([e[2] for e in ex], dtype=np.float64),
            ex_closes=np.array([e[3] for e in ex], dtype=np.float64),
            ex_geom=[e[4] for e in ex], ex_len=np.array([e[5] for e in ex], dtype=np.float64),
            ex_base=np.array([e[6] for e in ex], dtype=np.int64),
            start_nodes=start_nodes, shelter_nodes=shelter_nodes,
            start_snaps=start_snaps, shelter_snaps=shelter_snaps,
            x=np.concatenate([csr.x, np.asarray(vx, dtype=np.float64)]),
            y=np.concatenate([csr.y, np.asarray(vy, dtype=np.float64)]),
            start_fire_s=start_fire, shelter_fire_s=shelter_fire, anchor=anchor)

    def _place_fire_s(self, places: Sequence[Place]) -> list[float]:
        """Fire arrival (s) at each place's own position (``inf``: never, or no fire raster)."""
        if self.arrival_min is None or self.grid is None or not places:
            return [math.inf] * len(places)
        return [float(t) for t in point_arrival_s(self.arrival_min, self.grid, np.array([p.x for p in places]),
                                                  np.array([p.y for p in places]))]

    def _search(self, q: _Query, sources: Sequence[int], times: Sequence[float], goals: Sequence[int], *,
                fire: bool = True, cost_mult: np.ndarray | None = None, ex_mult: np.ndarray | None = None,
                stop: bool = True,
                t_max: float = math.inf) -> tuple[np.ndarray, ...]:
        from geofire.routing.kernels import td_search

        csr = self.csr
        x, y = q.x, q.y
        is_goal = np.zeros(csr.n_nodes + q.n_virtual, dtype=np.bool_)
        is_goal[list(goals)] = True
        gl = list(goals)
        if len(gl) <= 64:
            gx, gy = x[gl], y[gl]
        else:
            gx = gy = np.empty(0)
        if self.landmarks is not None and self.landmarks.nodes.size:
            an: list[int] = []
            ao: list[float] = []
            for goal in gl:
                g = q.anchor.get(goal, goal)  # a shelter's fire-deadline step takes no time
                if g < csr.n_nodes:
                    an.append(g)
                    ao.append(0.0)
                for k in np.flatnonzero(q.ex_dst == g):
                    if q.ex_src[k] < csr.n_nodes:
                        an.append(int(q.ex_src[k]))
                        ao.append(float(q.ex_tt[k]))
            alt = (self.landmarks.d_from, self.landmarks.d_to, np.asarray(an, dtype=np.int64), np.asarray(ao))
        else:
            z = np.zeros((0, 0))
            alt = (z, z, np.empty(0, dtype=np.int64), np.empty(0))
        return td_search(csr.indptr, csr.heads, self.tt, self.closes if fire else self._no_fire,
                         np.empty(0) if cost_mult is None else cost_mult, x, y, q.n_virtual,
                         q.ex_src, q.ex_dst, q.ex_tt, q.ex_closes if fire else np.full(q.ex_closes.shape, np.inf),
                         np.empty(0) if ex_mult is None else ex_mult,
                         np.asarray(sources, dtype=np.int64), np.asarray(times, dtype=np.float64),
                         is_goal, gx, gy, self.h_scale, self.margin if fire else 0.0, t_max, stop, *alt,
                         self._tails)

    def _build_route(self, q: _Query, time: np.ndarray, pred_slot: np.ndarray, pred_node: np.ndarray,
                     goal: int, start: Place, shelters: Sequence[Place], depart_s: float, fire: bool = True) -> Route:
        import shapely

        csr = self.csr
        chain: list[tuple[int, int]] = []
        v = goal
        while pred_slot[v] != -1:
            chain.append((int(pred_slot[v]), v))
            v = int(pred_node[v])
        chain.reverse()
        # the zero-length fire-deadline steps out of the start and into the shelter are no road:
        # they count for the slack only
        deadline = [k for k in (-2 - ps for ps, _ in chain if ps <= -2) if q.ex_base[k] == -1]
        while chain and chain[0][0] <= -2 and q.ex_base[-2 - chain[0][0]] == -1:
            v = chain.pop(0)[1]
        chain = [(ps, w) for ps, w in chain if not (ps <= -2 and q.ex_base[-2 - ps] == -1)]
        segs: list[Segment] = []
        nodes: list[Any] = [csr.node_ids[v] if v < csr.n_nodes else None]
        for ps, w in chain:
            u = int(pred_node[w])
            if ps >= 0:
                segs.append(Segment(ps, self._geom(ps), float(time[u]), float(time[w]),
                                    float(self.closes[ps] if fire else math.inf), float(csr.length_m[ps]),
                                    base=self._base(ps)))
            else:
                k = -2 - ps
                segs.append(Segment(-1, q.ex_geom[k], float(time[u]), float(time[w]),
                                    float(q.ex_closes[k] if fire else math.inf), float(q.ex_len[k]), extra=k,
                                    base=int(q.ex_base[k])))
            nodes.append(csr.node_ids[w] if w < csr.n_nodes else None)
        coords: list[tuple[float, float]] = []
        vt: list[float] = []
        for sg in segs:
            c = shapely.get_coordinates(sg.geometry)
            d = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(c[:, 0]), np.diff(c[:, 1])))])
            frac = d / d[-1] if d[-1] > 0 else np.zeros_like(d)
            ts = sg.t_enter + frac * (sg.t_exit - sg.t_enter)
            for i in range(c.shape[0]):
                if coords and i == 0:
                    continue  # joint vertex already there (same time)
                coords.append((float(c[i, 0]), float(c[i, 1])))
                vt.append(float(ts[i]))
        if len(coords) == 0:
            sn = q.start_snaps[0] if q.start_snaps else None
            coords = [(sn.x, sn.y)] if sn else [(float(csr.x[goal]), float(csr.y[goal]))]
            vt = [float(depart_s)]
        if len(coords) == 1:
            coords.append(coords[0])
            vt.append(vt[0])
        geom = shapely.LineString(coords)
        slack = min((sg.closes_at - sg.t_exit for sg in segs), default=math.inf)
        if fire:
            slack = min([slack, *(float(q.ex_closes[k]) - float(time[q.ex_dst[k]]) for k in deadline)])
        gi = q.shelter_nodes.index(goal)
        route = Route(start_id=start.id, shelter_id=shelters[gi].id, rank=0, mode=self.travel.mode,
                      depart_s=float(depart_s), eta_s=float(time[goal]),
                      length_m=float(sum(sg.length_m for sg in segs)), min_slack_s=float(slack),
                      min_fire_distance_m=math.inf, geometry=geom, vertex_times_s=vt, nodes=nodes, segments=segs)
        return route

    def _closest_approach(self, route: Route) -> float:
        if self.arrival_min is None or self.grid is None:
            return math.inf
        g = route.geometry
        L = g.length
        step = max(self.grid.cell_size / 2.0, L / 4000.0)
        nsamp = max(2, int(math.ceil(L / step)) + 1)
        d = np.linspace(0.0, L, nsamp)
        import shapely

        pts = shapely.get_coordinates(shapely.line_interpolate_point(g, d))
        cv = shapely.get_coordinates(g)
        cd = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(cv[:, 0]), np.diff(cv[:, 1])))])
        t = np.interp(d, cd, np.asarray(route.vertex_times_s))
        dist = fire_front_distance(self.arrival_min, self.grid, pts[:, 0], pts[:, 1], t)
        return float(dist.min()) if dist.size else math.inf

    def connected_to(self, shelters: Sequence[Place]) -> np.ndarray:
        """Which road nodes can reach a shelter along the allowed directions, fire ignored.

        Tells a node cut off by the fire from one the road network never connects to a shelter.

        Parameters
        ----------
        shelters
            Destinations (snapped as for routing).

        Returns
        -------
        numpy.ndarray
            bool per road node.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import breadth_first_order

        csr = self.csr
        n = csr.n_nodes
        tails = np.asarray(csr.tails, dtype=np.int64)
        seeds: set[int] = set()
        for sh in shelters:
            sn = self.snap_reachable(sh.x, sh.y)  # as the routing snaps it
            if sn.node >= 0:
                seeds.add(int(sn.node))
            seeds.add(int(tails[sn.slot]))  # along the snapped edge towards the shelter
            if sn.twin >= 0:
                seeds.add(int(tails[sn.twin]))
        # reverse edges (head -> tail) plus a virtual source n linked to every seed
        rows = np.concatenate([np.asarray(csr.heads, dtype=np.int64), np.full(len(seeds), n)])
        cols = np.concatenate([tails, np.fromiter(seeds, dtype=np.int64, count=len(seeds))])
        g = csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n + 1, n + 1))
        reached = breadth_first_order(g, n, directed=True, return_predecessors=False)
        out = np.zeros(n, dtype=bool)
        out[reached[reached < n]] = True
        return out

    def latest_departures(self, shelters: Sequence[Place], starts: Sequence[Place] = (), *,
                          query: _Query | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Query]:
        """Latest safe time to be at every node (and at each start) and still reach a shelter.

        Parameters
        ----------
        shelters
            Destinations.
        starts
            Start positions, snapped into the graph as extra (virtual) nodes.
        query
            The snapped query of an earlier call (its fourth return value) to reuse.

        Returns
        -------
        latest_s : numpy.ndarray
            Latest safe time per node, seconds since the reference time (``-inf`` = no safe
            time, ``inf`` = never threatened); real nodes, then the query's virtual nodes.
        next_node : numpy.ndarray
            Node to go to next from each node on that latest route.
        shelter_index : numpy.ndarray
            Index into ``shelters`` of the shelter the latest departure leads to (-1 = none).
        query
            The snapped query, for :meth:`route_many` (``latest=``).
        """
        from geofire.routing.kernels import latest_departure

        q = query or self._prepare(starts, shelters)
        rptr, rtails, rslot = self.csr.reverse()
        order = np.argsort(q.ex_dst, kind="stable")
        lat, nslot, nnode, tgt = latest_departure(
            rptr, rtails, rslot, self.tt, self.closes, q.n_virtual,
            q.ex_dst[order], q.ex_src[order], q.ex_tt[order], q.ex_closes[order],
            np.asarray(sorted(set(q.shelter_nodes)), dtype=np.int64), self.margin)
        lookup = {g: i for i, g in reversed(list(enumerate(q.shelter_nodes)))}
        shelter_idx = np.array([lookup.get(int(t), -1) for t in tgt], dtype=np.int64)
        return lat, nnode, shelter_idx, q

    def route(self, start: Place, shelters: Sequence[Place], *, depart_s: float = 0.0, k: int = 1,
              max_overlap: float = 0.7, penalty: float = 1.5) -> EvacuationResult:
        """Fastest fire-safe route (plus up to ``k-1`` diverse alternatives) from one start.

        Parameters
        ----------
        start
            The evacuee's position.
        shelters
            Destinations; the route goes to whichever is reached first.
        depart_s
            Departure time, seconds since the reference time.
        k
            Number of routes wanted (>= 1).
        max_overlap
            Largest fraction (0-1) of an alternative's length it may share with a kept route.
        penalty
            Factor on the cost of the road pieces of the last route found, per alternative
            search (penalty method).

        Returns
        -------
        EvacuationResult
            Status, routes by arrival time, latest safe departure and, when nothing is safe,
            a diagnosis per shelter.

        Raises
        ------
        ConfigError
            If ``shelters`` is empty, ``k < 1`` or ``max_overlap`` is outside [0, 1].
        """
        return self.route_many([start], shelters, depart_s=depart_s, k=k, max_overlap=max_overlap,
                               penalty=penalty)[0]

    def replan(self, position: Place, now_s: float, shelters: Sequence[Place], *,
               arrival_min: np.ndarray | None = None, grid: GeoGrid | None = None, k: int = 1,
               max_overlap: float = 0.7, penalty: float = 1.5) -> EvacuationResult:
        """Replan from the traveller's current ``position`` at time ``now_s`` (seconds since the
        reference time), first switching to a newer arrival raster when one is given."""
        if arrival_min is not None:
            self.set_fire(arrival_min, grid)
        return self.route(position, shelters, depart_s=now_s, k=k, max_overlap=max_overlap, penalty=penalty)

    def route_many(self, starts: Sequence[Place], shelters: Sequence[Place], *,
                   depart_s: float | Sequence[float] = 0.0, k: int = 1, max_overlap: float = 0.7,
                   penalty: float = 1.5, with_latest: bool = True,
                   latest: tuple[np.ndarray, np.ndarray, np.ndarray, _Query] | None = None) -> list[EvacuationResult]:
        """Route many evacuees (one search each; the graph view and snapping are shared).

        Parameters
        ----------
        starts
            The evacuees' positions.
        shelters
            Destinations.
        depart_s
            Departure time, seconds since the reference time: one for all or one per start.
        k, max_overlap, penalty
            Number of routes per start and the alternative-route settings, as in :meth:`route`.
        with_latest
            Also compute each start's latest safe departure (NaN otherwise).
        latest
            The result of ``latest_departures(shelters, starts)`` to reuse.

        Returns
        -------
        list of EvacuationResult
            One per start, in order.

        Raises
        ------
        ConfigError
            If ``shelters`` is empty, ``k < 1``, ``max_overlap`` is outside [0, 1], or the
            number of departure times does not match the starts.
        """
        if not shelters:
            raise ConfigError("no shelters given: routing needs at least one destination")
        if k < 1:
            raise ConfigError(f"k (number of routes) must be >= 1, got {k}")
        if not (0.0 <= max_overlap <= 1.0):
            raise ConfigError(f"max_overlap must be within [0, 1], got {max_overlap}")
        if isinstance(depart_s, int | float | np.floating | np.integer):
            departs = [float(depart_s)] * len(starts)
        else:
            departs = [float(d) for d in depart_s]
        if len(departs) != len(starts):
            raise ConfigError("give one departure time per start (or one for all)")
        lat: np.ndarray | None
        if latest is not None:
            lat, _, _, q = latest  # from latest_departures(shelters, starts): same query
        else:
            q = self._prepare(starts, shelters)
            lat = self.latest_departures(shelters, starts, query=q)[0] if with_latest else None
        results = []
        for i, st in enumerate(starts):
            results.append(self._route_one(q, i, st, shelters, departs[i], k, max_overlap, penalty,
                                           float(lat[q.start_nodes[i]]) if lat is not None else math.nan))
        return results

    def _route_one(self, q: _Query, i: int, start: Place, shelters: Sequence[Place], t0: float, k: int,
                   max_overlap: float, penalty: float, latest: float) -> EvacuationResult:
        s = q.start_nodes[i]
        snap = q.start_snaps[i]
        goals = sorted(set(q.shelter_nodes))
        time, cost, pslot, pnode, goal, settled = self._search(q, [s], [t0], goals)
        if goal < 0:
            return self._diagnose(q, i, start, shelters, t0, time, latest, int(settled))
        best = self._build_route(q, time, pslot, pnode, int(goal), start, shelters, t0)
        routes = [best]
        if k > 1:
            mult = np.ones(self.csr.n_slots)
            exm = np.ones(q.ex_src.shape[0])
            tw = self.twin
            last = best
            for _ in range(3 * k):
                # penalise every road piece the last route used, in both directions and
                # including the split parts of it (so a U-turn is no cheap way round)
                for b in {sg.base for sg in last.segments}:
                    mult[b] *= penalty
                    if tw[b] >= 0:
                        mult[tw[b]] *= penalty
                    exm[q.ex_base == b] *= penalty
                t2, _, ps2, pn2, g2, _ = self._search(q, [s], [t0], goals, cost_mult=mult, ex_mult=exm)
                if g2 < 0:
                    break
                cand = self._build_route(q, t2, ps2, pn2, int(g2), start, shelters, t0)
                last = cand
                bases = [sg.base for sg in cand.segments]
                if len(set(bases)) < len(bases):
                    continue  # uses a road piece twice (a U-turn): not a sensible alternative
                if self._overlap(cand, routes) <= max_overlap:
                    routes.append(cand)
                    if len(routes) >= k:
                        break
        routes.sort(key=lambda r: r.eta_s)
        for rank, r in enumerate(routes, start=1):
            r.rank = rank
            r.min_fire_distance_m = self._closest_approach(r)  # only for the routes kept
        msg = (f"{start.id}: {len(routes)} safe route(s); best to {best.shelter_id} in "
               f"{best.travel_time_s / 60:.1f} min, slack "
               f"{'unlimited' if not math.isfinite(best.min_slack_s) else f'{best.min_slack_s / 60:.1f} min'}")
        if self.clock is not None and math.isfinite(latest):
            msg += f"; {self.clock.leave_by(latest)}"
        return EvacuationResult(start=start, snap=snap, depart_s=t0, status="ok", routes=routes,
                                latest_departure_s=latest, message=msg, settled=int(settled))

    def _overlap(self, cand: Route, routes: list[Route]) -> float:
        def key(sl: int) -> int:
            return sl if sl < 0 else self._base(sl)

        ce = {key(sl): ln for sl, ln in cand.physical_edges().items()}
        total = max(cand.length_m, 1e-9)
        worst = 0.0
        for r in routes:
            re = {key(sl) for sl in r.physical_edges()}
            shared = sum(ln for sl, ln in ce.items() if sl in re)
            if [sg.slot for sg in r.segments] == [sg.slot for sg in cand.segments] and r.shelter_id == cand.shelter_id:
                return 1.0
            worst = max(worst, shared / total)
        return worst

    def _component_of(self, q: _Query, v: int) -> int:
        """Road network component of node ``v`` (a virtual node: that of the road node it links to;
        -1 if none)."""
        csr = self.csr
        v = q.anchor.get(v, v)  # a place's fire-deadline node: the node it hangs on
        if v < csr.n_nodes:
            return int(csr.component[v])
        for k in range(q.ex_src.shape[0]):
            if q.ex_dst[k] == v and q.ex_src[k] < csr.n_nodes:
                return int(csr.component[q.ex_src[k]])
            if q.ex_src[k] == v and q.ex_dst[k] < csr.n_nodes:
                return int(csr.component[q.ex_dst[k]])
        return -1

    def _when(self, seconds: float) -> str:
        return self.clock.when(seconds) if self.clock is not None else f"t={seconds:.0f} s"

    def _where(self, x: float, y: float) -> str:
        return self.clock.where(x, y) if self.clock is not None else f"x={x:.0f}, y={y:.0f}"

    def _fire_block(self, q: _Query, r: Route, t0: float) -> str:
        """Why the no-fire fastest route ``r`` (departing at ``t0`` s) is unsafe: the first piece the
        fire closes before the traveller is off it."""
        csr = self.csr
        for sg in r.segments:
            closes = self.closes[sg.slot] if sg.slot >= 0 else float(q.ex_closes[sg.extra])
            if sg.t_exit + self.margin > closes:
                mid = sg.geometry.interpolate(0.5, normalized=True)
                name = ""
                if sg.slot >= 0 and "name" in csr.attrs and csr.attrs["name"][sg.slot]:
                    name = f" ({csr.attrs['name'][sg.slot]})"
                when = "before departure" if closes <= t0 else f"at {self._when(closes)}"
                return (f"fire closes the road{name} near {self._where(mid.x, mid.y)} {when}; the fastest "
                        f"road route would leave it at {self._when(sg.t_exit)} (+{self.margin:.0f} s margin)")
        return "blocked by fire"

    def _shelter_in_place(self, time: np.ndarray) -> dict[str, Any] | None:
        """The reachable road node with the most time before fire (one fire never reaches first,
        the earliest reached of those), or None when no node is reachable; ``time``: arrival (s)."""
        csr = self.csr
        n = csr.n_nodes
        reach = np.flatnonzero(np.isfinite(time[:n]))
        if not reach.size:
            return None
        spare = self.node_fire_s[reach] - time[reach]
        never = np.isinf(self.node_fire_s[reach])
        if never.any():
            cand = reach[never]
            j = int(cand[np.argmin(time[cand])])
        else:
            j = int(reach[np.argmax(spare)])
        return {"node": csr.node_ids[j], "x": float(csr.x[j]), "y": float(csr.y[j]),
                "eta_s": float(time[j]), "fire_arrival_s": float(self.node_fire_s[j]),
                "spare_s": float(self.node_fire_s[j] - time[j])}

    def _diagnose(self, q: _Query, i: int, start: Place, shelters: Sequence[Place], t0: float,
                  time: np.ndarray, latest: float, settled: int) -> EvacuationResult:
        """Nothing is safe: say why for each shelter and find a shelter-in-place candidate."""
        s = q.start_nodes[i]
        blocked: dict[str, str] = {}
        cs = self._component_of(q, s)
        margin = f"(+{self.margin:.0f} s margin)"
        start_fire = q.start_fire_s[i]
        for gi, sh in enumerate(shelters):
            g = q.shelter_nodes[gi]
            shelter_fire = q.shelter_fire_s[gi]
            if start_fire <= t0 + self.margin:
                blocked[sh.id] = (f"the start is in the forecast fire from {self._when(start_fire)}, before "
                                  f"departure {margin}")
                continue
            if shelter_fire <= t0 + self.margin:
                blocked[sh.id] = (f"the shelter is in the forecast fire from {self._when(shelter_fire)}, before "
                                  f"the group can be there {margin}")
                continue
            if self._component_of(q, g) != cs:
                blocked[sh.id] = "no road connects the start to this shelter (separate road network)"
                continue
            t2, _, ps, pn, goal, _ = self._search(q, [s], [t0], [g], fire=False)
            if goal < 0:
                blocked[sh.id] = "not reachable from the start along the allowed directions (one-way roads)"
                continue
            r = self._build_route(q, t2, ps, pn, int(goal), start, shelters, t0, fire=False)
            # first piece of the no-fire fastest route that the fire closes before the traveller is off it
            blocked[sh.id] = self._fire_block(q, r, t0)
            if blocked[sh.id] == "blocked by fire" and r.eta_s + self.margin >= shelter_fire:
                blocked[sh.id] = (f"the forecast fire reaches the shelter at {self._when(shelter_fire)}; the "
                                  f"fastest road route would arrive at {self._when(r.eta_s)} {margin}")
        # shelter in place: the reachable node with the most time before fire
        sip = self._shelter_in_place(time)
        msg = (f"{start.id}: NO SAFE ROUTE to any of {len(shelters)} shelter(s) departing at {self._when(t0)}. " +
               "; ".join(f"{k}: {v}" for k, v in blocked.items()))
        if sip is not None:
            spare = ("no fire reaches it" if not math.isfinite(sip["spare_s"])
                     else f"{sip['spare_s'] / 60:.0f} min before fire")
            msg += f". Shelter-in-place candidate: node {sip['node']} at {self._where(sip['x'], sip['y'])} ({spare})"
        return EvacuationResult(start=start, snap=q.start_snaps[i], depart_s=t0, status="no_safe_route",
                                routes=[], latest_departure_s=latest, blocked=blocked, shelter_in_place=sip,
                                message=msg, settled=settled)
