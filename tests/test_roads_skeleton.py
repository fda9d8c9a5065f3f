"""Mask -> skeleton -> graph, cleanup, and APLS with known answers."""

from __future__ import annotations

import cv2
import networkx as nx
import numpy as np
import pytest
from graph_builders import graph_from_lines
from shapely.geometry import LineString

from geofire.errors import ConfigError, CRSError, InputDataError
from geofire.grid import GeoGrid
from geofire.roads.apls import apls
from geofire.roads.merge import physical_edges
from geofire.roads.skeleton import GraphParams, mask_to_graph, trace_skeleton

X0, Y0 = 500000.0, 4000000.0


def _grid(h, w, res=1.0):
    return GeoGrid.from_bounds((X0, Y0, X0 + w * res, Y0 + h * res), res, "EPSG:32631")


def _graph_of(lines, crs="EPSG:32631"):
    return graph_from_lines(lines, crs=crs)


def _phys_lengths(G):
    return sorted(round(d["length"], 1) for *_, d in physical_edges(G))


def test_cross_mask_gives_plus_graph_georeferenced_at_pixel_centres():
    m = np.zeros((200, 300), np.uint8)
    cv2.line(m, (10, 100), (290, 100), 1, 7)
    cv2.line(m, (150, 10), (150, 190), 1, 7)
    G = mask_to_graph(m, _grid(200, 300))
    assert G.graph["crs"] == "EPSG:32631"
    assert G.number_of_nodes() == 5 and len(physical_edges(G)) == 4 and G.number_of_edges() == 8
    hub = [n for n, d in G.nodes(data=True) if d["street_count"] == 4]
    assert len(hub) == 1
    h = G.nodes[hub[0]]
    # row 100, col 150 -> pixel centre (x0 + 150.5, y_top - 100.5)
    assert h["x"] == pytest.approx(X0 + 150.5, abs=1.0) and h["y"] == pytest.approx(Y0 + 200 - 100.5, abs=1.0)
    assert _phys_lengths(G) == pytest.approx([89.0, 90.0, 140.0, 140.0], abs=2.0)
    for u, _v, d in G.edges(data=True):
        g = d["geometry"]
        assert g.coords[0] == pytest.approx((G.nodes[u]["x"], G.nodes[u]["y"]))
        assert d["length"] == pytest.approx(g.length)
        assert d["travel_time_s"] == pytest.approx(d["length"] / d["speed_mps"])


def test_closed_loop_and_isolated_pieces():
    m = np.zeros((120, 120), np.uint8)
    cv2.circle(m, (60, 60), 40, 1, 5)
    G = mask_to_graph(m, _grid(120, 120))
    (u, v, _k, d), = physical_edges(G)
    assert u == v  # one self-loop
    assert d["length"] == pytest.approx(2 * np.pi * 40, rel=0.05)
    # a short isolated dash is dropped as a small component
    m2 = np.zeros((100, 100), np.uint8)
    cv2.line(m2, (10, 50), (20, 50), 1, 3)
    assert mask_to_graph(m2, _grid(100, 100)).number_of_nodes() == 0


def test_spur_pruning_and_gap_bridging():
    m = np.zeros((100, 400), np.uint8)
    cv2.line(m, (10, 50), (180, 50), 1, 5)
    cv2.line(m, (192, 50), (390, 50), 1, 5)   # 12 px gap, collinear -> bridged
    cv2.line(m, (100, 50), (100, 47), 1, 1)   # a 3 px hair -> pruned
    G = mask_to_graph(m, _grid(100, 400), GraphParams(gap_m=15, spur_m=6))
    assert nx.number_weakly_connected_components(G) == 1
    assert G.number_of_nodes() == 2  # pass-through nodes merged away: one straight road
    assert sum(d.get("gap_bridged", False) for *_, d in physical_edges(G)) == 0  # merged into one edge
    assert _phys_lengths(G)[0] == pytest.approx(380, abs=3)
    # without bridging the gap stays
    G2 = mask_to_graph(m, _grid(100, 400), GraphParams(gap_m=0, join_m=0))
    assert nx.number_weakly_connected_components(G2) == 2
    # a dead end pointing at the side of another road is not a collinear gap ...
    m3 = np.zeros((200, 200), np.uint8)
    cv2.line(m3, (10, 100), (95, 100), 1, 5)
    cv2.line(m3, (105, 20), (105, 180), 1, 5)
    G3 = mask_to_graph(m3, _grid(200, 200), GraphParams(gap_m=15, gap_angle_deg=30, join_m=0))
    assert nx.number_weakly_connected_components(G3) == 2


def test_dead_end_joins_the_road_it_points_at():
    """T-junction gap: a road ending 10 m short of another road, pointing at it, is joined to
    it; the other road is split at the junction and keeps its length."""
    m = np.zeros((200, 200), np.uint8)
    cv2.line(m, (10, 100), (95, 100), 1, 5)
    cv2.line(m, (105, 20), (105, 180), 1, 5)
    grid = _grid(200, 200)
    G = mask_to_graph(m, grid, GraphParams(gap_m=15, gap_angle_deg=30, join_m=15))
    assert nx.number_weakly_connected_components(G) == 1
    deg3 = [n for n in G.nodes if G.nodes[n]["street_count"] == 3]
    assert len(deg3) == 1
    x, y = G.nodes[deg3[0]]["x"], G.nodes[deg3[0]]["y"]
    ex, ey = grid.pixel_to_map(100, 105)
    assert abs(x - ex) < 2.5 and abs(y - ey) < 2.5  # where the end's outward ray meets the road
    lengths = sorted(_phys_lengths(G))
    assert sum(lengths) == pytest.approx(85 + 10 + 160, abs=6)
    assert sum(d.get("gap_bridged", False) for *_, d in physical_edges(G)) == 1 or len(lengths) == 3
    # too far (20 m > join_m), pointing away, or parallel: not joined
    for far in ((10, 100, 85, 100), (95, 100, 180, 100)):
        m2 = np.zeros((200, 200), np.uint8)
        cv2.line(m2, far[:2], far[2:], 1, 5)
        cv2.line(m2, (105, 20), (105, 180), 1, 5) if far[0] == 10 else cv2.line(m2, (60, 20), (60, 180), 1, 5)
        G2 = mask_to_graph(m2, grid, GraphParams(gap_m=15, join_m=15))
        assert nx.number_weakly_connected_components(G2) == 2, far
    m4 = np.zeros((200, 200), np.uint8)
    cv2.line(m4, (10, 100), (150, 100), 1, 5)
    cv2.line(m4, (10, 110), (150, 110), 1, 5)
    assert nx.number_weakly_connected_components(mask_to_graph(m4, grid, GraphParams(join_m=15))) == 2


def test_trace_is_int64_safe_and_handles_empty():
    nodes, edges = trace_skeleton(np.zeros((10, 10), bool))
    assert len(nodes) == 0 and edges == []
    sk = np.zeros((5, 40), bool)
    sk[2, 3:37] = True
    nodes, edges = trace_skeleton(sk)
    assert len(nodes) == 2 and len(edges) == 1
    assert edges[0][2].dtype == np.int64 and len(edges[0][2]) == 32


def test_bad_inputs():
    with pytest.raises(InputDataError, match="shape"):
        mask_to_graph(np.zeros((10, 10), np.uint8), _grid(20, 20))
    with pytest.raises(ConfigError, match="spur_m"):
        GraphParams(spur_m=-1)


# ---- APLS --------------------------------------------------------------------------------


def test_apls_known_answers():
    gt = _graph_of([LineString([(0, 0), (100, 0)])])
    assert apls(gt, gt).apls == 1.0
    # a 20 m gap in the middle: the gt control point at 50 m has no proposal road within 4 m and
    # 0-100 is disconnected -> every gt pair fails (0); every proposal path exists in gt (1)
    r = apls(gt, _graph_of([LineString([(0, 0), (40, 0)]), LineString([(60, 0), (100, 0)])]))
    assert (r.gt_to_prop, r.prop_to_gt, r.apls) == (0.0, 1.0, 0.0)
    # a zig-zag within 3 m: control points 0, 50, 100 snap to its vertices, paths are longer by
    # the factor hypot(25, 3) / 25 on every pair
    z = _graph_of([LineString([(0, 0), (25, 3), (50, 0), (75, 3), (100, 0)])])
    r = apls(gt, z)
    assert r.gt_to_prop == pytest.approx(2 - np.hypot(25, 3) / 25, abs=1e-9)
    # a parallel copy 6 m away: outside the 4 m snapping radius -> 0; 2 m away -> 1
    assert apls(gt, _graph_of([LineString([(0, 6), (100, 6)])])).apls == 0.0
    assert apls(gt, _graph_of([LineString([(0, 2), (100, 2)])])).apls == pytest.approx(1.0)
    # harmonic mean
    r = apls(gt, z)
    assert r.apls == pytest.approx(2 / (1 / r.gt_to_prop + 1 / r.prop_to_gt))


def test_apls_missing_branch_and_crs_check():
    gt = _graph_of([LineString([(0, 0), (200, 0)]), LineString([(100, 0), (100, 150)])])
    prop = _graph_of([LineString([(0, 0), (200, 0)])])
    r = apls(gt, prop)
    assert 0 < r.gt_to_prop < 0.7 and r.prop_to_gt == pytest.approx(1.0)
    with pytest.raises(CRSError):
        apls(gt, _graph_of([LineString([(0, 0), (1, 0)])], crs="EPSG:32632"))
