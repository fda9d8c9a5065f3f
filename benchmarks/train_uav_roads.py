"""Train the bundled UAV road model ``geofire/roads/weights/dlinknet18_lite_rgbn_uav.pt`` and
score it on the demo ortho (docs/roads.md, "Bundled UAV model").

A 4-band (R, G, B, NIR) dlinknet18_lite, started from the bundled RGB model (v2; the NIR
filters initialised by :func:`geofire.roads.networks.expand_input_channels`) and trained with
:func:`geofire.roads.train.train` on demo-generator UAV windows only
(:mod:`geofire.synth.uav_windows`): 512 m x 512 m (1024^2 px at 0.5 m), world seeds 1-10,
**never the demo seed, never overlapping the demo's 1 km UAV footprint**, each with its own
random tracks, paved roads and village streets; every third window gets a village of its own.
Model selection on 4 windows of world seed
5000. The demo ortho (seed 20220824, the demo footprint and its road layout) is only scored at
the end.

Run (CPU, 2 cores)::

    nice -n 5 python benchmarks/train_uav_roads.py --out /tmp/roads_uav --minutes 40
    python benchmarks/train_uav_roads.py --evaluate /tmp/roads_uav/best.pt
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
DEMO_SEED = 20220824
WINDOW_M = 512.0
TRAIN_SEEDS = list(range(1, 11))
N_TRAIN, N_VAL, VAL_SEED = 48, 4, 5000
#: every VILLAGE_EVERY-th window gets a village of its own (only Village B and the school lie
#: outside the demo footprint)
VILLAGE_EVERY = 3


def windows(n_train: int = N_TRAIN, seeds: list[int] = TRAIN_SEEDS, layout_seed: int = 0
            ) -> tuple[list[tuple[int, float, float]], list[tuple[int, float, float]]]:
    from geofire.synth.uav_windows import landmarks, sample_windows

    near = landmarks()
    return (sample_windows(n_train, seeds, WINDOW_M, seed=layout_seed, near=near),
            sample_windows(N_VAL, [VAL_SEED], WINDOW_M, seed=1, near=near))


def train_uav(out_dir: str | Path, *, minutes: float | None, epochs: int = 60, steps_per_epoch: int = 50,
              seed: int = 11, threads: int = 2, lr: float = 5e-4, patience: int = 3, init: str | None = None,
              n_train: int = N_TRAIN, seeds: list[int] = TRAIN_SEEDS, layout_seed: int = 0) -> Any:
    from geofire.roads.checkpoints import bundled_weights_path
    from geofire.roads.train import train
    from geofire.synth.uav_windows import UAVWindows

    tr, va = windows(n_train, seeds, layout_seed)
    return train(
        [UAVWindows(tr, WINDOW_M, village_every=VILLAGE_EVERY)], out_dir, arch="dlinknet18_lite", in_channels=4,
        val_sources=[UAVWindows(va, WINDOW_M, village_every=2)], epochs=epochs, steps_per_epoch=steps_per_epoch,
        batch_size=8, crop=256, lr=lr, patience=patience, scale_range=(0.85, 1.2), seed=seed, threads=threads,
        time_limit_s=None if minutes is None else minutes * 60.0, init_weights=init or bundled_weights_path(),
    )


def evaluate(model: str, demo_dir: str | Path, *, threshold: float = 0.5, graph: dict[str, float] | None = None,
             tta: bool = False) -> dict[str, Any]:
    from geofire.roads.evaluate import evaluate_ortho
    from geofire.roads.skeleton import GraphParams
    from geofire.synth.demo import generate_demo

    d = generate_demo(Path(demo_dir), seed=DEMO_SEED)
    res = evaluate_ortho(d["uav_ortho"], d["uav_road_mask"], d["uav_road_lines"], model=model, tta=tta,
                         threshold=threshold, graph_params=GraphParams(**(graph or {})))
    return {"model": str(model), "threshold": threshold, "graph": graph or {}, "tta": tta, "demo": res}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "roads_uav"))
    ap.add_argument("--minutes", type=float, default=None, help="optional wall-clock training limit")
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--patience", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=11, help="training seed (crops, augmentation)")
    ap.add_argument("--init", default=None, help="checkpoint to start from (default: the bundled RGB model)")
    ap.add_argument("--n-train", type=int, default=N_TRAIN, help="number of training windows")
    ap.add_argument("--world-seeds", default="1-10", help="world seeds of the training windows, e.g. 1-30")
    ap.add_argument("--layout-seed", type=int, default=0, help="seed of the window placement")
    ap.add_argument("--evaluate", nargs="*", default=None, metavar="MODEL", help="only score these checkpoints")
    ap.add_argument("--threshold", type=float, default=0.5, help="with --evaluate: probability threshold")
    ap.add_argument("--graph", default="{}", help='with --evaluate: graph cleanup settings, e.g. \'{"join_m": 30}\'')
    ap.add_argument("--tta", action="store_true", help="with --evaluate: 8-fold test-time augmentation")
    ap.add_argument("--demo-dir", default=str(Path(tempfile.gettempdir()) / "geofire_demo"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.evaluate is not None:
        for m in args.evaluate or ["bundled-uav"]:
            print(json.dumps(evaluate(m, args.demo_dir, threshold=args.threshold, graph=json.loads(args.graph),
                                      tta=args.tta), default=float, indent=1), flush=True)
        return 0
    t = time.time()
    a, b = (int(x) for x in args.world_seeds.split("-"))
    r = train_uav(args.out, minutes=args.minutes, lr=args.lr, patience=args.patience, epochs=args.epochs,
                  seed=args.seed, init=args.init, n_train=args.n_train, seeds=list(range(a, b + 1)),
                  layout_seed=args.layout_seed)
    print(json.dumps({"best": str(r.best_path), "score": r.best_score, "minutes": (time.time() - t) / 60,
                      "history": r.history}, default=float, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
