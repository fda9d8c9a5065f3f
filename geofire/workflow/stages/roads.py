"""Workflow stage 'roads': find the roads and rate them (the paper's drone stage).

Steps (in order):

* ``roads``: UAV orthomosaic -> ``rasters/road_probability.tif`` (float32 0..1),
  ``rasters/road_mask.tif`` (uint8 1 road / 0 / 255 no data) and, when the ortho has a NIR
  band, ``rasters/uav_ndvi.tif``; all on the ortho's own grid. Runs when ``roads.ortho`` is set.
* ``road_graph``: road mask (skeleton -> graph) and/or road vectors (OSM, EMS, GeoJSON...),
  merged (vector wins), each edge rated by NDVI (UAV NDVI or Sentinel-2 ``s2_stack``) ->
  ``work/road_graph.gpkg`` (layers ``road_nodes``, ``road_edges``), ``work/road_graph_summary.json``,
  ``quicklooks/road_graph.png``.

The work is done by :mod:`geofire.roads.pipeline`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from geofire.workflow.base import InputPath, Section, Step

if TYPE_CHECKING:
    from geofire.workflow.base import StepContext
    from geofire.workflow.schema import Workflow


class VectorRoads(Section):
    """Road vectors to build (or complete) the graph from."""

    path: InputPath = Field(description="OSM .osm.pbf/.osm(.gz/.bz2), GeoJSON, GeoPackage or Shapefile of road lines")
    highway_types: list[str] | None = Field(
        None, description="Road classes to keep (OSM highway values; EMS classes are mapped to primary, "
        "secondary, unclassified, residential, track). Default: every drivable class incl. tracks")
    default_speeds_mps: dict[str, float] = Field(
        default_factory=dict, description="Speed (m/s) per road class where no maxspeed is tagged, overriding "
        "geofire.roads.vector.DEFAULT_SPEEDS_MPS (OSRM car profile)")
    layer: str | None = Field(None, description="Layer to read (default: OSM 'lines', else the first layer)")
    highway_field: str | None = Field(None, description="Column with the road class in generic files (default 'highway')")
    clip_to_aoi: bool = Field(True, description="Keep only roads inside the AOI (+ margin_m)")


class ConditionConfig(Section):
    """NDVI road condition: vegetation on the carriageway = poor road (paper Sect. II.B)."""

    buffer_m: float | None = Field(
        None, gt=0, description="Half-width of the strip around the centreline whose NDVI is sampled "
        "(default: the edge's width_m / 2, else 2 m)")
    poor_median: float = Field(0.25, ge=-1, le=1, description="Edge is poor when the NDVI median reaches this")
    poor_p80: float = Field(0.40, ge=-1, le=1, description="... or when the NDVI 80th percentile reaches this")
    drive_factor_poor: float = Field(0.5, gt=0, description="Driving speed factor on poor roads")
    walk_speed_mps: float = Field(1.4, gt=0, description="Walking speed on good roads, m/s")
    walk_factor_poor: float = Field(0.8, gt=0, description="Walking speed factor on poor roads")


class GraphCleanup(Section):
    """Mask -> graph cleanup (metres)."""

    spur_m: float = Field(6.0, ge=0, description="Prune dangling skeleton branches shorter than this")
    gap_m: float = Field(15.0, ge=0, description="Bridge gaps between collinear dead ends closer than this")
    gap_angle_deg: float = Field(30.0, ge=0, le=90, description="Max misalignment of a bridged gap or join")
    join_m: float = Field(15.0, ge=0, description="Join a dead end to the road it points at (T-junction gap) "
                          "closer than this")
    merge_m: float = Field(3.0, ge=0, description="Merge junction nodes closer than this")
    min_component_m: float = Field(20.0, ge=0, description="Drop road pieces shorter than this in total")
    simplify_m: float = Field(1.0, ge=0, description="Douglas-Peucker tolerance")
    min_blob_px: int = Field(20, ge=0, description="Ignore mask specks and holes smaller than this (pixels)")
    merge_tolerance_m: float = Field(
        8.0, gt=0, description="A segmented road within this distance of a vector road is the same road (vector wins)")

    def params(self) -> Any:
        """These settings as :class:`geofire.roads.skeleton.GraphParams`."""
        from geofire.roads.skeleton import GraphParams

        return GraphParams(spur_m=self.spur_m, gap_m=self.gap_m, gap_angle_deg=self.gap_angle_deg,
                           join_m=self.join_m, merge_m=self.merge_m, min_component_m=self.min_component_m,
                           simplify_m=self.simplify_m, min_blob_px=self.min_blob_px)


class Config(Section):
    """The `roads` section of a workflow."""

    ortho: InputPath | None = Field(None, description="UAV orthomosaic GeoTIFF (RGB or RGB+NIR, any CRS)")
    bands: list[str] | None = Field(
        None, description="Names of the ortho's bands in file order, e.g. [red, green, blue, nir] "
        "(default: from the band descriptions, else bands 1-3 = RGB and band 4 = NIR unless it is alpha)")
    model: str = Field(
        "bundled", description="'bundled' (the CPU-lite RGB D-LinkNet shipped with geofire), 'bundled-uav' (the "
        "CPU-lite D-LinkNet for R, G, B, NIR UAV orthos at ~0.5 m, trained on synthetic UAV orthos only), 'classical' (no "
        "weights: low NDVI + brightness + elongation), or a checkpoint path (geofire .pt or the official "
        "DeepGlobe log01_dink34.th), relative to this file")
    stretch: Literal["auto", "none"] = Field(
        "auto", description="Input scaling: auto = 1-99 % percentile stretch to 0..255 (R, G, B jointly; what the "
        "bundled model was trained with), none = 8-bit data as is (e.g. for the official DeepGlobe weights)")
    tile: int = Field(512, ge=64, le=4096, description="Inference tile size (pixels, multiple of 32)")
    overlap: int = Field(64, ge=0, le=1024, description="Tile overlap (pixels), blended linearly")
    tta: bool = Field(False, description="8-fold flip/rotate test-time augmentation (8x slower)")
    threshold: float = Field(0.5, gt=0, lt=1, description="Road probability threshold for the mask")
    batch_size: int = Field(4, ge=1, le=256, description="Tiles per forward pass")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="Torch device (auto: CUDA when present)")
    threads: int | None = Field(None, ge=1, description="CPU threads for torch (default: torch's choice)")
    vectors: VectorRoads | None = Field(None, description="Road vectors (OSM, EMS transportationL, ...)")
    ndvi_source: Literal["auto", "uav", "s2", "none"] = Field(
        "auto", description="NDVI for road condition: uav (ortho NIR/red), s2 (B08/B04 of the satellite "
        "step's s2_stack), auto (uav if the ortho has NIR, else s2 if present), none")
    condition: ConditionConfig = Field(default_factory=ConditionConfig, description="Road condition thresholds")
    graph: GraphCleanup = Field(default_factory=GraphCleanup, description="Mask -> graph cleanup")
    quicklook: bool = Field(True, description="Write quicklooks/road_graph.png")

    @field_validator("model")
    @classmethod
    def _model(cls, v: str, info: ValidationInfo) -> str:
        from geofire.roads.segment import is_bundled

        if v == "classical" or is_bundled(v):
            return v
        base = (info.context or {}).get("base_dir")
        p = Path(v).expanduser()
        if not p.is_absolute() and base is not None:
            p = (Path(base) / p).resolve()
        if (info.context or {}).get("check_files", True) and not p.exists():
            raise ValueError(f"model checkpoint not found: {p} (use 'bundled', 'bundled-uav', 'classical' or a "
                             "checkpoint path)")
        return str(p)

    @field_validator("tile")
    @classmethod
    def _tile(cls, v: int) -> int:
        if v % 32:
            raise ValueError(f"tile must be a multiple of 32, got {v}")
        return v

    @model_validator(mode="after")
    def _need_input(self) -> Config:
        if self.ortho is None and self.vectors is None:
            raise ValueError("the roads section needs `ortho` (UAV image) and/or `vectors` (road lines)")
        if self.overlap >= self.tile // 2 + 1:
            raise ValueError(f"overlap ({self.overlap}) must be at most half the tile ({self.tile})")
        return self


def _cfg(ctx: StepContext) -> Config:
    cfg = ctx.workflow.roads
    assert cfg is not None
    return cfg


def run_segmentation(ctx: StepContext) -> dict[str, Path]:
    """Step ``roads``: ortho -> road probability, mask, UAV NDVI."""
    from geofire.roads.pipeline import segment_ortho

    cfg = _cfg(ctx)
    assert cfg.ortho is not None
    ctx.progress(f"segmenting roads in {cfg.ortho.name} ({cfg.model})")
    return segment_ortho(
        cfg.ortho, ctx.path("rasters/road_probability.tif"), ctx.path("rasters/road_mask.tif"),
        ndvi_path=ctx.path("rasters/uav_ndvi.tif"), bands=cfg.bands, model=cfg.model, tile=cfg.tile,
        overlap=cfg.overlap, tta=cfg.tta, threshold=cfg.threshold, batch_size=cfg.batch_size,
        device=cfg.device, threads=cfg.threads, stretch=cfg.stretch,
        progress=lambda f: ctx.progress(f"roads: {100 * f:.0f} %"),
    )


def _ndvi(ctx: StepContext, cfg: Config) -> tuple[Any, Any] | None:
    from geofire.errors import InputDataError

    src = cfg.ndvi_source
    if src == "none":
        return None
    # read only the inputs this source uses: the runner keys the cache on what a step reads
    uav = ctx.inputs.get("uav_ndvi") if src in ("uav", "auto") else None
    s2 = ctx.inputs.get("s2_stack") if src == "s2" or (src == "auto" and uav is None) else None
    if src == "auto":
        src = "uav" if uav is not None else ("s2" if s2 is not None else "none")
        if src == "none":
            return None
    if src == "uav":
        if uav is None:
            raise InputDataError("roads.ndvi_source is 'uav' but the ortho has no NIR band (no uav_ndvi); "
                                 "name the bands with `bands:` or use ndvi_source: s2 / none")
        from geofire.grid import GeoGrid, open_raster

        with open_raster(uav) as ds:
            return ds.read(1), GeoGrid.from_dataset(ds)
    if s2 is None:
        raise InputDataError("roads.ndvi_source is 's2' but the workflow has no satellite step (no s2_stack)")
    from geofire.roads.condition import ndvi_from_s2_stack

    grid = ctx.aoi.grid(ctx.workflow.resolution_m, ctx.workflow.margin_m)
    return ndvi_from_s2_stack(s2, grid), grid


def run_road_graph(ctx: StepContext) -> dict[str, Path]:
    """Step ``road_graph``: mask and/or vectors -> rated road graph GeoPackage."""
    from geofire.grid import atomic_output
    from geofire.roads.condition import ConditionParams
    from geofire.roads.pipeline import VectorOptions, build_road_graph

    cfg = _cfg(ctx)
    g = cfg.graph
    gp = g.params()
    c = cfg.condition
    cp = ConditionParams(buffer_m=c.buffer_m, poor_median=c.poor_median, poor_p80=c.poor_p80,
                         drive_factor_poor=c.drive_factor_poor, walk_speed_mps=c.walk_speed_mps,
                         walk_factor_poor=c.walk_factor_poor)
    vec = None
    if cfg.vectors is not None:
        v = cfg.vectors
        clip = ctx.aoi.geometry.buffer(ctx.workflow.margin_m) if v.clip_to_aoi else None
        vec = VectorOptions(v.path, highway_types=v.highway_types, default_speeds=dict(v.default_speeds_mps) or None,
                            layer=v.layer, highway_field=v.highway_field, clip=clip)
    ctx.progress("building the road graph")
    path, summary = build_road_graph(
        ctx.path("work/road_graph.gpkg"), ctx.aoi.crs, mask_path=ctx.inputs.get("road_mask"), vectors=vec,
        graph_params=gp, merge_tolerance_m=g.merge_tolerance_m, ndvi=_ndvi(ctx, cfg), condition_params=cp,
        quicklook_path=ctx.path("quicklooks/road_graph.png") if cfg.quicklook else None,
        synthetic=ctx.workflow.synthetic, title=f"{ctx.workflow.name}: road graph by NDVI condition",
    )
    sp = ctx.path("work/road_graph_summary.json")
    with atomic_output(sp) as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    out = {"road_graph": path, "road_graph_summary": sp}
    if cfg.quicklook:
        out["road_graph_quicklook"] = ctx.run_dir / "quicklooks/road_graph.png"
    return out


def _files(wf: Workflow) -> list[Path]:
    c = wf.roads
    if c is None:
        return []
    files = [p for p in (c.ortho,) if p is not None]
    if c.vectors is not None:
        files.append(c.vectors.path)
    from geofire.roads.segment import BUNDLED_MODELS, is_bundled

    if c.ortho is not None and is_bundled(c.model):
        w = Path(__file__).resolve().parents[2] / "roads" / "weights" / BUNDLED_MODELS[c.model]
        if w.exists():  # new weights -> new cache key
            files.append(w)
    elif c.model != "classical" and not is_bundled(c.model):
        files.append(Path(c.model))
    return files


STEPS: list[Step] = [
    Step("roads", run_segmentation, sections=("roads",), input_files=_files,
         enabled=lambda wf: wf.roads is not None and wf.roads.ortho is not None,
         description="UAV ortho -> road probability, road mask, UAV NDVI (D-LinkNet or classical)"),
    Step("road_graph", run_road_graph, sections=("roads",), optional=("road_mask", "uav_ndvi", "s2_stack"),
         input_files=_files, enabled=lambda wf: wf.roads is not None,
         description="mask/vectors -> merged road graph rated by NDVI (work/road_graph.gpkg)"),
]
