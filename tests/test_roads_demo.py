"""The synthetic demo scenario (geofire.synth.demo): UAV ortho -> bundled model -> graph, APLS
against the generator's road centrelines; NDVI condition against its good/poor labels."""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio

from geofire.grid import GeoGrid

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> dict[str, Path]:
    from geofire.synth.demo import generate_demo

    return generate_demo(tmp_path_factory.mktemp("demo") / "demo")


def test_condition_matches_the_generators_labels(demo):
    from geofire.roads.condition import assess_condition, ndvi
    from geofire.roads.vector import graph_from_vectors

    with rasterio.open(demo["uav_ortho"]) as ds:
        a = ds.read().astype(np.float32)
        grid = GeoGrid.from_dataset(ds)
    G = graph_from_vectors(demo["uav_road_lines"], crs=grid.crs, highway_types=None)
    truth = gpd.read_file(demo["uav_road_lines"])
    label = dict(zip(truth["name"], truth["condition"], strict=True))
    assess_condition(G, ndvi(a[0], a[3]), grid)
    n = 0
    for *_, d in G.edges(data=True):
        assert d["condition"] == label[d["name"]], (d["name"], d["ndvi"], d["ndvi_p80"])
        n += 1
    assert n >= 20
    assert {d["condition"] for *_, d in G.edges(data=True)} == {"good", "poor"}


def test_truth_mask_to_graph_apls(demo):
    """The mask -> graph stage alone: the generator's own road mask gives APLS >= 0.95."""
    from geofire.roads.apls import apls
    from geofire.roads.evaluate import truth_graph
    from geofire.roads.skeleton import mask_to_graph

    with rasterio.open(demo["uav_road_mask"]) as ds:
        m = ds.read(1)
        grid = GeoGrid.from_dataset(ds)
    G = mask_to_graph(m, grid)
    r = apls(truth_graph(demo["uav_road_lines"], grid.crs), G)
    assert r.apls >= 0.95, r


def test_segmented_demo_ortho(demo, tmp_path):
    """The bundled model on the demo ortho (seed 20220824, never trained on; v2 saw other seeds
    and other windows of the generator): it finds most of the paved carriageway but few of the
    3 m unpaved tracks, and its false positives on the village and the burn scar make the graph
    poor (APLS ~0.04, docs/roads.md). The floors below guard what it does achieve."""
    from rasterio.features import rasterize

    from geofire.roads.pipeline import segment_ortho

    out = segment_ortho(demo["uav_ortho"], tmp_path / "p.tif", tmp_path / "m.tif", ndvi_path=tmp_path / "n.tif",
                        model="bundled", device="cpu")
    assert out["uav_ndvi"].exists()
    with rasterio.open(out["road_probability"]) as ds:
        p = ds.read(1)
        grid = GeoGrid.from_dataset(ds)
    lines = gpd.read_file(demo["uav_road_lines"]).to_crs(grid.crs)
    paved = lines[lines["surface"].isin(["asphalt", "concrete"])]
    m = rasterize([(g.buffer(w / 2, cap_style="flat"), 1)
                   for g, w in zip(paved.geometry, paved["width_m"], strict=True)],
                  out_shape=grid.shape, transform=grid.transform)
    assert (p[m > 0] >= 0.5).mean() >= 0.55  # measured 0.65 (v1: 0.62)
    with rasterio.open(demo["uav_road_mask"]) as ds:
        truth = ds.read(1) > 0
    pred = p >= 0.5
    assert (pred & truth).sum() / (pred | truth).sum() >= 0.14  # IoU measured 0.177 (v1: 0.075)


def test_bundled_uav_model_on_the_demo_ortho(demo):
    """The bundled UAV model (R, G, B, NIR; trained on generator windows that never overlap the
    demo footprint, other world seeds) with the demo workflow's own TTA, threshold and graph
    settings (chosen on tuning windows, not on the demo). Measured: IoU 0.761, APLS 0.750; the
    issue's target APLS >= 0.8 is met on held-out generator windows but not on this ortho
    (docs/roads.md), so the floors guard what it does achieve."""
    from geofire.roads.evaluate import evaluate_ortho
    from geofire.workflow.loader import load_workflow

    cfg = load_workflow(Path(__file__).resolve().parents[1] / "workflows" / "demo.yaml", check_files=False).roads
    assert cfg.model == "bundled-uav"
    r = evaluate_ortho(demo["uav_ortho"], demo["uav_road_mask"], demo["uav_road_lines"], model=cfg.model,
                       tta=cfg.tta, threshold=cfg.threshold, graph_params=cfg.graph.params())
    assert r["apls"]["apls"] >= 0.70, r       # measured 0.750
    assert r["pixels"]["iou"] >= 0.72, r      # measured 0.761
    assert r["recall_unpaved"] >= 0.85, r     # measured 0.910: the overgrown tracks are found
