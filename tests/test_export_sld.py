"""SLD styles exported by a real QGIS beside the QML: ``styles/<layer>.sld``, the GeoPackage's
``styleSLD`` column and ``rasters/<name>.sld``.

The QGIS tests share one module-scoped pair of runs through the real runner (a stand-in step
that writes the fixture run folder, then the real export step): a fresh run, whose export
starts the one QGIS child process of this module, and a fully cached rerun. They skip where
PyQGIS is missing and fail when ``GEOFIRE_REQUIRE_QGIS=1`` (as ``tests/test_export_qgis.py``
does). The tests without QGIS (the child is replaced) always run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pyogrio
import pytest

from geofire.export import qgis_render, qgis_sld
from geofire.export.gpkg import read_layer_styles
from geofire.export.qgis_render import qgis_python
from geofire.export.run import ExportOptions, export_run
from geofire.stages import outputs as export_stage
from geofire.stages.contract import Step
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run
from geofire.workflow import runner

SLD = "{http://www.opengis.net/sld}"
SE = "{http://www.opengis.net/se}"
OGC = "{http://www.opengis.net/ogc}"
#: A 2 km x 2 km lon/lat square at the fixture's site (Jinyun Mountain, UTM 48N).
AOI = {"type": "Polygon", "coordinates": [[[106.38, 29.83], [106.40, 29.83], [106.40, 29.85], [106.38, 29.85],
                                           [106.38, 29.83]]]}


def _needs_qgis() -> None:
    py, why = qgis_python()
    if py is None:
        if os.environ.get("GEOFIRE_REQUIRE_QGIS") == "1":  # CI (.ci/run): the QGIS checks must run
            pytest.fail(f"GEOFIRE_REQUIRE_QGIS=1 but {why}")
        pytest.skip(why)


def _stand_in(ctx):
    """Every stage before the export: the fixture run folder."""
    return make_fixture_run(ctx.run_dir, name=ctx.name, size=120).inputs


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A fresh run (QGIS exports the SLDs) and a fully cached rerun of it."""
    _needs_qgis()
    tmp = tmp_path_factory.mktemp("sld")
    (tmp / "aoi.geojson").write_text(json.dumps(AOI))
    wf = tmp / "sld.yaml"
    wf.write_text(f"name: sld\nsynthetic: true\naoi: {tmp / 'aoi.geojson'}\nreference_time: 2022-08-24T06:00:00Z\n"
                  "resolution_m: 10\noutputs:\n  quicklooks: false\n  web_map: false\n  print_map: false\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "ALL_STEPS", [Step("stand_in", _stand_in, may_produce=("*",)),
                                         *export_stage.STAGE.steps])
        fresh = runner.run_workflow(wf, out_root=tmp / "out")
        cached = runner.run_workflow(wf, out_root=tmp / "out")
    return fresh, cached


def _vector_layers(gpkg: Path) -> list[str]:
    return [str(n) for n, _ in pyogrio.list_layers(gpkg) if str(n) != "layer_styles"]


def _hex(r: str, g: str, b: str) -> str:
    return f"#{int(r):02x}{int(g):02x}{int(b):02x}"


def _qml_colours(qml: str) -> set[str]:
    """Every colour a QML names: ``"r,g,b,a"`` attribute values and ``#rrggbb``."""
    rgba = {_hex(*m) for m in re.findall(r'="(\d{1,3}),(\d{1,3}),(\d{1,3}),\d{1,3}[",]', qml)}
    return rgba | {c.lower() for c in re.findall(r"#[0-9a-fA-F]{6}\b", qml)}


def _sld_colours(sld: str) -> set[str]:
    return {c.lower() for c in re.findall(r"#[0-9a-fA-F]{6}\b", sld)}


@pytest.mark.qgis
@pytest.mark.slow
def test_every_vector_layer_has_an_sld_1_1_from_qgis(runs):
    fresh, _ = runs
    run = fresh.run_dir
    layers = _vector_layers(run / "sld.gpkg")
    assert {"routes", "road_edges", "fire_isochrones", "active_fire", "shelters"} <= set(layers)
    rep = json.loads((run / "validation.json").read_text())["sld"]
    assert rep["written"] and rep["failed"] == {} and rep["qgis_version"].startswith("3."), rep
    assert rep["vectors"] == {n: f"styles/{n}.sld" for n in layers}
    assert sorted(p.stem for p in (run / "styles").glob("*.sld")) == sorted(layers)
    for n in layers:
        root = ET.parse(run / "styles" / f"{n}.sld").getroot()
        assert root.tag == f"{SLD}StyledLayerDescriptor" and root.get("version") == "1.1.0", n
        assert root.find(f"{SLD}NamedLayer/{SE}Name").text == n
        rules = root.findall(f".//{SLD}UserStyle/{SE}FeatureTypeStyle/{SE}Rule")
        assert rules and any(el.tag.endswith("Symbolizer") for r in rules for el in r), n


@pytest.mark.qgis
@pytest.mark.slow
def test_slds_carry_the_layers_colours_and_labels(runs):
    fresh, _ = runs
    run = fresh.run_dir
    styles = read_layer_styles(run / "sld.gpkg")
    sld = {n: (run / "styles" / f"{n}.sld").read_text() for n in _vector_layers(run / "sld.gpkg")}
    for n, text in sld.items():
        assert _sld_colours(text), n
        assert _sld_colours(text) <= _qml_colours(styles[n]["styleQML"]), n  # QGIS's own, none made up
    assert {"#003cdc", "#145aff"} <= _sld_colours(sld["routes"])  # the routes' blue line and start marker
    assert "#1aaa32" in _sld_colours(sld["road_edges"])  # good roads green
    assert "#e61414" in _sld_colours(sld["active_fire"])  # fire red
    assert "#ffd700" in _sld_colours(sld["shelters"])  # shelters yellow
    routes = ET.fromstring(sld["routes"])
    filters = [el.text for el in routes.iter(f"{OGC}PropertyName")]
    assert "fire_aware" in filters  # the categories became filtered rules
    label = routes.find(f".//{SE}TextSymbolizer/{SE}Label/{OGC}PropertyName")
    assert label is not None and label.text == "eta_label"
    iso = ET.fromstring(sld["fire_isochrones"])
    assert len(iso.findall(f".//{SE}Rule")) >= 5  # one rule per graduated class


@pytest.mark.qgis
@pytest.mark.slow
def test_gpkg_style_sld_column_filled_and_gpkg_still_valid(runs):
    fresh, _ = runs
    run = fresh.run_dir
    gpkg = run / "sld.gpkg"
    styles = read_layer_styles(gpkg)
    layers = _vector_layers(gpkg)
    assert set(styles) == set(layers)
    for n, row in styles.items():
        assert row["styleSLD"] == (run / "styles" / f"{n}.sld").read_text(encoding="utf-8"), n
        assert row["styleQML"].lstrip().startswith("<!DOCTYPE qgis"), n
    counts = json.loads((run / "validation.json").read_text())["layers"]
    for n in layers:
        assert pyogrio.read_info(gpkg, layer=n)["features"] == counts[n]["features"], n
        assert len(pyogrio.read_dataframe(gpkg, layer=n)) == counts[n]["features"], n
    con = sqlite3.connect(f"file:{gpkg}?mode=ro", uri=True)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # 'GPKG'
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    finally:
        con.close()
    assert not list(run.glob("sld.gpkg-*"))  # no journal or WAL left beside it
    if shutil.which("ogrinfo"):
        r = subprocess.run(["ogrinfo", "-ro", "-so", "-al", str(gpkg)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "ERROR" not in r.stderr, r.stderr


@pytest.mark.qgis
@pytest.mark.slow
def test_raster_slds_beside_each_qml(runs):
    fresh, _ = runs
    rdir = fresh.run_dir / "rasters"
    qmls = sorted(rdir.glob("*.qml"))
    assert qmls
    for qml in qmls:
        sld = qml.with_suffix(".sld")
        root = ET.parse(sld).getroot()
        assert root.tag == f"{SLD}StyledLayerDescriptor" and root.get("version") == "1.0.0", sld.name
        entries = root.findall(f".//{SLD}RasterSymbolizer/{SLD}ColorMap/{SLD}ColorMapEntry")
        assert entries, sld.name
        assert {e.get("color").lower() for e in entries} <= _qml_colours(qml.read_text()), sld.name
    arrival = ET.parse(rdir / "fire_arrival.sld").getroot()
    assert arrival.find(f".//{SLD}ColorMap").get("type") == "ramp"
    assert not list(rdir.glob("*.aux.xml"))  # QGIS left nothing else beside the rasters


@pytest.mark.qgis
@pytest.mark.slow
def test_slds_are_export_outputs_and_come_back_in_a_cached_run(runs):
    fresh, cached = runs
    assert {s.name: s.status for s in fresh.steps} == {"stand_in": "ran", "export": "ran"}
    assert {s.name: s.status for s in cached.steps} == {"stand_in": "skipped", "export": "skipped"}
    export = next(s for s in fresh.steps if s.name == "export")
    slds = {k: v for k, v in export.outputs.items() if k.startswith("sld_")}
    layers = _vector_layers(fresh.run_dir / "sld.gpkg")
    rasters = [p.stem for p in (fresh.run_dir / "rasters").glob("*.qml")]
    assert slds == {**{f"sld_{n}": f"styles/{n}.sld" for n in layers},
                    **{f"sld_raster_{n}": f"rasters/{n}.sld" for n in rasters}}
    for rel in slds.values():
        assert (cached.run_dir / rel).read_bytes() == (fresh.run_dir / rel).read_bytes(), rel
    assert read_layer_styles(cached.run_dir / "sld.gpkg") == read_layer_styles(fresh.run_dir / "sld.gpkg")


# ---- without QGIS (always run) ---------------------------------------------------------------

@pytest.fixture(scope="module")
def fixture_run(tmp_path_factory):
    return make_fixture_run(tmp_path_factory.mktemp("nosld") / "fixture" / "20260101T000000Z", size=120)


_LEAN = {"quicklooks": False, "stac": False, "web_map": False, "qgis_project": False, "geojson": False}


def _assert_no_sld(fx, out):
    assert not [k for k in out if k.startswith("sld_")]
    assert not (fx.run_dir / "styles").exists()
    assert not list((fx.run_dir / "rasters").glob("*.sld"))
    assert {row["styleSLD"] for row in read_layer_styles(out["gpkg"]).values()} == {""}


@pytest.mark.parametrize(("python", "reason"), [
    (None, "no PyQGIS here"),
    ("/bin/false", "QGIS exited with 1"),  # a child that fails before reporting
])
def test_without_qgis_nothing_is_written_and_validation_says_why(fixture_run, monkeypatch, python, reason):
    # the export's child (qgis_child) looks QGIS up in qgis_render, export_sld alone in qgis_sld
    monkeypatch.setattr(qgis_render, "qgis_python_unchecked",
                        lambda: (python, "no PyQGIS here" if python is None else ""))
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**_LEAN))
    _assert_no_sld(fx, out)
    rep = json.loads((fx.run_dir / "validation.json").read_text())["sld"]
    assert rep["written"] is False and rep["reason"].startswith(reason), rep


@pytest.mark.parametrize(("python", "reason"), [
    (None, "no PyQGIS here"),
    ("/bin/false", "QGIS exited with 1"),
])
def test_export_sld_alone_without_qgis_says_why(fixture_run, tmp_path, monkeypatch, python, reason):
    monkeypatch.setattr(qgis_sld, "qgis_python", lambda: (python, "no PyQGIS here" if python is None else ""))
    tif = tmp_path / "fire_arrival.tif"
    shutil.copyfile(fixture_run.run_dir / "rasters" / "fire_arrival.tif", tif)
    tif.with_suffix(".qml").write_text("<qgis/>", encoding="utf-8")  # a sidecar: the raster is to be exported
    rep = qgis_sld.export_sld(None, [], tmp_path / "styles", [tif])
    assert rep["written"] is False and rep["reason"].startswith(reason), rep
    assert not (tmp_path / "styles").exists() and not tif.with_suffix(".sld").exists()


def test_sld_off_starts_no_qgis(fixture_run, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("QGIS started with sld off")

    monkeypatch.setattr(qgis_sld, "export_sld", boom)
    monkeypatch.setattr(qgis_render, "QgisChild", boom)
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**_LEAN, sld=False))
    _assert_no_sld(fx, out)
    assert "sld" not in json.loads((fx.run_dir / "validation.json").read_text())


def test_check_sld():
    ok = ('<StyledLayerDescriptor xmlns="http://www.opengis.net/sld" version="1.1.0"><NamedLayer><UserStyle/>'
          "</NamedLayer></StyledLayerDescriptor>")
    assert qgis_sld.check_sld(ok) == ""
    assert qgis_sld.check_sld("<StyledLayerDescriptor").startswith("not well-formed")
    assert "root element" in qgis_sld.check_sld('<qgis version="3.22"/>')
    assert qgis_sld.check_sld('<StyledLayerDescriptor xmlns="http://www.opengis.net/sld"/>') == (
        "no UserStyle in the document")
