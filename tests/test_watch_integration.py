"""geofire watch with the real workflow loader and the real satellite + fire-product steps."""

from __future__ import annotations

import json
import shutil

import pytest
from test_watch_support import age, make_safe

from geofire.scenes import WatchConfig
from geofire.stages import satellite as satellite_stage
from geofire.workflow.watch import Watcher, WatchState

pytestmark = pytest.mark.skipif("scene" not in satellite_stage.Config.model_fields,
                                reason="the satellite stage (satellite.scene) is not in this checkout")


def test_watch_runs_real_satellite_steps_on_new_passes(tmp_path, aoi_file):
    seed = make_safe(tmp_path / "seed", all_bands=True)  # the scene the workflow was written for
    wf = tmp_path / "jinyun.yaml"
    wf.write_text(f"name: jinyun\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\nresolution_m: 20\n"
                  f"satellite:\n  scene: {seed}\n  quicklooks: false\n")
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    w = Watcher([wf], state_path=tmp_path / "watch.sqlite", outputs_root=tmp_path / "out",
                defaults=WatchConfig(inbox=[inbox], settle_s=5))
    assert w.run_once().runs == []
    for day in (3, 6):
        src = make_safe(tmp_path / "staging", day=day, all_bands=True)
        age(shutil.move(src, inbox / src.name) and inbox / src.name)
    r = w.run_once()
    assert len(r.succeeded) == 2, r.failed
    st = WatchState(tmp_path / "watch.sqlite")
    runs = st.runs("jinyun")
    st.close()
    for run, day in zip(runs, (27, 30), strict=True):
        m = json.loads((tmp_path / "out" / "jinyun" / run["run_id"] / "manifest.json").read_text())
        assert m["status"] == "succeeded"
        assert f"202208{day}T033541" in m["config"]["satellite"]["scene"]
        assert {s["name"]: s["status"] for s in m["steps"]}["satellite"] == "ran"
        import rasterio

        with rasterio.open(tmp_path / "out" / "jinyun" / run["run_id"] / "work" / "s2_stack.tif") as ds:
            assert ds.tags()["SENSING_TIME"].startswith(f"2022-08-{day}T03:35")
    assert w.run_once().runs == []


_ROADS = {"type": "FeatureCollection", "features": [
    {"type": "Feature", "properties": {"highway": "track"},
     "geometry": {"type": "LineString", "coordinates": [[106.381, 29.84], [106.399, 29.84]]}},
    {"type": "Feature", "properties": {"highway": "track"},
     "geometry": {"type": "LineString", "coordinates": [[106.39, 29.831], [106.39, 29.849]]}}]}


@pytest.mark.slow
def test_new_pass_reuses_the_road_graph_when_it_does_not_read_the_satellite(tmp_path, aoi_file):
    from geofire.workflow import runner

    if not any(s.name == "road_graph" for s in runner.ALL_STEPS):
        pytest.skip("the roads stage is not in this checkout")
    seed = make_safe(tmp_path / "seed", all_bands=True)
    (tmp_path / "roads.geojson").write_text(json.dumps(_ROADS))
    wf = tmp_path / "jinyun.yaml"
    wf.write_text(f"name: jinyun\naoi: {aoi_file}\nreference_time: 2022-08-24T06:00:00Z\nresolution_m: 20\n"
                  f"satellite:\n  scene: {seed}\n  quicklooks: false\n"
                  "roads:\n  vectors:\n    path: roads.geojson\n  ndvi_source: none\n  quicklook: false\n")
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    for day in (3, 6):
        src = make_safe(tmp_path / "staging", day=day, all_bands=True)
        age(shutil.move(src, inbox / src.name) and inbox / src.name)
    w = Watcher([wf], state_path=tmp_path / "watch.sqlite", outputs_root=tmp_path / "out",
                defaults=WatchConfig(inbox=[inbox], settle_s=5))
    r = w.run_once()
    assert len(r.succeeded) == 2, r.failed
    st = WatchState(tmp_path / "watch.sqlite")
    first, second = (json.loads(x["steps"]) for x in st.runs("jinyun"))
    st.close()
    assert first["road_graph"] == "ran" and second["satellite"] == "ran" and second["fire_products"] == "ran"
    assert second["road_graph"] == "skipped"
