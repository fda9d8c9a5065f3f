"""Step functions of the ``roads`` stage: thin wiring to :mod:`geofire.roads.pipeline`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from geofire import products as P
from geofire.errors import InputDataError
from geofire.grid import GeoGrid, open_raster
from geofire.jsonio import write_json
from geofire.roads.condition import ConditionParams, ndvi_from_s2_stack
from geofire.roads.pipeline import VectorOptions, build_road_graph, segment_ortho
from geofire.stages.contract import StepContext
from geofire.stages.roads import Config

__all__ = ["run_segmentation", "run_road_graph", "condition_params", "vector_options"]


def run_segmentation(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``roads``: ortho -> road probability, mask, UAV NDVI."""
    cfg = ctx.config
    assert cfg.ortho is not None  # the step is enabled only with an ortho
    ctx.progress(f"segmenting roads in {cfg.ortho.name} ({cfg.model})")
    return segment_ortho(
        cfg.ortho, ctx.path("rasters/road_probability.tif"), ctx.path("rasters/road_mask.tif"),
        ndvi_path=ctx.path("rasters/uav_ndvi.tif"), bands=cfg.bands, model=cfg.model, tile=cfg.tile,
        overlap=cfg.overlap, tta=cfg.tta, threshold=cfg.threshold, batch_size=cfg.batch_size,
        device=cfg.device, threads=cfg.threads, stretch=cfg.stretch,
        progress=lambda f: ctx.progress(f"roads: {100 * f:.0f} %"),
    )


def _ndvi(ctx: StepContext[Config]) -> tuple[np.ndarray, GeoGrid] | None:
    src = ctx.config.ndvi_source
    if src == "none":
        return None
    # read only the inputs this source uses: the runner keys the cache on what a step reads
    uav = ctx.inputs.get(P.UAV_NDVI) if src in ("uav", "auto") else None
    s2 = ctx.inputs.get(P.S2_STACK) if src == "s2" or (src == "auto" and uav is None) else None
    if src == "auto":
        src = "uav" if uav is not None else ("s2" if s2 is not None else "none")
        if src == "none":
            return None
    if src == "uav":
        if uav is None:
            raise InputDataError("roads.ndvi_source is 'uav' but the ortho has no NIR band (no uav_ndvi); "
                                 "name the bands with `bands:` or use ndvi_source: s2 / none")
        with open_raster(uav) as ds:
            return ds.read(1), GeoGrid.from_dataset(ds)
    if s2 is None:
        raise InputDataError("roads.ndvi_source is 's2' but the workflow has no satellite step (no s2_stack)")
    grid = ctx.grid()
    return ndvi_from_s2_stack(s2, grid), grid


#: Share of road edges without NDVI above which the condition rating is said to be mostly missing.
UNRATED_SHARE_WARN = 0.25


def _say_unrated_roads(ctx: StepContext[Config], conditions: dict[str, int]) -> None:
    # an NDVI raster that misses the roads (another place, all no-data) would otherwise leave
    # every road "unknown" at full speed without a word
    total = sum(conditions.values())
    unknown = conditions.get("unknown", 0)
    if total and unknown / total > UNRATED_SHARE_WARN:
        ctx.warn(f"road condition: {unknown} of {total} road edges ({100 * unknown / total:.0f} %) have no valid "
                 f"NDVI under them (ndvi_source {ctx.config.ndvi_source!r}: the NDVI raster does not cover them or "
                 f"is no-data there); they are rated 'unknown' and keep their full speed - check that the NDVI "
                 f"source covers the roads", kind="partial")


def condition_params(cfg: Config) -> ConditionParams:
    """The NDVI road-condition parameters of a ``roads`` section.

    Parameters
    ----------
    cfg
        The workflow's ``roads`` section.

    Returns
    -------
    geofire.roads.condition.ConditionParams
    """
    c = cfg.condition
    return ConditionParams(buffer_m=c.buffer_m, poor_median=c.poor_median, poor_p80=c.poor_p80,
                           drive_factor_poor=c.drive_factor_poor, walk_speed_mps=c.walk_speed_mps,
                           walk_factor_poor=c.walk_factor_poor)


def vector_options(cfg: Config, clip: object = None) -> VectorOptions | None:
    """The road-vector options of a ``roads`` section (None without ``vectors``).

    Parameters
    ----------
    cfg
        The workflow's ``roads`` section.
    clip
        Polygon (processing CRS) to clip the roads to when ``vectors.clip_to_aoi`` is set.

    Returns
    -------
    geofire.roads.pipeline.VectorOptions or None
    """
    v = cfg.vectors
    if v is None:
        return None
    return VectorOptions(v.path, highway_types=v.highway_types, default_speeds=dict(v.default_speeds_mps) or None,
                         layer=v.layer, highway_field=v.highway_field, clip=clip if v.clip_to_aoi else None)


def run_road_graph(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``road_graph``: mask and/or vectors -> rated road graph GeoPackage."""
    cfg = ctx.config
    ctx.progress("building the road graph")
    ndvi = _ndvi(ctx)
    path, summary = build_road_graph(
        ctx.path("work/road_graph.gpkg"), ctx.aoi.crs, mask_path=ctx.inputs.get(P.ROAD_MASK),
        vectors=vector_options(cfg, ctx.aoi.geometry.buffer(ctx.settings.margin_m)),
        graph_params=cfg.graph.params(), merge_tolerance_m=cfg.graph.merge_tolerance_m, ndvi=ndvi,
        condition_params=condition_params(cfg),
        quicklook_path=ctx.path("quicklooks/road_graph.png") if cfg.quicklook else None,
        synthetic=ctx.synthetic, title=f"{ctx.name}: road graph by NDVI condition", dem_path=cfg.dem,
        valid_time=ctx.reference_time,
    )
    if ndvi is not None:
        _say_unrated_roads(ctx, summary.get("conditions", {}))
    out = {P.ROAD_GRAPH: path, P.ROAD_GRAPH_SUMMARY: write_json(ctx.path("work/road_graph_summary.json"), summary)}
    if cfg.quicklook:
        out[P.ROAD_GRAPH_QUICKLOOK] = ctx.run_dir / "quicklooks/road_graph.png"
    return out
