"""Node-to-node searches on a :class:`CSRGraph` (thin wrappers over the compiled kernels).

For points in the middle of edges, shelters, alternatives and diagnostics use
:class:`geofire.routing.evacuation.RoutePlanner`; these functions are the plain
graph-theoretic core (and what the benchmarks time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from geofire.errors import InputDataError
from geofire.routing.csr import CSRGraph

__all__ = ["PathResult", "earliest_arrival", "latest_departure_times", "one_to_all", "shortest_path"]

_EMPTY_I = np.empty(0, dtype=np.int64)
_EMPTY_F = np.empty(0, dtype=np.float64)


@dataclass
class PathResult:
    """``time`` at the goal (``inf`` = unreachable), the node positions and slots of the path,
    and how many nodes the search settled."""

    time: float
    nodes: list[int]
    slots: list[int]
    settled: int
    goal: int

    @property
    def reachable(self) -> bool:
        return math.isfinite(self.time)


def _alt(landmarks: Any, goals: np.ndarray, use: bool) -> tuple[np.ndarray, ...]:
    if landmarks is None or not use or landmarks.nodes.size == 0:
        z = np.zeros((0, 0))
        return z, z, _EMPTY_I, _EMPTY_F
    return landmarks.d_from, landmarks.d_to, goals.astype(np.int64), np.zeros(goals.size)


def _h_scale(csr: CSRGraph, tt: np.ndarray) -> float:
    """chord_ratio / top speed for these travel times (cached per travel-time array: it is an
    O(m) scan, too slow to repeat on every query of a big graph)."""
    cached = getattr(csr, "_hs_cache", None)
    if cached is not None and cached[0] is tt:
        return cached[1]
    pos = tt > 0
    if not pos.all() or tt.size == 0:
        hs = 0.0  # a zero-time edge: no useful lower bound from distance
    else:
        hs = csr.chord_ratio / float(np.max(csr.length_m / tt))
    csr._hs_cache = (tt, hs)  # type: ignore[attr-defined]
    return hs


def earliest_arrival(csr: CSRGraph, tt: np.ndarray, source: int, goals: Any, *, depart_s: float = 0.0,
                     closes: np.ndarray | None = None, margin: float = 0.0, heuristic: bool = True,
                     landmarks: Any = None) -> PathResult:
    """Earliest arrival from node position ``source`` at any of ``goals`` (positions), leaving at
    ``depart_s``, using slot ``s`` only if ``t_exit + margin <= closes[s]``.

    An unreachable goal is detected in O(1) when it lies in another weakly connected component;
    a goal sealed off by fire by a bounded backward search over the edges that could ever be
    used (it explores only the sealed region); otherwise by the one forward search, which
    settles only what can be reached (never the graph twice).
    ``landmarks``: :class:`geofire.routing.landmarks.Landmarks` built for these ``tt`` (ALT bound)."""
    from geofire.routing.kernels import reset_ws, td_search_ws

    goals = np.atleast_1d(np.asarray(goals, dtype=np.int64))
    if not np.any(csr.component[goals] == csr.component[source]):
        return PathResult(math.inf, [], [], 0, -1)
    tt = np.ascontiguousarray(tt, dtype=np.float64)
    cl = _EMPTY_F if closes is None else np.ascontiguousarray(closes, dtype=np.float64)
    ws = _workspace(csr)
    t_last = math.inf
    if closes is not None:
        # a goal sealed off by fire: proved by a small backward search, not by settling
        # everything the traveller can reach
        from geofire.routing.kernels import reverse_sealed

        rptr, rtails, rslot = csr.reverse()
        if reverse_sealed(rptr, rtails, rslot, tt, cl, float(margin), float(depart_s), goals, int(source),
                          max(1000, csr.n_nodes // 50), ws.mark, ws.stack):
            return PathResult(math.inf, [], [], 0, -1)
        # the last useful arrival time: a route must leave its last edge (into a goal) before
        # that edge closes (minus the margin); beyond it the search can stop
        into = np.concatenate([rslot[rptr[g]:rptr[g + 1]] for g in goals])
        if into.size:
            t_last = float(np.max(cl[into])) - float(margin)
        if int(source) in set(goals.tolist()):
            t_last = math.inf
    ws.is_goal[goals] = True
    if heuristic and goals.size <= 64:
        gx, gy, hs = csr.x[goals], csr.y[goals], _h_scale(csr, tt)
    else:
        gx = gy = _EMPTY_F
        hs = 0.0
    try:
        if landmarks is None or not heuristic:
            from geofire.routing.kernels import plain_search_ws

            goal, settled, nt = plain_search_ws(
                csr.indptr, csr.heads, tt, cl, csr.x, csr.y, int(source), float(depart_s), ws.is_goal, gx, gy,
                hs, float(margin), t_last, ws.time, ws.pslot, ws.done, ws.touched, ws.hk, ws.hv)
        else:
            goal, settled, nt = td_search_ws(  # type: ignore[call-arg]
                csr.indptr, csr.heads, tt, cl, _EMPTY_F, csr.x, csr.y, 0, _EMPTY_I, _EMPTY_I, _EMPTY_F, _EMPTY_F,
                _EMPTY_F, np.array([source], dtype=np.int64), np.array([float(depart_s)]), ws.is_goal, gx, gy, hs,
                float(margin), t_last, True, *_alt(landmarks, goals, heuristic),
                ws.time, ws.time, ws.pslot, ws.pnode, ws.done, ws.touched, ws.hk, ws.hv)
        if goal < 0:
            return PathResult(math.inf, [], [], int(settled), -1)
        nodes = [int(goal)]
        slots: list[int] = []
        v = int(goal)
        while ws.pslot[v] != -1:
            ps = int(ws.pslot[v])
            slots.append(ps)
            v = int(csr.tails[ps])
            nodes.append(v)
        return PathResult(float(ws.time[goal]), nodes[::-1], slots[::-1], int(settled), int(goal))
    finally:
        ws.is_goal[goals] = False
        if "nt" in locals():
            reset_ws(ws.time, ws.time, ws.pslot, ws.pnode, ws.done, ws.touched, nt)


class _Workspace:
    """Per-graph work arrays reused by every query (reset in O(touched nodes))."""

    def __init__(self, n: int, m: int) -> None:
        self.time = np.full(n, np.inf)
        self.pslot = np.full(n, -1, dtype=np.int64)
        self.pnode = np.full(n, -1, dtype=np.int64)
        self.done = np.zeros(n, dtype=np.bool_)
        self.touched = np.empty(n, dtype=np.int64)
        self.is_goal = np.zeros(n, dtype=np.bool_)
        self.mark = np.zeros(n, dtype=np.bool_)
        self.stack = np.empty(n, dtype=np.int64)
        self.hk = np.empty(m + 2, dtype=np.float64)
        self.hv = np.empty(m + 2, dtype=np.int64)


def _workspace(csr: CSRGraph) -> _Workspace:
    ws = getattr(csr, "_ws", None)
    if ws is None:
        ws = _Workspace(csr.n_nodes, csr.n_slots)
        csr._ws = ws  # type: ignore[attr-defined]
    return ws


def shortest_path(csr: CSRGraph, source: int, target: int, *, weight: np.ndarray | None = None,
                  heuristic: bool = True, landmarks: Any = None) -> PathResult:
    """Static shortest path (no fire); ``weight`` defaults to ``length_m``."""
    w = csr.length_m if weight is None else weight
    return earliest_arrival(csr, w, source, [target], heuristic=heuristic, landmarks=landmarks)


def one_to_all(csr: CSRGraph, source: int, *, weight: np.ndarray | None = None, depart_s: float = 0.0,
               closes: np.ndarray | None = None, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Cost (or earliest arrival) from one node to every node: a full Dijkstra search.

    Exact like :func:`earliest_arrival` (the same cost at every node, to rounding where two
    paths tie); its own kernel, :func:`geofire.routing.kernels.dijkstra_all`, with an indexed
    heap suited to settling the whole graph.

    Parameters
    ----------
    csr : CSRGraph
        The graph.
    source : int
        Node position to start from.
    weight : numpy.ndarray, optional
        (m,) non-negative cost per slot (travel times, for a time-dependent search with
        ``closes``); default ``csr.length_m``.
    depart_s : float, optional
        Cost (time) at the source.
    closes : numpy.ndarray, optional
        (m,) time each slot closes; a slot is used only if ``t_exit + margin <= closes[s]``.
        None: no fire.
    margin : float, optional
        Safety margin before a slot closes, in the units of ``weight``.

    Returns
    -------
    cost : numpy.ndarray
        (n,) float64 cost at each node, ``inf`` where it cannot be reached.
    pred_slot : numpy.ndarray
        (n,) int64 slot by which each node is reached on a cheapest path (its tail is
        ``csr.tails[slot]``), ``-1`` at the source and at unreached nodes.

    Raises
    ------
    InputDataError
        If ``source`` is not a node, or ``weight`` / ``closes`` do not have one value per
        slot, or ``weight`` has a negative or missing value.
    """
    from geofire.routing.kernels import dijkstra_all

    n, m = csr.n_nodes, csr.n_slots
    if not 0 <= int(source) < n:
        raise InputDataError(f"source node {source} is not a node of the graph (0..{n - 1})")
    w = csr.length_m if weight is None else np.ascontiguousarray(weight, dtype=np.float64)
    if w.shape != (m,):
        raise InputDataError(f"weight has shape {w.shape}; the graph has {m} slots")
    if weight is not None and not (w >= 0).all():
        raise InputDataError("weight has negative or missing (NaN) values; Dijkstra needs costs >= 0")
    cl = _EMPTY_F if closes is None else np.ascontiguousarray(closes, dtype=np.float64)
    if closes is not None and cl.shape != (m,):
        raise InputDataError(f"closes has shape {cl.shape}; the graph has {m} slots")
    return dijkstra_all(csr.indptr, csr.heads, w, cl, int(source), float(depart_s), float(margin))


def latest_departure_times(csr: CSRGraph, tt: np.ndarray, targets: Any, *, closes: np.ndarray | None = None,
                           margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Latest time to be at each node and still reach a target safely (``-inf`` = never,
    ``inf`` = no fire on the way); returns ``(latest, next_node)``."""
    from geofire.routing.kernels import latest_departure

    rptr, rtails, rslot = csr.reverse()
    cl = np.full(csr.n_slots, np.inf) if closes is None else np.ascontiguousarray(closes, dtype=np.float64)
    lat, _, nnode, _ = latest_departure(rptr, rtails, rslot, np.ascontiguousarray(tt, dtype=np.float64), cl, 0,
                                        _EMPTY_I, _EMPTY_I, _EMPTY_F, _EMPTY_F,
                                        np.unique(np.atleast_1d(np.asarray(targets, dtype=np.int64))), float(margin))
    return lat, nnode
