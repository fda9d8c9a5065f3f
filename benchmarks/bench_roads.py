"""Road benchmarks: D-LinkNet CPU inference throughput and mask -> graph time.

Cases (``--quick``: smaller images):

* ``dlinknet34_infer`` / ``dlinknet34_infer_tta`` / ``lite_infer``: tiled, blended inference
  (tile 512, overlap 64, batch 4) of a random 3-band ortho, megapixels per second in
  ``mp_per_s``; baseline: one untiled forward pass over the same image (the reference
  ``test.py`` way, memory-bound on big orthos), or for TTA the same run without TTA;
* ``mask_to_graph``: a road-grid mask (8192^2 px full, 2048^2 quick) -> cleaned graph, vs
  scikit-image ``skeletonize`` alone (a lower bound: thinning is the first step).

Torch uses the threads torch chooses (set ``OMP_NUM_THREADS`` to pin).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _timing import best_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _infer_cases(quick: bool) -> list[dict]:
    import torch

    from geofire.roads.infer import TorchPredictor, predict_array
    from geofire.roads.networks import build_model

    rows = []
    side = 512 if quick else 1024
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (3, side, side)).astype(np.float32)
    mp = side * side / 1e6
    for arch, name in (("dlinknet34", "dlinknet34_infer"), ("dlinknet18_lite", "lite_infer")):
        model = build_model(arch).eval()
        pred = TorchPredictor(model, batch_size=4)
        g = best_of(lambda p=pred: predict_array(img, p, tile=512, overlap=64), repeat=2)

        def whole(m=model) -> None:
            with torch.inference_mode():
                x = torch.from_numpy(img[None]) / 255 * 3.2 - 1.6
                torch.sigmoid(m(x))

        b = best_of(whole, repeat=2)
        rows.append({"name": name, "size": f"{side}x{side}", "geofire_s": g, "baseline": "untiled forward",
                     "baseline_s": b, "ratio": b / g, "mp_per_s": mp / g, "threads": torch.get_num_threads()})
        if arch == "dlinknet34":
            pt = TorchPredictor(model, batch_size=4, tta=True)
            small = img[:, :512, :512] if not quick else img[:, :256, :256]
            mps = small.shape[1] * small.shape[2] / 1e6
            gt = best_of(lambda s=small, p=pt: predict_array(s, p, tile=256, overlap=32))
            gn = best_of(lambda s=small, p=pred: predict_array(s, p, tile=256, overlap=32))
            rows.append({"name": "dlinknet34_infer_tta", "size": f"{small.shape[1]}x{small.shape[2]}",
                         "geofire_s": gt, "baseline": "same without TTA", "baseline_s": gn, "ratio": gn / gt,
                         "mp_per_s": mps / gt, "threads": torch.get_num_threads()})
    return rows


def road_grid_mask(side: int, spacing: int = 256, width: int = 9, seed: int = 0) -> np.ndarray:
    """A jittered grid of roads with gaps and crossings (uint8 0/1)."""
    import cv2

    rng = np.random.default_rng(seed)
    m = np.zeros((side, side), np.uint8)
    for k in range(spacing // 2, side, spacing):
        pts = np.array([[x, k + rng.integers(-20, 20)] for x in range(0, side + spacing, spacing)], np.int32)
        cv2.polylines(m, [pts], False, 1, width)
        pts = np.array([[k + rng.integers(-20, 20), y] for y in range(0, side + spacing, spacing)], np.int32)
        cv2.polylines(m, [pts], False, 1, width)
    # some occlusions (gaps) and diagonal tracks
    for _ in range(side // 128):
        x, y = rng.integers(0, side, 2)
        m[max(0, y - 6):y + 6, max(0, x - 6):x + 6] = 0
    for _ in range(side // 512):
        a, b = rng.integers(0, side, 2), rng.integers(0, side, 2)
        cv2.line(m, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, 5)
    return m


def _graph_cases(quick: bool) -> list[dict]:
    from skimage.morphology import skeletonize

    from geofire.grid import GeoGrid
    from geofire.roads.skeleton import mask_to_graph

    side = 2048 if quick else 8192
    m = road_grid_mask(side)
    grid = GeoGrid.from_bounds((0, 0, side * 0.5, side * 0.5), 0.5, "EPSG:32631")
    mask_to_graph(m[:256, :256], GeoGrid.from_bounds((0, 0, 128, 128), 0.5, "EPSG:32631"))  # numba warm-up
    out = {}

    def run() -> None:
        out["G"] = mask_to_graph(m, grid)

    g = best_of(run)
    b = best_of(lambda: skeletonize(m > 0))
    G = out["G"]
    return [{"name": "mask_to_graph", "size": f"{side}x{side}", "geofire_s": g, "baseline": "skimage skeletonize only",
             "baseline_s": b, "ratio": b / g, "nodes": G.number_of_nodes(), "edges": G.number_of_edges()}]


def cases(quick: bool) -> list[dict]:
    return _infer_cases(quick) + _graph_cases(quick)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    for row in cases(args.quick):
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
