"""Figure helpers and the quicklooks (geofire.export.figures, geofire.export.quicklooks)."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from geofire.export import figures as F
from geofire.export.gpkg import collect_vectors, prepare_layers
from geofire.export.quicklooks import _position, draw_all
from geofire.export.run import find_rasters
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run


@pytest.mark.parametrize("span,expected", [(3200, 500), (10, 2), (1000, 200), (7.3e4, 1e4), (0.9, 0.1)])
def test_nice_length(span, expected):
    assert F.nice_length(span) == pytest.approx(expected)


def test_true_north_follows_meridian_convergence():
    # gamma ~= (lon - lon0) * sin(lat) for Transverse Mercator near the central meridian
    assert F.true_north_angle("EPSG:32648", 500000.0, 3300000.0) == pytest.approx(0.0, abs=1e-6)
    from pyproj import Transformer

    x, y = Transformer.from_crs(4326, 32648, always_xy=True).transform(106.4, 29.8)
    assert F.true_north_angle("EPSG:32648", x, y) == pytest.approx(1.4 * math.sin(math.radians(29.8)), abs=0.01)
    assert F.true_north_angle("EPSG:4326", 10.0, 50.0) == 0.0


def test_map_furniture(tmp_path):
    fig, ax = F.map_axes(extent=(634000, 3300000, 637200, 3303200), crs="EPSG:32648", title="t")
    assert F.add_scale_bar(ax) == 500.0
    assert "500 m" in [t.get_text() for t in ax.texts]
    F.add_north_arrow(ax, crs="EPSG:32648")
    assert "N" in [t.get_text() for t in ax.texts]
    leg = F.add_legend(ax, [F.line_handle("good road", F.COLOURS["road_good"]),
                            F.line_handle("poor road", "white", casing="grey"),
                            F.marker_handle("shelter", F.COLOURS["shelter"]), F.patch_handle("fire", "red")])
    assert [t.get_text() for t in leg.get_texts()] == ["good road", "poor road", "shelter", "fire"]
    label = F.label_inputs(fig, synthetic=True)
    assert "SYNTHETIC" in label.get_text()
    assert F.label_inputs(fig, synthetic=False, source="Sentinel-2 L2A").get_text() == "Real data | Sentinel-2 L2A"
    p = F.save_figure(fig, tmp_path / "m.png", dpi=50)
    assert Image.open(p).size[0] > 100
    assert not plt.fignum_exists(fig.number)
    fig, ax = F.map_axes(extent=(0, 0, 2500, 2500))
    F.add_scale_bar(ax)
    assert "500 m" in [t.get_text() for t in ax.texts]
    plt.close(fig)


def test_position_along_route_by_vertex_times():
    from shapely.geometry import LineString

    line = LineString([(0, 0), (100, 0), (100, 300)])
    # 0 -> 10 min over the first 100 m, then 10 -> 20 min over 300 m
    p = _position(line, 15.0, 0.0, 20.0, [0.0, 10.0, 20.0])
    assert (p.x, p.y) == pytest.approx((100.0, 150.0))
    q = _position(line, 10.0, 0.0, 20.0, None)  # constant speed: half of 400 m
    assert (q.x, q.y) == pytest.approx((100.0, 100.0))
    assert _position(line, 99.0, 0.0, 20.0, None).coords[0] == (100.0, 300.0)


def _red_fraction(img: Image.Image) -> float:
    a = np.asarray(img.convert("RGB")).astype(int)
    red = (a[..., 0] > 100) & (a[..., 1] < 60) & (a[..., 2] < 60)
    return float(red.mean())


@pytest.mark.slow
def test_draw_all_on_fixture(tmp_path):
    fx = make_fixture_run(tmp_path / "run")
    layers = prepare_layers(collect_vectors(fx.run_dir), reference_time=REFERENCE_TIME)
    out = draw_all(fx.run_dir, layers, rasters=find_rasters(fx.run_dir), s2_stack=fx.inputs["s2_stack"], name="fixture",
                   synthetic=True, reference_time=REFERENCE_TIME, dpi=60, frames=5)
    assert set(out) == {"quicklook_s2_views", "quicklook_road_condition", "quicklook_fire_spread", "quicklook_routes",
                        "quicklook_overview", "animation_fire_routes"}
    for key, p in out.items():
        assert p.parent.name == "quicklooks" and p.name.startswith("map_"), key
        img = Image.open(p)
        arr = np.asarray(img.convert("RGB"))
        assert arr.std() > 10, f"{key} looks blank"
    gif = Image.open(out["animation_fire_routes"])
    assert gif.n_frames == 5
    fractions = []
    for i in range(gif.n_frames):
        gif.seek(i)
        fractions.append(_red_fraction(gif))
    assert fractions[-1] > 2 * fractions[0] > 0, fractions  # the fire grows over the 30-min window
    assert all(b >= a - 1e-3 for a, b in zip(fractions, fractions[1:], strict=False)), fractions


def test_static_routes_known_answer():
    """Square a-b-c-d: the routed path goes a-d-c (slow, 2 x 100 s); ignoring the fire, a-b-c
    is 2 x 30 s; the off-graph access legs (10 s each by vertex_times_s) are kept."""
    import geopandas as gpd
    from shapely.geometry import LineString

    from geofire.export.quicklooks import static_routes

    a, b, c, d = (0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)
    rows = [("a", "b", a, b, 30.0), ("b", "c", b, c, 30.0), ("a", "d", a, d, 100.0), ("d", "c", d, c, 100.0)]
    rows += [(v, u, q, p, t) for u, v, p, q, t in rows]
    edges = gpd.GeoDataFrame({"u": [r[0] for r in rows], "v": [r[1] for r in rows],
                              "travel_time_s": [r[4] for r in rows]},
                             geometry=[LineString([r[2], r[3]]) for r in rows], crs="EPSG:32648")
    route = gpd.GeoDataFrame({"rank": [1], "vertex_times_s": ["[0, 10, 110, 210, 220]"]},
                             geometry=[LineString([(-10, 0), a, d, c, (110, 100)])], crs="EPSG:32648")
    out = static_routes(route, edges)
    assert len(out) == 1
    assert out["travel_time_s"].iloc[0] == pytest.approx(60.0 + 20.0)
    assert out["eta_label"].iloc[0] == "no fire: 1.3 min"
    assert list(out.geometry.iloc[0].coords) == [(-10, 0), a, b, c, (110, 100)]
    assert static_routes(route, None) is None


def test_display_reads_are_decimated_and_keep_single_fire_pixels(tmp_path, monkeypatch):
    """Quicklooks read rasters at most DISPLAY_MAX_PX on a side; a lone fire pixel survives the
    block maximum, and band means survive the averaging."""
    import rasterio
    from rasterio.transform import from_origin

    from geofire.export import quicklooks as Q

    monkeypatch.setattr(Q, "DISPLAY_MAX_PX", 100)
    a = np.zeros((1, 450, 300), dtype="uint8")
    a[0, 401, 7] = 1                        # one fire pixel -> block (80, 1) at factor 5
    a[0, 0:5, 0:5] = 255
    p = tmp_path / "fire.tif"
    with rasterio.open(p, "w", driver="GTiff", width=300, height=450, count=1, dtype="uint8", nodata=255,
                       crs="EPSG:32650", transform=from_origin(0, 4500, 10, 10)) as ds:
        ds.write(a)
    with rasterio.open(p) as ds:
        m = Q._read_display_mask(ds)
        v = Q._read_display(ds, [1])
    assert m.shape == (90, 60) and m.sum() == 1 and m[80, 1]
    assert v.shape == (1, 90, 60) and np.isnan(v[0, 0, 0]) and np.nanmax(v) < 1
