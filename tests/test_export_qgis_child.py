"""The export's QGIS work (SLD styles and the map print in one child process) runs beside the
quicklooks and the web map, and is recorded as if it had run in place: outputs in the same
order, reports in validation.json, errors raised. The child is replaced here (no QGIS needed);
tests/test_export_qgis.py and tests/test_export_sld.py run the real one."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import pytest

from geofire.export import qgis_child, qgis_render, webmap
from geofire.export.gpkg import read_layer_styles
from geofire.export.run import ExportOptions, export_run
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

SLD_TEXT = ('<StyledLayerDescriptor xmlns="http://www.opengis.net/sld"><NamedLayer><UserStyle/></NamedLayer>'
            '</StyledLayerDescriptor>')
OPTS = {"quicklooks": False, "stac": False, "print_map": True}


@pytest.fixture
def fixture_run(tmp_path):
    return make_fixture_run(tmp_path / "fixture" / "20260101T000000Z", size=80)


def _fake_child(calls, wait_for=None):
    """A stand-in for styles_and_map: writes what QGIS would and reports it, after ``wait_for``."""

    def fake(*, gpkg, layers, styles_dir, rasters, sld, project, pdf, png, timeout_s=900.0):
        if wait_for is not None:
            calls.append(("waited", wait_for.wait(timeout=20)))
        calls.append(("child", sorted(layers), project is not None))
        Path(styles_dir).mkdir(parents=True, exist_ok=True)
        vectors = {}
        for n in layers:
            vectors[n] = Path(styles_dir) / f"{n}.sld"
            vectors[n].write_text(SLD_TEXT, encoding="utf-8")
        Path(pdf).write_bytes(b"%PDF-1.4\n")
        Path(png).write_bytes(b"\x89PNG\r\n")
        return {"sld": {"written": True, "qgis_version": "stand-in", "seconds": 0.0, "vectors": vectors,
                        "rasters": {}, "failed": {}},
                "map_sheet": {"written": True, "qgis_version": "stand-in"}}

    return fake


def test_outputs_in_place_order_and_reports(fixture_run, monkeypatch):
    calls: list = []
    monkeypatch.setattr(qgis_child, "styles_and_map", _fake_child(calls))
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**OPTS))
    assert len(calls) == 1 and calls[0][2]  # one child, with the print
    keys = list(out)
    sld = [k for k in keys if k.startswith("sld_")]
    assert sld and sld == sorted(sld, key=keys.index)
    # as when they ran one after the other: GeoPackage, GeoJSON, SLDs, project, print, web map, validation
    i_proj = keys.index("qgis_project")
    assert keys[:2] == ["gpkg", "fire_geojson"] and keys[2:i_proj] == sld
    assert keys[i_proj + 1:i_proj + 3] == ["map_pdf", "map_png"]
    assert keys[-1] == "export_validation" and "web_map" in keys[i_proj + 3:]
    report = json.loads((fx.run_dir / "validation.json").read_text())
    assert list(report)[-3:] == ["sld", "map_sheet", "problems"]
    assert report["map_sheet"]["written"] and report["sld"]["gpkg_rows"] == len(sld)
    assert list(report["written"]) == keys[:-1]  # written before validation.json itself
    styles = read_layer_styles(out["gpkg"])
    assert {n for n, row in styles.items() if row["styleSLD"] == SLD_TEXT} == {k.removeprefix("sld_") for k in sld}


def test_qgis_runs_beside_the_web_map(fixture_run, monkeypatch):
    # the child waits until the web map is being written: it can only go on if it runs beside it
    started = threading.Event()
    real = webmap.write_web_map

    def web_map(*a, **k):
        started.set()
        return real(*a, **k)

    calls: list = []
    monkeypatch.setattr(webmap, "write_web_map", web_map)
    monkeypatch.setattr(qgis_child, "styles_and_map", _fake_child(calls, wait_for=started))
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**OPTS))
    assert calls[0] == ("waited", True) and "map_pdf" in out


def test_a_failing_child_fails_the_export(fixture_run, monkeypatch):
    def boom(**kw):
        raise RuntimeError("QGIS child broke")

    monkeypatch.setattr(qgis_child, "styles_and_map", boom)
    fx = fixture_run
    with pytest.raises(RuntimeError, match="QGIS child broke"):
        export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                   options=ExportOptions(**OPTS))


@pytest.mark.parametrize("python", ["missing", "no-qgis"])
def test_without_qgis_both_reports_say_why(fixture_run, tmp_path, monkeypatch, python):
    # a Python that is not there, and one without PyQGIS (this one): the child finds out itself
    py = str(tmp_path / "missing") if python == "missing" else sys.executable
    monkeypatch.setenv("GEOFIRE_QGIS_PYTHON", py)
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**OPTS))
    report = json.loads((fx.run_dir / "validation.json").read_text())
    why = f"{py} not found" if python == "missing" else qgis_render.no_pyqgis(py)
    assert report["sld"]["reason"] == report["map_sheet"]["reason"] == why
    assert not [k for k in out if k.startswith(("sld_", "map_"))] and not (fx.run_dir / "map.pdf").exists()


def test_a_child_that_dies_fails_both_parts_with_its_reason(tmp_path):
    # /bin/false exits 1 before any part reports
    (tmp_path / "p.qgz").write_bytes(b"")
    run = qgis_render.run_child("/bin/false", [qgis_render.PRINT_PART], {"map": {}}, tmp_path, timeout_s=30)
    assert run.returncode == 1 and run.result("GEOFIRE_MAP") is None
    rep = qgis_render.print_report(run, qgis_render.print_spec(tmp_path / "p.qgz", tmp_path / "m.pdf",
                                                               tmp_path / "m.png"))
    assert rep == {"written": False, "reason": "QGIS exited with 1: "}


def test_bad_requests_are_refused():
    with pytest.raises(ValueError, match="PDF"):
        qgis_child.styles_and_map(sld=False, project="p.qgz")
    with pytest.raises(ValueError, match="styles folder"):
        qgis_child.styles_and_map(sld=True)
    assert qgis_child.styles_and_map(sld=False) == {}
