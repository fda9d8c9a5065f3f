"""Snapping that respects reachability: starts and shelters snap onto edges joined to the road
network (the strongly connected components of the mode's view), and the walk/drive check on
every real OSM extract bundled with the tests.

Synthetic map (EPSG:32631, metres), a two-way 4 x 3 grid with 100 m blocks, plus::

    island:  (150, 260) <-> (250, 260)       a 2-node two-way road 60 m above the grid
    dead end: (300, 0) --> (300, -150)       a one-way road into a node nothing leaves

A shelter 10 m below the island and a start 10 m beside the dead end: their nearest edges are
the island and the dead end, from which no route reaches the other.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import networkx as nx
import numpy as np
import pytest
import shapely
from graph_builders import graph_from_lines
from shapely.geometry import LineString

from geofire.errors import InputDataError
from geofire.roads.vector import graph_from_vectors
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import Place, RoutePlanner, Snap, TravelModel

X0, Y0 = 500000.0, 4700000.0
DATA = Path(__file__).parent / "data"
#: every real OSM extract bundled with the tests
OSM_EXTRACTS = sorted(p for p in DATA.rglob("*") if p.name.endswith((".osm.pbf", ".osm", ".osm.gz", ".osm.bz2")))


def _line(*pts: tuple[float, float]) -> LineString:
    return LineString([(X0 + x, Y0 + y) for x, y in pts])


def _grid_lines() -> list[LineString]:
    out = []
    for j in range(3):
        for i in range(3):
            out.append(_line((100 * i, 100 * j), (100 * (i + 1), 100 * j)))
    for i in range(4):
        for j in range(2):
            out.append(_line((100 * i, 100 * j), (100 * i, 100 * (j + 1))))
    return out


def _map() -> nx.MultiDiGraph:
    G = graph_from_lines([*_grid_lines(), _line((150, 260), (250, 260))], two_way=True)
    one_way = graph_from_lines([_line((300, 0), (300, -150))])
    index = {(d["x"], d["y"]): n for n, d in G.nodes(data=True)}
    for u, v, d in one_way.edges(data=True):
        a = one_way.nodes[u]
        b = one_way.nodes[v]
        ua = index[(a["x"], a["y"])]
        vb = len(G)
        G.add_node(vb, x=b["x"], y=b["y"])
        G.add_edge(ua, vb, **d)
    return G


def _planner(G: nx.MultiDiGraph | None = None) -> RoutePlanner:
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    return RoutePlanner(CSRGraph.from_networkx(_map() if G is None else G), tm)


START = Place("s", X0 + 310, Y0 - 100, "by the dead end")
SHELTER = Place("h", X0 + 200, Y0 + 250, "below the island")


def test_components_of_the_view():
    pl = _planner()
    label, size = pl.strong_components()
    assert sorted(size.tolist(), reverse=True)[:2] == [12, 2]
    assert int((size == 1).sum()) == 1  # the dead-end node


def test_reachable_snap_moves_off_island_and_dead_end():
    pl = _planner()
    plain_h, plain_s = pl.snap(SHELTER.x, SHELTER.y), pl.snap(START.x, START.y)
    h, s = pl.snap_reachable(SHELTER.x, SHELTER.y), pl.snap_reachable(START.x, START.y)
    # plain: the island (10 m) and the one-way dead end (10 m)
    assert plain_h.distance_m == pytest.approx(10.0) and plain_s.distance_m == pytest.approx(10.0)
    assert not plain_h.moved and plain_h.component_nodes == 0  # snap() records nothing more
    # reachable: the top row of the grid (50 m) and the grid corner (300, 0): hypot(10, 100)
    assert h.slot != plain_h.slot and h.moved and not h.small_component
    assert h.distance_m == pytest.approx(50.0) and h.nearest_m == pytest.approx(10.0)
    assert (h.x - X0, h.y - Y0) == pytest.approx((200.0, 200.0))
    assert s.slot != plain_s.slot and s.moved and s.node >= 0
    assert s.distance_m == pytest.approx(math.hypot(10, 100)) and s.nearest_m == pytest.approx(10.0)
    assert h.component_nodes == s.component_nodes == 12
    assert h.reachable_m == pytest.approx(h.distance_m)


def test_reachable_snap_routes_and_plain_nearest_edge_does_not():
    pl = _planner()
    res = pl.route(START, [SHELTER])
    assert res.status == "ok", res.message
    assert res.snap.moved
    # from the corner (300, 0) to (200, 200) on the grid: 300 m
    assert res.routes[0].length_m == pytest.approx(300.0)
    # the old rule (plain nearest edge for the query): stuck on the dead end
    old = _planner()
    old.snap_reachable = old.snap  # type: ignore[method-assign]
    res_old = old.route(START, [SHELTER])
    assert res_old.status == "no_safe_route"
    assert res_old.snap.slot != res.snap.slot


def test_points_on_the_main_network_snap_as_before():
    pl = _planner()
    rng = np.random.default_rng(3)
    for x, y in rng.uniform([-20, -20], [280, 220], size=(60, 2)):
        a, b = pl.snap(X0 + x, Y0 + y), pl.snap_reachable(X0 + x, Y0 + y)
        if a.component_nodes == 0 and not b.moved:
            assert (a.slot, a.x, a.y, a.distance_m, a.frac, a.node) == (b.slot, b.x, b.y, b.distance_m, b.frac, b.node)
            assert b.nearest_m == b.distance_m


def test_too_far_keeps_the_nearest_and_says_so():
    G = graph_from_lines([*_grid_lines(), _line((150, 900), (250, 900))], two_way=True)
    pl = _planner(G)
    sn = pl.snap_reachable(X0 + 200, Y0 + 905)
    # the grid is 705 m away: more than max(2 * 5, 5 + 200) m
    assert not sn.moved and sn.small_component
    assert sn.distance_m == pytest.approx(5.0) and sn.reachable_m == pytest.approx(705.0)
    assert sn.component_nodes == 2
    pl.snap_detour_m = 800.0
    assert pl.snap_reachable(X0 + 200, Y0 + 905).moved


def test_big_enough_components_and_a_small_main_one_are_kept():
    pl = _planner()
    pl.min_component_nodes = 2  # the island is big enough now
    sn = pl.snap_reachable(SHELTER.x, SHELTER.y)
    assert not sn.moved and sn.component_nodes == 2 and sn.distance_m == pytest.approx(10.0)
    # a graph whose largest component is smaller than min_component_nodes: still the main one
    G = graph_from_lines([_line((0, 0), (100, 0)), _line((100, 0), (200, 0))], two_way=True)
    small = _planner(G)
    sn = small.snap_reachable(X0 + 50, Y0 + 5)
    assert not sn.moved and not sn.small_component and sn.component_nodes == 3


def _check(planner: RoutePlanner, places: list[Place], max_m: float = 2000.0) -> list[tuple[str, str]]:
    from geofire.stages.routing_steps import _check_snaps

    warnings: list[tuple[str, str]] = []
    ctx: Any = SimpleNamespace(config=SimpleNamespace(snap_warning_m=200.0),
                               warn=lambda msg, kind: warnings.append((kind, msg)))
    planner.clock = SimpleNamespace(where=lambda x, y: f"lon/lat of {x - X0:.0f},{y - Y0:.0f}")  # type: ignore[assignment]
    _check_snaps(ctx, planner, places, max_m)
    return warnings


def test_check_snaps_warns_for_moved_and_small_component_points():
    pl = _planner()
    w = _check(pl, [START, SHELTER, Place("ok", X0 + 100, Y0 + 3)])
    assert [k for k, _ in w] == ["snap", "snap"]
    assert "'s'" in w[0][1] and "lon/lat of 310,-100" in w[0][1] and "100 m away" in w[0][1] and "10 m" in w[0][1]
    assert "'h'" in w[1][1] and "50 m away" in w[1][1]
    G = graph_from_lines([*_grid_lines(), _line((150, 900), (250, 900))], two_way=True)
    w = _check(_planner(G), [Place("far", X0 + 200, Y0 + 905)])
    assert len(w) == 1 and "small piece" in w[0][1] and "705 m" in w[0][1] and "2 node" in w[0][1]
    with pytest.raises(InputDataError, match="far"):
        _check(_planner(G), [Place("far", X0 + 200, Y0 + 905)], max_m=1.0)


# ---- real OSM extracts ---------------------------------------------------------------------
def _walk_oracle(G: nx.MultiDiGraph) -> nx.Graph:
    """The walkable edges as an undirected graph, the shortest parallel edge's length."""
    H = nx.Graph()
    for u, v, d in G.edges(data=True):
        if d.get("access_walk", True) and (not H.has_edge(u, v) or d["length"] < H.edges[u, v]["length"]):
            H.add_edge(u, v, length=d["length"])
    return H


def random_points(G: nx.MultiDiGraph, n: int, seed: int, offset_m: float = 40.0) -> list[tuple[float, float]]:
    """Points near the roads: a random place along a random edge, moved up to ``offset_m`` metres
    in x and y."""
    rng = np.random.default_rng(seed)
    edges = list(G.edges(data=True))
    out = []
    for k in rng.choice(len(edges), n):
        u, v, d = edges[int(k)]
        g = d.get("geometry") or shapely.LineString([(G.nodes[u]["x"], G.nodes[u]["y"]),
                                                      (G.nodes[v]["x"], G.nodes[v]["y"])])
        p = g.interpolate(float(rng.uniform()), normalized=True)
        dx, dy = rng.uniform(-offset_m, offset_m, 2)
        out.append((p.x + dx, p.y + dy))
    return out


def _ends(pl: RoutePlanner, sn: Snap) -> dict[Any, float]:
    """Graph node -> distance (m) along the snapped edge from the snapped point to it."""
    csr = pl.csr
    if sn.node >= 0:
        return {csr.node_ids[sn.node]: 0.0}
    L = pl._geom(sn.slot).length
    a, b = int(csr.tails[sn.slot]), int(csr.heads[sn.slot])
    return {csr.node_ids[a]: sn.frac * L, csr.node_ids[b]: (1 - sn.frac) * L}


def walk_check(G: nx.MultiDiGraph, pairs: int, seed: int) -> dict[str, Any]:
    """Walk routes between random points vs networkx on the undirected walkable graph.

    Returns the number of pairs, of routed ones, of pairs where the oracle disagrees on
    reachability, the largest relative length error, how many points changed snap edge and
    how many stayed in a small component.
    """
    H = _walk_oracle(G)
    pl = RoutePlanner(CSRGraph.from_networkx(G, mode="walk"), TravelModel.for_mode("walk", use_edge_speed=False))
    pts = random_points(G, 2 * pairs, seed)
    worst, routed, disagree, moved, small = 0.0, 0, 0, 0, 0
    for k in range(pairs):
        a, b = Place(f"s{k}", *pts[2 * k]), Place(f"g{k}", *pts[2 * k + 1])
        sa, sb = pl.snap_reachable(a.x, a.y), pl.snap_reachable(b.x, b.y)
        moved += int(sa.moved) + int(sb.moved)
        small += int(sa.small_component) + int(sb.small_component)
        ea, eb = _ends(pl, sa), _ends(pl, sb)
        ref = math.inf
        for u, du in ea.items():
            dist = nx.single_source_dijkstra_path_length(H, u, weight="length") if u in H else {u: 0.0}
            for w, dw in eb.items():
                if w in dist:
                    ref = min(ref, du + dist[w] + dw)
        base = pl._base(sa.slot)
        if base == pl._base(sb.slot) and sa.node < 0 and sb.node < 0:  # on one road piece: direct
            pos = [sn.frac if sn.slot == base else 1.0 - sn.frac for sn in (sa, sb)]
            ref = min(ref, abs(pos[0] - pos[1]) * pl._geom(base).length)
        res = pl.route(a, [b], k=1)
        if res.status == "ok":
            routed += 1
            got = res.routes[0].length_m
            if math.isfinite(ref):
                worst = max(worst, abs(got - ref) / max(ref, 1.0))
            else:
                disagree += 1
        elif math.isfinite(ref):
            disagree += 1
    return {"pairs": pairs, "routed": routed, "disagree": disagree, "worst_rel": worst, "moved": moved,
            "small_component": small, "points": 2 * pairs}


def drive_check(G: nx.MultiDiGraph, pairs: int, seed: int) -> dict[str, Any]:
    """Drive routes between random points: every piece on an edge open to cars; how many
    pairs route with the reachable snap and with the plain nearest edge, how many points moved."""
    csr = CSRGraph.from_networkx(G, mode="drive")
    pl = RoutePlanner(csr, TravelModel.for_mode("drive"))
    old = RoutePlanner(csr, TravelModel.for_mode("drive"))
    old.snap_reachable = old.snap  # type: ignore[method-assign]
    pts = random_points(G, 2 * pairs, seed + 1)
    routed = routed_old = moved = small = closed = 0
    for k in range(pairs):
        a, b = Place(f"s{k}", *pts[2 * k]), Place(f"g{k}", *pts[2 * k + 1])
        snaps = [pl.snap_reachable(p.x, p.y) for p in (a, b)]
        moved += sum(sn.moved for sn in snaps)
        small += sum(sn.small_component for sn in snaps)
        res = pl.route(a, [b])
        routed_old += old.route(a, [b]).status == "ok"
        if res.status != "ok":
            continue
        routed += 1
        for sg in res.routes[0].segments:
            u, v, key = csr.edges[int(csr.edge_index[sg.slot if sg.slot >= 0 else sg.base])]
            closed += not G.edges[u, v, key].get("access_drive", True)
    return {"pairs": pairs, "routed": routed, "routed_plain": routed_old, "closed_edges_used": closed,
            "moved": moved, "small_component": small, "points": 2 * pairs}


@pytest.fixture(scope="module", params=[p.name for p in OSM_EXTRACTS])
def osm_graph(request):
    return graph_from_vectors(next(p for p in OSM_EXTRACTS if p.name == request.param))


def test_osm_extracts_present():
    assert OSM_EXTRACTS, "no OSM extract in tests/data"


def test_walk_routes_from_random_points_equal_undirected_oracle(osm_graph):
    r = walk_check(osm_graph, 50, seed=5)
    assert r["disagree"] == 0, r
    assert r["routed"] >= 40, r
    assert r["worst_rel"] <= 5e-3, r


def test_drive_routes_from_random_points_stay_on_car_roads(osm_graph):
    r = drive_check(osm_graph, 50, seed=5)
    assert r["closed_edges_used"] == 0, r
    assert r["routed"] >= r["routed_plain"], r
