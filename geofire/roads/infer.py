"""Tiled, windowed road-probability inference over GeoTIFF orthomosaics.

The ortho is read strip by strip (``tile`` rows at a time, windowed reads), cut into tiles of
``tile`` x ``tile`` pixels overlapping by ``overlap`` pixels, predicted in batches (optionally
with 8-fold flip/rotate test-time augmentation, the dihedral group D4, averaging the sigmoid
outputs as the DeepGlobe reference ``test.py`` does), and blended with a separable weight that
ramps linearly from ~0 at a tile edge to 1 at ``overlap`` pixels inside it (so neighbouring tiles
cross-fade and no seam is visible). Only a rolling buffer of ``tile`` rows is kept, so memory is
O(tile x width), independent of the ortho's height: a 20000 x 20000 ortho never sits in memory.

The same engine runs any per-tile predictor ``f(tile: (C, h, w) float32) -> (h, w)`` in [0, 1]:
a torch model (:class:`TorchPredictor`) or the classical extractor.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
from collections.abc import Callable, Generator, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from geofire.errors import ConfigError, InputDataError

__all__ = [
    "blend_weights",
    "predict_array",
    "predict_raster",
    "TorchPredictor",
    "normalise_to_uint8_range",
    "band_stretch",
    "image_stretch",
]

log = logging.getLogger(__name__)

#: GDAL block cache while an ortho is predicted, MB. GDAL's default (5 % of RAM) keeps the
#: written probability and mask blocks, so memory would grow with the ortho up to that share.
GDAL_CACHE_MB = 256

Predictor = Callable[[np.ndarray], np.ndarray]


def blend_weights(tile: int, overlap: int) -> np.ndarray:
    """(tile, tile) blending weight: separable linear ramp over ``overlap`` pixels at each
    edge, ``(i + 0.5) / overlap`` there, 1 in the interior (never exactly 0, so image corners
    covered by a single tile still get a weight)."""
    if overlap <= 0:
        return np.ones((tile, tile), dtype=np.float32)
    r = np.ones(tile, dtype=np.float32)
    ramp = (np.arange(overlap, dtype=np.float32) + 0.5) / overlap
    n = min(overlap, tile // 2)
    r[:n] = ramp[:n]
    r[tile - n:] = ramp[:n][::-1]
    return np.outer(r, r)


def _starts(length: int, tile: int, stride: int) -> list[int]:
    if length <= tile:
        return [0]
    s = list(range(0, length - tile, stride))
    s.append(length - tile)
    return sorted(set(s))


# ---- input scaling ---------------------------------------------------------------------------


def band_stretch(sample: np.ndarray, nodata_mask: np.ndarray | None = None,
                 percentiles: tuple[float, float] = (1.0, 99.0), *,
                 joint_rgb: bool = True) -> list[tuple[float, float]]:
    """Per-band (low, high) percentiles of a sample (C, h, w) of the image, for a linear stretch
    to 0..255. With ``joint_rgb`` the first three bands (R, G, B) share one (low, high) taken
    over all three, so colours keep their ratios (grey stays grey); other bands (NIR) get their
    own."""
    def pct(v: np.ndarray) -> tuple[float, float]:
        v = v[np.isfinite(v)]
        if v.size == 0:
            return (0.0, 255.0)
        lo, hi = np.percentile(v, percentiles)
        return (float(lo), float(hi) if hi > lo else float(lo) + 1.0)

    keep = ~nodata_mask if nodata_mask is not None else np.ones(sample.shape[1:], bool)
    out = [pct(b[keep]) for b in sample]
    if joint_rgb and sample.shape[0] >= 3:
        j = pct(sample[:3][:, keep].ravel())
        out[:3] = [j, j, j]
    return out


def image_stretch(image: np.ndarray) -> np.ndarray:
    """Stretch a whole in-memory (C, H, W) image to 0..255 with :func:`band_stretch` (the
    normalisation used in training and, with ``stretch="auto"``, in inference)."""
    return normalise_to_uint8_range(image, band_stretch(image))


def normalise_to_uint8_range(tile: np.ndarray, stretch: Sequence[tuple[float, float]] | None) -> np.ndarray:
    """Bring a raw tile to the 0..255 range the networks are trained on."""
    t = tile.astype(np.float32, copy=False)
    if stretch is None:
        return t
    out = np.empty_like(t)
    for i, (lo, hi) in enumerate(stretch):
        out[i] = np.clip((t[i] - lo) / (hi - lo) * 255.0, 0.0, 255.0)
    return out


# ---- torch predictor -------------------------------------------------------------------------


def _d4(x: Any, k: int) -> Any:
    """Element k (0..7) of the dihedral group on the last two axes: k % 4 quarter turns, then
    a horizontal flip when k >= 4."""
    import torch

    y = torch.rot90(x, k % 4, dims=(-2, -1))
    return torch.flip(y, dims=(-1,)) if k >= 4 else y


def _d4_inv(y: Any, k: int) -> Any:
    import torch

    if k >= 4:
        y = torch.flip(y, dims=(-1,))
    return torch.rot90(y, -(k % 4), dims=(-2, -1))


@dataclass
class TorchPredictor:
    """Wraps a segmentation network: input tiles in 0..255 -> road probability.

    Input normalisation is the DeepGlobe reference's ``x / 255 * 3.2 - 1.6``.
    """

    model: Any
    device: str = "cpu"
    tta: bool = False
    batch_size: int = 4

    def __post_init__(self) -> None:
        self.model.eval()
        self.model.to(self.device)

    def predict_batch(self, tiles: np.ndarray) -> np.ndarray:
        """(N, C, h, w) in 0..255 -> (N, h, w) probabilities. h, w are padded to multiples
        of 32 internally (reflect)."""
        import torch

        n, c, h, w = tiles.shape
        ph, pw = (-h) % 32, (-w) % 32
        x = torch.from_numpy(np.ascontiguousarray(tiles, dtype=np.float32)) / 255.0 * 3.2 - 1.6
        if ph or pw:
            mode = "reflect" if (ph < h and pw < w) else "replicate"
            x = torch.nn.functional.pad(x, (0, pw, 0, ph), mode=mode)
        out = np.empty((n, h, w), dtype=np.float32)
        ks = range(8) if self.tta else range(1)
        with torch.inference_mode():
            for i0 in range(0, n, self.batch_size):
                xb = x[i0:i0 + self.batch_size].to(self.device)
                acc: Any = None
                for k in ks:
                    p = torch.sigmoid(_d4_inv(self.model(_d4(xb, k)), k))
                    acc = p if acc is None else acc + p
                acc = acc / len(ks)
                out[i0:i0 + len(xb)] = acc[:, 0, :h, :w].float().cpu().numpy()
        return out

    def __call__(self, tile: np.ndarray) -> np.ndarray:
        return self.predict_batch(tile[np.newaxis])[0]


# ---- engine ----------------------------------------------------------------------------------


def _predict_tiles(predictor: Any, tiles: list[np.ndarray]) -> list[np.ndarray]:
    if hasattr(predictor, "predict_batch") and tiles:
        return list(predictor.predict_batch(np.stack(tiles)))
    return [np.asarray(predictor(t), dtype=np.float32) for t in tiles]


def _pad_tile(a: np.ndarray, tile: int) -> np.ndarray:
    c, h, w = a.shape
    if h == tile and w == tile:
        return a
    if tile - h < h and tile - w < w:
        return np.pad(a, ((0, 0), (0, tile - h), (0, tile - w)), mode="reflect")
    return np.pad(a, ((0, 0), (0, tile - h), (0, tile - w)), mode="edge")


def predict_array(
    image: np.ndarray,
    predictor: Any,
    *,
    tile: int = 512,
    overlap: int = 64,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """Blend-tiled prediction of an in-memory image (C, H, W) -> (H, W) float32."""
    c, H, W = image.shape
    reader = lambda r0, r1, c0, c1: image[:, r0:r1, c0:c1]  # noqa: E731
    out = np.zeros((H, W), dtype=np.float32)

    def sink(r0: int, rows: np.ndarray) -> None:
        out[r0:r0 + len(rows)] = rows

    _run(reader, (H, W), predictor, sink, tile=tile, overlap=overlap, progress=progress)
    return out


def _tiling(shape: tuple[int, int], tile: int, overlap: int) -> tuple[list[int], list[int], np.ndarray]:
    """(strip start rows, tile start columns, blend weight) of an image of ``shape``."""
    if tile < 32 or tile % 32:
        raise ConfigError(f"tile must be a multiple of 32 and >= 32, got {tile}")
    if not (0 <= overlap < tile // 2 + 1):
        raise ConfigError(f"overlap must be between 0 and tile/2 ({tile // 2}), got {overlap}")
    stride = tile - overlap
    return _starts(shape[0], tile, stride), _starts(shape[1], tile, stride), blend_weights(tile, overlap)


def _predict_strip(predictor: Any, strip: np.ndarray, cols0: Sequence[int], tile: int) -> list[np.ndarray]:
    """Predictions of the tiles of one strip (C, h, W), cropped to the image. The whole strip
    is one call (batches of ``batch_size`` in column order), wherever it runs: a batch's
    makeup changes a network's output in the last bits."""
    W = strip.shape[2]
    tiles = [_pad_tile(strip[:, :, c0:min(c0 + tile, W)], tile) for c0 in cols0]
    preds = _predict_tiles(predictor, tiles)
    h = strip.shape[1]
    return [np.ascontiguousarray(p[:h, :min(c0 + tile, W) - c0]) for c0, p in zip(cols0, preds, strict=True)]


def _blend(strips: Iterable[list[np.ndarray]], shape: tuple[int, int], rows0: Sequence[int], cols0: Sequence[int],
           wgt: np.ndarray, sink: Callable[[int, np.ndarray], None],
           progress: Callable[[float], None] | None) -> None:
    """Blend the strips' tile predictions (one list per start row of ``rows0``, in order) into
    a rolling buffer of one strip's height and hand every finished row band to ``sink``."""
    H, W = shape
    tile = wgt.shape[0]
    acc = np.zeros((tile, W), dtype=np.float32)
    wsum = np.zeros((tile, W), dtype=np.float32)
    buf_r0 = 0  # image row of acc[0]
    done = 0
    total = len(rows0) * len(cols0)
    for si, (r0, preds) in enumerate(zip(rows0, strips, strict=True)):
        # shift the rolling buffer so that it starts at r0; rows above are final
        if r0 > buf_r0:
            shift = r0 - buf_r0
            final = min(shift, H - buf_r0)
            sink(buf_r0, acc[:final] / np.maximum(wsum[:final], 1e-12))
            acc = np.concatenate([acc[shift:], np.zeros((shift, W), np.float32)])
            wsum = np.concatenate([wsum[shift:], np.zeros((shift, W), np.float32)])
            buf_r0 = r0
        for c0, p in zip(cols0, preds, strict=True):
            h, w = p.shape
            acc[:h, c0:c0 + w] += p * wgt[:h, :w]
            wsum[:h, c0:c0 + w] += wgt[:h, :w]
        done += len(cols0)
        if progress:
            progress(done / total)
        log.debug("strip %d/%d done", si + 1, len(rows0))
    n = H - buf_r0
    sink(buf_r0, acc[:n] / np.maximum(wsum[:n], 1e-12))


def _run(reader: Callable[[int, int, int, int], np.ndarray], shape: tuple[int, int], predictor: Any,
         sink: Callable[[int, np.ndarray], None], *, tile: int, overlap: int,
         progress: Callable[[float], None] | None) -> None:
    H, W = shape
    rows0, cols0, wgt = _tiling(shape, tile, overlap)
    strips = (_predict_strip(predictor, reader(r0, min(r0 + tile, H), 0, W), cols0, tile) for r0 in rows0)
    _blend(strips, shape, rows0, cols0, wgt, sink, progress)


# ---- fan-out: strips as Dask tasks -----------------------------------------------------------

#: Predictors built in this (worker) process, by their pickled factory: one model load per worker.
_WORKER_PREDICTORS: dict[bytes, Any] = {}


def _worker_predictor(factory: Callable[[], Any]) -> Any:
    import pickle
    import sys

    key = pickle.dumps(factory)
    pred = _WORKER_PREDICTORS.get(key)
    if pred is None:
        pred = factory()
        _WORKER_PREDICTORS.clear()  # one model per worker: a new factory replaces the old one
        _WORKER_PREDICTORS[key] = pred
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        # one core per worker: N workers x a thread pool over every core would oversubscribe
        torch.set_num_threads(1)
    return pred


def _read_window(ds: Any, bands: Sequence[int], stretch: Sequence[tuple[float, float]] | None,
                 r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    from rasterio.windows import Window

    a = ds.read(list(bands), window=Window(c0, r0, c1 - c0, r1 - r0)).astype(np.float32)
    return normalise_to_uint8_range(a, stretch)


def _strip_task(job: dict[str, Any]) -> list[np.ndarray]:
    """One strip, on a worker: read its window from the file, predict its tiles."""
    from geofire.grid import open_raster

    pred = _worker_predictor(job["factory"])
    with open_raster(job["src"]) as ds:
        strip = _read_window(ds, job["bands"], job["stretch"], job["r0"], job["r1"], 0, ds.width)
    return _predict_strip(pred, strip, job["cols0"], job["tile"])


def predict_raster(
    src: str | os.PathLike[str],
    predictor: Any,
    probability_path: str | os.PathLike[str],
    *,
    mask_path: str | os.PathLike[str] | None = None,
    threshold: float = 0.5,
    bands: Sequence[int] | None = None,
    stretch: Sequence[tuple[float, float]] | str | None = "auto",
    tile: int = 512,
    overlap: int = 64,
    progress: Callable[[float], None] | None = None,
    fan_out: Any = None,
    predictor_factory: Callable[[], Any] | None = None,
) -> tuple[Path, Path | None]:
    """Predict a road-probability GeoTIFF (COG, float32, NaN where the ortho has no data) on
    the ortho's own grid, and optionally a uint8 mask (1 road, 0 not, 255 no data) at
    ``threshold``.

    ``bands``: 1-based band indexes fed to the predictor in order (default: the first
    ``in_channels`` bands for a torch predictor, all bands otherwise). ``stretch``: ``"auto"``
    (linear stretch between the 1st and 99th percentile of a decimated read, R/G/B jointly: the
    normalisation the bundled model was trained with, which makes dark reflectance-scaled and
    bright display-ready orthos look alike), ``None`` (as is: data already 0..255) or explicit
    per-band (low, high).

    ``fan_out``: where the strips (one row of tiles each) are predicted. ``None``: as Dask
    tasks when a cluster is active (inside a Dask task, or a Dask client in this process; see
    :mod:`geofire.parallel`) and ``predictor_factory`` is given, else here; a
    ``distributed.Client``: on that cluster; ``False``: here. On the cluster every worker
    reads its strip's window from ``src`` itself (the path must be visible to the workers)
    and builds its predictor once with ``predictor_factory`` (a picklable callable without
    arguments, e.g. a :func:`functools.partial` of
    :func:`geofire.roads.checkpoints.load_predictor`), with one torch thread; this process
    blends the strips in order and writes the rasters window by window, so the bytes written
    are those of a serial run with one torch thread (a network's output changes in the last
    bits with the thread count), and memory stays bounded as in a serial run.

    Memory: a rolling buffer of ``tile`` rows (O(tile x width)) and GDAL's block cache,
    bounded to :data:`GDAL_CACHE_MB` during the call; it does not grow with the ortho's height.
    """
    import rasterio
    from rasterio.windows import Window

    from geofire.grid import GeoGrid, atomic_output, cog_copy, open_raster
    from geofire.parallel import cluster_active, iter_tasks

    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"threshold must be in (0, 1), got {threshold}")
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB), open_raster(src) as ds:
        grid = GeoGrid.from_dataset(ds)
        if bands is None:
            n_in = getattr(getattr(predictor, "model", None), "in_channels", None)
            bands = list(range(1, (n_in or ds.count) + 1))
        bands = [int(b) for b in bands]
        bad = [b for b in bands if not 1 <= b <= ds.count]
        if bad:
            raise InputDataError(f"{src}: band(s) {bad} requested but the ortho has {ds.count} band(s)")
        dtype = ds.dtypes[bands[0] - 1]
        if stretch == "auto":
            # percentiles from a decimated read (overviews when present): never the whole ortho
            f = max(1, int(math.ceil(max(ds.width, ds.height) / 2048)))
            shp = (max(1, ds.height // f), max(1, ds.width // f))
            sample = ds.read(bands, out_shape=(len(bands), *shp)).astype("float32")
            msk = ds.read_masks(bands[0], out_shape=shp) == 0
            stretch = band_stretch(sample, msk)
            log.info("%s: %s data stretched to 0..255 with (low, high) %s", Path(src).name, dtype, stretch)
        elif isinstance(stretch, str):
            raise ConfigError(f"stretch must be 'auto', None or per-band (low, high) pairs, got {stretch!r}")

        if fan_out not in (None, False) and predictor_factory is None:
            raise ConfigError("fan_out needs predictor_factory: the workers build their own predictor")
        distribute = predictor_factory is not None and cluster_active(fan_out)
        rows0, cols0, wgt = _tiling(grid.shape, tile, overlap)
        if distribute:
            jobs = ({"factory": predictor_factory, "src": os.fspath(Path(src).resolve()), "bands": bands,
                     "stretch": stretch, "r0": r0, "r1": min(r0 + tile, grid.height), "cols0": cols0,
                     "tile": tile} for r0 in rows0)
            strips: Generator[list[np.ndarray], None, None] = iter_tasks(_strip_task, jobs, client=fan_out,
                                                           name="geofire-roads-strip")
            log.info("%s: %d strips of %d tiles on the Dask cluster", Path(src).name, len(rows0), len(cols0))
        else:
            strips = (_predict_strip(predictor, _read_window(ds, bands, stretch, r0, min(r0 + tile, grid.height),
                                                             0, grid.width), cols0, tile) for r0 in rows0)

        def valid(r0: int, n: int) -> np.ndarray:
            return ds.read_masks(bands[0], window=Window(0, r0, ds.width, n)) > 0

        prob_dst = Path(probability_path)
        with tempfile.TemporaryDirectory(dir=prob_dst.parent if prob_dst.parent.exists() else None) as td:
            prof = grid.profile(dtype="float32", nodata=float("nan"))
            prof.update(tiled=True, blockxsize=256, blockysize=256, compress="deflate", predictor=3,
                        BIGTIFF="IF_SAFER")
            mprof = grid.profile(dtype="uint8", nodata=255)
            mprof.update(tiled=True, blockxsize=256, blockysize=256, compress="deflate", BIGTIFF="IF_SAFER")
            if grid.width < 256 or grid.height < 256:
                for p in (prof, mprof):
                    p.update(tiled=False)
                    p.pop("blockxsize")
                    p.pop("blockysize")
            sp, sm = Path(td) / "prob.tif", Path(td) / "mask.tif"
            mctx: Any = rasterio.open(sm, "w", **mprof) if mask_path else contextlib.nullcontext()
            with rasterio.open(sp, "w", **prof) as pds, mctx as mds:
                def sink(r0: int, rows: np.ndarray) -> None:
                    v = valid(r0, len(rows))
                    pr = np.where(v, rows, np.nan).astype(np.float32)
                    pds.write(pr, 1, window=Window(0, r0, grid.width, len(rows)))
                    if mask_path:
                        m = np.where(v, (rows >= threshold).astype(np.uint8), 255).astype(np.uint8)
                        mds.write(m, 1, window=Window(0, r0, grid.width, len(rows)))

                with contextlib.closing(strips) as parts:  # closing cancels what a failure left pending
                    _blend(parts, grid.shape, rows0, cols0, wgt, sink, progress)
                pds.update_tags(THRESHOLD=str(threshold), SOURCE=str(src))
            with atomic_output(prob_dst) as tmp:
                cog_copy(sp, tmp, is_float=True)
            mpath = None
            if mask_path:
                mpath = Path(mask_path)
                with atomic_output(mpath) as tmp:
                    cog_copy(sm, tmp, is_float=False, overview_resampling="nearest")
    return prob_dst, mpath
