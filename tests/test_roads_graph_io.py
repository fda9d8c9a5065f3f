"""Road graph GeoPackage round trip (geofire.roads.graph_io)."""

from __future__ import annotations

import math

import networkx as nx
import pyogrio
import pytest
import shapely
from pyproj import CRS
from shapely.geometry import LineString

from geofire.errors import InputDataError
from geofire.roads.graph_io import read_graph, write_graph


def _sample_graph() -> nx.MultiDiGraph:
    G = nx.MultiDiGraph(crs="EPSG:32631", name="test", simplified=True)
    G.add_node(1, x=500000.0, y=4649776.25, street_count=3)
    G.add_node(2**40 + 7, x=500100.123456789, y=4649800.0, street_count=1, highway="traffic_signals")
    G.add_node(3, x=500050.0, y=4649700.0, street_count=2)
    g12 = LineString([(500000.0, 4649776.25), (500040.5, 4649790.0), (500100.123456789, 4649800.0)])
    G.add_edge(1, 2**40 + 7, key=0, geometry=g12, length=float(g12.length), highway="primary",
               oneway=False, speed_mps=13.88888888888889, travel_time_s=g12.length / 13.88888888888889,
               ndvi=float("nan"), condition="good", osmid=[10, 11], lanes=2)
    G.add_edge(2**40 + 7, 1, key=0, geometry=shapely.reverse(g12), length=float(g12.length),
               highway="primary", oneway=False, speed_mps=13.88888888888889, ndvi=0.12,
               travel_time_s=1.5, condition="poor", osmid=[10, 11], lanes=2)
    # parallel edge with another key and no geometry, missing several attributes
    G.add_edge(1, 3, key=0, length=90.0, highway="track", name=None)
    G.add_edge(1, 3, key=1, length=91.5, highway="track", bridge=True, ndvi=0.5, lanes=2.5)
    return G


def _assert_same(G: nx.MultiDiGraph, H: nx.MultiDiGraph) -> None:
    assert list(G.nodes) == list(H.nodes)
    assert list(G.edges(keys=True)) == list(H.edges(keys=True))
    for n in G.nodes:
        assert G.nodes[n] == H.nodes[n], n
    for u, v, k, d in G.edges(keys=True, data=True):
        e = H.edges[u, v, k]
        assert set(d) == set(e), (u, v, k, set(d) ^ set(e))
        for name, val in d.items():
            got = e[name]
            if name == "geometry":
                assert got.equals_exact(val, 0.0)
                assert shapely.get_coordinates(got).tolist() == shapely.get_coordinates(val).tolist()
            elif isinstance(val, float) and math.isnan(val):
                assert isinstance(got, float) and math.isnan(got)
            else:
                assert got == val and type(got) is type(val), (name, val, got)
    gd = {k: v for k, v in G.graph.items()}
    assert gd == H.graph


def test_round_trip_exact(tmp_path):
    G = _sample_graph()
    p = write_graph(G, tmp_path / "g.gpkg")
    assert set(pyogrio.list_layers(p)[:, 0]) == {"road_nodes", "road_edges"}
    H = read_graph(p)
    assert isinstance(H, nx.MultiDiGraph)
    _assert_same(G, H)
    # the file is a normal GeoPackage: CRS and the documented columns are there
    info = pyogrio.read_info(p, layer="road_edges")
    assert CRS.from_user_input(info["crs"]) == CRS.from_epsg(32631)
    for col in ("u", "v", "key", "length", "highway", "speed_mps"):
        assert col in info["fields"]
    ninfo = pyogrio.read_info(p, layer="road_nodes")
    for col in ("osmid", "x", "y"):
        assert col in ninfo["fields"]


def test_round_trip_pyproj_crs_and_string_ids(tmp_path):
    G = nx.MultiDiGraph(crs=CRS.from_epsg(32756))
    G.add_node("a", x=1.0, y=2.0)
    G.add_node("b", x=3.0, y=2.0)
    G.add_edge("a", "b", length=2.0)
    H = read_graph(write_graph(G, tmp_path / "s.gpkg"))
    assert H.graph["crs"] == CRS.from_epsg(32756)
    assert list(H.edges(keys=True, data=True)) == [("a", "b", 0, {"length": 2.0})]


def test_empty_graph(tmp_path):
    G = nx.MultiDiGraph(crs="EPSG:32633")
    H = read_graph(write_graph(G, tmp_path / "e.gpkg"))
    assert H.number_of_nodes() == 0 and H.number_of_edges() == 0
    assert H.graph["crs"] == "EPSG:32633"


def test_atomic_overwrite_keeps_old_file_on_failure(tmp_path):
    p = tmp_path / "g.gpkg"
    write_graph(_sample_graph(), p)
    bad = nx.MultiDiGraph(crs="EPSG:32631")
    bad.add_node(1)  # no x/y
    with pytest.raises(InputDataError, match="x"):
        write_graph(bad, p)
    _assert_same(_sample_graph(), read_graph(p))
    assert [f.name for f in tmp_path.iterdir()] == ["g.gpkg"]


def test_bad_inputs(tmp_path):
    with pytest.raises(InputDataError, match="not found"):
        read_graph(tmp_path / "nope.gpkg")
    G = nx.MultiDiGraph(crs="EPSG:32631")
    G.add_node(1, x=0.0, y=0.0)
    G.add_node(2, x=1.0, y=0.0)
    G.add_edge(1, 2, Speed=1.0, speed=2.0)
    with pytest.raises(InputDataError, match="case"):
        write_graph(G, tmp_path / "c.gpkg")
    # a GeoPackage without the layers
    import geopandas as gpd

    gpd.GeoDataFrame({"a": [1]}, geometry=gpd.points_from_xy([0], [0]), crs=32631).to_file(tmp_path / "o.gpkg")
    with pytest.raises(InputDataError, match="road_nodes"):
        read_graph(tmp_path / "o.gpkg")


# ---- plain values in the GeoPackage (format 2) -----------------------------------------------


def _names_graph() -> nx.MultiDiGraph:
    """Edges whose attributes mix the kinds real OSM graphs have: names (non-ASCII, None, NaN,
    lists of names), ints, an int that only a text column holds exactly, bools, absent values."""
    G = nx.MultiDiGraph(crs="EPSG:3067")
    for n in range(6):
        G.add_node(n, x=385000.0 + 10 * n, y=6672000.0, street_count=n if n != 4 else None)
    names: list[object] = ["Kalevankatu", "Lönnrotinkatu", None, float("nan"), ["Mannerheimintie", "Läntinen"], ""]
    for i, name in enumerate(names):
        attrs: dict[str, object] = {"length": 10.0 + i, "name": name, "lanes": i + 1,
                                    "osmid": [100 + i, 200 + i] if i == 2 else 100 + i,
                                    "ref": 2**60 + i if i != 3 else None}
        if i % 2:
            attrs["bridge"] = i == 1
            attrs["maxspeed"] = 30 + i
        G.add_edge(i, (i + 1) % 6, key=0, **attrs)
    return G


def _sqlite_column(path, layer: str, col: str) -> list[object]:
    import sqlite3

    con = sqlite3.connect(path)
    try:
        return [r[0] for r in con.execute(f'SELECT "{col}" FROM "{layer}" ORDER BY fid')]
    finally:
        con.close()


def test_plain_values_in_the_geopackage(tmp_path):
    G = _names_graph()
    p = write_graph(G, tmp_path / "n.gpkg")
    # what SQL (and QGIS) sees: strings as strings, missing as NULL, lists as JSON text
    assert _sqlite_column(p, "road_edges", "name") == [
        "Kalevankatu", "Lönnrotinkatu", None, None, '["Mannerheimintie", "L\\u00e4ntinen"]', ""]
    assert _sqlite_column(p, "road_edges", "lanes") == [1, 2, 3, 4, 5, 6]
    assert _sqlite_column(p, "road_edges", "osmid") == ["100", "101", "[102, 202]", "103", "104", "105"]
    assert _sqlite_column(p, "road_edges", "maxspeed") == [None, 31, None, 33, None, 35]
    assert _sqlite_column(p, "road_edges", "bridge") == [None, 1, None, 0, None, 0]
    assert _sqlite_column(p, "road_edges", "ref") == [str(2**60 + i) if i != 3 else None for i in range(6)]
    assert _sqlite_column(p, "road_nodes", "street_count") == [0, 1, 2, 3, None, 5]
    df = pyogrio.read_dataframe(p, layer="road_edges")
    assert df["name"].tolist()[:2] == ["Kalevankatu", "Lönnrotinkatu"]
    info = pyogrio.read_info(p, layer="road_edges")
    dtypes = dict(zip(info["fields"], info["dtypes"], strict=True))
    assert dtypes["lanes"] == "int64" and dtypes["maxspeed"] == "int64" and dtypes["bridge"] == "bool"
    assert dtypes["length"] == "float64" and dtypes["name"] == "object"
    assert info["layer_metadata"]["GEOFIRE_FORMAT"] == "2"
    for layer in ("road_edges", "road_nodes"):
        for col in pyogrio.read_info(p, layer=layer)["fields"]:
            for v in _sqlite_column(p, layer, col):
                assert v not in ("NaN", "nan", "None", "null"), (layer, col)
                assert not (isinstance(v, str) and v.startswith('"')), (layer, col, v)
    # read_graph gives back every attribute, kinds included
    _assert_same(G, read_graph(p))


def test_plain_value_edge_cases_round_trip(tmp_path):
    G = nx.MultiDiGraph(crs="EPSG:32631", note="é")
    G.add_node("a", x=1, y=2.5, tag=("t", 1), flag=True)
    G.add_node(("b", 2), x=3.0, y=2, tag={"k": [1, 2]}, flag=None)
    G.add_node(7, x=4.0, y=2.0, tag="[1, 2]", flag=0.5)
    G.add_edge("a", ("b", 2), key="k", v1=1.5, v2="x", v3=None, v4=2**70, big=-(2**63))
    G.add_edge(("b", 2), 7, key=3, v1="1.5", v2=float("inf"), v3=False, v4="True", big=2**53 + 1)
    G.add_edge(7, "a", key=0, v1=float("nan"), v2=-0.0, v3="None", v4=[None], length=1.25)
    H = read_graph(write_graph(G, tmp_path / "e.gpkg"))
    _assert_same(G, H)
    assert H.nodes["a"]["tag"] == ("t", 1) and H.edges[7, "a", 0]["v4"] == [None]


def _write_format1(path) -> nx.MultiDiGraph:
    """A road graph GeoPackage in format 1 (every value of a mixed column JSON text), as that
    format wrote :func:`_sample_graph`; returns the graph it holds."""
    import geopandas as gpd

    G = _sample_graph()
    nodes = list(G.nodes)
    n = gpd.GeoDataFrame({
        "osmid": nodes, "x": [G.nodes[k]["x"] for k in nodes], "y": [G.nodes[k]["y"] for k in nodes],
        "street_count": [3, 1, 2], "highway": [None, "traffic_signals", None],
        "_absent": ['["highway"]', None, '["highway"]']},
        geometry=shapely.points([G.nodes[k]["x"] for k in nodes], [G.nodes[k]["y"] for k in nodes]), crs=32631)
    nan = None
    edges = list(G.edges(keys=True, data=True))
    e = gpd.GeoDataFrame({
        "u": [u for u, _, _, _ in edges], "v": [v for _, v, _, _ in edges], "key": [k for _, _, k, _ in edges],
        "length": [d["length"] for *_, d in edges], "highway": ["primary", "track", "track", "primary"],
        "oneway": ["false", nan, nan, "false"], "speed_mps": [13.88888888888889, nan, nan, 13.88888888888889],
        "travel_time_s": [edges[0][3]["travel_time_s"], nan, nan, 1.5], "ndvi": [nan, nan, 0.5, 0.12],
        "condition": ["good", nan, nan, "poor"], "osmid": ["[10, 11]", nan, nan, "[10, 11]"],
        "lanes": ["2", nan, "2.5", "2"], "name": [nan, "null", nan, nan], "bridge": [nan, nan, "true", nan],
        "_absent": ['["name", "bridge"]',
                    '["oneway", "speed_mps", "travel_time_s", "ndvi", "condition", "osmid", "lanes", "bridge", '
                    '"geometry"]',
                    '["oneway", "speed_mps", "travel_time_s", "condition", "osmid", "name", "geometry"]',
                    '["name", "bridge"]']},
        geometry=[d.get("geometry") or shapely.linestrings([(G.nodes[u]["x"], G.nodes[u]["y"]),
                                                            (G.nodes[v]["x"], G.nodes[v]["y"])])
                  for u, v, _, d in edges], crs=32631)
    pyogrio.write_dataframe(n, path, layer="road_nodes", driver="GPKG", layer_metadata={
        "GEOFIRE_GRAPH": '{"version": 1, "crs_kind": "str", "graph": {"crs": "EPSG:32631", "name": "test", '
                         '"simplified": true}}',
        "GEOFIRE_SCHEMA": '{"street_count": "int", "highway": "str", "_absent": "absent", "osmid": "int", '
                          '"x": "float", "y": "float"}'})
    pyogrio.write_dataframe(e, path, layer="road_edges", driver="GPKG", layer_metadata={
        "GEOFIRE_SCHEMA": '{"length": "float", "highway": "str", "oneway": "json", "speed_mps": "float", '
                          '"travel_time_s": "float", "ndvi": "float", "condition": "str", "osmid": "json", '
                          '"lanes": "json", "name": "json", "bridge": "json", "_absent": "absent", "u": "int", '
                          '"v": "int", "key": "int"}'})
    return G


def test_format1_files_still_read(tmp_path):
    p = tmp_path / "v1.gpkg"
    G = _write_format1(p)
    _assert_same(G, read_graph(p))
    # the same graph written now: plain values where format 1 had JSON text
    q = write_graph(G, tmp_path / "v2.gpkg")
    assert _sqlite_column(p, "road_edges", "oneway") == ["false", None, None, "false"]
    assert _sqlite_column(q, "road_edges", "oneway") == [0, None, None, 0]
    assert _sqlite_column(q, "road_edges", "lanes") == ["2", None, "2.5", "2"]
    _assert_same(G, read_graph(q))


def test_real_osm_names_are_plain(tmp_path):
    """Andorra (OSM): names as osmnx simplification and GeoDataFrames leave them (some a list of
    names, some NaN) are plain text in the GeoPackage and read back as they were."""
    from pathlib import Path

    from geofire.roads.vector import graph_from_vectors

    G = graph_from_vectors(Path(__file__).parent / "data" / "roads" / "andorra.osm.pbf")
    named = [d for *_, d in G.edges(keys=True, data=True) if isinstance(d.get("name"), str)]
    assert len(named) > 100 and any(not n["name"].isascii() for n in named)
    for i, (*_, d) in enumerate(G.edges(keys=True, data=True)):
        if "name" not in d and i % 7 == 0:
            d["name"] = float("nan")
        elif "name" in d and i % 11 == 0:
            d["name"] = [d["name"], "Carrer d'Or"]
    p = write_graph(G, tmp_path / "andorra.gpkg")
    names = _sqlite_column(p, "road_edges", "name")
    text = [v for v in names if isinstance(v, str)]
    plain = [v for v in text if not v.startswith("[")]
    assert len(plain) > 100 and all(not v.startswith('"') for v in text)
    assert {v for v in text if not v.isascii()} and "NaN" not in names and "nan" not in names
    assert all(v == n["name"] for v, n in zip(plain, [d for d in named if isinstance(d["name"], str)], strict=False))
    _assert_same(G, read_graph(p))
