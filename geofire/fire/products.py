"""All fire products of one scene, computed block by block from the ``s2_stack`` file.

Pixel-wise products (indices, the active-fire algorithms with a halo for their contextual
tests, smoke, the burned-area index) are computed per block and written straight into
their rasters; the few steps that need the whole scene work on compact uint8/bool masks:
minimum-mapping-unit cleaning of the burned area, fire-source clustering, polygons and the
smoke plume. Peak memory is therefore a few bytes per pixel plus one block of bands.

The same per-pixel steps also run on the strips of an ingest, without the stack being read
back (:mod:`geofire.fire.onepass`): :func:`block_products` is one block's share, and
:func:`finish_products` the whole-scene part both paths end with.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from rasterio.windows import Window

from geofire.errors import ConfigError, MissingBandsError
from geofire.fire import active, burned, indices, smoke, views
from geofire.fire.clusters import FireCluster, fire_clusters
from geofire.fire.polygons import iso_utc, mask_to_polygons
from geofire.grid import GeoGrid, atomic_output, open_raster, read_strided
from geofire.jsonio import write_json
from geofire.sentinel2.bands import canonical_band
from geofire.sentinel2.ingest import BlockWriter
from geofire.sentinel2.metadata import parse_time
from geofire.sentinel2.stack import MASK_CLOUD, MASK_NODATA, MASK_SHADOW, iter_blocks

__all__ = ["FireParams", "FireOutputs", "compute_fire_products", "write_vectors"]

log = logging.getLogger(__name__)


@dataclass
class FireParams:
    """Plain parameters of the fire products (the workflow's ``satellite`` section maps onto it).

    Parameters
    ----------
    active_fire_enabled : bool
        Run the active-fire detection at all (False: only burned area, indices and smoke).
    algorithms : list of str
        Active-fire algorithms to run (:data:`geofire.fire.active.ALGORITHMS`); those whose
        bands the stack lacks are skipped with a warning. When none can run the active fire
        is skipped (said in :attr:`FireOutputs.skipped`) and the other products still run.
    primary : str
        ``vote`` (a pixel is fire where at least ``min_votes`` algorithms agree) or one of
        ``algorithms``: the mask behind ``active_fire``.
    min_votes : int
        Votes a pixel needs with ``primary="vote"`` (lowered to the number of algorithms that run).
    biome : str
        Biome of the Hu et al. (2021) coefficients.
    nir_band : str
        NIR band of NBR and the active-fire tests (``B8A`` or ``B08``).
    saturation : float
        Reflectance at and above which a band counts as saturated (unitless surface
        reflectance; DN 65535 is about 6.45).
    burned_method : str
        ``auto``, ``dnbr``, ``nbr2`` or ``nbr`` (:mod:`geofire.fire.burned`).
    burned_threshold : float or None
        Index threshold of the burned area; None: the method's literature default.
    mmu_m2 : float
        Minimum mapping unit of the burned area (m²): smaller patches and holes are removed.
    smoke_enabled : bool
        Compute the smoke mask and the plume direction.
    plume_attach_m : float
        Smoke within this distance of the fire source (m) belongs to its plume.
    cluster_gap_px : int
        Fire pixels up to this many pixels apart form one cluster.
    min_polygon_area_m2 : float
        Smallest polygon kept in the active-fire and burned-area layers (m²).
    block : int
        Block size of the block-by-block processing (pixels per side).
    quicklooks : bool
        Write the four quicklook views.
    synthetic : bool
        The inputs are synthetic (recorded in the summary, stamped on the quicklooks).
    """

    active_fire_enabled: bool = True
    algorithms: list[str] = field(default_factory=lambda: ["sentinel_hub", "hu2021", "liu2021", "murphy2016"])
    primary: str = "vote"
    min_votes: int = 2
    biome: str = "temperate_conifer_forest"
    nir_band: str = "B8A"
    saturation: float = active.SATURATION_REFLECTANCE
    burned_method: str = "auto"
    burned_threshold: float | None = None
    mmu_m2: float = 10000.0
    smoke_enabled: bool = True
    plume_attach_m: float = 1000.0
    cluster_gap_px: int = 1
    min_polygon_area_m2: float = 0.0
    block: int = 1024
    quicklooks: bool = True
    synthetic: bool = False


@dataclass
class FireOutputs:
    """What :func:`compute_fire_products` made.

    Parameters
    ----------
    rasters : dict of str to Path
        Logical raster name (file stem) -> COG path.
    vectors : dict of str to GeoDataFrame
        Layer name -> features in the stack's CRS.
    summary : dict
        The scene summary (``fire_summary.json``).
    quicklooks : dict of str to Path
        View name -> PNG path.
    clusters : list of FireCluster
        Fire clusters, strongest first.
    skipped : dict of str to str
        Products that could not be made (``active_fire``, ``smoke``, ``burned_area``) -> why, in
        words; the caller says these to the user.
    """

    rasters: dict[str, Path]
    vectors: dict[str, Any]  # layer name -> GeoDataFrame
    summary: dict[str, Any]
    quicklooks: dict[str, Path]
    clusters: list[FireCluster]
    skipped: dict[str, str] = field(default_factory=dict)


def _band_indices(ds: Any) -> dict[str, int]:
    """Band name -> 1-based band index of an open stack (descriptions naming no band are ignored)."""
    out = {}
    for i, d in enumerate(ds.descriptions, start=1):
        name = canonical_band(d or "")
        if name:
            out[name] = i
    return out


def _read_window(ds: Any, window: Window) -> dict[str, np.ndarray]:
    # all bands in one read: the stack is pixel-interleaved, so one read decompresses each tile once
    names = _band_indices(ds)
    arr = ds.read(list(names.values()), window=window)
    return {name: arr[k].astype("float32", copy=False) for k, name in enumerate(names)}


def _read_decimated(path: Path, step: int) -> dict[str, np.ndarray]:
    """Every ``step``-th pixel of each band of a stack, by name."""
    with open_raster(path) as ds:
        names = _band_indices(ds)
        arr = read_strided(ds, step, list(names.values()))
    return {name: arr[k].astype("float32", copy=False) for k, name in enumerate(names)}


def _crop(a: np.ndarray, core: Window, padded: Window) -> np.ndarray:
    r0 = int(core.row_off - padded.row_off)
    c0 = int(core.col_off - padded.col_off)
    return a[r0:r0 + int(core.height), c0:c0 + int(core.width)]


def compute_fire_products(
    stack_path: Path,
    masks_path: Path | None,
    out_dir: Path,
    params: FireParams,
    *,
    pre_stack_path: Path | None = None,
    quicklook_dir: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> FireOutputs:
    """Compute every fire product of one scene, block by block.

    GDAL's block cache is bounded (:data:`geofire.sentinel2.ingest.GDAL_CACHE_MB`) so memory
    does not grow with the grid.

    Parameters
    ----------
    stack_path : Path
        The ``s2_stack`` GeoTIFF: reflectance bands named by their band descriptions, tag
        ``SENSING_TIME`` (ISO 8601, UTC) when known.
    masks_path : Path or None
        The ``s2_masks`` GeoTIFF (mask codes of :mod:`geofire.sentinel2.stack`), or None; a path
        that does not exist counts as None.
    out_dir : Path
        Folder of the rasters: one COG per product, ``<name>.tif`` (logical name = stem).
    params : FireParams
        Algorithms, thresholds, minimum mapping unit (m²), block size (pixels), ...
    pre_stack_path : Path or None, optional
        A pre-fire stack on the same grid: dNBR, RdNBR and their classes, and the dNBR burned
        area where ``params.burned_method`` chooses it.
    quicklook_dir : Path or None, optional
        Folder of the quicklook PNGs (written when ``params.quicklooks`` is set).
    progress : callable or None, optional
        Called with one message per block when the scene has more than one block.

    Returns
    -------
    FireOutputs
        The rasters (logical name -> path), the vector layers (GeoDataFrames in the stack's
        CRS), the summary dict, the quicklooks (view name -> path) and the fire clusters
        (strongest first).

    Raises
    ------
    ConfigError
        An unknown algorithm, a primary algorithm that is neither ``vote`` nor one of
        ``params.algorithms``, or a pre-fire stack on another grid.
    """
    import rasterio

    from geofire.sentinel2.ingest import GDAL_CACHE_MB

    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
        return _compute(stack_path, masks_path, out_dir, params, pre_stack_path, quicklook_dir, progress)


@dataclass
class _Plan:
    """What runs on this stack, decided once from its band list (and the pre-fire stack's)."""

    grid: GeoGrid
    observed_at: str | None
    t_obs: datetime | None
    present: set[str]
    runnable: list[str]
    skipped: dict[str, str]
    min_votes: int
    halo: int
    pre_ds: Any
    method: str | None
    index_fns: dict[str, tuple[tuple[str, ...], Callable[..., np.ndarray]]]
    idx_names: list[str]
    nir_pre: str
    do_dnbr: bool  # the change indices (dNBR, RdNBR, RBR, severity) can be made
    do_dnbr2: bool  # ... and dNBR2 (B11 + B12 in both scenes)
    smoke_ok: bool
    #: product -> why it is not made (said to the user)
    skipped_products: dict[str, str] = field(default_factory=dict)
    #: the burned-area rule fitted on a decimated read of the whole scene
    burn_fit: burned.BurnFit | None = None
    #: with a change method: the single-image rule for pixels no pre-fire pass saw (None: none can run)
    burn_fit_post: burned.BurnFit | None = None
    #: the pre-fire stack's tags (its composite's dates)
    pre_tags: dict[str, str] = field(default_factory=dict)


@dataclass
class _Accumulators:
    """Whole-scene masks and statistics filled block by block (compact uint8/bool arrays)."""

    fire_count: np.ndarray
    primary_mask: np.ndarray
    smoke_mask: np.ndarray | None
    burn_raw: np.ndarray | None
    burn_idx_valid: np.ndarray | None
    burn_conf: np.ndarray | None  # uint8: confidence x 254
    severity: np.ndarray | None  # uint8 USGS dNBR class (255 none), written once the burned area is final
    alg_pixels: dict[str, int]
    b12_sample: list[np.ndarray] = field(default_factory=list)
    fire_b12: dict[tuple[int, int], float] = field(default_factory=dict)
    burn_thr: float | None = None
    single_image_px: int = 0  # change method: pixels the single-image rule decided (no pre-fire view)

    @classmethod
    def allocate(cls, plan: _Plan) -> _Accumulators:
        shape = plan.grid.shape
        return cls(fire_count=np.zeros(shape, dtype="uint8"), primary_mask=np.zeros(shape, dtype=bool),
                   smoke_mask=np.zeros(shape, dtype=bool) if plan.smoke_ok else None,
                   burn_raw=np.zeros(shape, dtype=bool) if plan.method else None,
                   burn_idx_valid=np.zeros(shape, dtype=bool) if plan.method else None,
                   burn_conf=np.zeros(shape, dtype="uint8") if plan.method else None,
                   severity=np.full(shape, 255, dtype="uint8") if plan.do_dnbr else None,
                   alg_pixels=dict.fromkeys(plan.runnable, 0))

    def store_burned(self, sl: tuple[slice, ...], raw: np.ndarray, valid: np.ndarray, conf: np.ndarray) -> None:
        """The burned-area rule's candidates, observed pixels and confidence (0-1, kept as
        uint8 x 254) of the block ``sl``."""
        assert self.burn_raw is not None and self.burn_idx_valid is not None and self.burn_conf is not None
        self.burn_raw[sl], self.burn_idx_valid[sl] = raw, valid
        self.burn_conf[sl] = np.round(conf * 254).astype("uint8")

    def release_fire_masks(self) -> None:
        """Free the fire count and smoke masks once the fire vectors are made (the primary mask
        stays: it seeds the burned area)."""
        self.smoke_mask = None
        self.fire_count = np.zeros((0, 0), dtype="uint8")


def _check_params(params: FireParams) -> None:
    """Validate the algorithm names and the primary algorithm before any file is opened."""
    for a in params.algorithms:
        active.required_bands(a, params.nir_band)  # validates the names
    if params.primary != "vote" and params.primary not in params.algorithms:
        raise ConfigError(f"active_fire.primary {params.primary!r} must be 'vote' or one of {params.algorithms}")


def _runnable_algorithms(params: FireParams, present: set[str]
                         ) -> tuple[list[str], dict[str, str], int, str | None]:
    """The active-fire algorithms the bands allow, why the others are skipped, the votes
    needed (lowered to the number that can run) and, when none can run, why the active fire
    as a whole is skipped."""
    if not params.active_fire_enabled:
        return [], {}, 0, "switched off (satellite.active_fire.enabled: false)"
    runnable = [a for a in params.algorithms if set(active.required_bands(a, params.nir_band)) <= present]
    skipped = {a: str(MissingBandsError(active.required_bands(a, params.nir_band), sorted(present), a))
               for a in params.algorithms if a not in runnable}
    for a, why in skipped.items():
        log.warning("active fire: %s skipped: %s", a, why)
    if not runnable:
        needed = sorted({b for a in params.algorithms for b in active.required_bands(a, params.nir_band)})
        what = f"any of the active-fire algorithms {', '.join(params.algorithms)}"
        return [], skipped, 0, str(MissingBandsError(needed, sorted(present), what))
    if params.primary != "vote" and params.primary not in runnable:
        # another detector than the one asked for is not substituted: the active fire is skipped
        why = str(MissingBandsError(active.required_bands(params.primary, params.nir_band), sorted(present),
                                    f"the primary active-fire algorithm {params.primary}"))
        return [], skipped, 0, why + " (or set active_fire.primary: vote to use the algorithms that can run)"
    min_votes = params.min_votes
    if params.primary == "vote" and min_votes > len(runnable):
        log.warning("active fire: vote needs %d votes but only %d algorithms can run (%s); using %d",
                    min_votes, len(runnable), ", ".join(runnable), len(runnable))
        min_votes = len(runnable)
    return runnable, skipped, min_votes, None


def _burned_method(params: FireParams, present: set[str], pre_ds: Any, pre_present: set[str], grid: GeoGrid,
                   pre_stack_path: Path | None) -> tuple[str | None, str | None]:
    """The burned-area method the bands allow, or (None, why it is skipped)."""
    try:
        method = burned.choose_method(present, pre_present if pre_ds else None, params.burned_method,
                                      params.nir_band)
    except MissingBandsError as exc:
        return None, str(exc)
    if method == "dnbr" and pre_ds is not None:
        if GeoGrid.from_dataset(pre_ds).shape != grid.shape:
            raise ConfigError(f"{pre_stack_path}: the pre-fire stack is not on the post-fire grid")
    return method, None


def _index_functions(params: FireParams) -> dict[str, tuple[tuple[str, ...], Callable[..., np.ndarray]]]:
    """Spectral index name -> (the bands it needs, the function of a band dict)."""
    return {
        "ndvi": (("B04", "B08"), indices.ndvi),
        "nbr": ((params.nir_band, "B12"), lambda b: indices.nbr(b, params.nir_band)),
        "nbr2": (("B11", "B12"), indices.nbr2),
        "bais2": (("B04", "B06", "B07", "B8A", "B12"), indices.bais2),
    }


def _plan(stack_path: Path, params: FireParams, pre_stack_path: Path | None) -> _Plan:
    """Decide what runs from the band lists; the pre-fire stack (if any) is left open in the plan."""
    with open_raster(stack_path) as ds:
        grid = GeoGrid.from_dataset(ds)
        present = set(_band_indices(ds))
        tags = ds.tags()
    return _plan_for(grid, present, tags, params, pre_stack_path)


def _plan_for(grid: GeoGrid, present: set[str], tags: dict[str, str], params: FireParams,
              pre_stack_path: Path | None) -> _Plan:
    """:func:`_plan` from the stack's grid, band names and tags (known before it is written)."""
    observed_at = tags.get("SENSING_TIME") or None
    t_obs = parse_time(observed_at) if observed_at else None
    runnable, skipped, min_votes, fire_skip = _runnable_algorithms(params, present)
    skipped_products = {"active_fire": fire_skip} if fire_skip else {}
    halo = active.halo_for(runnable) if runnable else 0

    pre_ds = open_raster(pre_stack_path) if pre_stack_path else None
    pre_present: set[str] = set(_band_indices(pre_ds)) if pre_ds else set()
    try:
        method, burn_skip = _burned_method(params, present, pre_ds, pre_present, grid, pre_stack_path)
    except BaseException:
        if pre_ds is not None:
            pre_ds.close()
        raise
    index_fns = _index_functions(params)
    idx_names = [k for k, (need, _) in index_fns.items() if set(need) <= present]
    nir_pre = params.nir_band if params.nir_band in pre_present else ("B8A" if "B8A" in pre_present else "B08")
    do_dnbr = pre_ds is not None and {nir_pre, "B12"} <= pre_present and (
        params.nir_band in present or "B8A" in present or "B08" in present) and "B12" in present
    smoke_ok = params.smoke_enabled and set(smoke.SMOKE_REQUIRED) <= present
    if params.smoke_enabled and not smoke_ok:
        skipped_products["smoke"] = str(MissingBandsError(list(smoke.SMOKE_REQUIRED), sorted(present),
                                                          "the smoke mask and the plume direction"))
    if burn_skip:
        skipped_products["burned_area"] = burn_skip
    for product, why in skipped_products.items():
        log.warning("%s skipped: %s", product, why)
    return _Plan(grid, observed_at, t_obs, present, runnable, skipped, min_votes, halo, pre_ds, method, index_fns,
                 idx_names, nir_pre, do_dnbr, do_dnbr and {"B11", "B12"} <= pre_present & present, smoke_ok,
                 skipped_products, pre_tags=dict(pre_ds.tags()) if pre_ds is not None else {})


def _open_writers(plan: _Plan, params: FireParams, out_dir: Path) -> tuple[dict[str, BlockWriter], dict[str, Path]]:
    """One block writer per per-pixel product, in the order the rasters are reported."""
    rasters: dict[str, Path] = {}
    writers: dict[str, BlockWriter] = {}

    def writer(name: str, dtype: str = "float32", nodata: float | None = None, desc: str | None = None,
               ov: str = "average") -> None:
        p = out_dir / f"{name}.tif"
        writers[name] = BlockWriter(p, plan.grid, dtype=dtype, nodata=nodata, descriptions=[desc or name],
                                    tags={"SENSING_TIME": plan.observed_at or ""}, overview_resampling=ov)
        rasters[name] = p

    for name in plan.idx_names:
        writer(name)
    if plan.do_dnbr:
        writer("dnbr", desc="dNBR (Key & Benson 2006)")
        writer("rdnbr", desc="RdNBR (Miller & Thode 2007)")
        writer("rbr", desc="RBR (Parks et al. 2014)")
    if plan.do_dnbr2:
        writer("dnbr2", desc="dNBR2 = NBR2 pre - NBR2 post")
    for a in plan.runnable:
        writer(f"active_fire_{a}", "uint8", 255, ov="nearest")
    if plan.smoke_ok:
        writer("smoke", "uint8", 255, desc="smoke; 0 no 1 smoke 255 no data", ov="nearest")
    if plan.runnable:
        writer("active_fire", "uint8", 255, desc=f"active fire ({params.primary})", ov="nearest")
    return writers, rasters


def _write_blocks(stack_path: Path, masks_path: Path | None, plan: _Plan, params: FireParams, acc: _Accumulators,
                  writers: dict[str, BlockWriter], progress: Callable[[str], None] | None) -> None:
    """Run every block through the per-pixel products; close the writers, or abort them all on error."""
    blocks = list(iter_blocks(plan.grid, params.block, plan.halo))
    try:
        with open_raster(stack_path) as ds:
            mds = open_raster(masks_path) if masks_path and Path(masks_path).exists() else None
            try:
                for bi, (core, padded, _pgrid) in enumerate(blocks):
                    _process_block(plan, params, acc, writers, ds, mds, core, padded)
                    if progress and len(blocks) > 1:
                        progress(f"fire products block {bi + 1}/{len(blocks)}")
            finally:
                if mds is not None:
                    mds.close()
        # the COG conversions in parallel: GDAL reads, computes overviews and compresses without the GIL
        with ThreadPoolExecutor(max_workers=max(1, min(len(writers), os.cpu_count() or 1))) as pool:
            list(pool.map(BlockWriter.close, writers.values()))
    except BaseException:
        for w in writers.values():
            w.abort()
        raise


def _process_block(plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter], ds: Any,
                   mds: Any, core: Window, padded: Window) -> None:
    """All per-pixel products of one block (``padded`` = ``core`` plus the contextual tests' halo)."""
    masks_c = mds.read(1, window=core) if mds is not None else None
    pre_c = (_read_window(plan.pre_ds, core)
             if plan.pre_ds is not None and (plan.do_dnbr or plan.method == "dnbr") else None)
    block_products(plan, params, acc, writers, _read_window(ds, padded), masks_c, pre_c, core, padded)


def block_products(plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter],
                   bands_p: dict[str, np.ndarray], masks_c: np.ndarray | None, pre_c: dict[str, np.ndarray] | None,
                   core: Window, padded: Window, *, defer_burned: bool = False) -> None:
    """All per-pixel products of one block from its bands (``padded``: ``core`` plus the
    contextual tests' halo), its mask codes and pre-fire bands (``core``), written into
    ``writers`` and ``acc``. ``defer_burned``: keep the burned-area rule's hidden and
    unburnable pixels in ``acc.burn_raw`` / ``acc.burn_idx_valid`` for
    the pass to classify once the rule is fitted (:mod:`geofire.fire.onepass`)."""
    bands_c = {k: _crop(v, core, padded) for k, v in bands_p.items()}
    valid_c = np.ones(bands_c[next(iter(bands_c))].shape, dtype=bool)
    for v in bands_c.values():
        valid_c &= np.isfinite(v)
    prim = _active_fire_block(plan, params, acc, writers, bands_p, valid_c, core, padded)
    b12 = bands_c.get("B12")
    if b12 is not None:
        _record_b12(acc, b12, prim, core, plan.grid.height, params.block)
    # --- smoke and unobserved pixels
    unobs = ~valid_c
    if masks_c is not None:
        unobs |= np.isin(masks_c, (MASK_CLOUD, MASK_SHADOW, MASK_NODATA))
    if acc.smoke_mask is not None:
        sm = smoke.smoke_mask(bands_c, fire=prim) & valid_c
        acc.smoke_mask[core.toslices()] = sm
        writers["smoke"].write(np.where(valid_c, sm.astype("uint8"), 255).astype("uint8"), core, band=1)
        unobs |= sm
    # --- indices (masked where unobserved, except the active fire hot cores)
    for name in plan.idx_names:
        v = plan.index_fns[name][1](bands_c)
        v = np.where(unobs, np.nan, v).astype("float32")
        writers[name].write(v, core, band=1)
    if plan.do_dnbr and pre_c is not None:
        _change_block(plan, params, acc, writers, bands_c, pre_c, unobs, core)
    # --- burned area (raw threshold; cleaned globally later)
    if plan.method is None or acc.burn_raw is None or acc.burn_idx_valid is None:
        return
    sl = core.toslices()
    if defer_burned:
        acc.burn_raw[sl], acc.burn_idx_valid[sl] = burned.hidden_and_unburnable(bands_c, unobserved=unobs)
    else:
        assert plan.burn_fit is not None
        blk = burned.classify(bands_c, pre=pre_c if plan.method in burned.CHANGE_METHODS else None,
                              unobserved=unobs, method=plan.method, fit=plan.burn_fit,
                              threshold=params.burned_threshold, nir=params.nir_band)
        if plan.burn_fit_post is not None and pre_c is not None:
            blk = _single_image_where_unseen(plan, params, acc, blk, bands_c, pre_c, unobs)
        acc.store_burned(sl, blk.raw, blk.valid, blk.confidence)


def _single_image_where_unseen(plan: _Plan, params: FireParams, acc: _Accumulators, blk: burned.BurnBlock,
                               bands_c: dict[str, np.ndarray], pre_c: dict[str, np.ndarray],
                               unobs: np.ndarray) -> burned.BurnBlock:
    """Where no pre-fire pass saw the ground (the composite is empty there) but the post-fire
    scene did, the single-image rule decides: better than leaving a possible burn unobserved."""
    assert plan.burn_fit_post is not None
    pre_seen = np.ones(unobs.shape, dtype=bool)
    for v in pre_c.values():
        pre_seen &= np.isfinite(v)
    gap = ~pre_seen & ~unobs
    if not gap.any():
        return blk
    post = burned.classify(bands_c, unobserved=~gap, method=plan.burn_fit_post.method, fit=plan.burn_fit_post,
                           nir=params.nir_band)
    use = gap & post.valid
    acc.single_image_px += int(use.sum())
    return burned.BurnBlock(raw=np.where(use, post.raw, blk.raw), valid=blk.valid | use,
                            index=np.where(use, post.index, blk.index),
                            confidence=np.where(use, post.confidence, blk.confidence), excluded=blk.excluded)


def _active_fire_block(plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter],
                       bands_p: dict[str, np.ndarray], valid_c: np.ndarray, core: Window,
                       padded: Window) -> np.ndarray:
    """Each algorithm's mask and the primary mask of one block (written and counted); returns the primary."""
    sl = core.toslices()
    if not plan.runnable:
        return np.zeros(valid_c.shape, dtype=bool)
    masks_alg: dict[str, np.ndarray] = {}
    for a in plan.runnable:
        m = active.ALGORITHMS[a](bands_p, nir=params.nir_band, biome=params.biome, saturation=params.saturation)
        masks_alg[a] = _crop(m, core, padded)
        code = np.where(valid_c, masks_alg[a].astype("uint8"), 255).astype("uint8")
        writers[f"active_fire_{a}"].write(code, core, band=1)
        acc.fire_count[sl] += masks_alg[a]
        acc.alg_pixels[a] += int(np.count_nonzero(masks_alg[a]))
    if params.primary == "vote":
        prim = active.vote(list(masks_alg.values()), plan.min_votes)
    else:
        prim = masks_alg[params.primary]
    acc.primary_mask[sl] = prim
    writers["active_fire"].write(np.where(valid_c | prim, prim.astype("uint8"), 255).astype("uint8"), core, band=1)
    return prim


def _record_b12(acc: _Accumulators, b12: np.ndarray, prim: np.ndarray, core: Window, height: int,
                block: int) -> None:
    """Keep B12 at the fire pixels (for clustering) and a decimated sample of the rest (background).

    The sample is the same whatever the rows of ``core``: in each ``block`` x ``block`` block
    of the grid (``height`` rows; ``core``'s columns are one block's), every k-th pixel from
    the block's corner, k from the block's size, so a strip of rows yields the union of its
    blocks' samples."""
    rr, cc = np.nonzero(prim)
    for r, c in zip(rr.tolist(), cc.tolist(), strict=True):
        acc.fire_b12[(r + int(core.row_off), c + int(core.col_off))] = float(b12[r, c])
    r0, r1 = int(core.row_off), int(core.row_off + core.height)
    for k0 in range(r0 - r0 % block, r1, block):
        step = max(1, int(math.sqrt(min(block, height - k0) * b12.shape[1] / 20000)))
        first = max(r0, k0) + (k0 - max(r0, k0)) % step  # the block's first sampled row in the core
        rows = slice(first - r0, min(r1, k0 + block) - r0, step)
        s = b12[rows, ::step]
        pm = prim[rows, ::step]
        acc.b12_sample.append(s[np.isfinite(s) & ~pm])


def _change_block(plan: _Plan, params: FireParams, acc: _Accumulators, writers: dict[str, BlockWriter],
                  bands_c: dict[str, np.ndarray], pre_c: dict[str, np.ndarray], unobs: np.ndarray,
                  core: Window) -> None:
    """dNBR, RdNBR, RBR, dNBR2 and the USGS dNBR classes of one block."""
    nb_post = indices.nbr(bands_c, params.nir_band)
    nb_pre = indices.nbr(pre_c, plan.nir_pre)

    def masked(a: np.ndarray) -> np.ndarray:
        return np.where(unobs, np.nan, a).astype("float32")

    d = masked(indices.dnbr(nb_pre, nb_post))
    writers["dnbr"].write(d, core, band=1)
    writers["rdnbr"].write(masked(indices.rdnbr(nb_pre, nb_post)), core, band=1)
    writers["rbr"].write(masked(indices.rbr(nb_pre, nb_post)), core, band=1)
    if plan.do_dnbr2:
        writers["dnbr2"].write(masked(indices.dnbr2(indices.nbr2(pre_c), indices.nbr2(bands_c))), core, band=1)
    assert acc.severity is not None
    acc.severity[core.toslices()] = indices.dnbr_classes(d)


def _fit_burned(stack_path: Path, masks_path: Path | None, plan: _Plan,
                params: FireParams) -> tuple[burned.BurnFit, burned.BurnFit | None]:
    """The burned-area rule fitted on a decimated read of the whole scene (<= ~4 Mpx), so a
    scene-wide statistic needs no second pass over the blocks; with a change method also the
    single-image rule for the pixels no pre-fire pass saw."""
    assert plan.method is not None
    step = fit_step(plan.grid)
    bands = _read_decimated(stack_path, step)
    pre = (_read_decimated(Path(plan.pre_ds.name), step)
           if plan.pre_ds is not None and plan.method in burned.CHANGE_METHODS else None)
    masks = None
    if masks_path is not None and Path(masks_path).exists():
        with open_raster(masks_path) as mds:
            masks = read_strided(mds, step, [1])[0]
    return fit_decimated(bands, masks, pre, plan, params)


def fit_step(grid: GeoGrid) -> int:
    """The decimation of the burned-area fit's sample: every k-th row and column, <= ~4 Mpx."""
    return max(1, int(math.ceil(math.sqrt(grid.width * grid.height / 4e6))))


def fit_decimated(bands: dict[str, np.ndarray], masks: np.ndarray | None, pre: dict[str, np.ndarray] | None,
                  plan: _Plan, params: FireParams) -> tuple[burned.BurnFit, burned.BurnFit | None]:
    """The burned-area rule (and with a change method the single-image rule for the pixels no
    pre-fire pass saw) fitted on the decimated bands, mask codes and pre-fire bands
    (:func:`fit_step`)."""
    assert plan.method is not None
    unobs = np.zeros(next(iter(bands.values())).shape, dtype=bool)
    for v in bands.values():
        unobs |= ~np.isfinite(v)
    if masks is not None:
        unobs |= np.isin(masks, (MASK_CLOUD, MASK_SHADOW, MASK_NODATA))
    if plan.smoke_ok:
        unobs |= smoke.smoke_mask(bands)
    sample = burned.sample_for_fit(bands, pre=pre, unobserved=unobs, method=plan.method, max_pixels=200_000,
                                   nir=params.nir_band)
    post_fit = None
    if plan.method in burned.CHANGE_METHODS:
        try:
            post_method = burned.choose_method(plan.present, None, "auto", params.nir_band)
        except MissingBandsError:
            post_method = None
        if post_method is not None:
            post_fit = burned.fit([burned.sample_for_fit(bands, unobserved=unobs, method=post_method,
                                                         max_pixels=200_000, nir=params.nir_band)], post_method)
    return burned.fit([sample], plan.method), post_fit


def _write_agreement(out_dir: Path, plan: _Plan, params: FireParams, fire_count: np.ndarray) -> Path:
    """The fraction of algorithms flagging each pixel as fire, as a float raster."""
    n_run = len(plan.runnable)
    path = out_dir / "active_fire_agreement.tif"
    with BlockWriter(path, plan.grid, descriptions=["fraction of algorithms flagging fire"],
                     tags={"SENSING_TIME": plan.observed_at or ""}) as aw:
        for core, _, _ in iter_blocks(plan.grid, params.block):
            aw.write((fire_count[core.toslices()].astype("float32") / n_run), core, band=1)
    return path


def _source_and_plume(plan: _Plan, params: FireParams, acc: _Accumulators,
                      agreement: _Agreement) -> tuple[list[FireCluster], smoke.Plume | None]:
    """Fire clusters (strongest first) and the smoke plume attached to the strongest one."""
    sample = acc.b12_sample
    bg = float(np.median(np.concatenate(sample))) if sample and sum(s.size for s in sample) else 0.0
    clusters, _labels = fire_clusters(acc.primary_mask, plan.grid, _SparseB12(acc.fire_b12, plan.grid.shape),
                                      gap_px=params.cluster_gap_px, agreement=agreement, background=bg)
    del _labels
    source = clusters[0] if clusters else None
    plume = None
    if acc.smoke_mask is not None and source is not None:
        plume = smoke.plume_direction(acc.smoke_mask, plan.grid, (source.x, source.y), attach_m=params.plume_attach_m)
    return clusters, plume


def _burned_area(out_dir: Path, plan: _Plan, params: FireParams, acc: _Accumulators, rasters: dict[str, Path],
                 vecs: dict[str, Any]) -> np.ndarray | None:
    """Clean the burned area to the minimum mapping unit (needs the whole mask), write its raster
    and polygons; returns the codes (None when no method could run)."""
    grid, t_obs, method = plan.grid, plan.t_obs, plan.method
    if method is None or acc.burn_raw is None or acc.burn_idx_valid is None:
        vecs["burned_area"] = mask_to_polygons(np.zeros((1, 1), bool), grid, observed_at=t_obs, algorithm="none")
        return None
    assert plan.burn_fit is not None and acc.burn_conf is not None
    min_px = max(1, int(round(params.mmu_m2 / (grid.res[0] * grid.res[1]))))
    seeds = acc.primary_mask if acc.primary_mask.shape == grid.shape else None
    ba_codes = burned.finalize(acc.burn_raw, acc.burn_idx_valid, min_pixels=min_px, seeds=seeds)
    acc.burn_raw = acc.burn_idx_valid = None
    acc.primary_mask = np.zeros((0, 0), dtype=bool)
    thr = plan.burn_fit.threshold if params.burned_threshold is None else float(params.burned_threshold)
    acc.burn_thr = thr
    # 255 (cloud/smoke: unobserved) is nodata for GIS: neither burned nor unburned
    with BlockWriter(out_dir / "burned_area.tif", grid, dtype="uint8", nodata=255,
                     descriptions=[f"burned area ({method}); 0 unburned 1 burned 255 unobserved"],
                     tags={"METHOD": method, "THRESHOLD": thr, "MMU_M2": params.mmu_m2,
                           "SENSING_TIME": plan.observed_at or ""}, overview_resampling="nearest") as bw:
        for core, _, _ in iter_blocks(grid, params.block):
            bw.write(ba_codes[core.toslices()], core, band=1)
    rasters["burned_area"] = out_dir / "burned_area.tif"
    # per-polygon confidence: the mean per-pixel score of "burned" (0.5 at the threshold)
    conf: Any = _Agreement(acc.burn_conf, 254)  # sliced like an array, never expanded whole
    vecs["burned_area"] = mask_to_polygons(ba_codes == burned.BURNED, grid, observed_at=t_obs,
                                           algorithm=f"burned_{method}", confidence=conf,
                                           min_area_m2=params.min_polygon_area_m2)
    acc.burn_conf = None
    return ba_codes


#: USGS dNBR classes that are burned (low .. high severity), see :data:`indices.DNBR_CLASS_NAMES`
_BURNED_CLASSES = (3, 4, 5, 6)


def _burn_severity(out_dir: Path, plan: _Plan, params: FireParams, acc: _Accumulators, ba_codes: np.ndarray | None,
                   rasters: dict[str, Path], vecs: dict[str, Any]) -> dict[str, float] | None:
    """The USGS severity classes of the final burned area: ``burn_severity.tif`` and one polygon
    layer with a class per feature; returns the area (ha) per class. Inside the burned area a
    pixel is at least "low severity"; outside it, never burned (the regrowth classes stay)."""
    import geopandas as gpd
    import pandas as pd

    if acc.severity is None:
        return None
    cls = acc.severity
    acc.severity = None
    is_burned = (ba_codes == burned.BURNED) if ba_codes is not None else np.isin(cls, _BURNED_CLASSES)
    cls = np.where(is_burned & (cls != 255), np.maximum(cls, _BURNED_CLASSES[0]),
                   np.where(np.isin(cls, _BURNED_CLASSES), 2, cls)).astype("uint8")
    path = out_dir / "burn_severity.tif"
    names = indices.DNBR_CLASS_NAMES
    with BlockWriter(path, plan.grid, dtype="uint8", nodata=255, overview_resampling="nearest",
                     descriptions=["USGS dNBR severity: " + ", ".join(f"{i} {n}" for i, n in enumerate(names))],
                     tags={"SENSING_TIME": plan.observed_at or "", "CLASSES": json.dumps(dict(enumerate(names)))}) as w:
        for core, _, _ in iter_blocks(plan.grid, params.block):
            w.write(cls[core.toslices()], core, band=1)
    rasters["burn_severity"] = path
    parts = []
    for c in _BURNED_CLASSES:
        gdf = mask_to_polygons(cls == c, plan.grid, observed_at=plan.t_obs, algorithm="usgs_dnbr",
                               min_area_m2=params.min_polygon_area_m2)
        gdf.insert(0, "severity_class", np.full(len(gdf), c, dtype="int32"))
        gdf.insert(1, "severity", [names[c]] * len(gdf))
        parts.append(gdf)
    vecs["burn_severity"] = gpd.GeoDataFrame(pd.concat(parts, ignore_index=True), geometry="geometry",
                                             crs=parts[0].crs)
    pa = plan.grid.res[0] * plan.grid.res[1]
    return {names[c]: round(float((cls == c).sum()) * pa / 1e4, 3) for c in _BURNED_CLASSES}


def _pre_fire_summary(plan: _Plan) -> dict[str, Any] | None:
    """Which pre-fire passes the change detection differenced (from the composite's tags)."""
    if not plan.pre_tags:
        return None
    return {"sensing_time": plan.pre_tags.get("SENSING_TIME") or None,
            "composite": json.loads(plan.pre_tags.get("PRE_FIRE_COMPOSITE", "null"))}


def _summary(plan: _Plan, params: FireParams, acc: _Accumulators, clusters: list[FireCluster],
             plume: smoke.Plume | None, n_fire: int, n_smoke: int | None,
             ba_codes: np.ndarray | None) -> dict[str, Any]:
    """The scene summary (``fire_summary.json``): fire source, wind, detections, burned area."""
    source = clusters[0] if clusters else None
    pa = plan.grid.res[0] * plan.grid.res[1]
    runnable = plan.runnable
    return {
        "observed_at": iso_utc(plan.t_obs),
        "crs": plan.grid.crs.to_string(),
        "fire_source": {"x": source.x, "y": source.y} if source else None,
        "wind_from_deg": round(plume.wind_from_deg, 2) if plume else None,
        "wind_confidence": round(plume.confidence, 3) if plume else None,
        "plume": ({"azimuth_deg": round(plume.azimuth_deg, 2), "length_m": round(plume.length_m, 1),
                   "n_pixels": plume.n_pixels} if plume else None),
        "skipped_products": plan.skipped_products,
        "active_fire": {"computed": bool(runnable), "algorithms_run": runnable, "skipped": plan.skipped,
                        "primary": params.primary,
                        "min_votes": plan.min_votes if params.primary == "vote" else None,
                        "n_pixels": n_fire, "nir_band": params.nir_band,
                        "biome": params.biome if "hu2021" in runnable else None,
                        "pixels_by_algorithm": {a: int(n) for a, n in acc.alg_pixels.items()}},
        "fire_clusters": [{"rank": c.id, "x": c.x, "y": c.y, "n_pixels": c.n_pixels, "area_m2": c.area_m2,
                           "peak_b12": round(c.peak_b12, 4), "intensity": round(c.intensity, 3),
                           "confidence": round(c.confidence, 3)} for c in clusters[:20]],
        "burned_area": ({**(plan.burn_fit.describe() if plan.burn_fit else {}),
                         "method": plan.method, "threshold": acc.burn_thr, "mmu_m2": params.mmu_m2,
                         **({"single_image_where_no_pre_fire_view": {
                             **plan.burn_fit_post.describe(), "ha": round(acc.single_image_px * pa / 1e4, 3)}}
                            if plan.burn_fit_post is not None and acc.single_image_px else {}),
                         "area_ha": round(float((ba_codes == 1).sum()) * pa / 1e4, 3),
                         "unobserved_ha": round(float((ba_codes == 255).sum()) * pa / 1e4, 3)}
                        if ba_codes is not None else None),
        "smoke_pixels": n_smoke,
        "bands": sorted(plan.present),
        "synthetic": params.synthetic,
    }


def _compute(stack_path: Path, masks_path: Path | None, out_dir: Path, params: FireParams, pre_stack_path: Path | None,
             quicklook_dir: Path | None, progress: Callable[[str], None] | None) -> FireOutputs:
    """:func:`compute_fire_products` inside its GDAL environment."""
    _check_params(params)
    out_dir = Path(out_dir)
    plan = _plan(stack_path, params, pre_stack_path)
    try:
        if plan.method is not None:
            plan.burn_fit, plan.burn_fit_post = _fit_burned(stack_path, masks_path, plan, params)
        acc = _Accumulators.allocate(plan)
        writers, rasters = _open_writers(plan, params, out_dir)
        _write_blocks(stack_path, masks_path, plan, params, acc, writers, progress)
    finally:
        if plan.pre_ds is not None:
            plan.pre_ds.close()
    return finish_products(out_dir, plan, params, acc, rasters, stack_path, quicklook_dir)


def finish_products(out_dir: Path, plan: _Plan, params: FireParams, acc: _Accumulators, rasters: dict[str, Path],
                    stack_path: Path, quicklook_dir: Path | None) -> FireOutputs:
    """The products that need the whole scene, once every block went through
    :func:`block_products`: agreement, clusters and plume, the vector layers, the burned area
    cleaned to the minimum mapping unit, severity, summary and quicklooks."""
    if plan.runnable:
        rasters["active_fire_agreement"] = _write_agreement(out_dir, plan, params, acc.fire_count)
    agreement = _Agreement(acc.fire_count, max(1, len(plan.runnable)))
    # --- fire source, plume and the small vector layers first, then free their masks
    clusters, plume = _source_and_plume(plan, params, acc, agreement)
    vecs = _vectors(plan.grid, plan.t_obs, params, acc.primary_mask, agreement, acc.smoke_mask, clusters, plume,
                    bool(plan.runnable))
    n_smoke = int(acc.smoke_mask.sum()) if acc.smoke_mask is not None else None
    n_fire = int(acc.primary_mask.sum())
    del agreement
    acc.release_fire_masks()

    ba_codes = _burned_area(out_dir, plan, params, acc, rasters, vecs)
    severity = _burn_severity(out_dir, plan, params, acc, ba_codes, rasters, vecs)
    vecs = {k: vecs[k] for k in ("active_fire", "burned_area", "burn_severity", "smoke", "fire_source",
                                 "fire_clusters", "plume") if k in vecs}
    summary = _summary(plan, params, acc, clusters, plume, n_fire, n_smoke, ba_codes)
    if severity is not None:
        summary["burn_severity_ha"] = severity
    summary["pre_fire"] = _pre_fire_summary(plan)

    qls = quicklooks_of(plan, params, rasters, stack_path, quicklook_dir)
    return FireOutputs(rasters, vecs, summary, qls, clusters, dict(plan.skipped_products))


def quicklooks_of(plan: _Plan, params: FireParams, rasters: dict[str, Path], stack_path: Path,
                  quicklook_dir: Path | None) -> dict[str, Path]:
    """The quicklook PNGs (when ``params.quicklooks`` is set and there is a folder for them),
    from the stack and the written ``active_fire`` raster."""
    if not params.quicklooks or quicklook_dir is None:
        return {}
    return _quicklooks(stack_path, Path(quicklook_dir), plan.grid, rasters.get("active_fire"), plan.present,
                       params.synthetic, iso_utc(plan.t_obs))


class _Agreement:
    """The per-pixel agreement fraction (count / n) without a full float array."""

    def __init__(self, count: np.ndarray, n: int) -> None:
        self.count, self.n, self.shape = count, n, count.shape

    def __getitem__(self, key: Any) -> np.ndarray:
        return np.asarray(self.count[key], dtype="float32") / self.n

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        a = self.count.astype("float32") / self.n
        return a if dtype is None else a.astype(dtype)


class _SparseB12:
    """B12 values known only at fire pixels (what clustering needs), indexable like an array."""

    def __init__(self, values: dict[tuple[int, int], float], shape: tuple[int, int]) -> None:
        self.values = values
        self.shape = shape

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.array([self.values.get((int(r), int(c)), np.nan) for r, c in zip(rows, cols, strict=True)],
                        dtype="float64")


def _vectors(grid: GeoGrid, t_obs: datetime | None, params: FireParams, primary: np.ndarray, agreement: Any,
             smoke_mask: np.ndarray | None, clusters: list[FireCluster], plume: smoke.Plume | None,
             ran_fire: bool) -> dict[str, Any]:
    import geopandas as gpd
    from shapely.geometry import LineString, Point

    crs = grid.crs.to_wkt()
    t = iso_utc(t_obs)
    out: dict[str, Any] = {}
    if ran_fire:  # a layer of no features would read as "no fire seen" where nothing was looked for
        out["active_fire"] = mask_to_polygons(primary, grid, observed_at=t_obs, algorithm=params.primary,
                                              confidence=agreement, min_area_m2=params.min_polygon_area_m2)
    if smoke_mask is not None:
        out["smoke"] = mask_to_polygons(smoke_mask, grid, observed_at=t_obs, algorithm="smoke_blue_swir",
                                        min_area_m2=max(params.min_polygon_area_m2, 4 * grid.res[0] * grid.res[1]))
    else:
        out["smoke"] = mask_to_polygons(np.zeros(grid.shape, bool), grid, observed_at=t_obs, algorithm="none")
    rows = [{"observed_at": t, "algorithm": params.primary, "rank": c.id, "area_ha": round(c.area_m2 / 1e4, 4),
             "n_pixels": c.n_pixels, "peak_b12": c.peak_b12, "intensity": c.intensity, "confidence": c.confidence}
            for c in clusters]
    geoms = [Point(c.x, c.y) for c in clusters]
    clus = gpd.GeoDataFrame(rows, geometry=geoms, crs=crs) if rows else gpd.GeoDataFrame(
        {k: [] for k in ("observed_at", "algorithm", "rank", "area_ha", "n_pixels", "peak_b12", "intensity",
                         "confidence")}, geometry=[], crs=crs)
    out["fire_source"] = clus.iloc[:1].copy()
    out["fire_clusters"] = clus
    if plume is not None:
        out["plume"] = gpd.GeoDataFrame(
            [{"observed_at": t, "algorithm": "smoke_pca", "azimuth_deg": plume.azimuth_deg,
              "wind_from_deg": plume.wind_from_deg, "confidence": plume.confidence, "length_m": plume.length_m,
              "n_pixels": plume.n_pixels}],
            geometry=[LineString([plume.source_xy, plume.end_xy])], crs=crs)
    else:
        out["plume"] = gpd.GeoDataFrame({k: [] for k in ("observed_at", "algorithm", "azimuth_deg", "wind_from_deg",
                                                        "confidence", "length_m", "n_pixels")}, geometry=[], crs=crs)
    return out


_GEOM_TYPES = {"active_fire": "MultiPolygon", "burned_area": "MultiPolygon", "burn_severity": "MultiPolygon",
               "smoke": "MultiPolygon",
               "fire_source": "Point", "fire_clusters": "Point", "plume": "LineString"}


def write_vectors(path: Path, layers: dict[str, Any]) -> Path:
    """Write the layers into one GeoPackage atomically (polygons promoted to MultiPolygon).

    Parameters
    ----------
    path : Path
        The GeoPackage to write (replaced if it exists).
    layers : dict of str to GeoDataFrame
        Layer name -> features, e.g. :attr:`FireOutputs.vectors`.

    Returns
    -------
    Path
        ``path``.
    """
    import pyogrio

    with atomic_output(path) as tmp:
        for name, df in layers.items():
            gtype = _GEOM_TYPES.get(name)
            kw: dict[str, Any] = {"layer": name, "driver": "GPKG"}
            if gtype:
                kw["geometry_type"] = gtype
            if gtype == "MultiPolygon":
                kw["promote_to_multi"] = True
            pyogrio.write_dataframe(df, tmp, append=tmp.exists(), **kw)
    return path


def write_summary(path: Path, summary: dict[str, Any]) -> Path:
    """Write the scene summary as indented strict JSON, atomically (:func:`geofire.jsonio.write_json`).

    Parameters
    ----------
    path : Path
        The JSON file to write (replaced if it exists).
    summary : dict
        The summary, e.g. :attr:`FireOutputs.summary`; NaN and infinities are written as
        ``null``, numpy values as numbers, anything else JSON cannot hold as a string.

    Returns
    -------
    Path
        ``path``.
    """
    return write_json(path, summary, indent=2)


def _quicklooks(stack_path: Path, qdir: Path, grid: GeoGrid, fire_path: Path | None, present: set[str],
                synthetic: bool, when: str | None) -> dict[str, Path]:
    """The four views as PNGs from a decimated read of the stack (<= 1200 px long side)."""

    step = max(1, int(math.ceil(max(grid.shape) / 1200)))
    h, w = math.ceil(grid.height / step), math.ceil(grid.width / step)
    bands = _read_decimated(stack_path, step)  # nearest (every step-th pixel), as the fire mask below
    if fire_path is None:
        fire = np.zeros(grid.shape, dtype=bool)
    else:
        with open_raster(fire_path) as ds:
            fire = ds.read(1) == 1
    if step > 1:  # a decimated pixel is fire when any pixel of its step x step block is
        pad = np.zeros((h * step, w * step), dtype=bool)
        pad[:grid.height, :grid.width] = fire
        f = np.asarray(pad.reshape(h, step, w, step).any(axis=(1, 3)))
        del pad
    else:
        f = fire
    out: dict[str, Path] = {}
    suffix = f" | {when}" if when else ""
    makers: dict[str, tuple[str, Callable[[], np.ndarray]]] = {
        "true_colour": ("True colour (B04, B03, B02)", lambda: views.true_colour(bands)),
        "active_fire": ("Active fire detection", lambda: views.active_fire_view(bands, f)),
        "wildfire": ("Wildfire visualization (Markuse-style)", lambda: views.wildfire_view(bands)),
        "fire_boundary": ("Fire boundary (B12, B11)", lambda: views.fire_boundary_view(bands)),
    }
    for name, (title, fn) in makers.items():
        need = views.VIEW_BANDS[name]
        if name == "active_fire" and fire_path is None:
            continue  # no active fire was computed: a view without it would read as "none seen"
        if not set(need) <= present:
            log.info("quicklook %s skipped: needs %s, the scene has %s", name, ", ".join(need),
                     ", ".join(sorted(present)))
            continue
        out[name] = views.write_quicklook(qdir / f"{name}.png", fn(), title=title + suffix, synthetic=synthetic)
    return out
