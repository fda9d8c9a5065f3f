"""RFC 7946 writer and validator (geofire.export.geojson)."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon, shape
from shapely.geometry.polygon import orient

from geofire.errors import CRSError, InputDataError
from geofire.export.geojson import (
    assert_rfc7946,
    iso_utc,
    to_rfc7946,
    validate_geojson,
    write_geojson,
)

UTM48 = "EPSG:32648"


def _signed_area(ring):
    a = np.asarray(ring, dtype=float)
    return 0.5 * float(np.sum(a[:-1, 0] * a[1:, 1] - a[1:, 0] * a[:-1, 1]))


def _clockwise_polygon_with_ccw_hole() -> Polygon:
    ext = [(640000, 3302000), (640000, 3303000), (641000, 3303000), (641000, 3302000)]  # clockwise
    hole = [(640200, 3302200), (640800, 3302200), (640800, 3302800), (640200, 3302800)]  # counter-clockwise
    p = Polygon(ext, [hole])
    assert not p.exterior.is_ccw and p.interiors[0].is_ccw
    return p


def test_point_on_central_meridian_is_exact():
    # UTM 48N: false easting 500000 m at the central meridian 105 E; northing 0 at the equator.
    g = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(500000.0, 0.0)], crs=UTM48)
    fc = to_rfc7946(g)
    assert fc["features"][0]["geometry"]["coordinates"] == [105.0, 0.0]
    assert fc["bbox"] == [105.0, 0.0, 105.0, 0.0]


def test_polygon_rings_are_reoriented_rounded_and_boxed(tmp_path):
    g = gpd.GeoDataFrame({"when": [pd.Timestamp("2022-08-24T06:00:00Z")], "v": [float("nan")], "n": [np.int64(3)]},
                         geometry=[_clockwise_polygon_with_ccw_hole()], crs=UTM48)
    path = write_geojson(g, tmp_path / "x.geojson")
    text = path.read_text()
    obj = json.loads(text)
    assert "crs" not in obj
    ext, hole = obj["features"][0]["geometry"]["coordinates"]
    assert _signed_area(ext) > 0, "exterior must be counter-clockwise"
    assert _signed_area(hole) < 0, "holes must be clockwise"
    decimals = [len(repr(c).split(".")[1]) for ring in (ext, hole) for p in ring for c in p if "." in repr(c)]
    assert max(decimals) <= 7
    props = obj["features"][0]["properties"]
    assert props == {"when": "2022-08-24T06:00:00Z", "v": None, "n": 3}
    lon = [p[0] for p in ext]
    lat = [p[1] for p in ext]
    assert obj["bbox"] == [min(lon), min(lat), max(lon), max(lat)]
    assert validate_geojson(path) == []
    # same place as a direct reprojection, within the rounding (1e-7 deg)
    back = gpd.read_file(path)
    ref = g.to_crs("EPSG:4326").geometry.iloc[0]
    assert back.geometry.iloc[0].hausdorff_distance(ref) <= 0.5e-7 * math.sqrt(2) + 1e-12  # rounding bound
    assert orient(back.geometry.iloc[0], 1.0).equals_exact(back.geometry.iloc[0], 1e-9)


def test_layers_mapping_and_foreign_members():
    a = gpd.GeoDataFrame({"k": [1, 2]}, geometry=[Point(640000, 3302000), Point(640100, 3302100)], crs=UTM48)
    b = gpd.GeoDataFrame({"k": [3]}, geometry=[LineString([(640000, 3302000), (640500, 3302500)])], crs=UTM48)
    fc = to_rfc7946({"a": a, "b": b}, foreign_members={"synthetic": True})
    assert [f["properties"]["layer"] for f in fc["features"]] == ["a", "a", "b"]
    assert fc["synthetic"] is True
    assert validate_geojson(fc) == []
    with pytest.raises(ValueError, match="foreign member"):
        to_rfc7946(a, foreign_members={"crs": "x"})


def test_feature_ids_from_a_field_or_the_layer_and_row():
    a = gpd.GeoDataFrame({"name": ["x", None]}, geometry=[Point(640000, 3302000), Point(640100, 3302100)], crs=UTM48)
    b = gpd.GeoDataFrame({"name": ["y"]}, geometry=[Point(640200, 3302000)], crs=UTM48)
    assert ["id" in f for f in to_rfc7946({"a": a, "b": b})["features"]] == [False] * 3
    fc = to_rfc7946({"a": a, "b": b}, index_ids=True)
    assert [f["id"] for f in fc["features"]] == ["a.1", "a.2", "b.1"]
    assert [f["id"] for f in to_rfc7946(a, index_ids=True)["features"]] == ["1", "2"]
    assert [f["id"] for f in to_rfc7946({"a": a}, id_field="name", index_ids=True)["features"]] == ["x", "a.2"]
    assert validate_geojson(fc) == []


def test_iso_utc_converts_zones():
    t = datetime(2022, 8, 24, 14, 0, tzinfo=UTC).astimezone()  # any local zone
    assert iso_utc(t) == "2022-08-24T14:00:00Z"
    assert iso_utc(pd.Timestamp("2022-08-24T14:00:00+08:00")) == "2022-08-24T06:00:00Z"
    assert iso_utc(pd.Timestamp("2022-08-24T06:00:00.250Z")) == "2022-08-24T06:00:00.250Z"


def test_bad_inputs_give_clear_errors():
    g = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(1, 2)])
    with pytest.raises(CRSError, match="no CRS"):
        to_rfc7946(g)
    with pytest.raises(ValueError, match="precision"):
        to_rfc7946(g.set_crs(4326), precision=8)


BAD = {
    "crs member": ({"type": "FeatureCollection", "crs": {"type": "name"}, "bbox": [0, 0, 1, 1], "features": []}, "crs"),
    "clockwise exterior": ({"type": "Polygon", "bbox": [0, 0, 1, 1],
                            "coordinates": [[[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]]]}, "clockwise"),
    "ccw hole": ({"type": "Polygon", "bbox": [0, 0, 3, 3], "coordinates": [
        [[0, 0], [3, 0], [3, 3], [0, 3], [0, 0]], [[1, 1], [2, 1], [2, 2], [1, 2], [1, 1]]]}, "hole"),
    "unclosed ring": ({"type": "Polygon", "bbox": [0, 0, 1, 1],
                       "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0.5]]]}, "not closed"),
    "short ring": ({"type": "Polygon", "bbox": [0, 0, 1, 1], "coordinates": [[[0, 0], [1, 0], [0, 0]]]}, "at least 4"),
    "projected coordinates": ({"type": "Point", "bbox": [640000, 3302000, 640000, 3302000],
                               "coordinates": [640000.0, 3302000.0]}, "longitude, latitude"),
    "no bbox": ({"type": "Point", "coordinates": [1.0, 2.0]}, "bbox"),
    "bbox too small": ({"type": "LineString", "bbox": [0, 0, 1, 1], "coordinates": [[0, 0], [2, 2]]}, "contain"),
    "4-number position": ({"type": "Point", "bbox": [1, 2, 1, 2], "coordinates": [1.0, 2.0, 3.0, 4.0]}, "2 or 3"),
    "one-point line": ({"type": "LineString", "bbox": [1, 2, 1, 2], "coordinates": [[1.0, 2.0]]}, "at least 2"),
    "feature without properties": ({"type": "Feature", "bbox": [1, 2, 1, 2],
                                    "geometry": {"type": "Point", "coordinates": [1, 2]}}, "properties"),
    "local time": ({"type": "Feature", "bbox": [1, 2, 1, 2], "geometry": {"type": "Point", "coordinates": [1, 2]},
                    "properties": {"eta": "2022-08-24T14:00:00+08:00"}}, "not UTC"),
    "unknown type": ({"type": "Circle", "coordinates": [1, 2]}, "unknown"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_validator_catches(case):
    obj, needle = BAD[case]
    problems = validate_geojson(obj)
    assert problems, f"{case} passed validation"
    assert any(needle in p for p in problems), problems


def test_validator_reads_decimals_from_text_and_rejects_non_json(tmp_path):
    text = '{"type":"Point","bbox":[1.12345678,2,1.12345678,2],"coordinates":[1.12345678,2.0]}'
    assert any("more than 7 decimals" in p for p in validate_geojson(text))
    assert validate_geojson('{"type":"Point","bbox":[1.5,2,1.5,2],"coordinates":[1.50000,2.0]}') == []
    p = tmp_path / "bad.geojson"
    p.write_text("{nope")
    assert validate_geojson(p)[0].startswith("$: not JSON")
    with pytest.raises(InputDataError, match="not valid RFC 7946"):
        assert_rfc7946(str(p))
    with pytest.raises(InputDataError, match="cannot read"):
        validate_geojson(tmp_path / "missing.geojson")


def test_antimeridian_bbox_is_allowed():
    obj = {"type": "LineString", "bbox": [179.5, 0, -179.5, 1], "coordinates": [[179.5, 0], [-179.5, 1]]}
    assert validate_geojson(obj) == []


@settings(max_examples=40, deadline=None)
@given(cx=st.floats(300000, 700000), cy=st.floats(1000, 9000000), w=st.floats(1, 5000), h=st.floats(1, 5000),
       cw=st.booleans(), hole=st.booleans())
def test_any_utm_polygon_writes_valid(cx, cy, w, h, cw, hole):
    ext = [(cx, cy), (cx + w, cy), (cx + w, cy + h), (cx, cy + h)]
    if cw:
        ext = ext[::-1]
    holes = [[(cx + w * 0.25, cy + h * 0.25), (cx + w * 0.25, cy + h * 0.75), (cx + w * 0.75, cy + h * 0.75),
              (cx + w * 0.75, cy + h * 0.25)]] if hole else []
    g = gpd.GeoDataFrame({"a": [1]}, geometry=[Polygon(ext, holes)], crs=UTM48)
    fc = to_rfc7946(g)
    assert validate_geojson(json.loads(json.dumps(fc))) == []
    out = shape(fc["features"][0]["geometry"])
    assert out.hausdorff_distance(g.to_crs(4326).geometry.iloc[0]) <= 0.5e-7 * math.sqrt(2) + 1e-12


def test_null_3d_and_multi_geometries():
    from shapely.geometry import MultiPolygon, box

    mp = MultiPolygon([box(640000, 3302000, 640100, 3302100), box(640200, 3302000, 640300, 3302100)])
    g = gpd.GeoDataFrame({"k": [1, 2, 3]}, geometry=[mp, None, Point(640000, 3302000, 250.0)], crs=UTM48)
    fc = to_rfc7946(g)
    assert validate_geojson(fc) == []
    f0, f1, f2 = fc["features"]
    assert f0["geometry"]["type"] == "MultiPolygon"
    assert all(_signed_area(p[0]) > 0 for p in f0["geometry"]["coordinates"])
    assert f1["geometry"] is None and "bbox" not in f1
    assert f2["geometry"]["coordinates"][2] == 250.0
    assert len(fc["bbox"]) == 6 and fc["bbox"][2] == 250.0 and fc["bbox"][5] == 250.0
