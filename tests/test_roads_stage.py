"""The `roads` workflow section and its two steps, end to end on real data."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import pytest
import rasterio
from pydantic import ValidationError

from geofire.roads.graph_io import read_graph

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data" / "roads"


def _wf(tmp_path, roads, aoi=None, **top):
    from geofire.workflow.schema import Workflow

    doc = {"name": "t", "aoi": str(aoi or ROOT / "aoi" / "vegas.geojson"),
           "reference_time": "2017-01-01T00:00:00Z", "resolution_m": 5, "roads": roads, **top}
    return Workflow.model_validate(doc, context={"base_dir": str(tmp_path), "check_files": True})


def test_config_validation(tmp_path):
    with pytest.raises(ValidationError, match="ortho"):
        _wf(tmp_path, {})
    with pytest.raises(ValidationError, match="checkpoint not found"):
        _wf(tmp_path, {"ortho": str(DATA / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"), "model": "nope.pt"})
    with pytest.raises(ValidationError, match="multiple of 32"):
        _wf(tmp_path, {"ortho": str(DATA / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"), "tile": 500})
    with pytest.raises(ValidationError, match="extra"):
        _wf(tmp_path, {"vectors": {"path": str(DATA / "andorra.osm.pbf")}, "colour": "red"})
    wf = _wf(tmp_path, {"vectors": {"path": str(DATA / "andorra.osm.pbf")}})
    assert wf.roads.model == "bundled" and wf.roads.ndvi_source == "auto"


def test_bundled_model_names(tmp_path):
    """`bundled` and `bundled-uav` name the shipped weights; the UAV model takes R, G, B, NIR, so
    an RGB ortho gets a clear error; an unknown name is a missing checkpoint."""
    from geofire.errors import ConfigError, InputDataError
    from geofire.roads.checkpoints import bundled_weights_path, load_model
    from geofire.roads.pipeline import segment_ortho
    from geofire.stages.roads import _files

    vegas = str(DATA / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif")
    wf = _wf(tmp_path, {"ortho": vegas, "model": "bundled-uav"})
    assert wf.roads.model == "bundled-uav"
    assert bundled_weights_path("bundled-uav") in _files(wf.roads)  # new weights -> new cache key
    assert load_model("bundled-uav").in_channels == 4 and load_model("bundled").in_channels == 3
    with pytest.raises(ConfigError, match="bundled-uav"):
        bundled_weights_path("bundled-xl")
    with pytest.raises(ValidationError, match="checkpoint not found"):
        _wf(tmp_path, {"ortho": vegas, "model": "bundled-xl"})
    with pytest.raises(InputDataError, match="RGB\\+NIR"):
        segment_ortho(vegas, tmp_path / "p.tif", tmp_path / "m.tif", bands=["red", "green", "blue", "alpha"],
                      model="bundled-uav", device="cpu")
    assert not (tmp_path / "p.tif").exists()


def test_vegas_workflow_file_validates():
    from geofire.workflow.loader import load_workflow

    wf = load_workflow(ROOT / "workflows" / "vegas-roads.yaml")
    assert wf.roads.ortho.exists() and wf.roads.model == "bundled"


@pytest.mark.slow
def test_classical_segmentation_and_graph_on_vegas(tmp_path):
    from geofire.workflow.runner import run_workflow

    wf = _wf(tmp_path, {"ortho": str(DATA / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"),
                        "bands": ["red", "green", "blue", "alpha"], "model": "classical", "ndvi_source": "none"})
    res = run_workflow(wf, out_root=tmp_path / "out")
    run = res.run_dir
    with rasterio.open(run / "rasters" / "road_probability.tif") as ds:
        assert ds.crs.to_epsg() == 4326 and ds.shape == (1300, 1300)
    with rasterio.open(run / "rasters" / "road_mask.tif") as ds:
        assert set(ds.read(1).ravel().tolist()) <= {0, 1, 255}
    assert not (run / "rasters" / "uav_ndvi.tif").exists()  # RGB only
    G = read_graph(run / "work" / "road_graph.gpkg")
    assert G.graph["crs"] == "EPSG:32611"  # the AOI's UTM zone
    summary = json.loads((run / "work" / "road_graph_summary.json").read_text())
    assert summary["nodes"] == G.number_of_nodes()
    assert set(summary["conditions"]) <= {"unknown"}
    assert (run / "quicklooks" / "road_graph.png").stat().st_size > 1000


def test_vector_only_graph_clipped_to_aoi(tmp_path):
    from geofire.stages.roads_steps import run_road_graph
    from geofire.workflow.runner import make_context

    aoi = tmp_path / "aoi.geojson"
    aoi.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
        [[1.50, 42.50], [1.56, 42.50], [1.56, 42.55], [1.50, 42.55], [1.50, 42.50]]]}}))
    wf = _wf(tmp_path, {"vectors": {"path": str(DATA / "andorra.osm.pbf"), "highway_types": ["primary", "secondary"]},
                        "quicklook": False}, aoi=aoi)
    from geofire.aoi import load_aoi

    a = load_aoi(wf.aoi)

    ctx = make_context(wf, "road_graph", aoi=a, run_dir=tmp_path / "run", inputs={})
    out = run_road_graph(ctx)
    G = read_graph(out["road_graph"])
    assert {d["highway"] for *_, d in G.edges(data=True)} <= {"primary", "secondary"}
    bx = a.geometry.buffer(1.0).bounds
    for _, d in G.nodes(data=True):
        assert bx[0] <= d["x"] <= bx[2] and bx[1] <= d["y"] <= bx[3]
    assert nx.number_weakly_connected_components(G) >= 1
    assert {d["condition"] for *_, d in G.edges(data=True)} == {"unknown"}


def test_condition_from_the_satellite_stack(tmp_path):
    """ndvi_source: s2 reads B04/B08 of the satellite step's s2_stack on the AOI grid."""

    import numpy as np

    from geofire.aoi import load_aoi
    from geofire.grid import write_raster
    from geofire.stages.roads_steps import run_road_graph
    from geofire.workflow.runner import make_context

    aoi = tmp_path / "aoi.geojson"
    aoi.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
        [[1.50, 42.50], [1.56, 42.50], [1.56, 42.55], [1.50, 42.55], [1.50, 42.50]]]}}))
    wf = _wf(tmp_path, {"vectors": {"path": str(DATA / "andorra.osm.pbf")}, "ndvi_source": "s2", "quicklook": False},
             aoi=aoi, resolution_m=10)
    a = load_aoi(wf.aoi)
    grid = a.grid(10.0)
    red = np.full(grid.shape, 0.05, np.float32)
    nir = np.full(grid.shape, 0.10, np.float32)   # NDVI 1/3 on the west half: poor (median >= 0.25)
    nir[:, grid.width // 2:] = 0.06               # NDVI 0.09 on the east half: good
    s2 = write_raster(tmp_path / "s2_stack.tif", np.stack([red, nir]), grid, descriptions=["B04", "B08"])
    ctx = make_context(wf, "road_graph", aoi=a, run_dir=tmp_path / "run", inputs={"s2_stack": s2})
    G = read_graph(run_road_graph(ctx)["road_graph"])
    xmid = grid.bounds[0] + 0.5 * (grid.bounds[2] - grid.bounds[0])
    seen = set()
    for *_, d in G.edges(data=True):
        xs = d["geometry"].xy[0]
        if max(xs) < xmid - 20:
            assert d["condition"] == "poor" and d["ndvi"] == pytest.approx(1 / 3, abs=1e-3)
            seen.add("poor")
        elif min(xs) > xmid + 20:
            assert d["condition"] == "good"
            seen.add("good")
    assert seen == {"good", "poor"}
    assert not [n for n in ctx.notices if "road condition" in n.message]
    # a stack that holds no values under the roads (another place, all no-data) is said, not
    # silently turned into "unknown" roads at full speed
    blank = write_raster(tmp_path / "s2_blank.tif", np.full((2, *grid.shape), np.nan, np.float32), grid,
                         descriptions=["B04", "B08"])
    ctx_blank = make_context(wf, "road_graph", aoi=a, run_dir=tmp_path / "run_blank", inputs={"s2_stack": blank})
    G = read_graph(run_road_graph(ctx_blank)["road_graph"])
    assert {d["condition"] for *_, d in G.edges(data=True)} == {"unknown"}
    said = [n.message for n in ctx_blank.notices if "road condition" in n.message]
    assert len(said) == 1 and "road edges (100 %) have no valid NDVI" in said[0]
    # without a satellite step, ndvi_source: s2 is a clear error
    from geofire.errors import InputDataError

    ctx.inputs.clear()
    with pytest.raises(InputDataError, match="s2_stack"):
        run_road_graph(ctx)
