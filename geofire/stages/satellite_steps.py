"""Step functions of the ``satellite`` stage: thin wiring from its section to
:mod:`geofire.sentinel2` (ingest) and :mod:`geofire.fire` (products)."""

from __future__ import annotations

from pathlib import Path

from geofire import products as P
from geofire.fire.products import FireParams, compute_fire_products, write_summary, write_vectors
from geofire.fire.validation import score_against_reference
from geofire.sentinel2.ingest import ingest
from geofire.sentinel2.readers import SceneSource, open_source
from geofire.stages.contract import StepContext
from geofire.stages.satellite import Config

__all__ = ["run_satellite", "run_fire_products", "fire_params"]


def _open(path: Path, cfg: Config) -> SceneSource:
    return open_source(path, band_names=cfg.band_names, dn_scale=cfg.dn_scale, dn_offset=cfg.dn_offset,
                       sensing_time=cfg.sensing_time, item_id=cfg.item_id)


def run_satellite(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``satellite``: the scene (and pre-fire scene) onto the AOI grid."""
    cfg = ctx.config
    grid = ctx.grid()
    extra = {"SYNTHETIC": "yes"} if ctx.synthetic else {}
    out: dict[str, Path] = {}
    # (product suffix, scene, bands): the pre-fire stack keeps every band it has
    scenes = [("", cfg.scene, cfg.bands)]
    if cfg.pre_fire_scene is not None:
        scenes.append(("_pre", cfg.pre_fire_scene, None))
    for suffix, scene, bands in scenes:
        src = _open(scene, cfg)
        for note in src.notes:
            ctx.warn(note, kind="input")
        if not suffix:
            ctx.progress(f"reading {src.kind} scene {Path(scene).name} ({', '.join(src.band_names)})")
        stack, masks = ctx.path(f"work/s2_stack{suffix}.tif"), ctx.path(f"work/s2_masks{suffix}.tif")
        ingest(src, grid, stack, masks, bands=bands, block=cfg.block_size, resampling=cfg.resampling,
               progress=ctx.progress, extra_tags=extra)
        out[P.S2_STACK + suffix] = stack
        out[P.S2_MASKS + suffix] = masks
    return out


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
