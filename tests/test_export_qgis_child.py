"""The export's QGIS work (SLD styles and the map print in one child process): the child starts
first, gets its work once the files it reads are written, runs beside the quicklooks and the web
map, and is recorded as if each part had run in place: outputs in the same order, reports in
validation.json, errors raised. The QGIS work is replaced here (no QGIS needed), and the child's
job loop runs in a plain Python; tests/test_export_qgis.py and tests/test_export_sld.py run the
real QGIS."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from geofire.export import gpkg as gpkg_module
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


def _fake_work(log, fail=False):
    """A stand-in for QgisWork: writes what QGIS would and reports it; ``log`` records the calls."""

    class FakeWork:
        def __init__(self, **kw):
            log.append("start")

        def send(self, *, gpkg, layers, styles_dir, rasters, sld, project, pdf, png):
            log.append("send")
            self.kw = {"layers": layers, "styles_dir": Path(styles_dir), "pdf": Path(pdf), "png": Path(png)}

        def collect(self):
            log.append("collect")
            if fail:
                raise RuntimeError("QGIS child broke")
            k = self.kw
            k["styles_dir"].mkdir(parents=True, exist_ok=True)
            vectors = {}
            for n in k["layers"]:
                vectors[n] = k["styles_dir"] / f"{n}.sld"
                vectors[n].write_text(SLD_TEXT, encoding="utf-8")
            k["pdf"].write_bytes(b"%PDF-1.4\n")
            k["png"].write_bytes(b"\x89PNG\r\n")
            return {"sld": {"written": True, "qgis_version": "stand-in", "seconds": 0.0, "vectors": vectors,
                            "rasters": {}, "failed": {}},
                    "map_sheet": {"written": True, "qgis_version": "stand-in"}}

        def close(self):
            log.append("close")

    return FakeWork


def test_outputs_in_place_order_and_reports(fixture_run, monkeypatch):
    calls: list = []
    monkeypatch.setattr(qgis_child, "QgisWork", _fake_work(calls))
    fx = fixture_run
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(**OPTS))
    assert calls == ["start", "send", "collect", "close"]
    keys = list(out)
    sld = [k for k in keys if k.startswith("sld_")]
    # as when they ran one after the other: GeoPackage, GeoJSON, SLDs, project, print, web map, validation
    i_proj = keys.index("qgis_project")
    assert sld and keys[:2] == ["gpkg", "fire_geojson"] and keys[2:i_proj] == sld
    assert keys[i_proj + 1:i_proj + 3] == ["map_pdf", "map_png"]
    assert keys[-1] == "export_validation" and "web_map" in keys[i_proj + 3:]
    report = json.loads((fx.run_dir / "validation.json").read_text())
    assert list(report)[-3:] == ["sld", "map_sheet", "problems"]
    assert report["map_sheet"]["written"] and report["sld"]["gpkg_rows"] == len(sld)
    assert list(report["written"]) == keys[:-1]  # written before validation.json itself
    styles = read_layer_styles(out["gpkg"])
    assert {n for n, row in styles.items() if row["styleSLD"] == SLD_TEXT} == {k.removeprefix("sld_") for k in sld}


def test_qgis_starts_first_and_runs_beside_the_web_map(fixture_run, monkeypatch):
    calls: list = []
    real_gpkg, real_web = gpkg_module.write_styled_gpkg, webmap.write_web_map
    monkeypatch.setattr(gpkg_module, "write_styled_gpkg", lambda *a, **k: calls.append("gpkg") or real_gpkg(*a, **k))
    monkeypatch.setattr(webmap, "write_web_map", lambda *a, **k: calls.append("web map") or real_web(*a, **k))
    monkeypatch.setattr(qgis_child, "QgisWork", _fake_work(calls))
    fx = fixture_run
    export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
               options=ExportOptions(**OPTS))
    assert calls == ["start", "gpkg", "send", "web map", "collect", "close"]


def test_a_failing_child_fails_the_export_and_is_stopped(fixture_run, monkeypatch):
    calls: list = []
    monkeypatch.setattr(qgis_child, "QgisWork", _fake_work(calls, fail=True))
    fx = fixture_run
    with pytest.raises(RuntimeError, match="QGIS child broke"):
        export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                   options=ExportOptions(**OPTS))
    assert calls[-1] == "close"


def test_no_qgis_work_asked_starts_no_child(fixture_run, monkeypatch):
    calls: list = []
    monkeypatch.setattr(qgis_child, "QgisWork", _fake_work(calls))
    fx = fixture_run
    export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
               options=ExportOptions(**{**OPTS, "print_map": False, "sld": False, "web_map": False}))
    assert calls == []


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


def _plain_python_child(monkeypatch):
    """The child's script with QGIS taken out, so that its job loop runs in this Python."""
    script = qgis_render.CHILD_SCRIPT
    for qgis_line, plain in (("from qgis.core import Qgis, QgsApplication", "Qgis = None"),
                             ("app = QgsApplication([], False)\napp.initQgis()", ""), ("app.exitQgis()", "")):
        assert qgis_line in script
        script = script.replace(qgis_line, plain)
    monkeypatch.setattr(qgis_render, "CHILD_SCRIPT", script)


def test_the_child_runs_the_job_it_is_sent_part_by_part(tmp_path, monkeypatch):
    _plain_python_child(monkeypatch)
    with qgis_render.QgisChild(sys.executable) as child:
        run = child.run(['print("GEOFIRE_A " + json.dumps(spec["a"]))', "raise RuntimeError('part two broke')",
                         'print("GEOFIRE_C " + json.dumps({"n": len(spec)}))'], {"a": {"x": 1}}, timeout_s=60)
    assert run.returncode == 0 and run.result("GEOFIRE_A") == {"x": 1} and run.result("GEOFIRE_C") == {"n": 1}
    assert "part two broke" in run.stderr  # a failing part leaves its traceback, the next one runs
    assert not child.workdir.exists()


def test_the_child_works_from_the_send_on_not_from_the_wait(tmp_path, monkeypatch):
    _plain_python_child(monkeypatch)
    flag = tmp_path / "working"
    with qgis_render.QgisChild(sys.executable) as child:
        child.send([f"open({str(flag)!r}, 'w').close()"], {})
        deadline = time.monotonic() + 30
        while not flag.exists() and time.monotonic() < deadline:  # the caller goes on meanwhile
            time.sleep(0.05)
        assert flag.exists()
        run = child.wait(timeout_s=30)
    assert run.returncode == 0
    with pytest.raises(ValueError, match="already"):
        child.send([], {})


def test_a_child_given_no_work_is_stopped(monkeypatch):
    _plain_python_child(monkeypatch)
    child = qgis_render.QgisChild(sys.executable)
    assert child.proc is not None and child.proc.poll() is None  # waiting for its job
    child.close()
    assert child.proc.poll() is not None and not child.workdir.exists()


def test_a_child_that_dies_fails_its_part_with_its_reason(tmp_path):
    # /bin/false exits 1 before any part reports
    with qgis_render.QgisChild("/bin/false") as child:
        run = child.run([qgis_render.PRINT_PART], {"map": {}}, timeout_s=30)
    assert run.returncode == 1 and run.result("GEOFIRE_MAP") is None
    spec = qgis_render.print_spec(tmp_path / "p.qgz", tmp_path / "m.pdf", tmp_path / "m.png")
    assert qgis_render.print_report(run, spec) == {"written": False, "reason": "QGIS exited with 1: "}


def test_bad_requests_are_refused():
    assert qgis_child.styles_and_map(sld=False) == {}
    with qgis_child.QgisWork() as w:
        with pytest.raises(ValueError, match="PDF"):
            w.send(sld=False, project="p.qgz")
        with pytest.raises(ValueError, match="styles folder"):
            w.send(sld=True)
        w.send(sld=False)
        with pytest.raises(ValueError, match="already"):
            w.send(sld=False)
        assert w.collect() == {}
