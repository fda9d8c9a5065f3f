"""Road-graph conventions (geofire.roads.conventions): geofire's own builders pass, and each
broken convention gives exactly the expected problem."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import cv2
import geopandas as gpd
import networkx as nx
import numpy as np
import pytest
import shapely
from graph_builders import graph_from_lines
from shapely.affinity import translate
from shapely.geometry import LineString, MultiLineString

from geofire.errors import InputDataError
from geofire.grid import GeoGrid
from geofire.roads.condition import assess_condition
from geofire.roads.conventions import GraphProblem, validate_graph
from geofire.roads.graph_io import read_graph, write_graph
from geofire.roads.skeleton import mask_to_graph
from geofire.roads.vector import graph_from_lines as vector_graph_from_lines
from geofire.roads.vector import graph_from_vectors

DATA = Path(__file__).parent / "data" / "roads"
X0, Y0 = 500000.0, 4000000.0
UTM = "EPSG:32631"


def _grid(h: int, w: int) -> GeoGrid:
    return GeoGrid.from_bounds((X0, Y0, X0 + w, Y0 + h), 1.0, UTM)


def _mask_graph() -> nx.MultiDiGraph:
    m = np.zeros((200, 300), np.uint8)
    cv2.line(m, (10, 100), (290, 100), 1, 7)
    cv2.line(m, (150, 10), (150, 190), 1, 7)
    cv2.line(m, (20, 20), (120, 60), 1, 5)  # a loose diagonal road
    return mask_to_graph(m, _grid(200, 300))


def _assert_valid(G: nx.MultiDiGraph) -> None:
    problems = validate_graph(G)
    assert problems == [], "\n".join(map(str, problems[:10]))


# ---- geofire's own graphs pass ------------------------------------------------------------


@pytest.mark.parametrize("name", [
    "andorra.osm.pbf",
    "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz",
    "vegas/AOI_2_Vegas_img0.geojson",
])
def test_graph_from_vectors_follows_the_conventions(name):
    _assert_valid(graph_from_vectors(DATA / name))


def _lines(names: list[str | None]) -> gpd.GeoDataFrame:
    return gpd.GeoDataFrame({
        "highway": ["primary", "residential", "track", "primary"],
        "name": names,
        "oneway": [0, 1, 0, -1],
        "maxspeed_mps": [np.nan, 8.0, np.nan, np.nan],
        "bridge": [False, False, False, True], "tunnel": [False] * 4, "layer": [0, 0, 0, 1],
        "level": [0, 0, 0, 1], "osmid": [11, 12, 13, 14],
    }, geometry=[LineString([(X0, Y0), (X0 + 200, Y0)]), LineString([(X0 + 100, Y0 - 100), (X0 + 100, Y0 + 100)]),
                 LineString([(X0 + 200, Y0), (X0 + 260, Y0 + 40), (X0 + 300, Y0)]),
                 LineString([(X0 + 50, Y0 - 50), (X0 + 50, Y0 + 50)])], crs=UTM)


def test_graph_from_lines_follows_the_conventions():
    G = vector_graph_from_lines(_lines(["Main Road", "Side Street", "Cami Vell", "Main Road"]))
    assert G.number_of_edges() > 0
    assert any(d["oneway"] for *_, d in G.edges(data=True))
    _assert_valid(G)


def test_graph_from_lines_leaves_name_off_unnamed_roads():
    G = vector_graph_from_lines(_lines(["Main Road", "Side Street", None, "Main Road"]))
    _assert_valid(G)


def test_mask_graph_condition_and_round_trip_follow_the_conventions(tmp_path):
    G = _mask_graph()
    assert G.number_of_edges() >= 8
    _assert_valid(G)
    nd = np.full((200, 300), 0.05, dtype=np.float32)
    nd[:, 150:] = 0.6  # the east half is overgrown
    nd[:30, :30] = np.nan
    assess_condition(G, nd, _grid(200, 300))
    assert {d["condition"] for *_, d in G.edges(data=True)} >= {"good", "poor"}
    _assert_valid(G)
    H = read_graph(write_graph(G, tmp_path / "g.gpkg"))
    _assert_valid(H)
    E = read_graph(write_graph(graph_from_vectors(DATA / "vegas" / "AOI_2_Vegas_img0.geojson"), tmp_path / "v.gpkg"))
    _assert_valid(E)


def test_condition_without_ndvi_is_unknown_and_valid():
    G = assess_condition(_mask_graph(), None, None)
    assert {d["condition"] for *_, d in G.edges(data=True)} == {"unknown"}
    _assert_valid(G)


# ---- one broken graph per convention ------------------------------------------------------


def _base() -> nx.MultiDiGraph:
    """Two two-way roads meeting at node 1; every checked attribute present and right."""
    G = graph_from_lines([LineString([(X0, Y0), (X0 + 60, Y0 + 10), (X0 + 100, Y0)]),
                          LineString([(X0 + 100, Y0), (X0 + 100, Y0 + 80)])],
                         crs=UTM, two_way=True, highway="track", speed_mps=4.0, walk_speed_mps=1.4,
                         oneway=False, bridge=False, tunnel=False, layer=0, osmid=7, source="test")
    for n, d in G.nodes(data=True):
        d["street_count"] = 1 if n != 1 else 2
    for _u, _v, d in G.edges(data=True):
        d.update(travel_time_s=d["length"] / 4.0, walk_time_s=d["length"] / 1.4, ndvi=0.1, ndvi_p80=0.2,
                 condition="good", name="Cami de la Font", base_speed_mps=4.0)
    return G


def test_base_graph_is_valid():
    G = _base()
    assert G.number_of_nodes() == 3 and G.number_of_edges() == 4
    _assert_valid(G)
    assert validate_graph(G, strict=True) == []


E0 = (0, 1, 0)  # the first edge of _base, forward copy


def _edge(G: nx.MultiDiGraph, e: tuple = E0) -> dict:
    return G.edges[e]


def _set(attr: str, value: object, e: tuple = E0) -> Callable[[nx.MultiDiGraph], None]:
    def f(G: nx.MultiDiGraph) -> None:
        G.edges[e][attr] = value
    return f


def _del_crs(G):
    del G.graph["crs"]


def _crs(value):
    def f(G):
        G.graph["crs"] = value
    return f


def _del_x(G):
    del G.nodes[2]["x"]


def _node(attr, value):
    def f(G):
        G.nodes[0][attr] = value
    return f


def _length_off(G):
    d = _edge(G)
    d["length"] = d["length"] + 5.0
    d["travel_time_s"] = d["length"] / d["speed_mps"]
    d["walk_time_s"] = d["length"] / d["walk_speed_mps"]


def _del_length(G):
    del _edge(G)["length"]


def _geometry_moved(G):
    _edge(G)["geometry"] = translate(_edge(G)["geometry"], 3.0, 4.0)


def _geometry_flipped(G):
    _edge(G)["geometry"] = shapely.reverse(_edge(G)["geometry"])


def _geometry_multi(G):
    _edge(G)["geometry"] = MultiLineString([_edge(G)["geometry"]])


def _stale_time(G):
    _edge(G)["travel_time_s"] *= 2


def _drop_forward_twin(G):
    G.remove_edge(0, 1, 0)  # its reversed twin 1->0 stays
    del G.edges[1, 0, 0]["oneway"]  # (else that edge's missing twin is reported under 'oneway' too)


def _one_way_without_twin(G):
    G.remove_edge(1, 0, 0)  # 0->1 says oneway False, nothing drives 1->0


def _not_multidigraph(G):
    return nx.DiGraph(G)


CASES = [
    # (label, mutation, element, where, attribute, start of the message)
    ("missing crs", _del_crs, "graph", "graph", "crs", "missing"),
    ("geographic crs", _crs("EPSG:4326"), "graph", "graph", "crs", "EPSG:4326 is geographic"),
    ("crs in feet", _crs("EPSG:2263"), "graph", "graph", "crs", "EPSG:2263 has axes in"),
    ("unknown crs", _crs("not a crs"), "graph", "graph", "crs", "'not a crs' is not a CRS"),
    ("missing x", _del_x, "node", 2, "x", "missing"),
    ("x as text", _node("x", "500000"), "node", 0, "x", "'500000' is a str, not a number"),
    ("y not finite", _node("y", math.inf), "node", 0, "y", "inf is not finite"),
    ("negative street count", _node("street_count", -1), "node", 0, "street_count", "-1 is not an integer"),
    ("length mismatch", _length_off, "edge", E0, "length", "107.059 m differs from the geometry length 102.059 m"),
    ("length missing", _del_length, "edge", E0, "length", "missing"),
    ("length negative", _set("length", -3.0), "edge", E0, "length", "-3.0 is not a finite number > 0"),
    ("length NaN", _set("length", math.nan), "edge", E0, "length", "nan is not a finite number > 0"),
    ("geometry off its nodes", _geometry_moved, "edge", E0, "geometry", "starts 5 m from node u"),
    ("geometry against travel", _geometry_flipped, "edge", E0, "geometry", "runs from node v to node u"),
    ("geometry multi", _geometry_multi, "edge", E0, "geometry", "is a MultiLineString"),
    ("geometry not a shape", _set("geometry", "LINESTRING (0 0, 1 1)"), "edge", E0, "geometry", "is a str"),
    ("name as JSON text", _set("name", '["Main Road", "Old Road"]'), "edge", E0, "name", "is JSON text"),
    ("name as a list", _set("name", ["Main Road", "Old Road"]), "edge", E0, "name", "is a list"),
    ("name NaN", _set("name", math.nan), "edge", E0, "name", "is NaN"),
    ("name 'nan' text", _set("name", "nan"), "edge", E0, "name", "is 'nan', a missing value"),
    ("name None", _set("name", None), "edge", E0, "name", "is a NoneType"),
    ("name empty", _set("name", " "), "edge", E0, "name", "is empty"),
    ("negative travel time", _set("travel_time_s", -10.0), "edge", E0, "travel_time_s", "-10.0 is not a finite"),
    ("stale travel time", _stale_time, "edge", E0, "travel_time_s", "51.0293 s is not length / speed_mps = 25.5147 s"),
    ("walk time as text", _set("walk_time_s", "12"), "edge", E0, "walk_time_s", "'12' is a str"),
    ("zero speed", _set("speed_mps", 0.0), "edge", E0, "speed_mps", "0.0 is not a finite number > 0"),
    ("walk speed NaN", _set("walk_speed_mps", math.nan), "edge", E0, "walk_speed_mps", "nan is not"),
    ("oneway as text", _set("oneway", "yes"), "edge", E0, "oneway", "'yes' is not a bool"),
    ("reversed as list", _set("reversed", [False, True]), "edge", E0, "reversed", "[False, True] is not a bool"),
    ("bridge as int", _set("bridge", 1), "edge", E0, "bridge", "1 is not a bool"),
    ("reversed copy without its road", _drop_forward_twin, "edge", (1, 0, 0), "reversed", "is True but"),
    ("two-way road with one direction", _one_way_without_twin, "edge", E0, "oneway", "is False but"),
    ("highway as list", _set("highway", ["track", "path"]), "edge", E0, "highway", "['track', 'path'] is not"),
    ("layer as float", _set("layer", 1.0), "edge", E0, "layer", "1.0 is not an integer"),
    ("osmid empty list", _set("osmid", []), "edge", E0, "osmid", "[] is not an id"),
    ("source as int", _set("source", 3), "edge", E0, "source", "3 is not a str"),
    ("ndvi out of range", _set("ndvi_p80", 1.5), "edge", E0, "ndvi_p80", "1.5 is not an NDVI value"),
    ("condition unknown label", _set("condition", "bad"), "edge", E0, "condition", "'bad' is not one of"),
    ("condition unknown with ndvi", _set("condition", "unknown"), "edge", E0, "condition", "'unknown' with ndvi"),
    ("not a MultiDiGraph", _not_multidigraph, "graph", "graph", None, "is a networkx DiGraph"),
]


@pytest.mark.parametrize(("label", "mutate", "element", "where", "attribute", "message"), CASES,
                         ids=[c[0] for c in CASES])
def test_each_broken_convention_gives_exactly_its_problem(label, mutate, element, where, attribute, message):
    G = _base()
    H = mutate(G)
    G = G if H is None else H
    problems = validate_graph(G)
    assert len(problems) == 1, "\n".join(map(str, problems))
    (p,) = problems
    assert isinstance(p, GraphProblem)
    assert (p.element, p.where, p.attribute) == (element, where, attribute)
    assert message in p.message, p.message


def test_strict_raises_with_counts_and_the_first_problems():
    G = _base()
    for e in G.edges(keys=True):
        G.edges[e]["name"] = math.nan
    del G.graph["crs"]
    with pytest.raises(InputDataError) as info:
        validate_graph(G, strict=True)
    text = str(info.value)
    assert "5 of geofire's road-graph conventions" in text
    assert "4 x edge 'name'" in text and "1 x graph 'crs'" in text
    assert "graph 'crs': missing" in text and "edge (0, 1, 0) 'name': is NaN" in text
    # without strict the same problems come back as a list, graph first
    problems = validate_graph(G)
    assert [p.attribute for p in problems] == ["crs"] + ["name"] * 4


def test_tolerances_are_parameters():
    G = _base()
    _edge(G)["geometry"] = translate(_edge(G)["geometry"], 0.005, 0.0)
    assert validate_graph(G) == []  # within the default 1 cm
    assert [p.attribute for p in validate_graph(G, coord_tol_m=0.001)] == ["geometry"]
    d = _edge(G)
    d["length"] *= 1.005
    d["travel_time_s"] = d["length"] / d["speed_mps"]
    d["walk_time_s"] = d["length"] / d["walk_speed_mps"]
    assert validate_graph(G) == []  # within the default 1 %
    assert [p.attribute for p in validate_graph(G, length_rtol=1e-3)] == ["length"]


def test_edges_without_geometry_are_straight_and_valid():
    G = _base()
    for e in list(G.edges(keys=True)):
        del G.edges[e]["geometry"]
    _assert_valid(G)
