"""A scene's ingest and its fire products in one pass over the bands.

:func:`ingest_with_fire_products` hands every strip that :func:`geofire.sentinel2.ingest.ingest`
reads to the per-pixel products (indices, the active-fire masks and their vote, smoke, the
burned-area guards; written strip by strip into their rasters) while the next strip is
decoded, and keeps a decimated copy of the bands for the burned-area fit, so the stack is not
read back for them. After the pass the burned-area rule is fitted on that copy and applied to
the index raster already written; the COG conversions run in threads beside the products that
need the whole scene (:func:`geofire.fire.products.finish_products`). The outputs are those of
:func:`geofire.sentinel2.ingest.ingest` followed by
:func:`geofire.fire.products.compute_fire_products`, pixel for pixel.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from rasterio.windows import Window

from geofire.fire import burned
from geofire.fire.products import (
    FireOutputs,
    FireParams,
    _Accumulators,
    _check_params,
    _open_writers,
    _Plan,
    _plan_for,
    block_products,
    compute_fire_products,
    finish_products,
    fit_decimated,
    fit_step,
    quicklooks_of,
)
from geofire.grid import GeoGrid, open_raster
from geofire.sentinel2.ingest import GDAL_CACHE_MB, BlockWriter, _threads, ingest, iter_strips, stack_band_names
from geofire.sentinel2.readers import SceneSource
from geofire.sentinel2.stack import Scene

__all__ = ["ingest_with_fire_products"]

log = logging.getLogger(__name__)


def ingest_with_fire_products(source: SceneSource, grid: GeoGrid, stack_path: str | Path, masks_path: str | Path,
                              out_dir: str | Path, params: FireParams, *, bands: Sequence[str] | None = None,
                              resampling: str = "bilinear", progress: Callable[[str], None] | None = None,
                              extra_tags: dict[str, Any] | None = None,
                              quicklook_dir: Path | None = None) -> tuple[Scene, FireOutputs]:
    """Ingest ``source`` onto ``grid`` and compute every fire product of it in the same pass.

    Strips of ``params.block`` rows; the per-pixel products of a strip are computed in a worker
    thread while the next strip is read. A rule the pass cannot apply strip by strip (a
    burned-area index that is not among the written index rasters) falls back to the ingest
    followed by :func:`geofire.fire.products.compute_fire_products`; the outputs are the same.

    Parameters
    ----------
    source : SceneSource
        The opened scene (:func:`geofire.sentinel2.readers.open_source`).
    grid : GeoGrid
        Processing grid the bands are resampled onto.
    stack_path, masks_path : Path
        The stack and mask files to write (as :func:`geofire.sentinel2.ingest.ingest`).
    out_dir : Path
        Folder of the product rasters (as :func:`geofire.fire.products.compute_fire_products`).
    params : FireParams
        The fire products' parameters; ``params.block`` is also the ingest's strip height.
    bands : sequence of str, optional
        Bands to ingest (default: all present).
    resampling : str
        GDAL resampling name of the bands (default bilinear).
    progress : callable, optional
        Called with a message per strip.
    extra_tags : dict, optional
        Added to the stack's tags.
    quicklook_dir : Path, optional
        Folder of the quicklook PNGs (written when ``params.quicklooks`` is set).

    Returns
    -------
    tuple of (Scene, FireOutputs)
        The ingested scene without pixels, and the fire products.

    Raises
    ------
    ConfigError
        An unknown algorithm or a primary algorithm that cannot be chosen.
    MissingBandsError
        If a requested band is not in ``source``.
    InputDataError
        If the scene has no valid pixel on ``grid``.
    """
    import rasterio

    _check_params(params)
    names = stack_band_names(source, bands)
    tags = {**source.info.tags(), **(extra_tags or {})}
    plan = _plan_for(grid, set(names), {k: str(v) for k, v in tags.items()}, params, None)
    stack_path, masks_path, out_dir = Path(stack_path), Path(masks_path), Path(out_dir)
    kw: dict[str, Any] = {"bands": bands, "block": params.block, "resampling": resampling, "progress": progress,
                          "extra_tags": extra_tags}
    if not _one_pass_applies(plan, params):
        scene = ingest(source, grid, stack_path, masks_path, **kw)
        return scene, compute_fire_products(stack_path, masks_path, out_dir, params, quicklook_dir=quicklook_dir,
                                            progress=progress)
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
        acc = _Accumulators.allocate(plan)
        writers, rasters = _open_writers(plan, params, out_dir)
        strips = _FireStrips(plan, params, acc, writers, names)
        try:
            scene = ingest(source, grid, stack_path, masks_path, consumer=strips, **kw)
            for w in writers.values():
                w.finish_staging()
            if plan.method is not None:
                plan.burn_fit, plan.burn_fit_post = fit_decimated(strips.decimated(), strips.dec_masks, None, plan,
                                                                  params)
            del strips  # the decimated copy: not needed by the whole-scene products
            with ThreadPoolExecutor(max_workers=max(1, min(len(writers), _threads()))) as pool:
                out = _finish(plan, params, acc, writers, rasters, pool, out_dir, stack_path, quicklook_dir)
        except BaseException:
            for w in writers.values():
                w.abort()
            raise
    return scene, out


def _one_pass_applies(plan: _Plan, params: FireParams) -> bool:
    """The pass applies the burned-area rule after the fit to an index raster it wrote, so the
    rule's index must be one of them (the post-fire indices of :func:`burned.fit`); strips
    must hold the active-fire tests' halo twice (the ingest's own test, which would raise)."""
    if plan.grid.height > params.block and params.block < 2 * plan.halo:
        return False
    if plan.method is None:
        return True
    if plan.method in burned.CHANGE_METHODS:
        return False
    needed = {"nbr2", "nbr"} if plan.method == "adaptive" else {plan.method}
    return (needed & burned.post_fire_indices(plan.present, params.nir_band)) <= set(plan.idx_names)


def _finish(plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter],
            rasters: dict[str, Path], pool: ThreadPoolExecutor, out_dir: Path, stack_path: Path,
            quicklook_dir: Path | None) -> FireOutputs:
    """The burned-area rule on its index raster, then the whole-scene products while the
    per-pixel rasters become COGs in ``pool`` (the index raster once the rule has read it)."""
    index = (plan.burn_fit.index or plan.method) if plan.burn_fit is not None else None
    futures: list[Future[Path]] = [pool.submit(w.close) for k, w in writers.items() if k != index]
    if index is not None:
        _classify_deferred(plan, params, acc, writers[index].staging)
        futures.append(pool.submit(writers[index].close))
    out = finish_products(out_dir, plan, params, acc, rasters, stack_path, None)
    for f in futures:
        f.result()
    out.quicklooks = quicklooks_of(plan, params, rasters, stack_path, quicklook_dir)  # they read active_fire.tif
    return out


def _classify_deferred(plan: _Plan, params: FireParams, acc: _Accumulators, index_path: Path) -> None:
    """The fitted burned-area rule over the written index raster, strip by strip: until now
    ``acc.burn_raw`` held the hidden pixels and ``acc.burn_idx_valid`` the unburnable ones."""
    assert plan.burn_fit is not None and acc.burn_raw is not None and acc.burn_idx_valid is not None
    with open_raster(index_path) as ds:
        for win in iter_strips(plan.grid, params.block):
            sl = win.toslices()
            idx = ds.read(1, window=win)
            raw, valid, conf = burned.apply_fit(idx, acc.burn_raw[sl], acc.burn_idx_valid[sl], fit=plan.burn_fit,
                                                threshold=params.burned_threshold)
            acc.store_burned(sl, raw, valid, conf)


class _FireStrips:
    """The :class:`geofire.sentinel2.ingest.StripConsumer` of the fire products: each core in
    blocks of ``params.block`` columns through :func:`block_products`, and every
    :func:`fit_step`-th row and column of it kept for the burned-area fit."""

    def __init__(self, plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter],
                 names: list[str]) -> None:
        self.plan, self.params, self.acc, self.writers = plan, params, acc, writers
        self.halo = plan.halo
        self.step = fit_step(plan.grid) if plan.method is not None else 0
        h, w = plan.grid.shape
        shape = (-(-h // self.step), -(-w // self.step)) if self.step else (0, 0)
        self.names = names  # the stack's bands, the keys of every strip's bands
        self.dec = np.empty((len(names), *shape), dtype="float32")
        self.dec_masks = np.empty(shape, dtype="uint8")

    def __call__(self, bands: dict[str, np.ndarray], masks: np.ndarray, padded: Window, core: Window) -> None:
        p0, c0, c1 = int(padded.row_off), int(core.row_off), int(core.row_off + core.height)
        p1, width, halo, block = p0 + int(padded.height), self.plan.grid.width, self.halo, self.params.block
        masks_c = masks[c0 - p0:c1 - p0]
        if self.step:
            self._keep_decimated(bands, masks_c, c0 - p0, c0, c1)
        for k0 in range(0, width, block):
            k1 = min(width, k0 + block)
            q0, q1 = max(0, k0 - halo), min(width, k1 + halo)
            bands_p = {n: a[:, q0:q1] for n, a in bands.items()}
            block_products(self.plan, self.params, self.acc, self.writers, bands_p, masks_c[:, k0:k1], None,
                           Window(k0, c0, k1 - k0, c1 - c0), Window(q0, p0, q1 - q0, p1 - p0), defer_burned=True)

    def _keep_decimated(self, bands: dict[str, np.ndarray], masks_c: np.ndarray, off: int, c0: int, c1: int) -> None:
        """Rows 0, step, 2 step, ... of the grid that fall in the core [c0, c1), every step-th column."""
        step = self.step
        first = -(-c0 // step) * step
        if first >= c1:
            return
        rows = slice(first - c0 + off, c1 - c0 + off, step)
        d0 = first // step
        n = len(range(first, c1, step))
        for k, a in enumerate(bands.values()):
            self.dec[k, d0:d0 + n] = a[rows, ::step]
        self.dec_masks[d0:d0 + n] = masks_c[first - c0::step, ::step]

    def decimated(self) -> dict[str, np.ndarray]:
        """The kept copy, band name -> array (what a strided read of the stack gives)."""
        return {n: self.dec[k] for k, n in enumerate(self.names)}
