"""Reproduce the bundled road model ``geofire/roads/weights/dlinknet18_lite_rgb.pt`` (v2) and
score it (docs/roads.md, "Bundled model").

v2 = the v1 weights (``geofire.roads.train.train_bundled``, seed 7) fine-tuned with
``geofire.roads.train.train`` on three sources:

* the v1 synthetic scenes (``SyntheticScenes(160, seed=1000)``),
* the training columns 0-909 of the SpaceNet Vegas tile (columns >= 910 stay held out),
* UAV orthos rendered by the demo generator (:mod:`geofire.synth.uav`) for world seeds 1-4
  (validation: seed 5), **never the demo seed 20220824 and never the demo footprint**: the
  demo's road layout is the same for every seed (``geofire.synth.world.build_roads``), so the
  training windows (640 m x 640 m) are placed elsewhere in the world (disjoint from the demo's
  1 km UAV footprint) and get extra random roads (3 m unpaved tracks, 5-7 m paved roads) through
  the forest, grass and burn scar, because all the world's tracks lie inside the demo footprint.

Model selection on the 12 synthetic validation scenes (seeds 900000-900011) + the seed-5 UAV
window; the demo ortho and the Vegas hold-out are only scored at the end.

Run (CPU, ~7 min on 2 cores; the shipped file is OUT/best.pt, epoch 9), starting from v1 as
it was committed before v2 replaced it::

    git show 1014a8d:geofire/roads/weights/dlinknet18_lite_rgb.pt > /tmp/dlinknet18_lite_rgb_v1.pt

    nice -n 5 python benchmarks/train_bundled_roads.py --out /tmp/roads_v2
    python benchmarks/train_bundled_roads.py --evaluate geofire/roads/weights/dlinknet18_lite_rgb.pt
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
VEGAS_IMG = ROOT / "tests" / "data" / "roads" / "vegas" / "RGB-PanSharpen_AOI_2_Vegas_img0.tif"
VEGAS_GT = ROOT / "tests" / "data" / "roads" / "vegas" / "AOI_2_Vegas_img0.geojson"
DEMO_SEED = 20220824

#: (world seed, window SW corner u0, v0 in local metres); 640 m windows, none overlaps the
#: demo UAV footprint (u 2520-3520, v 1960-2960).
TRAIN_WINDOWS = [(1, 640.0, 2880.0),    # Village B + valley road
                 (2, 1700.0, 1300.0),   # burn scar (tail), ignition
                 (3, 1860.0, 1960.0),   # burn scar (head), forest
                 (4, 2240.0, 480.0)]    # ridge road, forest
VAL_WINDOWS = [(5, 2600.0, 1200.0)]
WINDOW_M = 640.0


def uav_source(windows: list[tuple[int, float, float]]) -> Any:
    """Training source of demo-generator UAV windows as v2 saw them: RGB, no extra village streets."""
    from geofire.synth.uav_windows import UAVWindows

    return UAVWindows(windows, WINDOW_M, bands=(0, 1, 2), streets=False)


def train_v2(out_dir: str | Path, *, minutes: float | None = None, epochs: int = 9, steps_per_epoch: int = 40,
             seed: int = 8, threads: int = 2) -> Any:
    from geofire.roads.train import VEGAS_HOLDOUT_COL0, GeoTiffLines, SyntheticScenes, train

    vegas = GeoTiffLines(VEGAS_IMG, VEGAS_GT, bands=(1, 2, 3), region=(0, 10**9, 0, VEGAS_HOLDOUT_COL0))
    return train(
        [SyntheticScenes(160, size=320, seed=1000), vegas, uav_source(TRAIN_WINDOWS)], out_dir,
        arch="dlinknet18_lite", in_channels=3,
        val_sources=[SyntheticScenes(12, size=384, seed=900000), uav_source(VAL_WINDOWS)],
        epochs=epochs, steps_per_epoch=steps_per_epoch, batch_size=8, crop=256, lr=2e-4, patience=2,
        source_weights=[0.3, 0.3, 0.4], seed=seed, threads=threads,
        time_limit_s=None if minutes is None else minutes * 60.0,
        init_weights=init_weights_v1(),
    )


def init_weights_v1() -> Path:
    """The v1 weights to start from (``V1_WEIGHTS``; the bundled file is v2 now)."""
    if not V1_WEIGHTS.exists():
        raise SystemExit(f"{V1_WEIGHTS} missing: "
                         f"git show 1014a8d:geofire/roads/weights/dlinknet18_lite_rgb.pt > {V1_WEIGHTS}")
    return V1_WEIGHTS


V1_WEIGHTS = Path(tempfile.gettempdir()) / "dlinknet18_lite_rgb_v1.pt"


def evaluate(model: str, demo_dir: str | Path) -> dict[str, Any]:
    """Demo ortho (:func:`geofire.roads.evaluate.evaluate_ortho`: IoU, paved/unpaved recall, APLS
    through segment_ortho -> mask_to_graph), Vegas (evaluate_tile, hold-out columns >= 910),
    synthetic validation scenes (evaluate_scenes)."""
    from geofire.roads.checkpoints import load_predictor
    from geofire.roads.evaluate import evaluate_ortho, evaluate_scenes, evaluate_tile
    from geofire.roads.train import VEGAS_HOLDOUT_COL0
    from geofire.synth.demo import generate_demo

    d = generate_demo(Path(demo_dir), seed=DEMO_SEED)
    res: dict[str, Any] = {"model": str(model)}
    res["demo"] = evaluate_ortho(d["uav_ortho"], d["uav_road_mask"], d["uav_road_lines"], model=model)
    pred = load_predictor(model, device="cpu", threads=2)
    res["vegas"] = evaluate_tile(VEGAS_IMG, VEGAS_GT, pred, holdout_col0=VEGAS_HOLDOUT_COL0)
    res["synthetic"] = evaluate_scenes(pred)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "roads_v2"))
    ap.add_argument("--minutes", type=float, default=None, help="optional wall-clock training limit")
    ap.add_argument("--evaluate", nargs="*", default=None, metavar="MODEL", help="only score these checkpoints")
    ap.add_argument("--demo-dir", default=str(Path(tempfile.gettempdir()) / "geofire_demo"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.evaluate is not None:
        for m in args.evaluate or ["bundled"]:
            print(json.dumps(evaluate(m, args.demo_dir), default=float, indent=1), flush=True)
        return 0
    t = time.time()
    r = train_v2(args.out, minutes=args.minutes)
    print(json.dumps({"best": str(r.best_path), "score": r.best_score, "minutes": (time.time() - t) / 60,
                      "history": r.history}, default=float, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
