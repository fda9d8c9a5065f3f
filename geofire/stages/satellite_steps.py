"""Step functions of the ``satellite`` stage: thin wiring from its section to
:mod:`geofire.sentinel2` (ingest) and :mod:`geofire.fire` (products)."""

from __future__ import annotations

import logging
import math
from datetime import datetime
from pathlib import Path

import numpy as np

from geofire import products as P
from geofire.fire import guards, smoke
from geofire.fire.products import FireParams, compute_fire_products, write_summary, write_vectors
from geofire.fire.validation import score_against_reference
from geofire.sentinel2.ingest import ingest
from geofire.sentinel2.metadata import ProductInfo
from geofire.sentinel2.mosaic import MosaicTile, mosaic_tiles, scene_label, scene_tiles
from geofire.sentinel2.prefire import (
    MAX_SHIFT_PX,
    PreFireCandidate,
    composite_pre_fire,
    find_pre_fire,
    measure_alignment,
)
from geofire.sentinel2.readers import SceneSource, open_source, scene_extents
from geofire.stages.contract import StepContext
from geofire.stages.satellite import Config, pre_fire_anchor

__all__ = ["run_satellite", "run_fire_products", "fire_params"]

log = logging.getLogger(__name__)


def _open(path: Path, cfg: Config) -> SceneSource:
    return open_source(path, band_names=cfg.band_names, dn_scale=cfg.dn_scale, dn_offset=cfg.dn_offset,
                       sensing_time=cfg.sensing_time, item_id=cfg.item_id)


def run_satellite(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``satellite``: the scene, or the mosaic of its tiles (and the pre-fire composite)
    onto the run's grid (the AOI grid, clipped to the scene: said as a notice)."""
    cfg = ctx.config
    pgrid = ctx.processing_grid()
    if pgrid.clipped:  # the AOI reaches beyond the scene: nothing is known out there
        ctx.warn(str(pgrid.notice(scene_label(cfg.scene))), kind="partial")
    tiles = scene_tiles(cfg.scene)
    stack, masks = ctx.path("work/s2_stack.tif"), ctx.path("work/s2_masks.tif")
    out = {P.S2_STACK: stack, P.S2_MASKS: masks}
    if len(tiles) > 1:
        info = _mosaic(ctx, tiles, out)
    else:
        src = _open(tiles[0], cfg)
        for note in src.notes:
            ctx.warn(note, kind="input")
        ctx.progress(f"reading {src.kind} scene {tiles[0].name} ({', '.join(src.band_names)})")
        ingest(src, pgrid.grid, stack, masks, bands=cfg.bands, block=cfg.block_size, resampling=cfg.resampling,
               progress=ctx.progress, extra_tags=_extra_tags(ctx))
        info = src.info
    if cfg.pre_fire is not None:
        out.update(_pre_fire(ctx, stack, info.sensing_time))
    return out


def _mosaic(ctx: StepContext[Config], tiles: list[Path], out: dict[str, Path]) -> ProductInfo:
    """The tiles of one pass mosaicked into ``s2_stack`` / ``s2_masks``, and ``scene_tile``
    (added to ``out``); each tile's share of the grid said, a tile outside it said and left out."""
    cfg = ctx.config
    names = [t.name for t in tiles]
    parts = []
    for path in tiles:
        src = _open(path, cfg)
        for note in src.notes:
            ctx.warn(note, kind="input")
        label = path.name if names.count(path.name) == 1 else f"{path.parent.name}/{path.name}"  # told apart
        parts.append(MosaicTile(label, src, scene_extents(path, item_id=cfg.item_id)))
    ctx.progress(f"mosaicking {len(parts)} tiles: {', '.join(t.label for t in parts)}")
    tile_raster = ctx.path("rasters/scene_tile.tif")
    res = mosaic_tiles(parts, ctx.grid(), out[P.S2_STACK], out[P.S2_MASKS], tile_raster, bands=cfg.bands,
                       block=cfg.block_size, resampling=cfg.resampling, progress=ctx.progress,
                       extra_tags=_extra_tags(ctx))
    for label in res.dropped:
        ctx.warn(f"tile {label} of satellite.scene has no data on the processing grid (it lies beside the AOI): "
                 "left out of the mosaic", kind="input")
    when = f", sensed {res.info.sensing_time:%Y-%m-%d %H:%M} UTC" if res.info.sensing_time else ""
    ctx.warn(f"satellite.scene is a mosaic of {len(res.covers)} tiles{when}: "
             + "; ".join(f"{label} covers {c:.0%} of the grid ({res.taken[label]:.0%} taken from it)"
                         for label, c in res.covers.items())
             + (f"; {res.unfilled:.0%} of the grid has no data in any tile" if res.unfilled >= 0.005 else "")
             + " (rasters/scene_tile.tif: the tile of each pixel)", kind="mosaic")
    out[P.SCENE_TILE] = tile_raster
    return res.info


def _extra_tags(ctx: StepContext[Config]) -> dict[str, str]:
    return {"SYNTHETIC": "yes"} if ctx.synthetic else {}


def _obscured(bands: dict[str, np.ndarray]) -> np.ndarray:
    """Pre-fire pixels whose ground is hidden by what the spectra show (cloud, shadow, snow,
    smoke), also where the scene had no SCL: an older pass fills them."""
    shape = next(iter(bands.values())).shape
    hidden, _ = guards.split(guards.exclusions(bands), shape)
    if set(smoke.SMOKE_REQUIRED) <= set(bands):
        hidden = hidden | smoke.smoke_mask(bands)
    return hidden


def _pre_fire(ctx: StepContext[Config], post_stack: Path, post_time: datetime | None) -> dict[str, Path]:
    """The pre-fire composite: each candidate onto the grid, those misaligned with the post-fire
    scene left out (said), then per pixel the latest clear view."""
    cfg = ctx.config
    assert cfg.pre_fire is not None
    grid = ctx.grid()
    cands = find_pre_fire(pre_fire_anchor(cfg.scene), cfg.pre_fire, post_time=post_time,
                          max_age_days=cfg.pre_fire_max_age_days)
    tiles = {t.resolve() for t in scene_tiles(cfg.scene)}
    cands = [c for c in cands if c.path.resolve() not in tiles or c.item_id is not None]  # not the pass itself
    if len(cands) > cfg.pre_fire_max_scenes:
        log.info("pre-fire: using the newest %d of %d candidates", cfg.pre_fire_max_scenes, len(cands))
        cands = cands[:cfg.pre_fire_max_scenes]
    staged: list[tuple[Path, Path, datetime | None]] = []
    labels: list[str] = []
    try:
        for k, cand in enumerate(cands):
            if _stage_pre_fire(ctx, k, cand, post_stack, staged):
                labels.append(cand.label)
        if not staged:
            ctx.warn("no usable pre-fire scene: the burned area uses the single-image method", kind="skipped")
            return {}
        out = {P.S2_STACK_PRE: ctx.path("work/s2_stack_pre.tif"), P.S2_MASKS_PRE: ctx.path("work/s2_masks_pre.tif"),
               P.PRE_FIRE_DATE: ctx.path("rasters/pre_fire_date.tif")}
        comp = composite_pre_fire(staged, grid, out[P.S2_STACK_PRE], out[P.S2_MASKS_PRE], out[P.PRE_FIRE_DATE],
                                  block=cfg.block_size, labels=labels, obscured=_obscured, progress=ctx.progress)
    finally:  # the staged passes are scratch: gone whether the composite was made or not
        for st, ms, _ in staged:
            st.unlink(missing_ok=True)
            ms.unlink(missing_ok=True)
    ctx.progress("pre-fire view: " + ", ".join(f"{d} {f:.0%}" for d, f in comp.dates.items()))
    if comp.unfilled > 0.01:
        ctx.warn(f"{comp.unfilled:.0%} of the grid has no clear pre-fire view in the {len(staged)} pre-fire "
                 "scene(s) (cloud, smoke, shadow or no data there): the burned area there comes from the "
                 "post-fire scene alone (the single-image rule), without severity classes",
                 kind="partial")
    return out


def _stage_pre_fire(ctx: StepContext[Config], k: int, cand: PreFireCandidate, post_stack: Path,
                    staged: list[tuple[Path, Path, datetime | None]]) -> bool:
    """One pre-fire candidate onto the grid; appended to ``staged`` unless it is misaligned with
    the post-fire scene (said). Returns whether it was kept."""
    cfg = ctx.config
    src = open_source(cand.path, band_names=cfg.band_names, dn_scale=cfg.dn_scale, dn_offset=cfg.dn_offset,
                      item_id=cand.item_id)
    for note in src.notes:
        if "sensing time" in note or note == src.info.time_note:
            continue  # said below in pre-fire terms (a pre-fire date without its hour is enough)
        ctx.warn(f"pre-fire {note}", kind="input")
    if src.info.sensing_time is None and cand.sensing_time is None:
        ctx.warn(f"pre-fire scene {cand.label} carries no sensing time: nothing checks that it is older than "
                 "the post-fire scene, and its pixels are dated 1 (unknown) in rasters/pre_fire_date.tif",
                 kind="input")
    ctx.progress(f"reading pre-fire scene {cand.label} ({', '.join(src.band_names)})")
    st, ms = ctx.path(f"work/pre_fire_{k}_stack.tif"), ctx.path(f"work/pre_fire_{k}_masks.tif")
    staged.append((st, ms, src.info.sensing_time or cand.sensing_time))  # listed first: cleaned up on any error
    ingest(src, ctx.grid(), st, ms, block=cfg.block_size, resampling=cfg.resampling, progress=ctx.progress,
           extra_tags=_extra_tags(ctx))
    dy, dx, match = measure_alignment(st, post_stack)
    off = math.hypot(dy, dx)
    log.info("pre-fire %s: offset %.2f, %.2f px (match %.2f)", cand.label, dy, dx, match)
    if match <= 0.2:
        ctx.warn(f"pre-fire scene {cand.label}: its alignment with the post-fire scene could not be checked (the two "
                 f"share little structure, match {match:.2f}: mostly cloud, or not the same place?); only its clear "
                 "pixels are used", kind="input")
    elif off > MAX_SHIFT_PX:
        ctx.warn(f"pre-fire scene {cand.label} is offset from the post-fire scene by {dy:+.1f} rows, {dx:+.1f} "
                 f"columns ({off * ctx.settings.resolution_m:.0f} m): left out of the change detection, "
                 "since differencing misaligned scenes maps every edge as change. Check the two scenes' "
                 "georeferencing (a different processing level or a hand-made export?)", kind="skipped")
        staged.pop()
        st.unlink(missing_ok=True)
        ms.unlink(missing_ok=True)
        return False
    return True


def fire_params(cfg: Config, *, synthetic: bool = False) -> FireParams:
    """The fire-product parameters of a ``satellite`` section.

    Parameters
    ----------
    cfg
        The workflow's ``satellite`` section.
    synthetic
        Mark every output as synthetic.

    Returns
    -------
    geofire.fire.products.FireParams
        What :func:`geofire.fire.products.compute_fire_products` takes.
    """
    af, ba = cfg.active_fire, cfg.burned_area
    return FireParams(
        active_fire_enabled=af.enabled, algorithms=list(af.algorithms), primary=af.primary,
        min_votes=af.min_votes, biome=af.biome,
        nir_band=af.nir_band, saturation=af.saturation_reflectance, burned_method=ba.method,
        burned_threshold=ba.threshold, mmu_m2=ba.min_mapping_unit_m2, smoke_enabled=cfg.smoke.enabled,
        plume_attach_m=cfg.smoke.plume_attach_m, cluster_gap_px=cfg.cluster_gap_px,
        min_polygon_area_m2=cfg.min_polygon_area_m2, block=cfg.block_size, quicklooks=cfg.quicklooks,
        synthetic=synthetic)


def run_fire_products(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``fire_products``: every fire product of the stack."""
    cfg = ctx.config
    res = compute_fire_products(ctx.inputs[P.S2_STACK], ctx.inputs.get(P.S2_MASKS), ctx.run_dir / "rasters",
                                fire_params(cfg, synthetic=ctx.synthetic),
                                pre_stack_path=ctx.inputs.get(P.S2_STACK_PRE),
                                quicklook_dir=ctx.run_dir / "quicklooks", progress=ctx.progress)
    for product, why in res.skipped.items():
        if why.startswith("switched off"):
            continue  # the user asked for it: nothing to warn about
        ctx.warn(f"{product.replace('_', ' ')} not computed: {why}", kind="skipped")
    if cfg.validation is not None:
        res.summary["validation"] = score_against_reference(
            res.rasters[cfg.validation.product], cfg.validation.reference, product=cfg.validation.product)
    out = {P.FIRE_VECTORS: write_vectors(ctx.path("work/fire.gpkg"), res.vectors),
           P.FIRE_SUMMARY: write_summary(ctx.path("work/fire_summary.json"), res.summary)}
    out.update(res.rasters)
    out.update({f"quicklook_{k}": v for k, v in res.quicklooks.items()})
    return out
