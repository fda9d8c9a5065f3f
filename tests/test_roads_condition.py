"""NDVI road condition, classical extractor, vector+segmented merge."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
import rasterio
from graph_builders import graph_from_lines
from shapely.geometry import LineString

from geofire.errors import ConfigError, MissingBandsError
from geofire.grid import GeoGrid, write_raster
from geofire.roads.classical import classical_road_mask
from geofire.roads.condition import (
    ConditionParams,
    assess_condition,
    ndvi,
    ndvi_from_s2_stack,
    write_ndvi_raster,
)
from geofire.roads.merge import merge_graphs, physical_edges

X0, Y0 = 500000.0, 4000000.0


def _two_way(lines, speed=10.0, crs="EPSG:32631", **attrs):
    return graph_from_lines(lines, crs=crs, two_way=True, **{"speed_mps": speed, "highway": "track", **attrs})


def test_ndvi_values():
    r = np.array([0.1, 0.2, 0.0, np.nan], np.float32)
    n = np.array([0.5, 0.2, 0.0, 0.3], np.float32)
    out = ndvi(r, n)
    assert out[0] == pytest.approx(0.4 / 0.6) and out[1] == 0.0
    assert math.isnan(out[2]) and math.isnan(out[3])


def test_condition_median_and_p80():
    # 1 m grid: NDVI 0.05 (bare road) everywhere, a vegetated block (0.7) in the east, and a
    # 2 m grass centre strip (0.6) along y = 50.5 between x = 0 and 100
    g = GeoGrid.from_bounds((X0, Y0, X0 + 200, Y0 + 100), 1.0, "EPSG:32631")
    nd = np.full(g.shape, 0.05, np.float32)
    nd[:, 150:] = 0.7
    nd[49:51, 0:100] = 0.6   # rows 49, 50: pixel centres y = Y0 + 50.5, Y0 + 49.5
    G = _two_way([
        LineString([(X0 + 10, Y0 + 20), (X0 + 100, Y0 + 20)]),     # bare: good
        LineString([(X0 + 160, Y0 + 20), (X0 + 190, Y0 + 80)]),    # in vegetation: median high -> poor
        LineString([(X0 + 0, Y0 + 50.5), (X0 + 100, Y0 + 50.5)]),  # grass strip in the middle: P80 -> poor
    ])
    prm = ConditionParams(buffer_m=2.0)
    assess_condition(G, nd, g, prm)
    by = {}
    for *_, d in G.edges(data=True):
        by.setdefault(round(d["length"]), []).append(d)
    good, veg, strip = by[90], by[round(math.hypot(30, 60))], by[100]
    assert all(d["condition"] == "good" for d in good)
    assert good[0]["ndvi"] == pytest.approx(0.05, abs=1e-6)
    assert veg[0]["condition"] == "poor" and veg[0]["ndvi"] == pytest.approx(0.7, abs=1e-6)
    # the 2 m buffer around y = 50.5 holds the pixel centres 48.5..52.5 (5 rows), 2 of them the
    # 0.6 strip: median 0.05, P80 0.6
    assert strip[0]["ndvi"] == pytest.approx(0.05, abs=1e-6)
    assert strip[0]["ndvi_p80"] == pytest.approx(0.6, abs=1e-6)
    assert strip[0]["condition"] == "poor"
    for d in good:
        assert d["speed_mps"] == 10.0 and d["walk_speed_mps"] == pytest.approx(1.4)
    for d in veg + strip:
        assert d["speed_mps"] == 5.0 and d["walk_speed_mps"] == pytest.approx(1.12)
        assert d["travel_time_s"] == pytest.approx(d["length"] / 5.0)
    # running twice does not compound the speed factor
    assess_condition(G, nd, g, prm)
    assert all(d["speed_mps"] in (10.0, 5.0) for *_, d in G.edges(data=True))
    # outside the raster -> unknown, speed kept
    H = _two_way([LineString([(X0 + 1000, Y0), (X0 + 1100, Y0)])])
    assess_condition(H, nd, g)
    assert {d["condition"] for *_, d in H.edges(data=True)} == {"unknown"}
    with pytest.raises(ConfigError):
        ConditionParams(poor_median=2.0)


def test_ndvi_from_s2_stack_and_raster(tmp_path):
    g10 = GeoGrid.from_bounds((X0, Y0, X0 + 100, Y0 + 100), 10.0, "EPSG:32631")
    red = np.full(g10.shape, 0.1, np.float32)
    nir = np.full(g10.shape, 0.3, np.float32)
    p = write_raster(tmp_path / "s2.tif", np.stack([red, nir]), g10, descriptions=["B04", "B08"])
    g2 = GeoGrid.from_bounds((X0 + 20, Y0 + 20, X0 + 60, Y0 + 60), 2.0, "EPSG:32631")
    out = ndvi_from_s2_stack(p, g2)
    assert out.shape == g2.shape and np.allclose(out, 0.5)
    q = write_raster(tmp_path / "s2b.tif", np.stack([red, nir]), g10, descriptions=["B11", "B12"])
    with pytest.raises(MissingBandsError, match="B04"):
        ndvi_from_s2_stack(q, g2)
    ortho = write_raster(tmp_path / "o.tif", np.stack([red * 255, red * 255, red * 255, nir * 255]).astype(np.uint8),
                         g10)
    nd = write_ndvi_raster(ortho, tmp_path / "ndvi.tif", red_band=1, nir_band=4, block_rows=3)
    with rasterio.open(nd) as ds:
        a = ds.read(1)
    assert np.allclose(a, (76 - 25) / (76 + 25))


def test_classical_extractor_keeps_roads_drops_roofs():
    res = 0.5
    img = np.zeros((4, 400, 400), np.float32)
    img[:] = np.array([40, 80, 35, 200], np.float32)[:, None, None]  # vegetation
    img[:, 195:205, :] = np.array([110, 110, 115, 100], np.float32)[:, None, None]  # 5 m road
    img[:, 40:100, 40:100] = np.array([200, 195, 190, 180], np.float32)[:, None, None]  # 30 m roof
    m = classical_road_mask(img, res_m=res)
    assert m[200, 10:390].mean() > 0.95
    assert not m[50:90, 50:90].any()
    assert not m[300:, :].any()
    # RGB only (excess-green vegetation index) gives the same here
    m3 = classical_road_mask(img[:3], res_m=res, nir_index=None)
    assert m3[200, 10:390].mean() > 0.95 and not m3[50:90, 50:90].any()


def test_merge_vector_wins_and_new_roads_connect():
    vec = _two_way([LineString([(X0, Y0), (X0 + 300, Y0)])], speed=20.0, name="Main road")
    for *_, d in vec.edges(data=True):
        d["highway"] = "primary"
    seg = _two_way([
        LineString([(X0 + 5, Y0 + 2), (X0 + 295, Y0 + 2)]),     # the same road, 2 m off
        LineString([(X0 + 150, Y0 + 3), (X0 + 150, Y0 + 200)]),  # a track the vector data lacks
    ], speed=6.9)
    M = merge_graphs(vec, seg, tolerance_m=8.0)
    phys = physical_edges(M)
    src = {}
    for *_, d in phys:
        src[d.get("source")] = src.get(d.get("source"), 0.0) + d["length"]
    assert src["vector"] == pytest.approx(300.0, abs=0.01)
    assert src["segmentation"] == pytest.approx(200 - 8, abs=0.5)  # cut at the 8 m buffer
    assert src["connector"] == pytest.approx(8.0, abs=0.5)
    assert nx.number_weakly_connected_components(M) == 1
    assert {d["highway"] for *_, d in phys if d.get("source") == "vector"} == {"primary"}
    assert all(d["speed_mps"] == 20.0 for *_, d in phys if d.get("source") == "vector")
