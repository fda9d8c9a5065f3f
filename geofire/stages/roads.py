"""Workflow stage 'roads': find the roads and rate them (the paper's drone stage).

Steps (in order):

* ``roads``: UAV orthomosaic -> ``rasters/road_probability.tif`` (float32 0..1),
  ``rasters/road_mask.tif`` (uint8 1 road / 0 / 255 no data) and, when the ortho has a NIR
  band, ``rasters/uav_ndvi.tif``; all on the ortho's own grid. Runs when ``roads.ortho`` is set.
* ``road_graph``: road mask (skeleton -> graph) and/or road vectors (OSM, EMS, GeoJSON...),
  merged (vector wins), each edge rated by NDVI (UAV NDVI or Sentinel-2 ``s2_stack``), walking
  speeds from slope when ``roads.dem`` is set ->
  ``work/road_graph.gpkg`` (layers ``road_nodes``, ``road_edges``), ``work/road_graph_summary.json``,
  ``quicklooks/road_graph.png``.

The step functions are in :mod:`geofire.stages.roads_steps`; the work is done by
:mod:`geofire.roads.pipeline`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from geofire import products as P
from geofire.config import Bool, Float, InputPath, Int, Section, resolve_path
from geofire.stages.contract import Stage, Step

__all__ = ["Config", "VectorRoads", "ConditionConfig", "GraphCleanup", "STAGE"]


class VectorRoads(Section):
    """Road vectors to build (or complete) the graph from."""

    path: InputPath = Field(description="OSM .osm.pbf/.osm(.gz/.bz2), GeoJSON, GeoPackage or Shapefile of road lines")
    highway_types: list[str] | None = Field(
        None, description="Road classes to keep (OSM highway values; EMS classes are mapped to primary, "
        "secondary, unclassified, residential, track). Default: every drivable class incl. tracks")
    default_speeds_mps: dict[str, Float] = Field(
        default_factory=dict, description="Speed (m/s) per road class where no maxspeed is tagged, overriding "
        "geofire.roads.vector.DEFAULT_SPEEDS_MPS (OSRM car profile)")
    layer: str | None = Field(None, description="Layer to read (default: OSM 'lines', else the first layer)")
    highway_field: str | None = Field(
        None, description="Column with the road class in generic files (default 'highway')")
    clip_to_aoi: Bool = Field(True, description="Keep only roads inside the AOI (+ margin_m)")


class ConditionConfig(Section):
    """NDVI road condition: vegetation on the carriageway = poor road (paper Sect. II.B)."""

    buffer_m: Float | None = Field(
        None, gt=0, description="Half-width of the strip around the centreline whose NDVI is sampled "
        "(default: the edge's width_m / 2, else 2 m)")
    poor_median: Float = Field(0.25, ge=-1, le=1, description="Edge is poor when the NDVI median reaches this")
    poor_p80: Float = Field(0.40, ge=-1, le=1, description="... or when the NDVI 80th percentile reaches this")
    drive_factor_poor: Float = Field(0.5, gt=0, description="Driving speed factor on poor roads")
    walk_speed_mps: Float = Field(1.4, gt=0, description="Walking speed on good roads, m/s")
    walk_factor_poor: Float = Field(0.8, gt=0, description="Walking speed factor on poor roads")


class GraphCleanup(Section):
    """Mask -> graph cleanup (metres)."""

    spur_m: Float = Field(6.0, ge=0, description="Prune dangling skeleton branches shorter than this")
    gap_m: Float = Field(15.0, ge=0, description="Bridge gaps between collinear dead ends closer than this")
    gap_angle_deg: Float = Field(30.0, ge=0, le=90, description="Max misalignment of a bridged gap or join")
    join_m: Float = Field(15.0, ge=0, description="Join a dead end to the road it points at (T-junction gap) "
                          "closer than this")
    merge_m: Float = Field(3.0, ge=0, description="Merge junction nodes closer than this")
    min_component_m: Float = Field(20.0, ge=0, description="Drop road pieces shorter than this in total")
    simplify_m: Float = Field(1.0, ge=0, description="Douglas-Peucker tolerance")
    min_blob_px: Int = Field(20, ge=0, description="Ignore mask specks and holes smaller than this (pixels)")
    merge_tolerance_m: Float = Field(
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
        "CPU-lite D-LinkNet for R, G, B, NIR UAV orthos at ~0.5 m, trained on synthetic UAV orthos only), "
        "'classical' (no "
        "weights: low NDVI + brightness + elongation), or a checkpoint path (geofire .pt or the official "
        "DeepGlobe log01_dink34.th), relative to this file")
    stretch: Literal["auto", "none"] = Field(
        "auto", description="Input scaling: auto = 1-99 % percentile stretch to 0..255 (R, G, B jointly; what the "
        "bundled model was trained with), none = 8-bit data as is (e.g. for the official DeepGlobe weights)")
    tile: Int = Field(512, ge=64, le=4096, description="Inference tile size (pixels, multiple of 32)")
    overlap: Int = Field(64, ge=0, le=1024, description="Tile overlap (pixels), blended linearly")
    tta: Bool = Field(False, description="8-fold flip/rotate test-time augmentation (8x slower)")
    threshold: Float = Field(0.5, gt=0, lt=1, description="Road probability threshold for the mask")
    batch_size: Int = Field(4, ge=1, le=256, description="Tiles per forward pass")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="Torch device (auto: CUDA when present)")
    threads: Int | None = Field(None, ge=1, description="CPU threads for torch (default: torch's choice)")
    vectors: VectorRoads | None = Field(None, description="Road vectors (OSM, EMS transportationL, ...)")
    dem: InputPath | None = Field(
        None, description="DEM GeoTIFF (heights in metres, any CRS): walking speed per edge and direction from "
        "slope (Tobler's hiking function, flat ground = condition.walk_speed_mps); default: flat ground")
    ndvi_source: Literal["auto", "uav", "s2", "none"] = Field(
        "auto", description="NDVI for road condition: uav (ortho NIR/red), s2 (B08/B04 of the satellite "
        "step's s2_stack), auto (uav if the ortho has NIR, else s2 if present), none")
    condition: ConditionConfig = Field(default_factory=ConditionConfig, description="Road condition thresholds")
    graph: GraphCleanup = Field(default_factory=GraphCleanup, description="Mask -> graph cleanup")
    quicklook: Bool = Field(True, description="Write quicklooks/road_graph.png")

    @field_validator("model")
    @classmethod
    def _model(cls, v: str, info: ValidationInfo) -> str:
        from geofire.roads.checkpoints import is_bundled

        if v == "classical" or is_bundled(v):
            return v
        p = resolve_path(v, (info.context or {}).get("base_dir"))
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


def _files(cfg: Config) -> list[Path]:
    files = [p for p in (cfg.ortho, cfg.dem) if p is not None]
    if cfg.vectors is not None:
        files.append(cfg.vectors.path)
    from geofire.errors import InputDataError
    from geofire.roads.checkpoints import bundled_weights_path, is_bundled

    if cfg.ortho is not None and is_bundled(cfg.model):
        try:
            files.append(bundled_weights_path(cfg.model))  # new weights -> new cache key
        except InputDataError:
            pass  # missing weights: the roads step says so
    elif cfg.model != "classical" and not is_bundled(cfg.model):
        files.append(Path(cfg.model))
    return files


def _segmentation_outputs(cfg: Config) -> tuple[str, ...]:
    return (P.ROAD_PROBABILITY, P.ROAD_MASK)


def _graph_outputs(cfg: Config) -> tuple[str, ...]:
    return (P.ROAD_GRAPH, P.ROAD_GRAPH_SUMMARY, *((P.ROAD_GRAPH_QUICKLOOK,) if cfg.quicklook else ()))


_STEPS = "geofire.stages.roads_steps"

STAGE = Stage("roads", Config, (
    Step("roads", f"{_STEPS}:run_segmentation", section="roads", input_files=_files,
         enabled=lambda cfg: cfg is not None and cfg.ortho is not None,
         produces=_segmentation_outputs, may_produce=(P.UAV_NDVI,),
         description="UAV ortho -> road probability, road mask, UAV NDVI (D-LinkNet or classical)"),
    Step("road_graph", f"{_STEPS}:run_road_graph", section="roads",
         optional=(P.ROAD_MASK, P.UAV_NDVI, P.S2_STACK), input_files=_files, produces=_graph_outputs,
         description="mask/vectors -> merged road graph rated by NDVI (work/road_graph.gpkg)"),
))
