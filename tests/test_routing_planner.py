"""Escape-route planner: snapping, closing times from a raster, slack, alternatives, latest
departure, diagnosis when nothing is safe, outputs. Hand-computed answers on a tiny map.

Map (EPSG:32756, metres, offsets from (500000, 6700000)), speed 10 m/s everywhere::

    D(0,1000) ---- E(1000,1000) ---- F(2000,1000)
    |                                 |
    A(0,0) ------- B(1000,0) -------- C(2000,0)   <- shelter at C

Fire: a patch on A-B around x=400..600 burning at 1 min, and a patch on F-C around
y=400..600 burning at 10 min.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime

import networkx as nx
import numpy as np
import pytest
import shapely

from geofire.errors import ConfigError
from geofire.grid import GeoGrid
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import Place, RoutePlanner, TravelModel

X0, Y0 = 500000.0, 6700000.0
CRS = "EPSG:32756"
REF = datetime(2019, 11, 8, 0, 0, tzinfo=UTC)
P = {"A": (0, 0), "B": (1000, 0), "C": (2000, 0), "D": (0, 1000), "E": (1000, 1000), "F": (2000, 1000)}


def _graph():
    G = nx.MultiDiGraph(crs=CRS)
    for k, (x, y) in P.items():
        G.add_node(k, x=X0 + x, y=Y0 + y)
    for a, b in ("AB", "BC", "AD", "DE", "EF", "FC"):
        for u, v in ((a, b), (b, a)):
            line = shapely.LineString([(X0 + P[u][0], Y0 + P[u][1]), (X0 + P[v][0], Y0 + P[v][1])])
            G.add_edge(u, v, geometry=line, length=line.length, name=f"road {u}{v}")
    return G


def _fire(ab_min=1.0, fc_min=10.0):
    grid = GeoGrid.from_bounds((X0 - 200, Y0 - 200, X0 + 2200, Y0 + 1200), 10.0, CRS)
    X, Y = grid.cell_centres()
    a = np.full(grid.shape, np.nan, dtype="float32")
    ab = (X >= X0 + 400) & (X <= X0 + 600) & (abs(Y - Y0) <= 50)
    fc = (abs(X - (X0 + 2000)) <= 50) & (Y >= Y0 + 400) & (Y <= Y0 + 600)
    if ab_min is not None:
        a[ab] = ab_min
    if fc_min is not None:
        a[fc] = fc_min
    return a, grid


@pytest.fixture(params=[0, 2], ids=["euclid", "alt"], autouse=True)
def _landmarks(request, monkeypatch):
    monkeypatch.setitem(globals(), "LANDMARKS", request.param)


LANDMARKS = 0


def _planner(margin=0.0, fire=True, **kw):
    csr = CSRGraph.from_networkx(_graph())
    a, grid = _fire(**kw)
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    return RoutePlanner(csr, tm, arrival_min=a if fire else None, grid=grid if fire else None,
                        safety_margin_s=margin, landmarks=LANDMARKS)


def pt(name, dx=0.0, dy=0.0, pid=None):
    return Place(pid or name, X0 + P[name][0] + dx, Y0 + P[name][1] + dy, name)


def test_snap_splits_the_edge_and_times_vertices():
    pl = _planner(fire=False)
    start = Place("s", X0 + 1250, Y0 + 7)   # on B-C, 7 m off the road
    shelter = Place("h", X0 + 2000 - 3, Y0 + 750)  # on F-C, 250 m below F
    res = pl.route(start, [shelter])
    assert res.status == "ok"
    r = res.routes[0]
    assert res.snap.distance_m == pytest.approx(7.0)
    # 750 m to C along B-C then 750 m up C-F: 1500 m at 10 m/s
    assert r.length_m == pytest.approx(1500.0)
    assert r.travel_time_s == pytest.approx(150.0)
    c = np.asarray(r.geometry.coords)
    assert np.allclose(c, [[X0 + 1250, Y0], [X0 + 2000, Y0], [X0 + 2000, Y0 + 750]])
    assert r.vertex_times_s == pytest.approx([0.0, 75.0, 150.0])
    assert math.isinf(r.min_slack_s)


def test_start_and_shelter_on_the_same_edge():
    pl = _planner(fire=False)
    res = pl.route(Place("s", X0 + 1200, Y0), [Place("h", X0 + 1700, Y0)])
    assert res.routes[0].length_m == pytest.approx(500.0)
    res = pl.route(Place("s", X0 + 1700, Y0), [Place("h", X0 + 1200, Y0)])  # backwards on the twin
    assert res.routes[0].length_m == pytest.approx(500.0)


def test_fire_forces_the_detour_with_hand_computed_slack():
    pl = _planner()
    res = pl.route(pt("A"), [pt("C", pid="C")])
    r = res.routes[0]
    # A-B closes at 60 s but would be left at 100 s: detour A-D-E-F-C, 4000 m = 400 s
    assert r.eta_s == pytest.approx(400.0)
    assert [n for n in r.nodes] == ["A", "D", "E", "F", "C"]
    # F-C closes at 600 s (10 min), left at 400 s
    assert r.min_slack_s == pytest.approx(200.0)
    # closest approach to the A-B patch: it ignites at 60 s, when the traveller is at (0, 600)
    # going north; nearest burning pixel centre (405, 45): hypot(405, 555) = 687.06 m
    assert r.min_fire_distance_m == pytest.approx(math.hypot(405, 555), abs=0.5)
    for sg in r.segments:  # never on an edge after it closes
        assert sg.t_exit <= sg.closes_at


def test_no_fire_takes_the_direct_road():
    res = _planner(fire=False).route(pt("A"), [pt("C")])
    assert res.routes[0].eta_s == pytest.approx(200.0)


def test_latest_departure_matches_forward_feasibility():
    pl = _planner()
    res = pl.route(pt("A"), [pt("C", pid="C")])
    # detour takes 400 s, F-C closes at 600 s -> leave by 200 s; direct road closed already
    assert res.latest_departure_s == pytest.approx(200.0)
    assert pl.route(pt("A"), [pt("C")], depart_s=200.0).status == "ok"
    late = pl.route(pt("A"), [pt("C")], depart_s=201.0)
    assert late.status == "no_safe_route"
    lat, nxt, idx, q = pl.latest_departures([pt("C", pid="C")])
    csr = pl.csr
    i = {n: k for k, n in enumerate(csr.node_ids)}
    assert math.isinf(lat[i["C"]]) and lat[i["C"]] > 0
    assert lat[i["F"]] == pytest.approx(600.0 - 100.0)
    assert lat[i["B"]] == pytest.approx(math.inf)  # B-C never burns
    assert lat[i["E"]] == pytest.approx(400.0)


def test_nothing_safe_names_the_blocking_road_and_a_shelter_in_place_node():
    pl = _planner(margin=250.0)
    res = pl.route(pt("A"), [pt("C", pid="C")])
    assert res.status == "no_safe_route" and res.routes == []
    assert "C" in res.blocked
    assert "road AB" in res.blocked["C"] or "road BA" in res.blocked["C"]
    assert "NO SAFE ROUTE" in res.message
    sip = res.shelter_in_place
    assert sip is not None and sip["node"] == "A" and math.isinf(sip["spare_s"])


def test_separate_network_is_reported():
    G = _graph()
    G.add_node("Z1", x=X0 + 5000, y=Y0)
    G.add_node("Z2", x=X0 + 5100, y=Y0)
    line = shapely.LineString([(X0 + 5000, Y0), (X0 + 5100, Y0)])
    G.add_edge("Z1", "Z2", geometry=line, length=100.0)
    G.add_edge("Z2", "Z1", geometry=shapely.reverse(line), length=100.0)
    pl = RoutePlanner(CSRGraph.from_networkx(G), TravelModel.for_mode("walk"))
    res = pl.route(pt("A"), [Place("far", X0 + 5050, Y0)])
    assert res.status == "no_safe_route"
    assert "separate road network" in res.blocked["far"]


def test_alternatives_are_fire_valid_and_diverse():
    pl = _planner(fire=False)
    res = pl.route(pt("A"), [pt("C")], k=2)
    assert [r.rank for r in res.routes] == [1, 2]
    assert res.routes[0].eta_s == pytest.approx(200.0)
    assert res.routes[1].eta_s == pytest.approx(400.0)
    # with fire only the detour is valid: one route, and it is valid
    pl = _planner()
    res = pl.route(pt("A"), [pt("C")], k=3)
    assert len(res.routes) >= 1
    for r in res.routes:
        for sg in r.segments:
            assert sg.t_exit + pl.margin <= sg.closes_at


def test_best_of_many_shelters_and_many_evacuees():
    pl = _planner()
    shelters = [pt("C", pid="C"), pt("E", pid="E")]
    starts = [pt("A", pid="a"), pt("B", 0, 0, pid="b"), Place("c", X0 + 2000, Y0 + 300)]
    many = pl.route_many(starts, shelters)
    for st, res in zip(starts, many, strict=True):
        one = pl.route(st, shelters)
        assert res.routes[0].eta_s == pytest.approx(one.routes[0].eta_s)
        assert res.routes[0].shelter_id == one.routes[0].shelter_id
    assert many[0].routes[0].shelter_id == "E"  # A-D-E 200 s beats the 400 s detour to C
    assert many[2].routes[0].shelter_id == "C"  # 300 m down to C


def test_replanning_with_a_newer_raster():
    pl = _planner()
    assert pl.route(pt("A"), [pt("C")]).routes[0].eta_s == pytest.approx(400.0)
    # newer forecast: the A-B patch burns only after 2 h; from x=500 at t=50 s go straight on
    a, grid = _fire(ab_min=120.0, fc_min=None)
    res = pl.replan(Place("me", X0 + 500, Y0), 50.0, [pt("C")], arrival_min=a, grid=grid)
    assert res.routes[0].eta_s == pytest.approx(50.0 + 150.0)
    assert res.routes[0].min_slack_s == pytest.approx(120 * 60 - 100.0)  # exits the patch edge at 100 s


def test_outputs_geojson_and_gpkg(tmp_path):
    from geofire.export.geojson import write_geojson
    from geofire.routing.output import (
        plot_routes,
        routes_frame,
        routing_layers,
        write_routing_gpkg,
    )

    pl = _planner()
    shelters = [pt("C", pid="C")]
    results = pl.route_many([pt("A", pid="a"), Place("b", X0 + 1500, Y0 + 5)], shelters, k=2)
    p = write_geojson(routes_frame(results, pl.csr.crs, REF), tmp_path / "routes.geojson", id_field="route_id")
    fc = json.loads(p.read_text())
    assert fc["type"] == "FeatureCollection" and "crs" not in fc
    f = fc["features"][0]
    props = [g["properties"] for g in fc["features"]]
    assert [g["id"] for g in fc["features"]] == [f"{q['start_id']}/{q['mode']}/{q['rank']}" for q in props]
    assert f["geometry"]["type"] == "LineString"
    lon, lat = f["geometry"]["coordinates"][0]
    assert 150 < lon < 155 and -31 < lat < -29  # EPSG:32756 near 153E, 29.5S
    pr = f["properties"]
    for key in ("eta", "travel_time_s", "length_m", "min_slack_s", "shelter_id", "rank", "mode", "vertex_times_s"):
        assert key in pr
    assert len(pr["vertex_times_s"]) == len(f["geometry"]["coordinates"])
    assert pr["eta"] == "2019-11-08T00:06:40Z"  # 400 s
    assert pr["vertex_times_s"][0] == 0.0 and pr["vertex_times_s"][-1] == pytest.approx(400.0)
    assert np.all(np.diff(pr["vertex_times_s"]) >= 0)
    lat_, nxt, idx, _ = pl.latest_departures(shelters)
    layers = routing_layers(pl, results, shelters, REF, trigger=(lat_, nxt, idx))
    g = write_routing_gpkg(tmp_path / "routing.gpkg", layers)
    import pyogrio

    names = [n for n, _ in pyogrio.list_layers(g)]
    assert {"routes", "shelters", "trigger_points"} <= set(names)
    tp = pyogrio.read_dataframe(g, layer="trigger_points")
    a_row = tp[tp["node"] == "A"].iloc[0]
    assert a_row["latest_departure_s"] == pytest.approx(200.0)
    assert a_row["latest_departure"] == "2019-11-08T00:03:20Z"
    png = plot_routes(tmp_path / "q.png", pl, results, shelters, arrival_min=pl.arrival_min, grid=pl.grid,
                      synthetic=True)
    assert png.stat().st_size > 1000


def test_landmarks_fixture_is_effective():
    pl = _planner()
    assert (pl.landmarks is not None) == (LANDMARKS > 0)


def test_bad_inputs():
    pl = _planner()
    with pytest.raises(ConfigError, match="shelters"):
        pl.route(pt("A"), [])
    with pytest.raises(ConfigError, match="mode"):
        TravelModel.for_mode("fly")
    with pytest.raises(ConfigError, match="speed"):
        TravelModel.for_mode("walk", {"good": 0.0})
    with pytest.raises(ConfigError, match="margin"):
        RoutePlanner(pl.csr, TravelModel.for_mode("walk"), safety_margin_s=-1)
    G = _graph()
    G.graph["crs"] = "EPSG:4326"
    from geofire.errors import CRSError

    with pytest.raises(CRSError, match="not projected"):
        CSRGraph.from_networkx(G)


def test_travel_model_uses_edge_speeds_then_the_condition_table():
    G = _graph()
    for u, v in (("A", "B"), ("B", "A")):
        G.edges[u, v, 0].update(condition="good", speed_mps=20.0, walk_speed_mps=1.0)
    for u, v in (("B", "C"), ("C", "B")):
        G.edges[u, v, 0].update(condition="poor")
    csr = CSRGraph.from_networkx(G)
    names = [f"{csr.node_ids[csr.tails[s]]}{csr.node_ids[csr.heads[s]]}" for s in range(csr.n_slots)]
    drive = dict(zip(names, TravelModel.for_mode("drive").slot_speeds(csr), strict=True))
    walk = dict(zip(names, TravelModel.for_mode("walk").slot_speeds(csr), strict=True))
    table = dict(zip(names, TravelModel.for_mode("drive", use_edge_speed=False).slot_speeds(csr), strict=True))
    assert drive["AB"] == 20.0 and drive["BC"] == 6.9 and drive["DE"] == 11.1
    assert walk["BA"] == 1.0 and walk["CB"] == 0.9 and walk["EF"] == 1.2
    assert table["AB"] == 16.7
    tt = TravelModel.for_mode("drive").travel_times(csr)
    assert tt[names.index("AB")] == pytest.approx(1000.0 / 20.0)


def test_fire_front_distance_equals_brute_force():
    from geofire.routing.fire_arrival import fire_front_distance

    rng = np.random.default_rng(5)
    grid = GeoGrid.from_bounds((X0, Y0, X0 + 3000, Y0 + 2000), 50.0, CRS)
    a = np.where(rng.random(grid.shape) < 0.02, rng.uniform(0, 100, grid.shape), np.nan).astype("float32")
    X, Y = grid.cell_centres()
    px = rng.uniform(X0 - 500, X0 + 3500, 200)
    py = rng.uniform(Y0 - 500, Y0 + 2500, 200)
    ts = rng.uniform(0, 110 * 60, 200)
    got = fire_front_distance(a, grid, px, py, ts, start_radius_m=100.0)
    for i in range(200):
        burnt = np.isfinite(a) & (a <= ts[i] / 60.0)
        want = np.min(np.hypot(X[burnt] - px[i], Y[burnt] - py[i])) if burnt.any() else np.inf
        assert got[i] == pytest.approx(want, rel=1e-12) or (np.isinf(got[i]) and np.isinf(want))
