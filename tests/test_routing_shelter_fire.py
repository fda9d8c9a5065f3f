"""A shelter or start inside the fire, decided by the planner: the last step into a shelter
closes at the fire arrival at the shelter's own position, the first step out of a start at the
fire arrival at the start's, like any road. Hand-computed answers on a tiny map, and a brute
force over every simple path on random small grids.

Map (EPSG:32756, metres, offsets from (500000, 6700000)), 10 m/s everywhere (100 s per edge)::

    D(0,1000) ---- E(1000,1000) ---- F(2000,1000)
    |                                 |
    A(0,0) ------- B(1000,0) -------- C(2000,0)

Shelters stand 150 m off the road (below B and C, snapped onto those nodes), so a fire at the
shelter never touches a road: only the shelter's own fire arrival can close it.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
import shapely

from geofire.grid import GeoGrid
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import Place, RoutePlanner, TravelModel

X0, Y0 = 500000.0, 6700000.0
CRS = "EPSG:32756"
P = {"A": (0, 0), "B": (1000, 0), "C": (2000, 0), "D": (0, 1000), "E": (1000, 1000), "F": (2000, 1000)}
OFF = 150.0  # shelters this far below their node


def _graph(nodes: dict[str, tuple[float, float]], edges: list[tuple[str, str]]) -> nx.MultiDiGraph:
    G = nx.MultiDiGraph(crs=CRS)
    for k, (x, y) in nodes.items():
        G.add_node(k, x=X0 + x, y=Y0 + y)
    for a, b in edges:
        for u, v in ((a, b), (b, a)):
            line = shapely.LineString([(X0 + nodes[u][0], Y0 + nodes[u][1]), (X0 + nodes[v][0], Y0 + nodes[v][1])])
            G.add_edge(u, v, geometry=line, length=line.length)
    return G


def _grid() -> GeoGrid:
    return GeoGrid.from_bounds((X0 - 305, Y0 - 305, X0 + 3305, Y0 + 3305), 10.0, CRS)


def _burn(a: np.ndarray, grid: GeoGrid, x: float, y: float, minutes: float) -> None:
    """Set the one pixel under map point (x, y) burning at ``minutes``."""
    r, c = grid.index(np.array([x]), np.array([y]))
    a[int(r[0]), int(c[0])] = minutes


def _planner(fires: dict[tuple[float, float], float], margin: float = 0.0, **kw) -> RoutePlanner:
    grid = _grid()
    a = np.full(grid.shape, np.nan, dtype="float32")
    for (x, y), m in fires.items():
        _burn(a, grid, X0 + x, Y0 + y, m)
    csr = CSRGraph.from_networkx(_graph(P, [tuple(e) for e in ("AB", "BC", "AD", "DE", "EF", "FC")]))
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    return RoutePlanner(csr, tm, arrival_min=a, grid=grid, safety_margin_s=margin, **kw)


def place(node: str, pid: str, dy: float = -OFF) -> Place:
    return Place(pid, X0 + P[node][0], Y0 + P[node][1] + dy, pid)


def test_a_shelter_the_fire_reaches_first_is_no_destination():
    """Shelter below C burning at 5 min; A -> C is 200 s."""
    fire = {(2000, -OFF): 5.0}
    h = place("C", "hC")
    ok = _planner(fire).route(place("A", "a", 0.0), [h])
    assert ok.status == "ok"
    assert ok.routes[0].eta_s == pytest.approx(200.0)
    assert ok.routes[0].min_slack_s == pytest.approx(100.0)  # the shelter burns 100 s after arrival
    assert ok.latest_departure_s == pytest.approx(100.0)  # 300 s - 200 s of travel
    assert [n for n in ok.routes[0].nodes] == ["A", "B", "C"]  # the deadline step is no road
    assert len(ok.routes[0].segments) == 2 and ok.routes[0].length_m == pytest.approx(2000.0)
    pl = _planner(fire)
    assert pl.route(place("A", "a", 0.0), [h], depart_s=99.0).status == "ok"
    late = pl.route(place("A", "a", 0.0), [h], depart_s=100.0)  # there when the fire is
    assert late.status == "no_safe_route"
    assert "the forecast fire reaches the shelter at t=300 s" in late.blocked["hC"]
    # with a 2-minute margin the group (there at 200 s + 120 s) comes too late
    res = _planner(fire, margin=120.0).route(place("A", "a", 0.0), [h])
    assert res.status == "no_safe_route" and res.latest_departure_s == pytest.approx(-20.0)


def test_a_shelter_at_the_fire_source_is_never_safe():
    """The fire starts at the only shelter (0 min): nobody is sent there, and the diagnosis says why."""
    pl = _planner({(2000, -OFF): 0.0})
    res = pl.route_many([place("A", "a", 0.0), place("E", "e", 0.0), place("C", "c", 0.0)], [place("C", "hC")])
    for r, latest in zip(res, (-200.0, -200.0, 0.0), strict=True):
        assert r.status == "no_safe_route" and not r.routes
        assert r.blocked["hC"].startswith("the shelter is in the forecast fire from t=0 s")
        assert r.latest_departure_s == pytest.approx(latest)  # there before the reference time


def test_fire_rated_refuges_may_burn():
    res = _planner({(2000, -OFF): 0.0}, shelters_may_burn=True).route(place("A", "a", 0.0), [place("C", "hC")])
    assert res.status == "ok" and math.isinf(res.routes[0].min_slack_s)


def test_the_nearer_burning_shelter_gives_way_to_a_safe_one():
    """Below B (100 s away) burns at 1 min, below C (200 s away) never: go to C."""
    shelters = [place("B", "hB"), place("C", "hC")]
    pl = _planner({(1000, -OFF): 1.0})
    res = pl.route(place("A", "a", 0.0), shelters)
    assert res.routes[0].shelter_id == "hC" and res.routes[0].eta_s == pytest.approx(200.0)
    assert math.isinf(res.routes[0].min_slack_s)
    # before the fire there, B is the nearest one: shelter B is open until 60 s; from B itself
    early = _planner({(1000, -OFF): 3.0}).route(place("A", "a", 0.0), shelters)
    assert early.routes[0].shelter_id == "hB" and early.routes[0].min_slack_s == pytest.approx(80.0)
    lat, _, idx, _ = pl.latest_departures(shelters)
    i = {n: k for k, n in enumerate(pl.csr.node_ids)}
    assert math.isinf(lat[i["A"]]) and shelters[idx[i["A"]]].id == "hC"


def test_a_start_in_the_fire_is_trapped():
    """A group standing where the fire is at departure cannot leave, even 150 m off the road."""
    pl = _planner({(0, -OFF): 1.0}, margin=60.0)
    res = pl.route(place("A", "a"), [place("C", "hC")])
    assert res.status == "no_safe_route"
    assert res.blocked["hC"].startswith("the start is in the forecast fire from t=60 s")
    assert res.latest_departure_s == pytest.approx(0.0)  # 60 s fire - 60 s margin
    assert pl.route(place("A", "a"), [place("C", "hC")], depart_s=-1.0).status == "ok"


def test_standing_at_a_shelter_that_burns_later():
    """Start and shelter at the same place below C, burning at 5 min: ok, nothing to drive, 300 s slack."""
    pl = _planner({(2000, -OFF): 5.0})
    res = pl.route(place("C", "s"), [place("C", "hC")])
    assert res.status == "ok" and res.routes[0].travel_time_s == 0.0
    assert res.routes[0].min_slack_s == pytest.approx(300.0)
    assert res.latest_departure_s == pytest.approx(300.0)
    assert pl.route(place("C", "s"), [place("C", "hC")], depart_s=300.0).status == "no_safe_route"


def _brute(G: nx.DiGraph, start: str, t0: float, shelters: list[tuple[str, float]], margin: float
           ) -> tuple[float, float]:
    """(earliest safe arrival at any shelter, latest safe departure) over every simple path."""
    best, latest = math.inf, -math.inf
    for node, deadline in shelters:
        paths = [[start]] if node == start else nx.all_simple_paths(G, start, node)
        for path in paths:
            t, lim = 0.0, math.inf  # time since departure; latest departure along the path
            for u, v in zip(path, path[1:], strict=False):
                d = G.edges[u, v]
                t += d["tt"]
                lim = min(lim, d["closes"] - margin - t)
            lim = min(lim, deadline - margin - t)
            latest = max(latest, lim)
            if t0 <= lim:
                best = min(best, t0 + t)
    return best, latest


@pytest.mark.parametrize("seed", range(40))
def test_brute_force_on_random_grids(seed):
    """A 4 x 4 grid (1 km edges), random travel times per direction, random fire on the edges'
    middles and at shelters 150 m off three border nodes: the planner's earliest arrival and
    latest departure equal the best over every simple path."""
    rng = np.random.default_rng(seed)
    nodes = {f"{i}{j}": (1000.0 * i, 1000.0 * j) for i in range(4) for j in range(4)}
    edges = [(f"{i}{j}", f"{i + 1}{j}") for i in range(3) for j in range(4)]
    edges += [(f"{i}{j}", f"{i}{j + 1}") for i in range(4) for j in range(3)]
    grid = _grid()
    a = np.full(grid.shape, np.nan, dtype="float32")
    X, Y = grid.cell_centres()
    edge_fire = {}
    for u, v in edges:
        m = float(rng.uniform(0, 12)) if rng.random() < 0.5 else math.nan
        edge_fire[frozenset((u, v))] = m * 60.0 if math.isfinite(m) else math.inf
        mx, my = X0 + (nodes[u][0] + nodes[v][0]) / 2, Y0 + (nodes[u][1] + nodes[v][1]) / 2
        a[(abs(X - mx) <= 40) & (abs(Y - my) <= 40)] = m
    border = [("00", -1, -1), ("20", 0, -1), ("33", 1, 1), ("30", 1, -1), ("03", -1, 1), ("13", 0, 1)]
    chosen = [border[k] for k in rng.choice(len(border), 3, replace=False)]
    shelters, truth = [], []
    for k, (node, dx, dy) in enumerate(chosen):
        x, y = nodes[node][0] + dx * OFF, nodes[node][1] + dy * OFF
        m = float(rng.uniform(0, 10)) if rng.random() < 0.8 else math.nan
        if math.isfinite(m):
            _burn(a, grid, X0 + x, Y0 + y, m)
        shelters.append(Place(f"h{k}", X0 + x, Y0 + y))
        truth.append((node, m * 60.0 if math.isfinite(m) else math.inf))
    G = _graph(nodes, edges)
    csr = CSRGraph.from_networkx(G)
    tt = rng.uniform(50.0, 150.0, csr.n_slots)
    margin = float(rng.choice([0.0, 30.0]))
    pl = RoutePlanner(csr, TravelModel("drive"), arrival_min=a, grid=grid, safety_margin_s=margin,
                      travel_time_s=tt)
    D = nx.DiGraph()
    for s in range(csr.n_slots):
        u, v = csr.node_ids[csr.tails[s]], csr.node_ids[csr.heads[s]]
        closes = edge_fire[frozenset((u, v))]
        assert pl.closes[s] == pytest.approx(closes)  # the raster closes exactly the edge it marks
        D.add_edge(u, v, tt=float(tt[s]), closes=closes)
    start_node = str(rng.choice(sorted(nodes)))
    t0 = float(rng.choice([0.0, 120.0]))
    res = pl.route(Place("s", X0 + nodes[start_node][0], Y0 + nodes[start_node][1]), shelters, depart_s=t0)
    eta, latest = _brute(D, start_node, t0, truth, margin)
    if math.isfinite(eta):
        assert res.status == "ok"
        assert res.routes[0].eta_s == pytest.approx(eta)
        r = res.routes[0]
        deadline = dict(zip([s.id for s in shelters], [t for _, t in truth], strict=True))[r.shelter_id]
        assert r.eta_s + margin <= deadline + 1e-9
    else:
        assert res.status == "no_safe_route"
    assert res.latest_departure_s == pytest.approx(latest)
