"""The bundled demo, end to end: every stage runs, a rerun reuses everything, an edited input
reruns only what depends on it. (Slow: a few minutes on 2 cores.)"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import geopandas as gpd
import pyogrio
import pytest
import rasterio
import yaml

from geofire.synth.demo import generate_demo
from geofire.workflow.runner import run_workflow

REPO = Path(__file__).resolve().parents[1]
DEMO_STEPS = ["satellite", "fire_products", "roads", "road_graph", "fire_spread", "routing", "export"]


@pytest.fixture(scope="module")
def demo_workflow(tmp_path_factory) -> Path:
    """workflows/demo.yaml on freshly generated inputs (data/demo, as `make demo` does), copied
    so the test can edit inputs without touching the shared generation."""
    tmp = tmp_path_factory.mktemp("demo")
    generate_demo(REPO / "data" / "demo")
    data = tmp / "data"
    shutil.copytree(REPO / "data" / "demo", data)
    text = (REPO / "workflows" / "demo.yaml").read_text()
    text = text.replace("../data/demo/", f"{data}/").replace("../aoi/", f"{REPO}/aoi/")
    wf = tmp / "demo.yaml"
    wf.write_text(text)
    return wf


@pytest.mark.slow
def test_demo_runs_every_stage_then_reuses_then_reruns_downstream(demo_workflow, tmp_path):
    out = tmp_path / "outputs" / "demo"
    first = run_workflow(demo_workflow, out_root=out)
    assert [r.name for r in first.steps] == DEMO_STEPS
    assert all(r.status == "ran" for r in first.steps)
    run = first.run_dir
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["status"] == "succeeded" and manifest["synthetic"] is True
    assert manifest["processing_crs"] == "EPSG:32648"

    layers = {name for name, _ in pyogrio.list_layers(run / "demo.gpkg")}
    assert {"active_fire", "burned_area", "fire_source", "fire_isochrones", "road_edges", "road_nodes",
            "routes", "shelters"} <= layers
    fire_src = gpd.read_file(run / "demo.gpkg", layer="fire_source")
    assert len(fire_src) >= 1 and fire_src.crs.to_epsg() == 32648
    routes = json.loads((run / "routes.geojson").read_text())
    assert routes["type"] == "FeatureCollection" and "crs" not in routes
    assert routes["features"], "the demo must produce at least one escape route"
    with rasterio.open(run / "rasters" / "fire_arrival.tif") as ds:
        assert ds.crs.to_epsg() == 32648 and ds.dtypes[0] == "float32"
    assert (out / "latest").resolve() == run.resolve()

    second = run_workflow(demo_workflow, out_root=out)
    assert {r.name: r.status for r in second.steps} == dict.fromkeys(DEMO_STEPS, "skipped")
    assert sum(r.seconds for r in second.steps) < 0.2 * sum(r.seconds for r in first.steps)
    # a fully cached run folder holds every file of the fresh one (frames, GIFs, .qml sidecars,
    # map sheet, web map) and the same STAC assets
    def files(d):
        return {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()}

    def assets(d):
        return set(json.loads((d / "item.json").read_text())["assets"])

    assert files(second.run_dir) == files(run) and assets(second.run_dir) == assets(run)

    # an edited shelter list reruns routing and export only
    shelters = Path(yaml.safe_load(demo_workflow.read_text())["routing"]["shelters_file"])
    fc = json.loads(shelters.read_text())
    fc["features"] = fc["features"][:-1]
    shelters.write_text(json.dumps(fc))
    third = run_workflow(demo_workflow, out_root=out)
    statuses = {r.name: r.status for r in third.steps}
    assert statuses == {**dict.fromkeys(DEMO_STEPS[:5], "skipped"), "routing": "ran", "export": "ran"}
