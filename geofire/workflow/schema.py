"""The workflow YAML: one file per area of interest.

Top-level fields are shared by every step; each stage owns one section (its model is the
stage's ``Config``, :mod:`geofire.stages`). Paths are relative to the YAML file.
"""

from __future__ import annotations

from typing import Any

from pydantic import AwareDatetime, Field, field_validator

from geofire.config import Bool, Float, InputPath, Section
from geofire.scenes.config import WatchConfig
from geofire.stages import STAGES
from geofire.stages import evacuation as evacuation_stage
from geofire.stages import fire_spread as spread_stage
from geofire.stages import outputs as export_stage
from geofire.stages import roads as roads_stage
from geofire.stages import routing as routing_stage
from geofire.stages import satellite as satellite_stage

__all__ = ["Workflow", "SECTION_MODELS"]

#: section name -> model, in the order of the data flow.
SECTION_MODELS: dict[str, type] = {stage.section: stage.config for stage in STAGES}


class Workflow(Section):
    """One area of interest and what to compute for it."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                      description="Workflow name: names the run folder outputs/NAME/ and NAME.gpkg")
    description: str = Field("", description="One line saying what the workflow is for")
    synthetic: Bool = Field(False, description="Inputs are synthetic: every output says so")
    aoi: InputPath = Field(description="AOI polygon file (GeoJSON, GeoPackage...) in any CRS")
    crs: str | None = Field(None, description="Processing CRS (projected, metres); default: the AOI's UTM zone")
    reference_time: AwareDatetime = Field(
        description="Clock origin (timezone-aware, e.g. 2022-08-24T06:00:00Z): arrival-time rasters "
        "store minutes since it, routes seconds since it")
    resolution_m: Float = Field(10.0, gt=0, le=1000, description="Processing grid resolution in metres")
    margin_m: Float = Field(0.0, ge=0, description="Extra margin around the AOI bounds, metres")

    satellite: satellite_stage.Config | None = Field(
        None, description="Sentinel-2 scene -> fire products (steps satellite, fire_products)")
    roads: roads_stage.Config | None = Field(
        None, description="UAV ortho and/or road vectors -> rated road graph (steps roads, road_graph)")
    fire_spread: spread_stage.Config | None = Field(
        None, description="Fire arrival-time forecast from the detected fire (step fire_spread)")
    routing: routing_stage.Config | None = Field(
        None, description="Escape routes ahead of the forecast fire (step routing)")
    evacuation: evacuation_stage.Config | None = Field(
        None, description="A whole community leaving with traffic against the fire (step evacuation)")
    outputs: export_stage.Config = Field(default_factory=export_stage.Config,
                                         description="GIS outputs of the run (step export)")
    watch: WatchConfig | None = Field(
        None, description="Where `geofire watch` looks for new satellite passes (inbox folders, STAC)")

    @field_validator("crs")
    @classmethod
    def _check_crs(cls, v: str | None) -> str | None:
        if v is None:
            return v
        from pyproj import CRS

        try:
            crs = CRS.from_user_input(v)
        except Exception as exc:
            raise ValueError(f"unknown CRS {v!r} (use e.g. 'EPSG:32648')") from exc
        if not crs.is_projected:
            raise ValueError(f"{v} is not a projected CRS; processing needs metres (e.g. a UTM zone)")
        return v

    def to_json(self) -> dict[str, Any]:
        return self.model_dump(mode="json")
