"""export_run on a fixture run folder: the styled GeoPackage, fire.geojson, the QGIS project,
validation.json, STAC; and run folders where stages did not run."""

from __future__ import annotations

import json
import sqlite3
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pyogrio
import pystac
import pytest

from geofire.export.cog import COG_MEDIA_TYPE
from geofire.export.geojson import validate_geojson
from geofire.export.run import ExportOptions, export_run
from geofire.export.stac import catalog_run_folder
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

DESIGN_LAYERS = ["active_fire", "burned_area", "smoke", "fire_source", "fire_isochrones", "road_edges",
                 "road_nodes", "routes", "shelters"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("outputs") / "fixture"
    fx = make_fixture_run(root / "20260101T000000Z")
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(quicklooks=False))
    return fx, out


def test_gpkg_has_every_layer_with_counts_and_crs(exported):
    fx, out = exported
    gpkg = out["gpkg"]
    names = {str(n) for n, _ in pyogrio.list_layers(gpkg)}
    assert set(DESIGN_LAYERS) <= names
    assert {"plume", "trigger_points", "layer_styles"} <= names
    for layer, n in fx.counts.items():
        info = pyogrio.read_info(gpkg, layer=layer)
        assert info["features"] == n, layer
        assert info["crs"] == "EPSG:32648", layer


def test_every_layer_has_a_default_style(exported):
    _fx, out = exported
    con = sqlite3.connect(out["gpkg"])
    rows = con.execute("SELECT f_table_name, f_geometry_column, styleQML, useAsDefault, f_table_schema "
                       "FROM layer_styles").fetchall()
    geom_cols = dict(con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns"))
    kind = con.execute("SELECT data_type FROM gpkg_contents WHERE table_name='layer_styles'").fetchone()
    con.close()
    assert kind == ("attributes",)
    styled = {r[0]: r for r in rows}
    assert set(styled) == set(geom_cols)
    for name, (_tname, gcol, qml, default, schema) in styled.items():
        assert default == 1 and gcol == geom_cols[name] and schema == ""
        root = ET.fromstring(qml.split("\n", 1)[1])
        assert root.tag == "qgis" and root.find("renderer-v2") is not None, name


def _renderer(out, layer):
    con = sqlite3.connect(out["gpkg"])
    qml = con.execute("SELECT styleQML FROM layer_styles WHERE f_table_name=?", (layer,)).fetchone()[0]
    con.close()
    return ET.fromstring(qml.split("\n", 1)[1])


def test_paper_colours(exported):
    _fx, out = exported
    roads = _renderer(out, "road_edges").find("renderer-v2")
    assert roads.get("type") == "categorizedSymbol" and roads.get("attr") == "condition"
    cats = {c.get("value"): c.get("symbol") for c in roads.iter("category")}
    syms = {s.get("name"): s for s in roads.find("symbols")}

    def colours(sym):
        return [ly.find("prop[@k='line_color']").get("v") for ly in sym.findall("layer")]

    assert colours(syms[cats["good"]]) == ["26,170,50,255"]  # green
    assert colours(syms[cats["poor"]])[-1] == "255,255,255,255"  # white (over a grey casing)
    fire = _renderer(out, "active_fire").find(".//layer[@class='SimpleFill']/prop[@k='color']").get("v")
    assert fire.startswith("230,20,20")  # red
    shelter = _renderer(out, "shelters").find(".//layer[@class='SimpleMarker']/prop[@k='color']").get("v")
    assert shelter == "255,215,0,255"  # yellow
    route = _renderer(out, "routes")
    lines = [p.get("v") for p in route.iter("prop") if p.get("k") == "line_color"]
    assert "0,60,220,255" in lines  # blue line: routes stand apart from the fire's reds and yellows
    start = route.find(".//layer[@class='MarkerLine']")
    assert start.find("prop[@k='placement']").get("v") == "firstvertex"
    assert start.find(".//layer[@class='SimpleMarker']/prop[@k='color']").get("v") == "20,90,255,255"  # blue start
    assert route.find("labeling/settings/text-style").get("fieldName") == "eta_label"


def test_isochrones_graded_by_time_and_temporal(exported):
    fx, out = exported
    q = _renderer(out, "fire_isochrones")
    r = q.find("renderer-v2")
    assert r.get("type") == "graduatedSymbol" and r.get("attr") == "minutes"
    uppers = [float(x.get("upper")) for x in r.iter("range")]
    assert uppers == fx.isochrone_minutes
    colours = [s.find(".//prop[@k='color']").get("v") for s in r.find("symbols")]
    assert len(set(colours)) == len(colours)  # one colour per time class
    t = q.find("temporal")
    assert t.get("enabled") == "1" and t.get("startField") == "valid_at" and t.get("mode") == "1"
    t2 = _renderer(out, "active_fire").find("temporal")
    assert t2.get("enabled") == "1" and t2.get("startField") == "observed_at"
    info = pyogrio.read_info(out["gpkg"], layer="fire_isochrones")
    types = dict(zip(info["fields"], info["dtypes"], strict=True))
    assert types["valid_at"].startswith("datetime64")


def test_eta_label_known_answer(exported):
    _fx, out = exported
    df = pyogrio.read_dataframe(out["gpkg"], layer="routes")
    for _, r in df.iterrows():
        eta = r["eta"]
        minutes = r["travel_time_s"] / 60.0
        assert r["eta_label"] == f"ETA {eta:%d %b %H:%M} UTC ({minutes:.1f} min)"
    assert df["eta_label"].iloc[0] == "ETA 24 Aug 06:08 UTC (8.1 min)"  # 486.8 s after 06:00:00


def test_fire_geojson_is_rfc7946(exported):
    fx, out = exported
    p = out["fire_geojson"]
    assert validate_geojson(p) == []
    obj = json.loads(Path(p).read_text())
    layers = [f["properties"]["layer"] for f in obj["features"]]
    for name in ("active_fire", "burned_area", "smoke", "fire_source", "plume", "fire_isochrones"):
        assert layers.count(name) == fx.counts[name]
    assert obj["synthetic"] is True
    assert obj["reference_time"] == "2022-08-24T06:00:00Z"
    times = [f["properties"]["valid_at"] for f in obj["features"] if f["properties"]["layer"] == "fire_isochrones"]
    assert times[0] == "2022-08-24T06:30:00Z"


def test_validation_report_is_clean(exported):
    fx, out = exported
    rep = json.loads(Path(out["export_validation"]).read_text())
    assert rep["problems"] == []
    assert set(rep["cogs"]) == {f"rasters/{p.name}" for p in (fx.run_dir / "rasters").glob("*.tif")}
    assert all(r["valid"] for r in rep["cogs"].values())
    assert rep["geojson"] == {"fire.geojson": [], "routes.geojson": []}
    for p in (fx.run_dir / "rasters").glob("*.tif"):
        assert p.with_suffix(".qml").exists()


def test_qgis_project_has_every_layer_with_relative_paths(exported):
    fx, out = exported
    qgz = Path(out["qgis_project"])
    with zipfile.ZipFile(qgz) as zf:
        names = zf.namelist()
        assert names == ["fixture.qgs"]
        root = ET.fromstring(zf.read(names[0]).decode().split("\n", 1)[1])
    assert root.find("properties/Paths/Absolute").text == "false"
    assert root.find("projectCrs/spatialrefsys/authid").text == "EPSG:32648"
    layers = root.findall("projectlayers/maplayer")
    sources = {m.find("datasource").text for m in layers}
    for layer in fx.counts:
        assert f"./fixture.gpkg|layername={layer}" in sources
    for p in (fx.run_dir / "rasters").glob("*.tif"):
        assert f"./rasters/{p.name}" in sources
    for s in sources:
        assert s.startswith("./")
        assert (qgz.parent / s[2:].split("|")[0]).exists(), s
    ids = {m.find("id").text for m in layers}
    tree_ids = {e.get("id") for e in root.iter("layer-tree-layer")}
    assert ids == tree_ids
    for m in layers:
        assert (m.find("renderer-v2") if m.get("type") == "vector" else m.find("pipe/rasterrenderer")) is not None
    tr = root.find("ProjectTimeSettings/TemporalRange")
    assert tr.find("start").text == "2022-08-24T05:40:00Z"  # the observation, 20 min before the reference time


def test_stac_catalog_per_aoi_one_item_per_run(exported, tmp_path):
    fx, out = exported
    root = fx.run_dir.parent
    cat = pystac.Catalog.from_file(str(root / "catalog.json"))
    items = list(cat.get_items(recursive=True))
    assert [i.id for i in items] == [fx.run_dir.name]
    item = items[0]
    assert item.datetime.isoformat() == "2022-08-24T05:40:00+00:00"
    assert item.properties["geofire:synthetic"] is True
    by_key = item.assets
    assert by_key["gpkg"].media_type == "application/geopackage+sqlite3"
    assert by_key["raster_fire_arrival"].media_type == COG_MEDIA_TYPE
    assert by_key["fire_geojson"].media_type == "application/geo+json"
    assert "data" in by_key["gpkg"].roles
    for a in by_key.values():
        assert Path(a.get_absolute_href()).exists(), a.href
    # a second run joins the same AOI catalog
    run2 = root / "20260102T000000Z"
    run2.mkdir()
    (run2 / "fixture.gpkg").write_bytes(Path(out["gpkg"]).read_bytes())
    catalog_run_folder(run2, "fixture", geometry=None, synthetic=True, reference_time=REFERENCE_TIME)
    cat = pystac.Catalog.from_file(str(root / "catalog.json"))
    assert sorted(i.id for i in cat.get_items(recursive=True)) == ["20260101T000000Z", "20260102T000000Z"]


def test_partial_run_folder_exports_what_exists(tmp_path):
    fx = make_fixture_run(tmp_path / "full")
    part = tmp_path / "roads_only" / "run1"
    (part / "work").mkdir(parents=True)
    (part / "work/road_graph.gpkg").write_bytes((fx.run_dir / "work/road_graph.gpkg").read_bytes())
    out = export_run(part, "roads_only", reference_time=REFERENCE_TIME, synthetic=False,
                     options=ExportOptions(animation=False, dpi=60))
    assert {str(n) for n, _ in pyogrio.list_layers(out["gpkg"])} == {"road_edges", "road_nodes", "layer_styles"}
    assert "fire_geojson" not in out
    assert (part / "roads_only.qgz").exists()
    assert "quicklook_road_condition" in out and "quicklook_routes" not in out


def test_empty_run_folder(tmp_path):
    out = export_run(tmp_path / "empty", "empty", reference_time=REFERENCE_TIME, synthetic=True,
                     options=ExportOptions(stac=False))
    assert set(out) == {"export_validation"}
    assert json.loads(Path(out["export_validation"]).read_text())["layers"] == {}
