"""What the export does to be quick gives the same bytes: GeoJSON numbers re-rounded through a
fast path for those already rounded, road geometries converted once per set of quicklooks."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import shapely

from geofire.export import figures as F
from geofire.export import geojson as gj
from geofire.export import quicklooks


def _slow(s: str, precision: int) -> str:
    v = round(float(s), precision)
    return repr(v) if math.isfinite(v) else s


@pytest.mark.parametrize("precision", range(0, gj.MAX_DECIMALS + 1))
def test_plain_numbers_are_what_round_and_repr_give(precision):
    plain = gj._plain_number(precision)
    rng = random.Random(precision)
    hits = 0
    for _ in range(20_000):
        x = round(rng.uniform(-10.0 ** rng.randint(0, 17), 10.0 ** rng.randint(0, 17)), rng.randint(0, 9))
        for s in (repr(x), f"{x:.17g}", f"{x:.15g}", f"{x:.{rng.randint(0, 9)}f}"):
            if plain(s):
                hits += 1
                assert _slow(s, precision) == s, s
    assert hits > 100  # the fast path is taken
    for s in ("0.5", "1e-05", "152", "151.50", "123456789.5", "nan"):
        assert not plain(s), s


def test_geometry_texts_round_as_before():
    rng = np.random.default_rng(3)
    geoms = np.array([shapely.LineString(rng.uniform(-180, 180, (50, 2))),
                      shapely.Polygon([(0, 0), (1e-5, 0), (1e-5, 2.5), (0, 0)]),
                      shapely.Point(106.44917450000001, 29.8), None,
                      shapely.MultiPoint([(1, 2), (-0.0, 3.14159265358979)])], dtype=object)
    for precision in (0, 3, 6, 7):
        texts = gj._geometry_texts(geoms, precision)
        assert texts[3] is None
        for g, t in zip(geoms, texts, strict=True):
            if g is not None:
                assert t == gj._NUMBER_RE.sub(lambda m, p=precision: _slow(m.group(), p), shapely.to_geojson(g))


def test_road_geometries_converted_once_per_draw_all(tmp_path, monkeypatch):
    from geofire import layers as L
    from geofire.export.gpkg import collect_vectors, prepare_layers
    from geofire.export.run import find_rasters
    from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

    fx = make_fixture_run(tmp_path / "run", size=80)
    layers = prepare_layers(collect_vectors(fx.run_dir, fx.inputs), reference_time=REFERENCE_TIME, observed_at=None)
    calls = []
    real = F.road_segments
    monkeypatch.setattr(F, "road_segments", lambda *a, **k: calls.append(1) or real(*a, **k))
    out = quicklooks.draw_all(tmp_path, layers, rasters=find_rasters(fx.run_dir, fx.inputs), s2_stack=None,
                              name="fixture", synthetic=True, reference_time=REFERENCE_TIME, animation=False)
    assert {"quicklook_road_condition", "quicklook_routes"} <= set(out) and len(layers[L.ROAD_EDGES])
    assert len(calls) == 1 and not quicklooks._SEGMENT_CACHE  # converted once, released after
