"""Scoring a road extractor on data with ground truth (used for docs/roads.md and the tests).

* :func:`evaluate_tile`: an image + ground-truth centrelines -> pixel scores (IoU, F1, precision,
  recall) on the whole tile and on a held-out column range, and APLS of the extracted graph
  against the ground-truth graph (both in the local UTM zone);
* :func:`evaluate_scenes`: the same pixel scores over synthetic scenes;
* :func:`evaluate_ortho`: a georeferenced ortho with a truth mask and truth centrelines (e.g.
  the demo UAV ortho) through the workflow's own path (:func:`geofire.roads.pipeline.segment_ortho`
  -> :func:`geofire.roads.skeleton.mask_to_graph`) -> pixel scores, recall per surface, APLS.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

__all__ = ["evaluate_tile", "evaluate_scenes", "evaluate_ortho", "truth_graph"]

log = logging.getLogger(__name__)


def truth_graph(lines_path: str | os.PathLike[str], crs: Any) -> Any:
    """Ground-truth road graph from centrelines (noded where they cross or touch), all lines
    kept whatever their attributes."""
    import geopandas as gpd

    from geofire.roads.vector import graph_from_lines

    g = gpd.read_file(lines_path).to_crs(crs)
    g = g[g.geom_type.isin(["LineString", "MultiLineString"])].explode(index_parts=False, ignore_index=True)
    return graph_from_lines(g[["geometry"]].assign(highway="road"), node_crossings=True)


def evaluate_tile(image: str | os.PathLike[str], lines: str | os.PathLike[str], predictor: Any, *,
                  bands: list[int] | None = None, holdout_col0: int | None = None, tile: int = 512,
                  overlap: int = 64, threshold: float = 0.5, graph_params: Any = None) -> dict[str, Any]:
    """Scores of ``predictor`` on one image with truth centrelines (mask from
    :class:`geofire.roads.train.GeoTiffLines`: lane-based widths, >= 2 m half-width)."""
    from geofire.aoi import utm_crs_for
    from geofire.grid import open_raster
    from geofire.roads.apls import apls
    from geofire.roads.infer import band_stretch, normalise_to_uint8_range, predict_array
    from geofire.roads.merge import reproject_graph
    from geofire.roads.metrics import mask_scores
    from geofire.roads.skeleton import mask_to_graph
    from geofire.roads.train import GeoTiffLines

    with open_raster(image) as ds:
        idx = bands or list(range(1, min(ds.count, 3) + 1))
        img = ds.read(idx).astype(np.float32)
    img = normalise_to_uint8_range(img, band_stretch(img))
    _, truth, grid = GeoTiffLines(image, lines, bands=idx).load()
    prob = predict_array(img, predictor, tile=tile, overlap=overlap)
    pred = prob >= threshold
    out: dict[str, Any] = {"tile": mask_scores(pred, truth > 0)}
    if holdout_col0 is not None:
        out["holdout"] = mask_scores(pred[:, holdout_col0:], truth[:, holdout_col0:] > 0)
        out["train_part"] = mask_scores(pred[:, :holdout_col0], truth[:, :holdout_col0] > 0)
    # graphs in the local UTM zone
    if grid.crs.is_geographic:
        b = grid.bounds
        crs = utm_crs_for(0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]))
        from rasterio.warp import calculate_default_transform

        from geofire.grid import GeoGrid, reproject_array
        from geofire.roads.pipeline import _metric_res

        t, w, h = calculate_default_transform(grid.crs, crs, grid.width, grid.height, *grid.bounds,
                                              resolution=_metric_res(grid))
        g2 = GeoGrid(int(w), int(h), t, crs)
        pm = reproject_array(pred.astype(np.uint8), grid, g2, resampling="nearest", dst_nodata=0, dtype="uint8")
        G = mask_to_graph(pm, g2, graph_params)
    else:
        crs = grid.crs
        G = mask_to_graph(pred.astype(np.uint8), grid, graph_params)
    T = truth_graph(lines, crs)
    r = apls(T, reproject_graph(G, crs))
    out["apls"] = r.as_dict()
    out["graph"] = {"nodes": G.number_of_nodes(), "edges": G.number_of_edges()}
    return out


def evaluate_scenes(predictor: Any, *, n: int = 12, size: int = 384, seed: int = 900000,
                    threshold: float = 0.5) -> dict[str, float]:
    """Pixel scores summed over ``n`` synthetic scenes (the training validation seeds by default)."""
    from geofire.roads.infer import image_stretch, predict_array
    from geofire.roads.metrics import mask_scores
    from geofire.roads.train import SyntheticScenes

    tp_pred = []
    tp_true = []
    for it in SyntheticScenes(n, size=size, seed=seed).items():
        p = predict_array(image_stretch(it.image), predictor, tile=size if size % 32 == 0 else 512, overlap=32)
        tp_pred.append((p >= threshold).ravel())
        tp_true.append((it.mask > 0).ravel())
    return mask_scores(np.concatenate(tp_pred), np.concatenate(tp_true))


def evaluate_ortho(ortho: str | os.PathLike[str], truth_mask: str | os.PathLike[str],
                   truth_lines: str | os.PathLike[str], *, model: str = "bundled", tta: bool = False,
                   threshold: float = 0.5, graph_params: Any = None, threads: int | None = 2) -> dict[str, Any]:
    """Segment ``ortho`` as the workflow does and score the mask against ``truth_mask`` (nonzero
    = road, on the ortho's grid) and the graph against ``truth_lines``. Lines with ``surface``
    and ``width_m`` attributes also give the recall of paved and unpaved carriageway pixels."""
    import tempfile
    import time
    from pathlib import Path

    import geopandas as gpd
    import rasterio
    from rasterio.features import rasterize

    from geofire.grid import GeoGrid
    from geofire.roads.apls import apls
    from geofire.roads.metrics import mask_scores
    from geofire.roads.pipeline import segment_ortho
    from geofire.roads.skeleton import mask_to_graph

    res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.time()
        out = segment_ortho(ortho, Path(tmp) / "p.tif", Path(tmp) / "m.tif", model=model, tta=tta, device="cpu",
                            threads=threads, threshold=threshold)
        res["seconds"] = time.time() - t
        with rasterio.open(out["road_mask"]) as ds:
            pm = ds.read(1) == 1
            grid = GeoGrid.from_dataset(ds)
    with rasterio.open(truth_mask) as ds:
        tm = ds.read(1) > 0
    if tm.shape != pm.shape:
        from geofire.errors import InputDataError

        raise InputDataError(f"{truth_mask}: shape {tm.shape} is not the ortho's {pm.shape}")
    res["pixels"] = mask_scores(pm, tm)
    lines = gpd.read_file(truth_lines).to_crs(grid.crs)
    if {"surface", "width_m"} <= set(lines.columns):
        paved = lines["surface"].isin(["asphalt", "concrete", "paved"])
        for kind, sel in (("paved", paved), ("unpaved", ~paved)):
            sub = lines[sel]
            if sub.empty:
                continue
            m = rasterize([(g.buffer(w / 2, cap_style="flat"), 1)
                           for g, w in zip(sub.geometry, sub["width_m"], strict=True)],
                          out_shape=grid.shape, transform=grid.transform) > 0
            res[f"recall_{kind}"] = float(pm[m].mean()) if m.any() else float("nan")
    G = mask_to_graph(pm.astype(np.uint8), grid, graph_params)
    res["apls"] = apls(truth_graph(truth_lines, grid.crs), G).as_dict()
    res["graph"] = {"nodes": G.number_of_nodes(), "edges": G.number_of_edges(),
                    "length_km": sum(float(d.get("length", 0.0)) for *_, d in G.edges(data=True)) / 2000.0}
    return res
