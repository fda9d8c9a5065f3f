"""Workflow stage 'routing': escape routes on the road graph ahead of the predicted fire.

Step ``routing`` reads the road graph (``road_graph`` from the road_graph step, or the
section's own ``road_vectors``), the fire arrival raster (``fire_arrival`` or the chosen
ensemble quantile) and the start points / shelters of the section, and writes
``routes.geojson`` (RFC 7946), ``work/routing.gpkg`` (layers ``routes``, ``shelters``,
``trigger_points``, ``evacuees``), ``work/routing_summary.json`` and
``quicklooks/routes.png``. The step function is in :mod:`geofire.stages.routing_steps`; the
work is done by :mod:`geofire.routing`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import AwareDatetime, Field, model_validator

from geofire import products as P
from geofire.config import Bool, Float, InputPath, Int, Section
from geofire.stages.contract import Stage, Step

__all__ = ["Config", "PointSpec", "STAGE", "Mode"]

#: Travel modes (the road rules of each: docs/routing.md, "Travel modes").
Mode = Literal["walk", "drive", "bicycle"]


class PointSpec(Section):
    """A start point or shelter: lon/lat (WGS 84) or x/y (the workflow's processing CRS)."""

    id: str = Field(description="Identifier (appears in routes as start_id / shelter_id)")
    name: str = Field("", description="Human-readable name")
    lon: Float | None = Field(None, ge=-180, le=180, description="Longitude, degrees (WGS 84)")
    lat: Float | None = Field(None, ge=-90, le=90, description="Latitude, degrees (WGS 84)")
    x: Float | None = Field(None, description="Easting in the processing CRS (metres)")
    y: Float | None = Field(None, description="Northing in the processing CRS (metres)")
    depart: AwareDatetime | None = Field(
        None, description="Start points only: departure time of this evacuee (default: the section's departure)")
    mode: Mode | None = Field(
        None, description="Start points only: travel mode of this evacuee (default: the section's mode)")

    @model_validator(mode="after")
    def _one_position(self) -> PointSpec:
        ll = self.lon is not None and self.lat is not None
        xy = self.x is not None and self.y is not None
        if ll == xy:
            raise ValueError(f"point {self.id!r}: give either lon+lat or x+y (exactly one pair)")
        return self


class Config(Section):
    """The `routing` section of a workflow."""

    mode: Mode = Field(
        "drive", description="Travel mode of evacuees without their own: sets the roads they may use (walkers "
        "ignore one-way rules, drivers stay off foot ways and roads closed to cars) and the speed table")
    speeds_mps: dict[str, Float] = Field(
        default_factory=dict,
        description="Speed (m/s) per road condition label (good, poor, unknown...) for edges without their "
        "own speed, overriding the section mode's defaults (walk: good 1.34, poor 0.9, unknown 1.2; drive: "
        "good 16.7, poor 6.9, unknown 11.1; bicycle: good 4.2, poor 2.8, unknown 4.2); evacuees of another "
        "mode get that mode's defaults")
    use_edge_speed: Bool = Field(
        True, description="Use each edge's own speed for the mode (speed_mps / walk_speed_mps from the roads "
        "stage, condition-adjusted); false: the speeds_mps table for every edge")
    departure: AwareDatetime | None = Field(None, description="Departure time (default: the workflow's reference_time)")
    safety_margin_s: Float = Field(
        600.0, ge=0, description="Required time between leaving an edge and the fire reaching it, s")
    arrival_raster: Literal["fire_arrival", "fire_arrival_p10", "fire_arrival_p50", "fire_arrival_p90"] = Field(
        "fire_arrival", description="Which arrival raster of the fire_spread step closes the roads (an early "
        "quantile such as fire_arrival_p10 is the cautious choice)")
    fire: Literal["auto", "required", "none"] = Field(
        "auto", description="auto: close roads by the fire_spread step's forecast when the workflow has one, "
        "else plan without fire (a static evacuation plan, said on the terminal); required: refuse to run "
        "without a forecast; none: ignore the forecast")
    sample_spacing_m: Float | None = Field(
        None, gt=0, description="Sampling step along edges for closing times (default: half a pixel)")
    starts: list[PointSpec] = Field(default_factory=list, description="Evacuees' start positions")
    starts_file: InputPath | None = Field(None, description="Point file with more start positions")
    shelters: list[PointSpec] = Field(default_factory=list, description="Shelters / safe destinations")
    shelters_file: InputPath | None = Field(None, description="Point file with more shelters")
    id_field: str = Field("id", description="Attribute holding the point id in starts_file/shelters_file")
    name_field: str = Field("name", description="Attribute holding the point name in the point files")
    mode_field: str = Field(
        "mode", description="Attribute holding an evacuee's travel mode in starts_file (empty: the section's mode)")
    alternatives: Int = Field(3, ge=1, le=10, description="Routes per evacuee (1 = only the fastest)")
    max_overlap: Float = Field(
        0.7, ge=0, le=1, description="Max shared length fraction of an alternative with a better route")
    penalty: Float = Field(1.5, gt=1, description="Cost factor on used edges when searching alternatives")
    road_vectors: InputPath | None = Field(
        None, description="Road vector file (OSM .pbf, GeoJSON, GPKG) to build the graph from when the "
        "workflow has no road_graph step")
    shelters_may_burn: Bool = Field(
        False, description="Keep shelters that are on fire before anyone can leave for them (fire-rated refuges); "
        "default: such a shelter is no destination, and the terminal says so")
    snap_warning_m: Float = Field(
        200.0, gt=0, description="A point farther than this from the road it snaps to is reported on the terminal")
    max_snap_distance_m: Float = Field(
        2000.0, gt=0, description="A point farther than this from every road is an error")
    quicklook: Bool = Field(True, description="Write quicklooks/routes.png")

    @model_validator(mode="after")
    def _need_points(self) -> Config:
        if not self.shelters and self.shelters_file is None:
            raise ValueError("routing needs shelters: give `shelters` or `shelters_file`")
        if not self.starts and self.starts_file is None:
            raise ValueError("routing needs start points: give `starts` or `starts_file`")
        ids = [p.id for p in self.shelters]
        if len(set(ids)) != len(ids):
            raise ValueError(f"shelter ids must be unique, got {ids}")
        ids = [p.id for p in self.starts]
        if len(set(ids)) != len(ids):
            raise ValueError(f"start ids must be unique, got {ids}")
        return self


def _files(cfg: Config) -> list[Path]:
    return [p for p in (cfg.starts_file, cfg.shelters_file, cfg.road_vectors) if p is not None]


def _needs(cfg: Config) -> tuple[str, ...]:
    # an explicitly chosen ensemble quantile, or a required forecast, must exist; the default
    # arrival raster is used when there is one
    if cfg.fire == "required" or (cfg.fire == "auto" and cfg.arrival_raster != P.FIRE_ARRIVAL):
        return (cfg.arrival_raster,)
    return ()


def _outputs(cfg: Config) -> tuple[str, ...]:
    return (P.ROUTES_GEOJSON, P.ROUTING_VECTORS, P.ROUTING_SUMMARY, *((P.ROUTING_QUICKLOOK,) if cfg.quicklook else ()))


STAGE = Stage("routing", Config, (
    Step(
        name="routing",
        run="geofire.stages.routing_steps:run_routing",
        section="routing",
        needs=_needs,
        optional=(P.ROAD_GRAPH, P.FIRE_ARRIVAL),
        input_files=_files,
        produces=_outputs,
        description="time-dependent escape routes ahead of the fire (routes.geojson, routing.gpkg)",
    ),
))
