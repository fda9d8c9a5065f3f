"""Bundled weights and the real SpaceNet Vegas tile (its right 30 % never seen in training)."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data" / "roads" / "vegas"
IMG = DATA / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"
GT = DATA / "AOI_2_Vegas_img0.geojson"


def test_bundled_weights_ship_and_load():
    from geofire.roads.checkpoints import bundled_weights_path, load_model

    p = bundled_weights_path()
    assert p.stat().st_size <= 25 * 2**20
    m = load_model("bundled")
    assert m.in_channels == 3 and not m.training
    info = m.checkpoint_info
    assert info["arch"] == "dlinknet" and info["depth"] == 18
    assert info["history"], "the checkpoint records its training history"


@pytest.mark.slow
def test_vegas_scores_bundled_and_classical():
    from geofire.roads.checkpoints import load_predictor
    from geofire.roads.classical import ClassicalExtractor
    from geofire.roads.evaluate import evaluate_tile
    from geofire.roads.train import VEGAS_HOLDOUT_COL0

    r = evaluate_tile(IMG, GT, load_predictor("bundled", device="cpu"), holdout_col0=VEGAS_HOLDOUT_COL0)
    # regression floors, well below the measured values in docs/roads.md
    assert r["holdout"]["iou"] >= HOLDOUT_IOU_FLOOR
    assert 0.0 <= r["apls"]["apls"] <= 1.0
    c = evaluate_tile(IMG, GT, ClassicalExtractor(res_m=0.3, nir_index=None), holdout_col0=VEGAS_HOLDOUT_COL0,
                      tile=1024, overlap=128)
    assert c["holdout"]["iou"] >= 0.2  # measured 0.251


HOLDOUT_IOU_FLOOR = 0.38  # measured 0.463 (v1: 0.443; docs/roads.md)


@pytest.mark.slow
def test_vegas_workflow_runs(tmp_path):
    from geofire.roads.graph_io import read_graph
    from geofire.workflow.runner import run_workflow

    root = Path(__file__).resolve().parents[1]
    res = run_workflow(root / "workflows" / "vegas-roads.yaml", out_root=tmp_path / "out")
    G = read_graph(res.run_dir / "work" / "road_graph.gpkg")
    assert G.graph["crs"] == "EPSG:32611" and G.number_of_nodes() > 10
    assert (res.run_dir / "rasters" / "road_probability.tif").exists()
