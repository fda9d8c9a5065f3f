"""Choose the mask -> graph cleanup settings (and the probability threshold) for a road model
on *tuning* windows of the demo generator, never on the demo ortho (docs/roads.md, "Bundled
UAV model").

Tuning windows: 4 windows of 800 m (1600^2 px) of world seed 6000, outside the demo footprint,
two with a village of their own (:mod:`geofire.synth.uav_windows`; the training used seeds
1-10 and selected the model on seed 5000). Score: mean APLS against the windows' centrelines.

    python benchmarks/tune_road_graph.py --model bundled-uav
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from typing import Any

import numpy as np

TUNE_SEED, TUNE_SIZE, TUNE_N = 6000, 800.0, 4
THRESHOLDS = (0.2, 0.3, 0.4, 0.5)
GAP_M = (15.0, 30.0, 45.0, 60.0, 90.0)
GAP_ANGLE_DEG = (30.0, 45.0, 60.0)
JOIN_M = (0.0, 15.0, 30.0, 45.0)
# a first search on the stage-1 model also tried min_component_m 20/50/80 (no effect, < 0.001)
# and spur_m 6/12 (12 always worse by 0.02-0.1): both stay at their defaults


def tuning_windows() -> list[tuple[int, float, float]]:
    from geofire.synth.uav_windows import landmarks, sample_windows

    return sample_windows(TUNE_N, [TUNE_SEED], TUNE_SIZE, seed=2, near=landmarks())


def probabilities(model: str) -> list[tuple[np.ndarray, Any, Any]]:
    """(road probability, grid, truth graph) of every tuning window."""
    from geofire.roads.infer import image_stretch, predict_array
    from geofire.roads.segment import load_predictor
    from geofire.synth.uav_windows import render_window, window_truth

    pred = load_predictor(model, device="cpu", threads=2)
    bands = [0, 1, 2, 3] if pred.model.in_channels == 4 else [0, 1, 2]
    out = []
    for i, (seed, u0, v0) in enumerate(tuning_windows()):
        r = render_window(seed, u0, v0, TUNE_SIZE, village=i % 2 == 1)
        grid, truth = window_truth(r)
        p = predict_array(image_stretch(r.image[bands].astype(np.float32)), pred, tile=512, overlap=64)
        out.append((p, grid, truth))
    return out


def score(windows: list[tuple[np.ndarray, Any, Any]], threshold: float, params: Any) -> float:
    from geofire.roads.apls import apls
    from geofire.roads.skeleton import mask_to_graph

    return float(np.mean([apls(t, mask_to_graph((p >= threshold).astype(np.uint8), g, params)).apls
                          for p, g, t in windows]))


def main() -> int:
    from geofire.roads.skeleton import GraphParams

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="bundled-uav")
    args = ap.parse_args()
    t0 = time.time()
    wins = probabilities(args.model)
    rows = []
    for thr, gap, ang, join in itertools.product(THRESHOLDS, GAP_M, GAP_ANGLE_DEG, JOIN_M):
        prm = GraphParams(gap_m=gap, gap_angle_deg=ang, join_m=join)
        rows.append({"threshold": thr, "gap_m": gap, "gap_angle_deg": ang, "join_m": join,
                     "apls": round(score(wins, thr, prm), 4)})
        print(json.dumps(rows[-1]), flush=True)
    rows.sort(key=lambda r: -r["apls"])
    dflt = GraphParams()
    default = next(r for r in rows if r["threshold"] == 0.5 and r["gap_m"] == dflt.gap_m
                   and r["gap_angle_deg"] == dflt.gap_angle_deg and r["join_m"] == dflt.join_m)
    print(json.dumps({"model": args.model, "best": rows[0], "defaults": default, "top5": rows[:5],
                      "minutes": round((time.time() - t0) / 60, 1)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
