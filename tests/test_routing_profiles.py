"""Travel-mode profiles: per-edge access (drive / walk / bicycle) and the mode-aware CSR view."""

from __future__ import annotations

import gzip
import json
import logging
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from graph_builders import write_osm_xml

from geofire.errors import ConfigError, InputDataError
from geofire.roads.vector import CEMS_ROAD_CLASSES, graph_from_vectors, mode_access
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import Place, RoutePlanner, TravelModel
from geofire.routing.search import shortest_path

DATA = Path(__file__).parent / "data"
#: every real OSM extract bundled with the tests
OSM_EXTRACTS = sorted(p for p in DATA.rglob("*") if p.name.endswith((".osm.pbf", ".osm", ".osm.gz")))
EMS_FILES = sorted(DATA.rglob("*transportationL*"))


@pytest.fixture(scope="module", params=[p.name for p in OSM_EXTRACTS])
def osm_graph(request):
    return graph_from_vectors(next(p for p in OSM_EXTRACTS if p.name == request.param))


def _undirected_walk_oracle(G: nx.MultiDiGraph) -> nx.Graph:
    """The walkable edges as an undirected graph, the shortest parallel edge's length."""
    H = nx.Graph()
    for u, v, d in G.edges(data=True):
        if not d["access_walk"]:
            continue
        if not H.has_edge(u, v) or d["length"] < H.edges[u, v]["length"]:
            H.add_edge(u, v, length=d["length"])
    return H


def _pairs(H: nx.Graph, n: int, seed: int) -> list[tuple[int, int]]:
    comp = max(nx.connected_components(H), key=len)
    nodes = sorted(comp)
    rng = np.random.default_rng(seed)
    return [tuple(int(nodes[i]) for i in rng.choice(len(nodes), 2, replace=False)) for _ in range(n)]


def test_osm_extracts_present():
    assert OSM_EXTRACTS, "no OSM extract in tests/data"


def test_walk_routes_equal_undirected_oracle(osm_graph):
    G = osm_graph
    H = _undirected_walk_oracle(G)
    csr = CSRGraph.from_networkx(G, mode="walk")
    planner = RoutePlanner(csr, TravelModel.for_mode("walk"))
    for k, (a, b) in enumerate(_pairs(H, 50, seed=11)):
        ref = nx.shortest_path_length(H, a, b, weight="length")
        start = Place(f"s{k}", G.nodes[a]["x"], G.nodes[a]["y"])
        goal = Place(f"g{k}", G.nodes[b]["x"], G.nodes[b]["y"])
        res = planner.route(start, [goal])
        assert res.status == "ok", (a, b, res.message)
        # all walk speeds are equal here: the fastest walk is the shortest
        assert res.routes[0].length_m == pytest.approx(ref, rel=5e-3, abs=0.5), (a, b)
        # the kernel on the same view: exact
        sp = shortest_path(csr, csr.node_index[a], csr.node_index[b])
        assert sp.time == pytest.approx(ref, rel=1e-9, abs=1e-6)


def test_drive_routes_never_use_edges_closed_to_cars(osm_graph):
    G = osm_graph
    csr = CSRGraph.from_networkx(G, mode="drive")
    closed = [d for *_, d in G.edges(data=True) if not d["access_drive"]]
    assert closed, "the extract has ways closed to cars"
    # the drive view holds only car edges, in their car direction
    for s in range(csr.n_slots):
        u, v, k = csr.edges[int(csr.edge_index[s])]
        assert G.edges[u, v, k]["access_drive"]
        assert (csr.node_ids[int(csr.tails[s])], csr.node_ids[int(csr.heads[s])]) == (u, v)
    assert csr.n_slots == G.number_of_edges() - len(closed)
    planner = RoutePlanner(csr, TravelModel.for_mode("drive"))
    Hd = nx.Graph((u, v) for u, v, d in G.edges(data=True) if d["access_drive"])
    n_ok = 0
    for k, (a, b) in enumerate(_pairs(Hd, 50, seed=5)):
        res = planner.route(Place(f"s{k}", G.nodes[a]["x"], G.nodes[a]["y"]),
                            [Place(f"g{k}", G.nodes[b]["x"], G.nodes[b]["y"])])
        for r in res.routes:
            n_ok += 1
            for sg in r.segments:
                if sg.slot >= 0:
                    u, v, kk = csr.edges[int(csr.edge_index[sg.slot])]
                    assert G.edges[u, v, kk]["access_drive"]
    assert n_ok >= 25


def _osm(tmp_path: Path, ways: dict[int, tuple[list[int], dict[str, str]]]) -> Path:
    nodes = {1: (0, 0), 2: (0.001, 0), 3: (0.002, 0), 4: (0.002, 0.001), 5: (0.001, 0.001), 6: (0.003, 0)}
    return write_osm_xml(tmp_path / "profiles.osm", nodes, ways)


def test_osm_access_tags_and_mode_views(tmp_path):
    p = _osm(tmp_path, {
        1: ([1, 2], {"highway": "residential", "oneway": "yes"}),
        2: ([2, 3], {"highway": "residential", "access": "private", "foot": "yes"}),
        3: ([3, 4], {"highway": "service", "motor_vehicle": "no"}),
        4: ([4, 5], {"highway": "track", "motorcar": "no", "bicycle": "no"}),
        5: ([5, 2], {"highway": "footway"}),
        6: ([3, 6], {"highway": "secondary", "oneway": "yes", "oneway:bicycle": "no", "foot": "no"}),
    })
    G = graph_from_vectors(p)
    by_way = {}
    for u, v, d in G.edges(data=True):
        by_way.setdefault(d["osmid"], []).append((u, v, d))
    acc = {w: tuple(es[0][2][f"access_{m}"] for m in ("drive", "walk", "bicycle")) for w, es in by_way.items()}
    assert acc == {1: (True, True, True), 2: (False, True, False), 3: (False, True, True),
                   4: (False, True, False), 5: (False, True, False), 6: (True, False, True)}
    assert by_way[6][0][2]["oneway_bicycle"] is False and by_way[1][0][2]["oneway_bicycle"] is True
    assert len(by_way[1]) == 1 and len(by_way[6]) == 1  # one-way: one edge (the car rule)

    def slots(mode):
        csr = CSRGraph.from_networkx(G, mode=mode)
        out = {}
        for s in range(csr.n_slots):
            u, v, k = csr.edges[int(csr.edge_index[s])]
            out.setdefault(G.edges[u, v, k]["osmid"], []).append(
                (csr.node_ids[int(csr.tails[s])], csr.node_ids[int(csr.heads[s])]))
        return {w: len(x) for w, x in out.items()}

    assert slots("drive") == {1: 1, 6: 1}
    assert slots("walk") == {1: 2, 2: 2, 3: 2, 4: 2, 5: 2}  # one-way way 1 both ways, no walking on 6
    assert slots("bicycle") == {1: 1, 3: 2, 6: 2}  # 6: oneway:bicycle=no
    assert slots(None) == {w: len(es) for w, es in by_way.items()}
    with pytest.raises(InputDataError, match="unknown travel mode"):
        CSRGraph.from_networkx(G, mode="boat")


def test_mode_access_table():
    assert mode_access("motorway", {}) == {"drive": True, "walk": False, "bicycle": False}
    assert mode_access("footway", {}) == {"drive": False, "walk": True, "bicycle": False}
    assert mode_access("footway", {"bicycle": "yes"})["bicycle"]
    assert mode_access("path", {"foot": "no"}) == {"drive": False, "walk": False, "bicycle": True}
    assert mode_access("primary", {"motorroad": "yes"}) == {"drive": True, "walk": False, "bicycle": False}
    assert mode_access("residential", {"access": "no", "bicycle": "designated"}) == {
        "drive": False, "walk": False, "bicycle": True}
    assert mode_access("residential", {"access": "yes"}) == {"drive": True, "walk": True, "bicycle": True}
    assert not mode_access("unclassified", {"motor_vehicle": "agricultural"})["drive"]
    assert mode_access("road", {}) == {"drive": True, "walk": True, "bicycle": True}


def _ems_codes(path: Path) -> set[str]:
    with gzip.open(path, "rt") if path.name.endswith(".gz") else open(path) as f:
        feats = json.load(f)["features"]
    return {str(f["properties"]["info"]).split("-")[0].strip() for f in feats
            if str(f["properties"]["obj_type"]).startswith("211")}


def test_ems_code_table_covers_bundled_products():
    assert EMS_FILES
    for p in EMS_FILES:
        missing = _ems_codes(p) - set(CEMS_ROAD_CLASSES)
        assert not missing, f"{p.name}: EMS road codes {missing} are not in CEMS_ROAD_CLASSES"
    assert CEMS_ROAD_CLASSES["21123"] == "path"
    assert not mode_access(CEMS_ROAD_CLASSES["21123"], {})["drive"]
    assert mode_access(CEMS_ROAD_CLASSES["21123"], {})["walk"]


def test_ems_no_driveway_and_unknown_code(tmp_path, caplog):
    feats = [
        {"type": "Feature", "properties": {"obj_type": "211-Highways, Streets and Roads", "info": info,
                                           "name": name},
         "geometry": {"type": "LineString", "coordinates": coords}}
        for info, name, coords in [
            ("21122-Local Road", "Road", [[152.0, -29.0], [152.001, -29.0]]),
            ("21123-No Driveway", "Sendero del Monte", [[152.001, -29.0], [152.002, -29.0]]),
            ("21199-Something New", "X", [[152.002, -29.0], [152.003, -29.0]]),
        ]]
    p = tmp_path / "EMSR999_transportationL.json"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    with caplog.at_level(logging.WARNING, logger="geofire.roads.vector"):
        G = graph_from_vectors(p)
    assert any("21199" in r.getMessage() for r in caplog.records)
    hw = {d["name"]: (d["highway"], d["access_drive"], d["access_walk"]) for *_, d in G.edges(data=True)}
    assert hw["Sendero del Monte"] == ("path", False, True)
    assert hw["X"] == ("road", True, True)
    drive = CSRGraph.from_networkx(G, mode="drive")
    assert all(G.edges[drive.edges[int(i)]]["name"] != "Sendero del Monte" for i in drive.edge_index)


def test_graph_without_access_attributes_behaves_as_before(osm_graph):
    G = osm_graph.copy()
    for *_, d in G.edges(data=True):
        for k in ("access_drive", "access_walk", "access_bicycle", "oneway_bicycle"):
            d.pop(k)
    legacy = CSRGraph.from_networkx(G)
    for mode in ("drive", "walk", "bicycle"):
        view = CSRGraph.from_networkx(G, mode=mode)
        assert np.array_equal(view.heads, legacy.heads) and np.array_equal(view.edge_index, legacy.edge_index)
        assert np.array_equal(view.length_m, legacy.length_m)


def test_access_attributes_survive_graph_io(tmp_path, osm_graph):
    from geofire.roads.graph_io import read_graph, write_graph

    keys = ("access_drive", "access_walk", "access_bicycle", "oneway_bicycle")
    write_graph(osm_graph, tmp_path / "g.gpkg")
    H = read_graph(tmp_path / "g.gpkg")
    a = sorted((u, v, k, *(d[x] for x in keys)) for u, v, k, d in osm_graph.edges(keys=True, data=True))
    b = sorted((u, v, k, *(d[x] for x in keys)) for u, v, k, d in H.edges(keys=True, data=True))
    assert a == b
    assert all(type(d["access_walk"]) is bool for *_, d in H.edges(data=True))


def test_bicycle_travel_model_and_mode_mismatch(osm_graph):
    tm = TravelModel.for_mode("bicycle")
    assert tm.speeds["unknown"] == pytest.approx(4.2)
    csr = CSRGraph.from_networkx(osm_graph, mode="bicycle")
    assert np.allclose(tm.slot_speeds(csr), 4.2)
    with pytest.raises(ConfigError, match="built for 'bicycle'"):
        RoutePlanner(csr, TravelModel.for_mode("walk"))
    with pytest.raises(ConfigError, match="unknown travel mode"):
        TravelModel.for_mode("boat")


def test_routing_stage_routes_each_start_in_its_mode(tmp_path):
    from test_routing_stage import _fire, _workflow

    from geofire.stages.routing_steps import run_routing
    from geofire.workflow.runner import make_context

    wf = _workflow(tmp_path, quicklook=False, starts=[
        {"id": "dalmorton", "name": "Dalmorton", "lon": 152.47, "lat": -29.89},
        {"id": "hiker", "name": "Hiker", "lon": 152.47, "lat": -29.89, "mode": "walk"},
        {"id": "cyclist", "name": "Cyclist", "lon": 152.47, "lat": -29.89, "mode": "bicycle"}])
    assert wf.routing.starts[1].mode == "walk" and wf.routing.starts[0].mode is None
    aoi, fire = _fire(tmp_path, wf)
    ctx = make_context(wf, "routing", aoi=aoi, run_dir=tmp_path / "run", inputs={"fire_arrival": fire})
    out = run_routing(ctx)
    summary = json.loads((tmp_path / "run" / "work" / "routing_summary.json").read_text())
    assert [(e["start_id"], e["mode"]) for e in summary["evacuees"]] == [
        ("dalmorton", "drive"), ("hiker", "walk"), ("cyclist", "bicycle")]
    fc = json.loads(out["routes_geojson"].read_text())
    modes = {f["properties"]["start_id"]: f["properties"]["mode"] for f in fc["features"]}
    assert all(modes[s] == m for s, m in (("dalmorton", "drive"), ("hiker", "walk"), ("cyclist", "bicycle"))
               if s in modes)


def test_starts_file_mode_attribute(tmp_path):
    from datetime import UTC, datetime

    from pyproj import CRS

    from geofire.stages.routing import Config
    from geofire.stages.routing_steps import read_points_modes

    feats = [{"type": "Feature", "properties": {"id": i, "name": n, "mode": m},
              "geometry": {"type": "Point", "coordinates": [152.5, -29.9]}}
             for i, n, m in [(0, "a", "drive"), (1, "b", None), (2, "c", "Walk")]]
    p = tmp_path / "starts.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    cfg = Config.model_validate({"mode": "walk", "starts_file": str(p), "shelters": [{"id": "s", "x": 0, "y": 0}]})
    crs = CRS.from_epsg(32756)
    ref = datetime(2019, 9, 12, tzinfo=UTC)
    _, _, modes = read_points_modes([], p, cfg, crs, "start", ref, 0.0)
    assert modes == ["drive", "walk", "walk"]
    feats[1]["properties"]["mode"] = "boat"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    with pytest.raises(InputDataError, match="travel mode 'boat'"):
        read_points_modes([], p, cfg, crs, "start", ref, 0.0)
