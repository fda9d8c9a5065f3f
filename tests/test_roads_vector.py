"""Road vectors -> graph (geofire.roads.vector): topology on hand-built cases with known
answers, and real OSM / Copernicus EMS files."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import pytest
from graph_builders import write_osm_xml
from pyproj import Transformer

from geofire.errors import CRSError, InputDataError
from geofire.roads.vector import (
    DEFAULT_SPEEDS_MPS,
    graph_from_vectors,
    parse_maxspeed,
    total_length_km,
)

DATA = Path(__file__).parent / "data" / "roads"
UTM = "EPSG:32631"
_to_ll = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
X0, Y0 = 400000.0, 4700000.0  # somewhere in UTM 31N


def _ll(x: float, y: float) -> list[float]:
    lon, lat = _to_ll.transform(X0 + x, Y0 + y)
    return [lon, lat]


def _geojson(path: Path, features: list[tuple[list[tuple[float, float]], dict]]) -> Path:
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props,
         "geometry": {"type": "LineString", "coordinates": [_ll(x, y) for x, y in pts]}}
        for pts, props in features]}
    path.write_text(json.dumps(fc))
    return path


def _physical(G: nx.MultiDiGraph) -> int:
    return sum(1 for *_, d in G.edges(data=True) if not d["reversed"])


def test_crossing_is_a_junction(tmp_path):
    p = _geojson(tmp_path / "x.geojson", [([(0, 0), (200, 0)], {"highway": "primary"}),
                                          ([(100, -100), (100, 100)], {"highway": "residential"})])
    G = graph_from_vectors(p, crs=UTM)
    assert G.graph["crs"] == "EPSG:32631"
    assert G.number_of_nodes() == 5
    assert _physical(G) == 4 and G.number_of_edges() == 8
    centre = [n for n, d in G.nodes(data=True) if d["street_count"] == 4]
    assert len(centre) == 1
    c = G.nodes[centre[0]]
    assert c["x"] == pytest.approx(X0 + 100, abs=0.02) and c["y"] == pytest.approx(Y0, abs=0.02)
    assert total_length_km(G) == pytest.approx(0.4, rel=1e-3)
    for u, v, d in G.edges(data=True):
        assert d["speed_mps"] == pytest.approx(DEFAULT_SPEEDS_MPS[d["highway"]])
        assert d["travel_time_s"] == pytest.approx(d["length"] / d["speed_mps"])
        assert d["geometry"].coords[0] == pytest.approx((G.nodes[u]["x"], G.nodes[u]["y"]))
        assert d["geometry"].coords[-1] == pytest.approx((G.nodes[v]["x"], G.nodes[v]["y"]))


def test_bridge_over_road_is_not_a_junction(tmp_path):
    p = _geojson(tmp_path / "b.geojson", [([(0, 0), (200, 0)], {"highway": "primary", "bridge": "yes"}),
                                          ([(100, -100), (100, 100)], {"highway": "residential"})])
    G = graph_from_vectors(p, crs=UTM)
    assert G.number_of_nodes() == 4 and _physical(G) == 2
    assert nx.number_weakly_connected_components(G) == 2
    # a layer tag says the same
    p2 = _geojson(tmp_path / "l.geojson", [([(0, 0), (200, 0)], {"highway": "primary", "layer": "-1"}),
                                           ([(100, -100), (100, 100)], {"highway": "residential"})])
    assert graph_from_vectors(p2, crs=UTM).number_of_nodes() == 4
    # and node_crossings=False never nodes crossings
    p3 = _geojson(tmp_path / "n.geojson", [([(0, 0), (200, 0)], {"highway": "primary"}),
                                           ([(100, -100), (100, 100)], {"highway": "primary"})])
    assert graph_from_vectors(p3, crs=UTM, node_crossings=False).number_of_nodes() == 4


def test_t_junction_overlap_dedupe_and_chain_merge(tmp_path):
    p = _geojson(tmp_path / "t.geojson", [
        ([(0, 0), (100, 0)], {"highway": "secondary", "name": "A"}),
        ([(50, 0), (150, 0)], {"highway": "secondary", "name": "A"}),   # overlapping copy, 50 m shared
        ([(0, 0), (100, 0)], {"highway": "track"}),                      # exact duplicate, lower class
        ([(150, 0), (150, 80), (220, 80)], {"highway": "secondary", "name": "A"}),  # continues A
        ([(75, 60), (75, 0)], {"highway": "track"}),                     # T onto A, no shared vertex
    ])
    G = graph_from_vectors(p, crs=UTM)
    # unique road: 150 + 80 + 70 (A) + 60 (the T): 360 m
    assert total_length_km(G) * 1000 == pytest.approx(360.0, abs=0.1)
    # nodes: A's two ends, the T foot on A, the T's far end
    assert G.number_of_nodes() == 4
    hw = sorted(d["highway"] for *_, d in G.edges(data=True) if not d["reversed"])
    assert hw == ["secondary", "secondary", "track"]  # the duplicate copy's class lost
    # A's 2 pieces are merged across the degree-2 vertices (50, 0), (100, 0), (150, 0), (150, 80)
    lens = sorted(round(d["length"], 1) for *_, d in G.edges(data=True) if not d["reversed"])
    assert lens == [60.0, 75.0, 225.0]


def test_osm_topology_oneway_bridge_and_filter(tmp_path):
    # a tiny OSM XML: way 1 (two-way primary) and way 2 (one-way) share node 2; way 3 is a
    # bridge crossing way 1 without a shared node; way 4 is a footway (kept, walk only).
    lon0, lat0 = 1.5, 42.5
    nodes = {1: (0, 0), 2: (0.001, 0), 3: (0.002, 0), 4: (0.001, 0.001), 5: (0.0015, -0.001),
             6: (0.0015, 0.001), 7: (0.0, 0.001), 8: (0.0, 0.002)}
    ways = {
        1: ([1, 2, 3], {"highway": "primary", "maxspeed": "30 mph"}),
        2: ([2, 4], {"highway": "residential", "oneway": "yes"}),
        3: ([5, 6], {"highway": "secondary", "bridge": "yes", "layer": "1"}),
        4: ([7, 8], {"highway": "footway"}),
        5: ([4, 7], {"highway": "residential", "oneway": "-1"}),
    }
    p = write_osm_xml(tmp_path / "tiny.osm", nodes, ways, lon0=lon0, lat0=lat0)
    G = graph_from_vectors(p)
    assert G.graph["crs"] == "EPSG:32631"  # UTM of the data
    # footways are kept by default (walkers need them), closed to cars
    foot = [d for *_, d in G.edges(data=True) if d["highway"] == "footway"]
    assert len(foot) == 2 and all(d["access_walk"] and not d["access_drive"] for d in foot)
    by_id: dict[int, list] = {}
    for u, v, d in G.edges(data=True):
        by_id.setdefault(d["osmid"], []).append((u, v, d))
    assert len(by_id[1]) == 4  # split at node 2, both directions
    assert len(by_id[2]) == 1 and len(by_id[5]) == 1  # one-way
    # way 2 runs node 2 -> node 4 (northwards); way 5 is oneway=-1: travel from node 7 to node 4
    (u2, v2, _), = by_id[2]
    assert G.nodes[v2]["y"] > G.nodes[u2]["y"]
    (u5, v5, _), = by_id[5]
    assert G.nodes[v5]["x"] > G.nodes[u5]["x"]
    # the bridge is an island (no shared node with way 1)
    bu, bv, _ = by_id[3][0]
    assert G.to_undirected().degree(bu) == 1 and G.to_undirected().degree(bv) == 1
    assert by_id[1][0][2]["speed_mps"] == pytest.approx(30 * 1609.344 / 3600)
    assert by_id[3][0][2]["bridge"] is True and by_id[3][0][2]["layer"] == 1
    # asking for footways keeps them
    G2 = graph_from_vectors(p, highway_types={"footway"})
    assert {d["highway"] for *_, d in G2.edges(data=True)} == {"footway"}


def test_maxspeed_parser():
    assert parse_maxspeed("50") == pytest.approx(50 / 3.6)
    assert parse_maxspeed("50 km/h") == pytest.approx(50 / 3.6)
    assert parse_maxspeed("30 mph") == pytest.approx(13.4112)
    assert parse_maxspeed("50;70") == pytest.approx(50 / 3.6)
    for bad in ("none", "signals", "FR:urban", "", None, "0", float("nan")):
        assert parse_maxspeed(bad) is None


def test_andorra_pbf_plausible():
    G = graph_from_vectors(DATA / "andorra.osm.pbf")
    assert G.graph["crs"] == "EPSG:32631"
    km = total_length_km(G)
    drive_km = sum(d["length"] for *_, d in G.edges(data=True)
                   if d["access_drive"] and not d["reversed"]) / 1000.0
    # Andorra (468 km^2): ~270 km of main roads plus streets and tracks; the extract's
    # drivable ways sum to ~530 km, ~850 km with the paths/footways/steps walkers use.
    assert 350 < drive_km < 800 and drive_km < km < 1200
    comps = sorted((len(c) for c in nx.weakly_connected_components(G)), reverse=True)
    assert comps[0] / G.number_of_nodes() > 0.9
    x = [d["x"] for _, d in G.nodes(data=True)]
    y = [d["y"] for _, d in G.nodes(data=True)]
    # inside Andorra's UTM 31N footprint (lon 1.41-1.79, lat 42.43-42.66); the extract's
    # trails run up to ~4 km over the borders
    assert 366000 < min(x) and max(x) < 404000 and 4697000 < min(y) and max(y) < 4729000
    for *_, d in G.edges(data=True):
        assert d["length"] > 0 and d["speed_mps"] > 0


@pytest.mark.slow
def test_emsr408_aoi05_transportation():
    G = graph_from_vectors(DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz")
    assert G.graph["crs"] == "EPSG:32756"
    assert {d["highway"] for *_, d in G.edges(data=True)} <= {"primary", "secondary", "unclassified", "track"}
    km = total_length_km(G)
    # roads sum to ~3030 km, ~380 km of it duplicated: ~2650 km unique (the numbers)
    assert km == pytest.approx(2648, abs=15)
    comps = sorted((len(c) for c in nx.weakly_connected_components(G)), reverse=True)
    assert comps[0] > 0.8 * G.number_of_nodes()


def test_bad_inputs(tmp_path):
    with pytest.raises(InputDataError, match="not found"):
        graph_from_vectors(tmp_path / "missing.geojson")
    (tmp_path / "junk.geojson").write_text("not json")
    with pytest.raises(InputDataError, match="cannot read"):
        graph_from_vectors(tmp_path / "junk.geojson")
    p = _geojson(tmp_path / "f.geojson", [([(0, 0), (10, 0)], {"highway": "footway"})])
    with pytest.raises(InputDataError, match="no road lines"):
        graph_from_vectors(p, highway_types={"primary"})
    with pytest.raises(CRSError, match="not projected"):
        graph_from_vectors(p, crs="EPSG:4326", highway_types={"footway"})
    with pytest.raises(InputDataError, match="no column"):
        graph_from_vectors(p, highway_field="klass")
