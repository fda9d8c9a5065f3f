"""The workflow step 'export' and its ``outputs`` section, through the real runner."""

from __future__ import annotations

import json
from pathlib import Path

import pystac
import pytest
from pydantic import ValidationError

from geofire.stages import outputs as export_stage
from geofire.stages.contract import Step
from geofire.testing.run_folder import make_fixture_run
from geofire.workflow import runner


def test_outputs_section_validates():
    assert export_stage.Config().gpkg is True
    with pytest.raises(ValidationError, match="extra"):
        export_stage.Config.model_validate({"gpkgs": True})
    with pytest.raises(ValidationError, match="less than or equal to 7"):
        export_stage.Config.model_validate({"geojson_precision": 8})
    with pytest.raises(ValidationError):
        export_stage.Config.model_validate({"animation_frames": 1})
    for name, f in export_stage.Config.model_fields.items():
        assert f.description, f"field {name} has no description"


@pytest.fixture
def fixture_then_export(monkeypatch):
    def stand_in(ctx):  # plays every earlier stage: writes the brief's files into the run folder
        fx = make_fixture_run(ctx.run_dir, name=ctx.name)
        return {k: v for k, v in fx.inputs.items()}

    steps = [Step("stand_in", stand_in, may_produce=("*",)), *export_stage.STAGE.steps]
    monkeypatch.setattr(runner, "ALL_STEPS", steps)


def test_runner_runs_export_and_catalogues_each_run(tmp_path, aoi_file, fixture_then_export):
    wf = tmp_path / "demo_t.yaml"
    wf.write_text(f"name: demo_t\nsynthetic: true\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
                  "outputs:\n  quicklooks: false\n")
    out = tmp_path / "out"
    r1 = runner.run_workflow(wf, out_root=out)
    assert r1.status == "succeeded"
    rec = {s.name: s for s in r1.steps}["export"]
    assert rec.status == "ran"
    for key in ("gpkg", "fire_geojson", "qgis_project", "export_validation"):
        assert (r1.run_dir / rec.outputs[key]).exists(), key
    assert rec.outputs["gpkg"] == "demo_t.gpkg" and rec.outputs["qgis_project"] == "demo_t.qgz"
    r2 = runner.run_workflow(wf, out_root=out)  # unchanged: export is reused, the catalogue still grows
    assert {s.name: s.status for s in r2.steps}["export"] == "skipped"
    cat = pystac.Catalog.from_file(str(out / "catalog.json"))
    items = sorted(cat.get_items(recursive=True), key=lambda i: i.id)
    assert [i.id for i in items] == sorted([r1.run_id, r2.run_id])
    for it in items:
        assert it.properties["geofire:synthetic"] is True
        assert it.geometry["type"] == "Polygon"
        assert Path(it.assets["gpkg"].get_absolute_href()).parent.name == it.id
        assert "manifest" in it.assets
    man = json.loads((r2.run_dir / "manifest.json").read_text())
    assert man["status"] == "succeeded"


def test_stac_off_writes_no_catalog(tmp_path, aoi_file, fixture_then_export):
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: w\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\n"
                  "outputs:\n  quicklooks: false\n  stac: false\n  qgis_project: false\n")
    r = runner.run_workflow(wf, out_root=tmp_path / "o")
    assert r.status == "succeeded"
    assert not (tmp_path / "o" / "catalog.json").exists()
    assert not (r.run_dir / "w.qgz").exists()
    assert (r.run_dir / "w.gpkg").exists()
