"""The QGIS print layout as written (no QGIS needed; tests/test_export_qgis.py opens it in QGIS)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile
from datetime import UTC, datetime

import pytest

from geofire.export.qgis_layout import LAYOUT_NAME, MapSheet, fit_extent, layout_element
from geofire.export.qgis_project import srs_element
from geofire.export.qgis_render import export_layout
from geofire.export.run import ExportOptions, export_run
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

T0 = datetime(2022, 8, 24, 21, 0, tzinfo=UTC)


def _sheet(synthetic: bool) -> MapSheet:
    return MapSheet(place="Jinyun Mountain", valid_from=T0, valid_to=datetime(2022, 8, 25, 3, 0, tzinfo=UTC),
                    observed_at=datetime(2022, 8, 24, 20, 40, tzinfo=UTC), synthetic=synthetic, credits="c")


def test_fit_extent_keeps_the_data_and_takes_the_frame_aspect():
    x0, y0, x1, y1 = fit_extent((0, 0, 1000, 200), 300, 250)
    assert x0 <= 0 and y0 <= 0 and x1 >= 1000 and y1 >= 200
    assert (x1 - x0) / (y1 - y0) == pytest.approx(300 / 250)
    assert (x0 + x1) / 2 == pytest.approx(500) and (y0 + y1) / 2 == pytest.approx(100)


def test_subtitle_says_dates_and_utc():
    assert _sheet(True).subtitle() == ("Fire spread and escape routes, valid 2022-08-24 21:00 to 2022-08-25 03:00 UTC"
                                       "  ·  satellite observation 2022-08-24 20:40 UTC")


@pytest.mark.parametrize("synthetic", [True, False])
def test_layout_items_and_links(synthetic):
    crs = srs_element("EPSG:32648")
    lay = layout_element(_sheet(synthetic), extent=(634000, 3302000, 635000, 3303000), crs=crs,
                         inset_crs=srs_element("EPSG:32648"), inset_layers=["fire_isochrones_x"]).find("Layout")
    assert lay.get("name") == LAYOUT_NAME
    items = {i.get("id"): i for i in lay.findall("LayoutItem")}
    expected = {"main map", "inset", "title", "subtitle", "credits", "inset title", "legend", "north arrow",
                "scale bar"}
    assert set(items) == expected | ({"synthetic stamp"} if synthetic else set())
    main = items["main map"].get("uuid")
    assert len({i.get("uuid") for i in items.values()}) == len(items)
    for k in ("north arrow", "scale bar"):
        assert items[k].get("mapUuid") == main
    assert items["legend"].get("map_uuid") == main and items["legend"].get("legendFilterByMap") == "1"
    assert items["inset"].find("ComposerMapOverview").get("frameMap") == main
    assert [e.text for e in items["inset"].find("LayerSet")] == ["fire_isochrones_x"]
    assert items["title"].get("labelText") == "Jinyun Mountain"
    page = lay.find("PageCollection/LayoutItem")
    assert page.get("size") == "420,297,mm"
    # every item lies on the page
    for i in items.values():
        x, y = (float(v) for v in i.get("position").split(",")[:2])
        w, h = (float(v) for v in i.get("size").split(",")[:2])
        assert 0 <= x and x + w <= 420 and 0 <= y and y + h <= 297, i.get("id")


def test_export_writes_the_layout_into_the_project(tmp_path, monkeypatch):
    fx = make_fixture_run(tmp_path / "run", size=80)
    monkeypatch.setenv("GEOFIRE_QGIS_PYTHON", str(tmp_path / "no-python"))
    from geofire.export import qgis_render

    qgis_render.qgis_python.cache_clear()
    try:
        out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                         options=ExportOptions(quicklooks=False, stac=False, print_map=True, place="Here"))
    finally:
        qgis_render.qgis_python.cache_clear()
    with zipfile.ZipFile(out["qgis_project"]) as zf:
        root = ET.fromstring(zf.read("fixture.qgs"))
    titles = [i.get("labelText") for i in root.iter("LayoutItem") if i.get("id") == "title"]
    assert titles == ["Here"]
    names = [m.findtext("layername") for m in root.iter("maplayer")]
    assert len(names) == len(set(names)) > 10, names  # no two layers share a name
    legend = next(i for i in root.iter("LayoutItem") if i.get("id") == "legend")
    listed = [e.get("name") for e in legend.iter("layer-tree-layer")]
    assert "Sentinel-2 true colour" not in listed and "Escape routes" in listed and "Fire isochrones" in listed
    # no QGIS: nothing printed, and validation.json says why
    assert "map_pdf" not in out and not (fx.run_dir / "map.pdf").exists()
    rep = json.loads((fx.run_dir / "validation.json").read_text())["map_sheet"]
    assert rep["written"] is False and "not found" in rep["reason"]


def test_export_layout_without_qgis_says_why(tmp_path, monkeypatch):
    from geofire.export import qgis_render

    monkeypatch.setenv("GEOFIRE_QGIS_PYTHON", str(tmp_path / "missing"))
    qgis_render.qgis_python.cache_clear()
    try:
        rep = export_layout(tmp_path / "p.qgz", tmp_path / "m.pdf", tmp_path / "m.png")
    finally:
        qgis_render.qgis_python.cache_clear()
    assert rep == {"written": False, "reason": f"{tmp_path / 'missing'} not found"}


def test_trigger_labels_only_on_large_scale_maps():
    import geopandas as gpd
    from shapely.geometry import Point

    from geofire.export.styles import TRIGGER_LABEL_SCALE, simple_labeling, vector_style

    r = simple_labeling("x").find("settings/rendering")
    assert r.get("scaleVisibility") == "0" and r.get("displayAll") == "0"
    tp = gpd.GeoDataFrame({"status": ["leave before"], "latest_departure": ["2022-08-24T06:00:00Z"]},
                          geometry=[Point(634000, 3302000)], crs="EPSG:32648")
    r = ET.fromstring(vector_style("trigger_points", tp).qml).find(".//labeling/settings/rendering")
    # QGIS 2 names: scaleMax is the most zoomed-out scale (denominator) that still has labels
    assert (r.get("scaleVisibility"), r.get("scaleMin"), r.get("scaleMax")) == ("1", "0", f"{TRIGGER_LABEL_SCALE:g}")
