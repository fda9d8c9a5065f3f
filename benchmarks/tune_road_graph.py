"""Choose the mask -> graph cleanup settings (and the probability threshold) for a road model
on *tuning* windows of the demo generator, never on the demo ortho (docs/roads.md, "Bundled
UAV model").

Tuning windows: 8 windows of 800 m (1600^2 px) of world seed 6000, outside the demo footprint,
every other one with a village of its own (:mod:`geofire.synth.uav_windows`; the training used
seeds 1-30 and selected the model on seed 5000). Score: mean APLS against the windows'
centrelines.

Choice (parsimony): among the settings within ``TOLERANCE`` of the best mean APLS, the one that
invents the least road (smallest ``gap_m + join_m``), then the highest threshold, then the best
APLS. The plain best mean was tried first on the stage-1 model: long bridges at a low threshold
(0.3, gap 90 m, join 30 m) joined false positives in the demo's village, so a setting on the flat
top of the landscape that bridges less is preferred.

    python benchmarks/tune_road_graph.py --model bundled-uav
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from typing import Any

import numpy as np

TUNE_SEED, TUNE_SIZE, TUNE_N = 6000, 800.0, 8
#: held-out test windows (``--test``): scored once, with the chosen setting, after the choice
TEST_SEED = 7000
TOLERANCE = 0.01
THRESHOLDS = (0.3, 0.4, 0.5)
GAP_M = (15.0, 30.0, 60.0)
GAP_ANGLE_DEG = (30.0, 45.0)
JOIN_M = (15.0, 30.0, 45.0)
MIN_COMPONENT_M = (20.0, 40.0, 60.0)
# earlier searches on the stage-1 model: spur_m 12 was always worse than 6 (by 0.02-0.1), gap
# 90 m and angle 60 deg no better than 60 m / 45 deg, join 0 always worse than 15-30 m


def tuning_windows(world_seed: int = TUNE_SEED, layout_seed: int = 2) -> list[tuple[int, float, float]]:
    from geofire.synth.uav_windows import landmarks, sample_windows

    return sample_windows(TUNE_N, [world_seed], TUNE_SIZE, seed=layout_seed, near=landmarks())


def probabilities(model: str, tta: bool = False, windows: list[tuple[int, float, float]] | None = None
                  ) -> list[tuple[np.ndarray, Any, Any]]:
    """(road probability, grid, truth graph) of every tuning window."""
    from geofire.roads.checkpoints import load_predictor
    from geofire.roads.infer import image_stretch, predict_array
    from geofire.synth.uav_windows import render_window, window_truth

    pred = load_predictor(model, device="cpu", threads=2, tta=tta)
    bands = [0, 1, 2, 3] if pred.model.in_channels == 4 else [0, 1, 2]
    out = []
    for i, (seed, u0, v0) in enumerate(windows or tuning_windows()):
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
    ap.add_argument("--tta", action="store_true", help="8-fold test-time augmentation")
    ap.add_argument("--test", action="store_true", help=f"then score the chosen setting on 8 held-out windows "
                    f"of world seed {TEST_SEED}")
    args = ap.parse_args()
    t0 = time.time()
    wins = probabilities(args.model, tta=args.tta)
    rows = []
    for thr, gap, ang, join, mc in itertools.product(THRESHOLDS, GAP_M, GAP_ANGLE_DEG, JOIN_M, MIN_COMPONENT_M):
        prm = GraphParams(gap_m=gap, gap_angle_deg=ang, join_m=join, min_component_m=mc)
        rows.append({"threshold": thr, "gap_m": gap, "gap_angle_deg": ang, "join_m": join, "min_component_m": mc,
                     "apls": round(score(wins, thr, prm), 4)})
        print(json.dumps(rows[-1]), flush=True)
    rows.sort(key=lambda r: -r["apls"])
    top = [r for r in rows if r["apls"] >= rows[0]["apls"] - TOLERANCE]
    chosen = min(top, key=lambda r: (r["gap_m"] + r["join_m"], -r["threshold"], -r["apls"]))
    dflt = GraphParams()
    default = next((r for r in rows if r["threshold"] == 0.5 and r["gap_m"] == dflt.gap_m
                    and r["gap_angle_deg"] == dflt.gap_angle_deg and r["join_m"] == dflt.join_m
                    and r["min_component_m"] == dflt.min_component_m), None)
    test = None
    if args.test:
        tw = probabilities(args.model, tta=args.tta, windows=tuning_windows(TEST_SEED, 3))
        test = {"chosen": round(score(tw, chosen["threshold"], GraphParams(
            **{k: chosen[k] for k in ("gap_m", "gap_angle_deg", "join_m", "min_component_m")})), 4),
            "defaults": round(score(tw, 0.5, dflt), 4)}
    print(json.dumps({"model": args.model, "tta": args.tta, "test": test, "chosen": chosen, "best": rows[0],
                      "defaults": default, "top5": rows[:5],
                      "minutes": round((time.time() - t0) / 60, 1)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
