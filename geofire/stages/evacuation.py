"""Workflow stage 'evacuation': a whole community leaving at once, with traffic, against the fire.

Step ``evacuation`` reads the road graph (``road_graph``, or the section's ``road_vectors``),
the fire arrival raster and the section's evacuees (points with a head count, buildings as
households, or a population raster of persons per cell), zones and shelters; it simulates the
plans (simultaneous, trigger, staged, free-flow) with Eclipse SUMO and writes
``evacuation.json``, ``work/evacuation.gpkg`` (layers ``evacuation_zones``, ``road_load``) and
``quicklooks/evacuation.png``. The step function is in :mod:`geofire.stages.evacuation_steps`;
the work is done by :mod:`geofire.evacuation`. The model: ``docs/evacuation.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import AwareDatetime, Field, model_validator

from geofire import products as P
from geofire.config import Bool, Float, InputPath, Int, Section
from geofire.stages.contract import Stage, Step
from geofire.stages.routing import PointSpec

__all__ = ["Config", "DepartureConfig", "TrafficConfig", "STAGE"]


class DepartureConfig(Section):
    """When households leave (``docs/evacuation.md``, "Departure behaviour")."""

    curve: Literal["rayleigh", "s_curve", "immediate"] = Field(
        "rayleigh", description="Departure-time curve after the warning: rayleigh (Tweedie et al. 1986), "
        "s_curve (logistic, Radwan et al. 1985) or immediate")
    mean_delay_min: Float = Field(30.0, gt=0, le=24 * 60, description="Mean delay from warning to departure, minutes")
    warning_time: AwareDatetime | None = Field(
        None, description="When the simultaneous plan warns everyone (default: the workflow's reference_time)")
    trigger_buffer_m: Float | None = Field(
        None, gt=0, description="Also simulate the trigger plan: a zone is warned when the forecast fire comes "
        "within this distance of it, m")


class TrafficConfig(Section):
    """Driver and simulation parameters of the traffic simulation (SUMO)."""

    headway_s: Float = Field(1.6, gt=0.3, le=5, description="Desired time headway (Krauss tau), s: with 1.6 s a "
                             "lane at 100 km/h carries about 1900 veh/h (HCM base capacity)")
    reroute_period_s: Float = Field(60.0, gt=0, description="How often the vehicles re-plan their way to the "
                                    "nearest open shelter on the current travel times, s (and at once after a "
                                    "road or a shelter closes)")
    horizon_h: Float = Field(6.0, gt=0, le=48, description="Simulated window after the earliest warning, hours")
    load_interval_min: Float = Field(5.0, gt=0, description="Time step of the road_load layer, minutes")
    step_s: Float = Field(0.5, gt=0, le=1, description="Simulation time step, s")
    seed: Int = Field(0, ge=0, description="Random seed of the simulation")


class Config(Section):
    """The `evacuation` section of a workflow."""

    road_vectors: InputPath | None = Field(
        None, description="Road vector file to build the graph from when the workflow has no road_graph step")
    evacuees_file: InputPath | None = Field(None, description="Point file of evacuees with a head count")
    count_field: str = Field("persons", description="Attribute of evacuees_file with the people per point "
                             "(missing: persons_per_household)")
    buildings_file: InputPath | None = Field(
        None, description="Building points or footprints: each holds households (households_field, else 1)")
    households_field: str = Field("households", description="Attribute of buildings_file with households per building")
    population_raster: InputPath | None = Field(
        None, description="Population raster, persons per cell (WorldPop / GHS-POP style GeoTIFF, any CRS): each "
        "cell with people whose centre is in the AOI evacuates from its centre, persons / persons_per_vehicle "
        "vehicles; nodata, NaN and negative cells are skipped")
    population_band: Int = Field(1, ge=1, description="Band of population_raster with the persons per cell")
    persons_per_household: Float = Field(2.5, gt=0, description="People per household")
    vehicles_per_household: Float = Field(1.0, gt=0, description="Vehicles a household evacuates in")
    persons_per_vehicle: Float = Field(2.5, gt=0, description="Occupancy of an evacuating vehicle (evacuee points and "
                                       "population_raster)")
    id_field: str = Field("id", description="Attribute with the id in the point, zone and shelter files")
    zones_file: InputPath | None = Field(None, description="Zone polygons (default: square cells of zone_size_m)")
    zone_size_m: Float = Field(2000.0, gt=0, description="Cell size of the derived zones, m")
    shelters: list[PointSpec] = Field(default_factory=list, description="Shelters / safe destinations")
    shelters_file: InputPath | None = Field(None, description="Point file with more shelters")
    capacity_field: str = Field("capacity", description="Attribute of shelters_file with the people it takes")
    shelter_capacity: dict[str, Float] = Field(default_factory=dict, description="People per shelter id")
    safety_margin_s: Float = Field(600.0, ge=0, description="A road closes this long before the fire reaches it, s")
    arrival_raster: Literal["fire_arrival", "fire_arrival_p10", "fire_arrival_p50", "fire_arrival_p90"] = Field(
        "fire_arrival", description="Which arrival raster of the fire_spread step closes the roads")
    fire: Literal["auto", "required", "none"] = Field(
        "auto", description="auto: close roads by the forecast when there is one; required: refuse without one; "
        "none: ignore it")
    speeds_mps: dict[str, Float] = Field(default_factory=dict, description="Drive speed (m/s) per road condition "
                                         "for edges without their own speed (routing's drive defaults)")
    snap_warning_m: Float = Field(300.0, gt=0, description="A source farther than this from its road is reported")
    departure: DepartureConfig = Field(default_factory=DepartureConfig, description="Departure behaviour")
    traffic: TrafficConfig = Field(default_factory=TrafficConfig, description="Traffic simulation parameters")
    quicklook: Bool = Field(True, description="Write quicklooks/evacuation.png")

    @model_validator(mode="after")
    def _need_points(self) -> Config:
        if not self.shelters and self.shelters_file is None:
            raise ValueError("evacuation needs shelters: give `shelters` or `shelters_file`")
        if self.evacuees_file is None and self.buildings_file is None and self.population_raster is None:
            raise ValueError("evacuation needs evacuees: give `evacuees_file`, `buildings_file` or "
                             "`population_raster`")
        return self


def _files(cfg: Config) -> list[Path]:
    return [p for p in (cfg.road_vectors, cfg.evacuees_file, cfg.buildings_file, cfg.population_raster,
                        cfg.zones_file, cfg.shelters_file) if p is not None]


def _needs(cfg: Config) -> tuple[str, ...]:
    if cfg.fire == "required" or (cfg.fire == "auto" and cfg.arrival_raster != P.FIRE_ARRIVAL):
        return (cfg.arrival_raster,)
    return ()


def _outputs(cfg: Config) -> tuple[str, ...]:
    return (P.EVACUATION_SUMMARY, P.EVACUATION_VECTORS, *((P.EVACUATION_QUICKLOOK,) if cfg.quicklook else ()))


STAGE = Stage("evacuation", Config, (
    Step(
        name="evacuation",
        run="geofire.stages.evacuation_steps:run_evacuation",
        section="evacuation",
        needs=_needs,
        optional=(P.ROAD_GRAPH, P.FIRE_ARRIVAL),
        input_files=_files,
        produces=_outputs,
        description="community evacuation with traffic against the fire (evacuation.json, evacuation.gpkg)",
    ),
))
