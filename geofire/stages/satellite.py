"""Workflow stage 'satellite': Sentinel-2 ingest and fire products.

Steps (in order):

* ``satellite`` -- read the scene (``.SAFE``/``.zip``/COG folder/GeoTIFF/ENVI/STAC) onto the
  AOI grid at ``resolution_m``: ``s2_stack`` (``work/s2_stack.tif``) and ``s2_masks``
  (``work/s2_masks.tif``); with ``pre_fire`` also the per-pixel pre-fire composite
  ``s2_stack_pre``/``s2_masks_pre`` and its dates ``pre_fire_date`` (``rasters/pre_fire_date.tif``);
  with several tiles of one pass as ``scene`` (a list, or a folder of them) the tiles are
  mosaicked (:mod:`geofire.sentinel2.mosaic`) and ``scene_tile`` (``rasters/scene_tile.tif``)
  records the tile of each pixel.
* ``fire_products`` -- indices, active fire, burned area, smoke + plume, fire source,
  polygons: ``fire_vectors`` (``work/fire.gpkg``), ``fire_summary``
  (``work/fire_summary.json``) and one COG per product in ``rasters/`` (logical name = stem),
  plus the four quicklooks in ``quicklooks/``.

The step functions are in :mod:`geofire.stages.satellite_steps`; the library code in
:mod:`geofire.sentinel2` and :mod:`geofire.fire`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    AwareDatetime,
    BeforeValidator,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from geofire import products as P
from geofire.config import Bool, Float, InputPath, Int, Section
from geofire.stages.contract import Stage, Step

__all__ = ["Config", "ActiveFireConfig", "BurnedAreaConfig", "SmokeConfig", "ValidationConfig", "STAGE"]

#: band_names entries that mark a layer to ignore (besides null)
SKIP_WORDS = ("skip", "none", "-", "")

AlgorithmName = Literal["sentinel_hub", "hu2021", "liu2021", "murphy2016"]
BiomeName = Literal["tropical_moist_forest", "tropical_dry_forest", "savanna", "mediterranean",
                    "temperate_conifer_forest", "temperate_broadleaf_forest", "boreal_forest"]


class ActiveFireConfig(Section):
    """Active-fire detection (see docs/satellite.md for every threshold)."""

    enabled: Bool = Field(True, description="Detect active fire; false: burned area, indices and smoke only "
                                            "(also what happens, with a notice, when no algorithm's bands are there)")
    algorithms: list[AlgorithmName] = Field(
        default_factory=lambda: list(get_args(AlgorithmName)),
        description="Algorithms to run; those whose bands are missing are skipped with a message naming them")
    primary: Literal["vote", "sentinel_hub", "hu2021", "liu2021", "murphy2016"] = Field(
        "vote", description="Which mask is 'the' active fire: one algorithm, or a vote of all that ran")
    min_votes: Int = Field(2, ge=1, description="Votes a pixel needs when primary is 'vote' "
                                                "(capped at the number of algorithms that ran)")
    biome: BiomeName = Field("temperate_conifer_forest", description="Biome for Hu et al. (2021) coefficients "
                             "(temperate_broadleaf_forest has none of its own: the temperate conifer set is used)")
    nir_band: Literal["B8A", "B08", "B09"] = Field(
        "B8A", description="NIR band for TAI/HOTMAP/NBR; B09 is an explicit substitute for scenes without B8A")
    saturation_reflectance: Float = Field(6.45, gt=0, description="Reflectance at which B11/B12 count as "
                                                                   "saturated (DN 65535 -> 6.45)")

    @model_validator(mode="after")
    def _check_primary(self) -> ActiveFireConfig:
        if not self.algorithms:
            raise ValueError("active_fire.algorithms is empty; list at least one of "
                             f"{', '.join(get_args(AlgorithmName))} (or leave it out for all), or switch the "
                             "active fire off with active_fire: {enabled: false}")
        if self.primary != "vote" and self.primary not in self.algorithms:
            raise ValueError(f"active_fire.primary {self.primary!r} is not in active_fire.algorithms "
                             f"{self.algorithms}; add it there or use primary: vote")
        return self


class BurnedAreaConfig(Section):
    """Burned-area mapping."""

    method: Literal["auto", "adaptive", "dnbr", "nbr2", "nbr"] = Field(
        "auto", description="auto: dnbr with a pre-fire view, else adaptive (the scene's own NBR2/NBR histogram, "
                            "accepted only below the published breaks); nbr2 (< 0) and nbr (< 0.10) are fixed rules")
    threshold: Float | None = Field(None, description="Override the threshold (dNBR >= 0.10, NBR2 < 0, NBR < 0.10, "
                                                       "or the adaptive rule's fitted one); leave unset")
    min_mapping_unit_m2: Float = Field(
        10000.0, ge=0, description="Patches and holes smaller than this are removed/filled")


class SmokeConfig(Section):
    """Smoke mask and plume direction."""

    enabled: Bool = Field(True, description="Compute the smoke mask and the plume/wind estimate")
    plume_attach_m: Float = Field(1000.0, gt=0, description="Smoke within this distance of the fire source "
                                                            "belongs to its plume")


class ValidationConfig(Section):
    """Optional reference mask to score the burned-area (or active-fire) mask against."""

    reference: InputPath = Field(description="Raster with 1 = reference burned (e.g. an official perimeter)")
    product: Literal["burned_area", "active_fire"] = Field("burned_area", description="Which product to score")


def _pre_fire_kind(v: Any) -> str:
    return "auto" if isinstance(v, str) and v == "auto" else "scenes"


def _as_list(v: Any) -> Any:
    """One pre-fire scene is a list of one (``auto`` and lists pass through)."""
    return v if v is None or v == "auto" or isinstance(v, list) else [v]


def _scene_kind(v: Any) -> str:
    return "tiles" if isinstance(v, list) else "one"


#: One scene, or the tiles of one pass (a list); the discriminator keeps a bad path's error to its branch
SceneSpec = Annotated[
    Annotated[InputPath, Tag("one")] | Annotated[list[InputPath], Tag("tiles"), Field(min_length=1)],
    Discriminator(_scene_kind)]


#: ``auto`` or a list of scenes; the discriminator keeps a bad path's error to the list branch
PreFireSpec = Annotated[
    Annotated[Literal["auto"], Tag("auto")] | Annotated[list[InputPath], Tag("scenes")],
    Discriminator(_pre_fire_kind), BeforeValidator(_as_list)]


class Config(Section):
    """The `satellite` section of a workflow."""

    scene: SceneSpec = Field(description="Post-fire (or active-fire) Sentinel-2 scene: .SAFE folder or .zip, "
                                         "folder of band GeoTIFFs/COGs, multi-band GeoTIFF/ENVI, or STAC item/catalog; "
                                         "or the tiles of one pass, mosaicked onto the grid: a list of scenes, or a "
                                         "folder holding them (sensed within 30 minutes of each other)")
    pre_fire: PreFireSpec | None = Field(
        None, description="Pre-fire view for change detection (dNBR, RdNBR, RBR, severity): a scene, a list of "
                          "scenes, or auto (the earlier scenes beside satellite.scene: its folder or STAC catalog); "
                          "per pixel the latest clear observation is used, its date in rasters/pre_fire_date.tif")
    pre_fire_max_age_days: Float = Field(120.0, gt=0, description="pre_fire: auto uses scenes at most this many "
                                                                   "days before the post-fire scene")
    pre_fire_max_scenes: Int = Field(4, ge=1, le=20, description="At most this many pre-fire scenes (newest "
                                                                 "first) fill the per-pixel composite")
    item_id: str | None = Field(None, description="STAC catalog: the item to use (default: the latest)")
    band_names: list[str | None] | None = Field(
        None, description="Names of the bands of a multi-band file, in order (overrides band descriptions); "
                          "null or 'skip' for a layer that is not a Sentinel-2 band (e.g. a TCI layer)")
    dn_scale: Float | None = Field(None, gt=0, description="GeoTIFF/ENVI/COG: reflectance = (value + dn_offset)"
                                                           " / dn_scale (default: 10000 for DNs, 1 for reflectance)")
    dn_offset: Float | None = Field(None, description="GeoTIFF/ENVI/COG: DN offset (default: by processing "
                                                      "baseline when known, else 0)")
    sensing_time: AwareDatetime | None = Field(None, description="Observation time when the file has none")
    bands: list[str] | None = Field(None, description="Bands to put in the stack (default: all present)")
    resampling: Literal["bilinear", "cubic", "nearest", "average"] = Field(
        "bilinear", description="Resampling for reflectance (masks always nearest)")
    block_size: Int = Field(1024, ge=64, le=8192, description="Block size in pixels for block-wise processing")
    active_fire: ActiveFireConfig = Field(default_factory=ActiveFireConfig)
    burned_area: BurnedAreaConfig = Field(default_factory=BurnedAreaConfig)
    smoke: SmokeConfig = Field(default_factory=SmokeConfig)
    cluster_gap_px: Int = Field(1, ge=0, le=10, description="Fire pixels this many pixels apart form one cluster")
    min_polygon_area_m2: Float = Field(0.0, ge=0, description="Drop fire/burn polygons smaller than this")
    quicklooks: Bool = Field(True, description="Write the four PNG views into quicklooks/")
    validation: ValidationConfig | None = Field(None, description="Score a product against a reference mask")

    @model_validator(mode="before")
    @classmethod
    def _older_spelling(cls, data: Any) -> Any:
        """``pre_fire_scene: x`` (one scene) is the older spelling of ``pre_fire: x``."""
        if isinstance(data, dict) and "pre_fire_scene" in data:
            data = dict(data)
            if data.get("pre_fire") is not None:
                raise ValueError("give satellite.pre_fire or its older spelling pre_fire_scene, not both")
            data["pre_fire"] = data.pop("pre_fire_scene")
        return data

    @field_validator("bands", "band_names")
    @classmethod
    def _check_bands(cls, v: list[str | None] | None, info: ValidationInfo) -> list[str | None] | None:
        if v is None:
            return v
        from geofire.sentinel2.bands import canonical_band

        if info.field_name == "band_names":
            v = [None if b is None or str(b).strip().lower() in SKIP_WORDS else b for b in v]
            if all(b is None for b in v):
                raise ValueError("band_names skips every layer; name the Sentinel-2 bands (B01..B12, B8A)")
            named = [b for b in v if b is not None]
            bad = [b for b in named if canonical_band(b) is None and b.upper() != "SCL"]
            if bad:
                raise ValueError(f"not Sentinel-2 band names: {bad} (use B01..B12, B8A, SCL, or null / skip "
                                 "for a layer to ignore)")
            return v
        if any(str(b).upper() == "SCL" for b in v):
            # the stack holds reflectance only; an SCL is always read into s2_masks
            raise ValueError("SCL is not a stack band: the scene classification is read into s2_masks "
                             "automatically; list only reflectance bands (B01..B12, B8A)")
        bad = [b for b in v if b is not None and canonical_band(b) is None]
        if bad:
            raise ValueError(f"not Sentinel-2 band names: {bad} (use B01..B12, B8A)")
        return v


def _scene_inputs(cfg: Config) -> list[Path]:
    """The files step ``satellite`` reads: the scene(s); with ``pre_fire: auto`` the scene's
    folder or catalog is listed again when the step runs."""
    from geofire.sentinel2.mosaic import scene_tiles

    # a folder of tiles is fingerprinted whole: a tile added to it must invalidate the cache
    scene = [cfg.scene] if isinstance(cfg.scene, Path) else list(cfg.scene)
    pre = cfg.pre_fire
    if pre is None:
        return scene
    if pre == "auto":  # a new earlier pass in the folder must invalidate the cached composite
        from geofire.sentinel2.prefire import scenes_beside

        return [*scene, *(p for p in scenes_beside(pre_fire_anchor(cfg.scene)) if p not in scene_tiles(cfg.scene))]
    return [*scene, *pre]


def pre_fire_anchor(scene: Path | list[Path]) -> Path:
    """The scene ``pre_fire: auto`` looks beside: the scene (a folder of tiles included), or the
    first tile of a list."""
    return scene if isinstance(scene, Path) else scene[0]


def _fire_inputs(cfg: Config) -> list[Path]:
    """The files step ``fire_products`` reads besides the stacks: the validation reference.
    (The scene reaches it only through ``s2_stack``, whose fingerprint is in its cache key.)"""
    return [cfg.validation.reference] if cfg.validation is not None else []


_PRE_FIRE = (P.S2_STACK_PRE, P.S2_MASKS_PRE, P.PRE_FIRE_DATE)


_STEPS = "geofire.stages.satellite_steps"

STAGE = Stage("satellite", Config, (
    Step("satellite", f"{_STEPS}:run_satellite", section="satellite", input_files=_scene_inputs,
         produces=(P.S2_STACK, P.S2_MASKS), satellite_dependent=True,
         # not made when every pre-fire scene is misaligned (said as a notice)
         produces_when={**dict.fromkeys(_PRE_FIRE, "satellite.pre_fire set"),
                        P.SCENE_TILE: "satellite.scene lists several tiles"}, may_produce=(*_PRE_FIRE, P.SCENE_TILE),
         description="Sentinel-2 scene -> band stack + masks on the AOI grid"),
    Step("fire_products", f"{_STEPS}:run_fire_products", section="satellite", needs=(P.S2_STACK,),
         optional=(P.S2_MASKS, P.S2_STACK_PRE), input_files=_fire_inputs, satellite_dependent=True,
         produces=(P.FIRE_VECTORS, P.FIRE_SUMMARY),
         may_produce=(P.ACTIVE_FIRE, P.ACTIVE_FIRE_AGREEMENT, P.ACTIVE_FIRE_ALGORITHM, P.BURNED_AREA, P.SMOKE,
                      P.NDVI, P.NBR, P.NBR2, P.BAIS2, P.DNBR, P.RDNBR, P.RBR, P.DNBR2,
                      P.BURN_SEVERITY, P.FIRE_QUICKLOOK),
         description="active fire, burned area, smoke/plume, fire source, polygons, quicklooks"),
))
