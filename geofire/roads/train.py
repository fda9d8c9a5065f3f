"""Train a road segmenter (D-LinkNet34, LinkNet34 or the CPU-lite D-LinkNet).

Data sources (mixed at random, each sample a ``crop`` x ``crop`` patch):

* DeepGlobe-format folders: ``*_sat.jpg`` + ``*_mask.png`` (mask > 127 = road), as in the
  DeepGlobe 2018 road challenge (Demir et al. 2018);
* GeoTIFF imagery + road centreline vectors, rasterised with a buffer (``half_width_m``, or a
  per-line width from a ``lanes``/``lane_number`` column: max(2 m, 1.75 m x lanes) each side; 2 m
  is the SpaceNet road-mask buffer), optionally restricted to a pixel ``region`` so that part of
  the image stays held out;
* synthetic scenes (:mod:`geofire.roads.synthetic_tiles`).

Recipe of the DeepGlobe reference (``train.py``/``framework.py``): loss BCE + (1 - Dice);
Adam (lr 2e-4); per epoch, if the monitored score did not improve for ``patience`` epochs,
reload the best weights and divide the learning rate by 5; stop when lr < ``min_lr`` or after
``epochs``. Augmentations: random flips and quarter turns (D4), colour jitter (per-band gain and
offset), random rescale. Everything is seeded; ``last.pt`` (model, optimiser, RNG states,
schedule) is written every epoch so ``resume=True`` continues exactly; ``best.pt`` keeps the
best validation IoU (or lowest training loss without validation data).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from geofire.errors import ConfigError, InputDataError

__all__ = [
    "DeepGlobeFolder",
    "GeoTiffLines",
    "SyntheticScenes",
    "train",
    "add_train_arguments",
    "main_train",
    "dice_bce_loss",
    "rasterise_lines",
    "save_checkpoint",
    "train_bundled",
    "VEGAS_HOLDOUT_COL0",
]

log = logging.getLogger(__name__)


# ---- sources ------------------------------------------------------------------------------


@dataclass
class _Item:
    image: np.ndarray  # (C, H, W) float32 0..255
    mask: np.ndarray  # (H, W) uint8 0/1
    valid: np.ndarray | None = None  # (H, W) bool: pixels that may be sampled (None = all)


class DeepGlobeFolder:
    """DeepGlobe road-challenge folder: ``<id>_sat.jpg`` with ``<id>_mask.png``."""

    def __init__(self, folder: str | os.PathLike[str], *, limit: int | None = None):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputDataError(f"{self.folder}: not a folder of DeepGlobe *_sat.jpg / *_mask.png pairs")
        sats = sorted(self.folder.glob("*_sat.jpg"))
        pairs = [(s, s.with_name(s.name.replace("_sat.jpg", "_mask.png"))) for s in sats]
        pairs = [p for p in pairs if p[1].exists()]
        if not pairs:
            raise InputDataError(f"{self.folder}: no *_sat.jpg with a matching *_mask.png")
        self.pairs = pairs[:limit] if limit else pairs

    def items(self) -> list[_Item]:
        import cv2

        out = []
        for s, m in self.pairs:
            img = cv2.imread(str(s), cv2.IMREAD_COLOR)
            msk = cv2.imread(str(m), cv2.IMREAD_GRAYSCALE)
            if img is None or msk is None:
                raise InputDataError(f"cannot read {s} or {m}")
            out.append(_Item(np.transpose(img[:, :, ::-1], (2, 0, 1)).astype(np.float32),
                             (msk > 127).astype(np.uint8)))
        return out


def rasterise_lines(lines: Any, grid: Any, *, half_width_m: float | None = None) -> np.ndarray:
    """Road mask (uint8 0/1) on ``grid`` from centrelines (GeoDataFrame, any CRS): each line
    buffered by ``half_width_m``, or by max(2, 1.75 x lanes) m when a ``lanes`` /
    ``lane_number`` column exists and no width is given."""
    from rasterio.features import rasterize

    g = lines.to_crs(grid.crs)
    if half_width_m is None:
        col = next((c for c in ("lanes", "lane_number") if c in g.columns), None)
        if col is not None:
            lanes = np.array([_num(v, 1.0) for v in g[col]])
            hw = np.maximum(2.0, 1.75 * lanes)
        else:
            hw = np.full(len(g), 2.0)
    else:
        hw = np.full(len(g), float(half_width_m))
    geoms = [geom.buffer(float(h), cap_style="flat")
             for geom, h in zip(g.geometry, hw, strict=True) if geom is not None]
    if not geoms:
        return np.zeros(grid.shape, np.uint8)
    return rasterize([(x, 1) for x in geoms], out_shape=grid.shape, transform=grid.transform, dtype="uint8")


def _num(v: Any, default: float) -> float:
    try:
        f = float(v)
        return f if math.isfinite(f) and f > 0 else default
    except (TypeError, ValueError):
        return default


class GeoTiffLines:
    """A GeoTIFF (any CRS) with road centrelines; ``region`` = (row0, row1, col0, col1) pixel
    box to sample from (the rest is held out); ``bands`` 1-based."""

    def __init__(self, image: str | os.PathLike[str], lines: str | os.PathLike[str], *,
                 bands: Sequence[int] = (1, 2, 3), half_width_m: float | None = None,
                 region: tuple[int, int, int, int] | None = None):
        self.image, self.lines = Path(image), Path(lines)
        self.bands, self.half_width_m, self.region = list(bands), half_width_m, region

    def load(self) -> tuple[np.ndarray, np.ndarray, Any]:
        """(image (C,H,W) 0..255, mask, grid) of the whole file."""
        import geopandas as gpd

        from geofire.grid import GeoGrid, open_raster
        from geofire.roads.infer import band_stretch, normalise_to_uint8_range

        with open_raster(self.image) as ds:
            grid = GeoGrid.from_dataset(ds)
            img = ds.read(self.bands).astype(np.float32)
            dt = ds.dtypes[self.bands[0] - 1]
        if dt != "uint8":  # bring to 0..255 (train() may stretch again, per image)
            img = normalise_to_uint8_range(img, band_stretch(img))
        try:
            lines = gpd.read_file(self.lines)
        except Exception as exc:
            raise InputDataError(f"{self.lines}: cannot read road centrelines ({exc})") from exc
        if grid.crs.is_geographic:
            # buffer in metres: rasterise in the local UTM zone, then back
            from geofire.aoi import utm_crs_for

            b = grid.bounds
            utm = utm_crs_for(0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]))
            lines = lines.to_crs(utm)
            if self.half_width_m is None:
                col = next((c for c in ("lanes", "lane_number") if c in lines.columns), None)
                hw = (np.maximum(2.0, 1.75 * np.array([_num(v, 1.0) for v in lines[col]]))
                      if col else np.full(len(lines), 2.0))
            else:
                hw = np.full(len(lines), float(self.half_width_m))
            polys = gpd.GeoSeries([g.buffer(float(h), cap_style="flat")
                                   for g, h in zip(lines.geometry, hw, strict=True)],
                                  crs=utm).to_crs(grid.crs)
            from rasterio.features import rasterize

            mask = rasterize([(p, 1) for p in polys], out_shape=grid.shape, transform=grid.transform, dtype="uint8")
        else:
            mask = rasterise_lines(lines, grid, half_width_m=self.half_width_m)
        return img, mask, grid

    def items(self) -> list[_Item]:
        img, mask, _ = self.load()
        if self.region is not None:  # only the region is sampled; the rest stays held out
            r0, r1, c0, c1 = self.region
            img, mask = img[:, r0:r1, c0:c1], mask[r0:r1, c0:c1]
        return [_Item(img, mask)]


class SyntheticScenes:
    """``n`` synthetic scenes (:func:`geofire.roads.synthetic_tiles.make_scene`), seeds ``seed..seed+n-1``,
    resolutions drawn from ``res_m``; ``bands`` picks from R, G, B, NIR (0-based)."""

    def __init__(self, n: int = 64, *, size: int = 320, seed: int = 1000,
                 res_m: tuple[float, float] = (0.3, 1.0), bands: Sequence[int] = (0, 1, 2)):
        self.n, self.size, self.seed, self.res_m, self.bands = n, size, seed, res_m, list(bands)

    def items(self) -> list[_Item]:
        from geofire.roads.synthetic_tiles import make_scene

        out = []
        rng = np.random.default_rng(self.seed)
        for i in range(self.n):
            sc = make_scene(self.size, seed=self.seed + i, res_m=float(rng.uniform(*self.res_m)))
            out.append(_Item(sc.image[self.bands], sc.mask))
        return out


# ---- sampling + augmentation -----------------------------------------------------------------


def _sample(items: list[_Item], weights: np.ndarray, crop: int, rng: np.random.Generator,
            scale_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    it = items[int(rng.choice(len(items), p=weights))]
    C, H, W = it.image.shape
    s = float(rng.uniform(*scale_range))
    src = int(round(crop / s))
    src = min(src, H, W)
    r0 = int(rng.integers(0, H - src + 1))
    c0 = int(rng.integers(0, W - src + 1))
    img = it.image[:, r0:r0 + src, c0:c0 + src]
    msk = it.mask[r0:r0 + src, c0:c0 + src]
    if src != crop:
        img = np.stack([cv2.resize(b, (crop, crop), interpolation=cv2.INTER_LINEAR) for b in img])
        msk = cv2.resize(msk, (crop, crop), interpolation=cv2.INTER_NEAREST)
    k = int(rng.integers(8))
    img = np.rot90(img, k % 4, axes=(1, 2))
    msk = np.rot90(msk, k % 4)
    if k >= 4:
        img, msk = img[:, :, ::-1], msk[:, ::-1]
    # colour jitter: per-band gain, global offset, contrast around the mean
    gain = rng.uniform(0.8, 1.2, size=(img.shape[0], 1, 1)).astype(np.float32)
    off = np.float32(rng.uniform(-25, 25))
    con = np.float32(rng.uniform(0.7, 1.3))
    m = img.mean()
    img = np.clip((img * gain - m) * con + m + off, 0, 255)
    return np.ascontiguousarray(img, dtype=np.float32), np.ascontiguousarray(msk, dtype=np.float32)


def dice_bce_loss(logits: Any, target: Any, smooth: float = 1.0) -> Any:
    """BCE-with-logits + (1 - soft Dice) over the batch (the reference ``dice_bce_loss``)."""
    import torch

    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits)
    inter = (p * target).sum()
    dice = (2.0 * inter + smooth) / (p.sum() + target.sum() + smooth)
    return bce + (1.0 - dice)


# ---- checkpoints -----------------------------------------------------------------------------


def save_checkpoint(path: str | os.PathLike[str], model: Any, *, extra: dict[str, Any] | None = None,
                    half: bool = False) -> Path:
    """Write a geofire checkpoint (atomically): architecture + state dict (+ ``extra``)."""
    import torch

    from geofire.grid import atomic_output

    sd = {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}
    payload = {"format": "geofire-roads-1", **model.config(), "state_dict": sd}
    if extra:
        payload.update(extra)
    dst = Path(path)
    with atomic_output(dst) as tmp:
        torch.save(payload, tmp)
    return dst


@dataclass
class TrainResult:
    best_path: Path
    last_path: Path
    history: list[dict[str, float]] = field(default_factory=list)
    best_score: float = float("nan")


def _val_iou(model: Any, val: list[_Item], tile: int) -> float:
    from geofire.roads.infer import TorchPredictor, predict_array
    from geofire.roads.metrics import iou

    pred = TorchPredictor(model, device=next(model.parameters()).device.type, batch_size=4)
    inter = union = 0
    for it in val:
        p = predict_array(it.image, pred, tile=min(tile, _ceil32(max(it.image.shape[1:]))), overlap=32) >= 0.5
        t = it.mask > 0
        inter += int((p & t).sum())
        union += int((p | t).sum())
    model.train()
    del iou
    return inter / union if union else 1.0


def _ceil32(n: int) -> int:
    return max(32, int(math.ceil(n / 32)) * 32)


def _training_items(sources: Sequence[Any], source_weights: Sequence[float] | None, in_channels: int,
                    stretch: bool) -> tuple[list[_Item], np.ndarray]:
    """Items of all ``sources`` (checked against ``in_channels``, stretched if ``stretch``) and
    their sampling weights (each source's weight shared among its items, normalised to sum 1)."""
    from geofire.roads.infer import image_stretch

    items: list[_Item] = []
    w_items: list[float] = []
    sw = list(source_weights) if source_weights is not None else [1.0] * len(sources)
    if len(sw) != len(sources):
        raise ConfigError(f"source_weights has {len(sw)} entries for {len(sources)} sources")
    for src, w in zip(sources, sw, strict=True):
        its = src.items()
        for it in its:
            if it.image.shape[0] != in_channels:
                raise InputDataError(f"{src}: images have {it.image.shape[0]} bands, the model takes {in_channels}")
            if min(it.image.shape[1:]) < 32:
                raise InputDataError(f"{src}: an image is smaller than 32 px")
        if stretch:
            for it in its:
                it.image = image_stretch(it.image)
        items += its
        w_items += [w / len(its)] * len(its)
    weights = np.asarray(w_items, dtype=np.float64)
    weights /= weights.sum()
    return items, weights


def _validation_items(val_sources: Sequence[Any], stretch: bool) -> list[_Item]:
    """Items of all ``val_sources``, stretched if ``stretch``."""
    from geofire.roads.infer import image_stretch

    val = [it for s in val_sources for it in s.items()]
    if stretch:
        for it in val:
            it.image = image_stretch(it.image)
    return val


def _resume_state(last_p: Path, model: Any, opt: Any, rng: np.random.Generator, device: str) -> dict[str, Any]:
    """Load model, optimiser and random states from the checkpoint ``last_p``; returns its train state."""
    import torch

    ck = torch.load(last_p, map_location=device, weights_only=True)  # data only, never code
    model.load_state_dict(ck["state_dict"])
    opt.load_state_dict(ck["optimizer"])
    state: dict[str, Any] = ck["train_state"]
    rng.bit_generator.state = ck["numpy_rng"]
    torch.set_rng_state(ck["torch_rng"])
    log.info("resumed from %s at epoch %d", last_p, state["epoch"])
    return state


def _train_epoch(model: Any, opt: Any, items: list[_Item], weights: np.ndarray, rng: np.random.Generator, *,
                 steps: int, batch_size: int, crop: int, scale_range: tuple[float, float], device: str) -> float:
    """Run ``steps`` optimiser steps on random crops; returns the mean training loss."""
    import torch

    tl = 0.0
    for _ in range(steps):
        xs, ys = zip(*(_sample(items, weights, crop, rng, scale_range) for _ in range(batch_size)), strict=True)
        x = torch.from_numpy(np.stack(xs)).to(device) / 255.0 * 3.2 - 1.6
        y = torch.from_numpy(np.stack(ys))[:, None].to(device)
        opt.zero_grad(set_to_none=True)
        loss = dice_bce_loss(model(x), y)
        loss.backward()
        opt.step()
        tl += float(loss.detach())
    return tl / steps


def _update_schedule(model: Any, opt: Any, state: dict[str, Any], rec: dict[str, float], score: float,
                     best_p: Path, patience: int, device: str) -> None:
    """Save ``best_p`` on an improvement of ``score``; after more than ``patience`` epochs without
    one, reload the best weights and divide the learning rate by 5 (updates ``state`` in place)."""
    import torch

    ep = rec["epoch"]
    if score > state["best"] + 1e-6:
        state["best"] = score
        state["no_improve"] = 0
        save_checkpoint(best_p, model, extra={"epoch": ep, "score": score, "history": state["history"] + [rec]})
    else:
        state["no_improve"] += 1
    if state["no_improve"] > patience:
        # reference schedule: reload the best weights, lr / 5
        ck = torch.load(best_p, map_location=device, weights_only=True)
        model.load_state_dict(ck["state_dict"])
        state["lr"] /= 5.0
        for g in opt.param_groups:
            g["lr"] = state["lr"]
        state["no_improve"] = 0
        log.info("epoch %d: no improvement for %d epochs; reloaded best, lr -> %.2e", ep, patience + 1, state["lr"])


def _save_last(last_p: Path, model: Any, opt: Any, state: dict[str, Any], rng: np.random.Generator) -> None:
    """Write the resumable checkpoint (weights, optimiser, train state, random states) to ``last_p``."""
    import torch

    from geofire.grid import atomic_output

    with atomic_output(last_p) as tmp:
        torch.save({"state_dict": model.state_dict(), "optimizer": opt.state_dict(), "train_state": state,
                    "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                    "format": "geofire-roads-1", **model.config()}, tmp)


def _should_stop(state: dict[str, Any], ep: int, min_lr: float, t0: float, c0: float, time_limit_s: float | None,
                 cpu_time_limit_s: float | None) -> bool:
    """Whether training stops after epoch ``ep``: the learning rate below ``min_lr`` or a wall-clock /
    CPU time limit (s) passed since ``t0`` / ``c0``."""
    if state["lr"] < min_lr:
        log.info("lr below %.1e: stopping", min_lr)
        return True
    if time_limit_s is not None and time.time() - t0 > time_limit_s:
        log.info("time limit reached after epoch %d", ep)
        return True
    if cpu_time_limit_s is not None and time.process_time() - c0 > cpu_time_limit_s:
        log.info("CPU time limit reached after epoch %d", ep)
        return True
    return False


def train(
    sources: Sequence[Any],
    out_dir: str | os.PathLike[str],
    *,
    arch: str = "dlinknet34",
    in_channels: int = 3,
    val_sources: Sequence[Any] = (),
    epochs: int = 50,
    steps_per_epoch: int = 100,
    batch_size: int = 8,
    crop: int = 256,
    lr: float = 2e-4,
    patience: int = 3,
    min_lr: float = 5e-7,
    source_weights: Sequence[float] | None = None,
    scale_range: tuple[float, float] = (0.75, 1.35),
    seed: int = 0,
    threads: int | None = None,
    device: str = "cpu",
    resume: bool = False,
    init_weights: str | os.PathLike[str] | None = None,
    time_limit_s: float | None = None,
    cpu_time_limit_s: float | None = None,
    stretch: bool = True,
    progress: Callable[[dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train and return the checkpoint paths and per-epoch history.

    ``sources`` / ``val_sources``: objects with ``items()`` (:class:`DeepGlobeFolder`,
    :class:`GeoTiffLines`, :class:`SyntheticScenes`). ``init_weights``: a checkpoint (geofire or
    the official DeepGlobe ``.th``) to start from. ``time_limit_s`` stops after the epoch that
    crosses it (the schedule state is saved, so ``resume`` continues); ``cpu_time_limit_s`` the
    same on the process CPU time (fair on a shared machine). ``stretch``: normalise
    every image with :func:`geofire.roads.infer.image_stretch` (1-99 % percentile stretch, RGB
    jointly), the same as inference with ``stretch="auto"``.
    """
    import torch

    from geofire.roads.networks import build_model, load_state_dict_compat

    if not sources:
        raise ConfigError("train needs at least one data source")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if threads:
        torch.set_num_threads(int(threads))
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    items, weights = _training_items(sources, source_weights, in_channels, stretch)
    val = _validation_items(val_sources, stretch)

    model = build_model(arch, in_channels).to(device)
    if init_weights:
        from geofire.roads.checkpoints import read_checkpoint

        load_state_dict_compat(model, read_checkpoint(init_weights)["state_dict"])
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    last_p, best_p = out / "last.pt", out / "best.pt"
    state: dict[str, Any] = {"epoch": 0, "lr": lr, "best": -math.inf, "no_improve": 0, "history": []}
    if resume and last_p.exists():
        state = _resume_state(last_p, model, opt, rng, device)
    t0 = time.time()
    c0 = time.process_time()
    model.train()
    while state["epoch"] < epochs:
        ep = state["epoch"] + 1
        te = time.time()
        tl = _train_epoch(model, opt, items, weights, rng, steps=steps_per_epoch, batch_size=batch_size,
                          crop=crop, scale_range=scale_range, device=device)
        rec: dict[str, float] = {"epoch": ep, "train_loss": tl, "lr": state["lr"], "seconds": time.time() - te}
        if val:
            model.eval()
            rec["val_iou"] = _val_iou(model, val, 512)
            score = rec["val_iou"]
        else:
            score = -tl
        _update_schedule(model, opt, state, rec, score, best_p, patience, device)
        state["epoch"] = ep
        state["history"].append(rec)
        log.info("epoch %d: %s", ep, json.dumps(rec))
        if progress:
            progress(rec)
        _save_last(last_p, model, opt, state, rng)
        if _should_stop(state, ep, min_lr, t0, c0, time_limit_s, cpu_time_limit_s):
            break
    return TrainResult(best_p, last_p, state["history"], state["best"])


# ---- CLI glue (`geofire roads train`, registered in geofire/roads/cli.py, calls these) --------


def add_train_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``geofire roads train``."""
    parser.add_argument("--out", required=True, help="output folder for best.pt / last.pt")
    parser.add_argument("--deepglobe", action="append", default=[], metavar="DIR",
                        help="DeepGlobe folder (*_sat.jpg + *_mask.png); repeatable")
    parser.add_argument("--image", action="append", default=[], metavar="TIF",
                        help="GeoTIFF image; pair with --lines (repeatable, same order)")
    parser.add_argument("--lines", action="append", default=[], metavar="VECTOR",
                        help="road centrelines for the matching --image")
    parser.add_argument("--half-width-m", type=float, default=None,
                        help="road half-width for rasterising lines (default: from lanes, >= 2 m)")
    parser.add_argument("--bands", default="1,2,3", help="1-based image bands in model order (default 1,2,3)")
    parser.add_argument("--synthetic", type=int, default=0, metavar="N", help="add N synthetic scenes")
    parser.add_argument("--val-deepglobe", default=None, metavar="DIR", help="validation DeepGlobe folder")
    parser.add_argument("--val-synthetic", type=int, default=0, metavar="N", help="N synthetic validation scenes")
    parser.add_argument("--arch", default="dlinknet34", help="dlinknet34 | linknet34 | dlinknet18_lite")
    parser.add_argument("--init", default=None, help="start from this checkpoint (e.g. the official log01_dink34.th)")
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--steps-per-epoch", type=int, default=100)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--crop", type=int, default=256)
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--device", default="auto", help="cpu | cuda | auto")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--no-stretch", action="store_true",
                        help="feed images as is (0..255) instead of the 1-99 %% percentile stretch "
                        "(e.g. to fine-tune the official DeepGlobe weights; then infer with stretch: none)")
    return parser


def main_train(args: argparse.Namespace) -> int:
    """Run training from parsed ``add_train_arguments`` arguments; returns an exit code."""
    if len(args.image) != len(args.lines):
        raise ConfigError(f"--image given {len(args.image)} times but --lines {len(args.lines)} times; pair them")
    try:
        bands = [int(b) for b in str(args.bands).split(",")]
    except ValueError as exc:
        raise ConfigError(f"--bands {args.bands!r}: give 1-based band numbers like 1,2,3") from exc
    sources: list[Any] = [DeepGlobeFolder(d) for d in args.deepglobe]
    sources += [GeoTiffLines(i, ln, bands=bands, half_width_m=args.half_width_m)
                for i, ln in zip(args.image, args.lines, strict=True)]
    if args.synthetic:
        sources.append(SyntheticScenes(args.synthetic, bands=[b - 1 for b in bands] if max(bands) <= 4 else [0, 1, 2]))
    if not sources:
        raise ConfigError("no training data: give --deepglobe DIR, --image TIF --lines VECTOR, or --synthetic N")
    val: list[Any] = []
    if args.val_deepglobe:
        val.append(DeepGlobeFolder(args.val_deepglobe))
    if args.val_synthetic:
        val.append(SyntheticScenes(args.val_synthetic, seed=900000,
                                   bands=[b - 1 for b in bands] if max(bands) <= 4 else [0, 1, 2]))
    device = args.device
    if device == "auto":
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    res = train(sources, args.out, arch=args.arch, in_channels=len(bands), val_sources=val,
                epochs=args.epochs, steps_per_epoch=args.steps_per_epoch, batch_size=args.batch_size,
                crop=args.crop, lr=args.lr, seed=args.seed, threads=args.threads, device=device,
                resume=args.resume, init_weights=args.init, stretch=not args.no_stretch)
    log.info("best checkpoint %s (score %.4f)", res.best_path, res.best_score)
    return 0


# ---- the recipe of the bundled weights -------------------------------------------------------

#: SpaceNet 3 Vegas tile (``tests/data/roads/vegas/``, from CosmiQ/apls): the columns from
#: ``VEGAS_HOLDOUT_COL0`` on (the right 30 %) are never trained on; they are the held-out real
#: test pixels reported in docs/roads.md.
VEGAS_HOLDOUT_COL0 = 910


def train_bundled(out_dir: str | os.PathLike[str], vegas_image: str | os.PathLike[str],
                  vegas_lines: str | os.PathLike[str], *, epochs: int = 20, steps_per_epoch: int = 60,
                  time_limit_s: float | None = 1080.0, cpu_time_limit_s: float | None = None,
                  seed: int = 7, threads: int = 2, resume: bool = False) -> TrainResult:
    """Reproduce the bundled ``dlinknet18_lite_rgb.pt``: the CPU-lite D-LinkNet on 160
    synthetic scenes + the training part of the Vegas tile (cols < ``VEGAS_HOLDOUT_COL0``),
    model selection on 12 synthetic validation scenes only (the Vegas hold-out is not used to
    pick anything)."""
    vegas = GeoTiffLines(vegas_image, vegas_lines, bands=(1, 2, 3), region=(0, 10**9, 0, VEGAS_HOLDOUT_COL0))
    return train(
        [SyntheticScenes(160, size=320, seed=1000), vegas], out_dir,
        arch="dlinknet18_lite", in_channels=3,
        val_sources=[SyntheticScenes(12, size=384, seed=900000)],
        epochs=epochs, steps_per_epoch=steps_per_epoch, batch_size=8, crop=256, lr=5e-4,
        patience=2, source_weights=[0.6, 0.4], seed=seed, threads=threads, time_limit_s=time_limit_s,
        cpu_time_limit_s=cpu_time_limit_s, resume=resume,
    )
