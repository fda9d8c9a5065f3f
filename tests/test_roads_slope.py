"""osmnx speed/time attributes on the road graph, and walking speeds from slope (Tobler 1993)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from graph_builders import graph_from_lines
from pyproj import Transformer
from shapely.geometry import LineString

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, write_raster
from geofire.roads.condition import apply_walk_slope, assess_condition, tobler_speed_kmh
from geofire.roads.conventions import validate_graph
from geofire.roads.graph_io import read_graph
from geofire.roads.pipeline import VectorOptions, build_road_graph, dem_elevation
from geofire.roads.vector import graph_from_vectors
from geofire.routing.csr import CSRGraph

UTM = "EPSG:32631"
X0, Y0 = 400000.0, 4700000.0
GRADE = 0.1  # 100 m over 1 km, rising eastwards
_to_ll = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)


def _geojson(path: Path, features: list[tuple[list[tuple[float, float]], dict]]) -> Path:
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props,
         "geometry": {"type": "LineString", "coordinates": [list(_to_ll.transform(X0 + x, Y0 + y)) for x, y in pts]}}
        for pts, props in features]}
    path.write_text(json.dumps(fc))
    return path


def _ramp_dem(path: Path, crs: str = UTM) -> Path:
    """A DEM rising GRADE eastwards from 500 m at X0 (in UTM 31N), written in ``crs``."""
    if crs == UTM:
        grid = GeoGrid.from_bounds((X0 - 200, Y0 - 300, X0 + 1200, Y0 + 300), 10.0, UTM, snap=False)
        x, _ = grid.cell_centres()
    else:
        lon0, lat0 = _to_ll.transform(X0 - 200, Y0 - 300)
        lon1, lat1 = _to_ll.transform(X0 + 1200, Y0 + 300)
        grid = GeoGrid.from_bounds((lon0, lat0, lon1, lat1), 1e-4, crs, snap=False)
        lon, lat = grid.cell_centres()
        x, _ = Transformer.from_crs(crs, UTM, always_xy=True).transform(lon, lat)
    return write_raster(path, (500.0 + GRADE * (x - X0)).astype("float32"), grid)


def _flat_rated(lines: list[LineString], **attrs: object) -> nx.MultiDiGraph:
    G = graph_from_lines(lines, crs=UTM, **attrs)
    assess_condition(G, None, None)
    return G


def _expected_times(length: float, grade: float, flat_mps: float = 1.4) -> tuple[float, float]:
    """(uphill, downhill) walking time of a straight edge of constant grade, Tobler's formula, s."""
    flat_kmh = 6.0 * math.exp(-3.5 * 0.05)
    up = length / (flat_mps * 6.0 * math.exp(-3.5 * abs(grade + 0.05)) / flat_kmh)
    down = length / (flat_mps * 6.0 * math.exp(-3.5 * abs(-grade + 0.05)) / flat_kmh)
    return up, down


# ---- osmnx attributes ---------------------------------------------------------------------


def test_builders_write_osmnx_speed_and_travel_time(tmp_path):
    p = _geojson(tmp_path / "r.geojson", [([(0, 0), (500, 0)], {"highway": "primary"}),
                                          ([(500, 0), (500, 300)], {"highway": "track", "oneway": "yes"})])
    G = graph_from_vectors(p, crs=UTM)
    for *_, d in G.edges(data=True):
        assert d["speed_kph"] == pytest.approx(d["speed_mps"] * 3.6)
        assert d["travel_time"] == pytest.approx(d["length"] / d["speed_mps"])
    assess_condition(G, None, None)  # rewrites the speeds: the osmnx pair follows
    for *_, d in G.edges(data=True):
        assert d["speed_kph"] == pytest.approx(d["speed_mps"] * 3.6)
        assert d["travel_time"] == pytest.approx(d["travel_time_s"])
    assert validate_graph(G) == []


def test_osmnx_functions_work_on_the_graph(tmp_path):
    ox = pytest.importorskip("osmnx")
    p = _geojson(tmp_path / "r.geojson", [([(0, 0), (500, 0)], {"highway": "primary"}),
                                          ([(500, 0), (500, 300)], {"highway": "residential"}),
                                          ([(0, 0), (0, 300), (500, 300)], {"highway": "track"})])
    G = graph_from_vectors(p, crs=UTM)
    assess_condition(G, None, None)
    ours = {(u, v, k): d["travel_time"] for u, v, k, d in G.edges(keys=True, data=True)}
    H = ox.routing.add_edge_travel_times(G.copy())  # osmnx's own: length / speed_kph
    for (u, v, k), t in ours.items():
        assert H.edges[u, v, k]["travel_time"] == pytest.approx(t, rel=1e-3)
    a, b = (min(G.nodes, key=lambda n: (G.nodes[n]["x"], G.nodes[n]["y"])),
            max(G.nodes, key=lambda n: (G.nodes[n]["x"], G.nodes[n]["y"])))
    route = ox.routing.shortest_path(G, a, b, weight="travel_time")
    assert route == nx.shortest_path(G, a, b, weight="travel_time_s")
    nodes, edges = ox.convert.graph_to_gdfs(G)
    assert {"speed_kph", "travel_time"} <= set(edges.columns)


def test_validate_graph_checks_speed_kph_and_travel_time():
    G = _flat_rated([LineString([(X0, Y0), (X0 + 100, Y0)])], speed_mps=10.0)
    assert validate_graph(G) == []
    d = G.edges[0, 1, 0]
    d["speed_kph"] = 10.0  # km/h mistaken for m/s
    d["travel_time"] = 1000.0
    problems = {p.attribute: p for p in validate_graph(G)}
    assert set(problems) == {"speed_kph", "travel_time"}
    assert "speed_mps * 3.6 = 36" in problems["speed_kph"].message
    d["speed_kph"] = -1.0
    assert [p.attribute for p in validate_graph(G)] == ["speed_kph", "travel_time"]
    del d["speed_mps"], d["travel_time_s"]  # osmnx's pair alone: travel_time = length / (speed_kph / 3.6)
    d["speed_kph"], d["travel_time"] = 36.0, 10.0
    assert validate_graph(G) == []
    d["walk_speed_reverse_mps"] = 0.0
    assert [p.attribute for p in validate_graph(G)] == ["walk_speed_reverse_mps"]


# ---- walking speed from slope -------------------------------------------------------------


def test_tobler_function():
    assert float(tobler_speed_kmh(-0.05)) == pytest.approx(6.0)
    assert float(tobler_speed_kmh(0.0)) == pytest.approx(6.0 * math.exp(-0.175))
    assert float(tobler_speed_kmh(0.1)) == pytest.approx(6.0 * math.exp(-3.5 * 0.15))
    assert float(tobler_speed_kmh(-0.1)) == pytest.approx(6.0 * math.exp(-3.5 * 0.05))


@pytest.mark.parametrize("dem_crs", [UTM, "EPSG:4326"])
def test_uphill_and_downhill_times_follow_tobler(tmp_path, dem_crs):
    dem = _ramp_dem(tmp_path / "dem.tif", dem_crs)
    G = _flat_rated([LineString([(X0, Y0), (X0 + 1000, Y0)])], speed_mps=10.0, two_way=True)
    elevation, pixel_m = dem_elevation(dem, UTM, (X0, Y0, X0 + 1000, Y0))
    assert pixel_m == pytest.approx(10.0, rel=0.25)
    assert apply_walk_slope(G, elevation, pixel_m) == 2
    up, down = _expected_times(1000.0, GRADE)
    east, west = G.edges[0, 1, 0], G.edges[1, 0, 0]
    assert east["walk_time_s"] == pytest.approx(up, rel=0.01)
    assert west["walk_time_s"] == pytest.approx(down, rel=0.01)
    assert east["walk_speed_reverse_mps"] == pytest.approx(1000.0 / down, rel=0.01)
    assert west["walk_speed_reverse_mps"] == pytest.approx(1000.0 / up, rel=0.01)
    assert east["walk_speed_mps"] == pytest.approx(east["length"] / east["walk_time_s"])
    assert validate_graph(G) == []


def test_flat_ground_keeps_the_condition_walk_speed(tmp_path):
    dem = _ramp_dem(tmp_path / "dem.tif")
    G = _flat_rated([LineString([(X0 + 100, Y0 - 200), (X0 + 100, Y0 + 200)])])  # along a contour
    elevation, pixel_m = dem_elevation(dem, UTM, (X0 + 100, Y0 - 200, X0 + 100, Y0 + 200))
    apply_walk_slope(G, elevation, pixel_m)
    d = G.edges[0, 1, 0]
    assert d["walk_speed_mps"] == pytest.approx(1.4) and d["walk_speed_reverse_mps"] == pytest.approx(1.4)


def test_edges_off_the_dem_walk_flat_and_a_dem_elsewhere_is_refused(tmp_path):
    dem = _ramp_dem(tmp_path / "dem.tif")
    G = _flat_rated([LineString([(X0, Y0), (X0 + 1000, Y0)]), LineString([(X0 + 5000, Y0), (X0 + 5100, Y0)])])
    elevation, pixel_m = dem_elevation(dem, UTM, (X0, Y0, X0 + 5100, Y0))
    assert apply_walk_slope(G, elevation, pixel_m) == 1
    far = G.edges[2, 3, 0]
    assert far["walk_speed_mps"] == pytest.approx(1.4) and far["walk_speed_reverse_mps"] == pytest.approx(1.4)
    with pytest.raises(InputDataError, match="does not cover the road graph"):
        dem_elevation(dem, UTM, (X0 + 1e5, Y0, X0 + 1e5 + 10, Y0 + 10))


def test_walk_view_uses_the_reverse_speed_on_the_reverse_slot(tmp_path):
    dem = _ramp_dem(tmp_path / "dem.tif")
    one_way = LineString([(X0, Y0), (X0 + 1000, Y0)])
    G = _flat_rated([one_way], access_walk=True, oneway=True)
    two = graph_from_lines([LineString([(X0, Y0 + 100), (X0 + 1000, Y0 + 100)])], crs=UTM, two_way=True,
                           access_walk=True, oneway=False)
    G = nx.disjoint_union(G, two)
    assess_condition(G, None, None)
    apply_walk_slope(G, *dem_elevation(dem, UTM, (X0, Y0, X0 + 1000, Y0 + 100)))
    up, down = _expected_times(1000.0, GRADE)
    csr = CSRGraph.from_networkx(G, mode="walk")
    assert csr.n_slots == 4  # the one-way edge both ways, the two-way pair as it is
    speed = {(csr.node_ids[int(a)], csr.node_ids[int(b)]): float(s)
             for a, b, s in zip(csr.tails, csr.heads, csr.attrs["walk_speed_mps"], strict=True)}
    assert speed[(0, 1)] == pytest.approx(1000.0 / up, rel=0.01)
    assert speed[(1, 0)] == pytest.approx(1000.0 / down, rel=0.01)  # the added reverse slot: downhill
    assert speed[(2, 3)] == pytest.approx(G.edges[2, 3, 0]["walk_speed_mps"])
    assert speed[(3, 2)] == pytest.approx(G.edges[3, 2, 0]["walk_speed_mps"])
    assert speed[(3, 2)] == pytest.approx(speed[(1, 0)], rel=1e-6)
    drive = CSRGraph.from_networkx(G, mode="drive")  # no walk rules bind the car: one slot per edge
    assert drive.n_slots == 3


def test_build_road_graph_with_dem_round_trip(tmp_path):
    p = _geojson(tmp_path / "r.geojson", [([(0, 0), (1000, 0)], {"highway": "residential"}),
                                          ([(1000, 0), (1000, 200)], {"highway": "footway", "oneway": "yes"})])
    dem = _ramp_dem(tmp_path / "dem.tif")
    flat_path, flat = build_road_graph(tmp_path / "flat.gpkg", UTM, vectors=VectorOptions(p))
    path, summary = build_road_graph(tmp_path / "g.gpkg", UTM, vectors=VectorOptions(p), dem_path=dem)
    assert "walk_slope" not in flat
    assert summary["walk_slope"]["edges_on_dem"] == summary["edges"] == 3
    F, G = read_graph(flat_path), read_graph(path)
    assert all("walk_speed_reverse_mps" not in d and d["walk_speed_mps"] == pytest.approx(1.4)
               for *_, d in F.edges(data=True))
    up, down = _expected_times(1000.0, GRADE)
    for u, v, d in G.edges(data=True):
        for k in ("speed_kph", "travel_time", "walk_speed_mps", "walk_speed_reverse_mps", "walk_time_s"):
            assert isinstance(d[k], float), k
        if d["highway"] == "residential":
            east = G.nodes[v]["x"] > G.nodes[u]["x"]
            assert d["walk_time_s"] == pytest.approx(up if east else down, rel=0.01)
            assert d["walk_speed_reverse_mps"] == pytest.approx(1000.0 / (down if east else up), rel=0.01)
        else:
            assert d["walk_speed_mps"] == pytest.approx(1.4, rel=1e-3)  # along the contour
    assert validate_graph(G) == [] and validate_graph(F) == []
    csr = CSRGraph.from_networkx(G, mode="walk")
    assert csr.n_slots == 4
    assert np.isfinite(csr.attrs["walk_speed_mps"].astype(float)).all()
