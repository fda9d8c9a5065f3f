"""Parameters of a fire-spread forecast: the ``fire_spread`` section of a workflow.

The forecast (:func:`geofire.spread.forecast.forecast`) takes a :class:`FireSpreadConfig`
whole, so the models live here, beside the code that reads them, and a Python user builds
one without a workflow file::

    FireSpreadConfig(horizon_h=6, wind={"from_deg": 250, "speed_mps": 5})

Times are timezone-aware; units are in the field names or descriptions (see
docs/fire-spread.md for every parameter).
"""

from __future__ import annotations

from typing import Literal

from pydantic import AwareDatetime, Field, model_validator

from geofire.config import Bool, Float, InputPath, Int, Section

__all__ = ["FireSpreadConfig", "IgnitionPoint", "FirmsConfig", "IgnitionConfig", "FuelConfig", "MoistureConfig",
           "WindStep", "WindConfig", "EnsembleConfig", "CalibrationConfig", "CAConfig"]


class IgnitionPoint(Section):
    """A point ignition: lon/lat (WGS 84) or x/y (processing CRS)."""

    lon: Float | None = Field(None, ge=-180, le=180, description="Longitude, degrees (WGS 84)")
    lat: Float | None = Field(None, ge=-90, le=90, description="Latitude, degrees (WGS 84)")
    x: Float | None = Field(None, description="Easting in the processing CRS (m)")
    y: Float | None = Field(None, description="Northing in the processing CRS (m)")
    time: AwareDatetime | None = Field(None, description="Ignition time (default: the workflow's reference_time)")

    @model_validator(mode="after")
    def _one_position(self) -> IgnitionPoint:
        if (self.lon is not None and self.lat is not None) == (self.x is not None and self.y is not None):
            raise ValueError("an ignition point needs either lon+lat or x+y (exactly one pair)")
        return self


class FirmsConfig(Section):
    """NASA FIRMS hotspots (CSV or GeoPackage with acq_date/acq_time UTC) as time-stamped ignitions."""

    path: InputPath = Field(description="FIRMS CSV (latitude, longitude, acq_date, acq_time) or vector file")
    start: AwareDatetime | None = Field(None, description="Use hotspots from this time (default: all before `until`)")
    until: AwareDatetime | None = Field(None, description="Use hotspots up to this time (default: reference_time)")
    min_confidence: Float = Field(0.0, ge=0, le=100, description="Drop hotspots with lower confidence (MODIS 0-100)")
    footprint_m: Float = Field(500.0, ge=0, description="Radius burning around each hotspot, m (MODIS pixel ~1 km)")


class IgnitionConfig(Section):
    """Where and when the fire burns at the start. All sources are combined (earliest time wins)."""

    use_satellite: Bool = Field(True, description="Use the satellite step's active fire and burned area (at its "
                                "observed_at; burned area counts as already burned) and its fire source")
    points: list[IgnitionPoint] = Field(default_factory=list, description="Point ignitions")
    radius_m: Float = Field(0.0, ge=0, description="Radius burning around each point ignition, m")
    polygons: InputPath | None = Field(None, description="Vector file of burning / burned polygons")
    polygons_time: AwareDatetime | None = Field(None, description="Time of the polygons (default: reference_time)")
    polygons_time_field: str | None = Field(None, description="Attribute with each polygon's ISO time instead")
    firms: FirmsConfig | None = Field(None, description="FIRMS hotspots as ignitions")


class FuelConfig(Section):
    """Fuel models per cell. Priority: raster > landcover > NDVI (if from_ndvi) > uniform model."""

    model: str = Field("GR2", description="Uniform fuel model (Anderson FM1..FM13, Scott & Burgan GR1..SB4, NB*)")
    raster: InputPath | None = Field(None, description="Raster of fuel-model codes (1-13, 91-99, 101-204)")
    landcover: InputPath | None = Field(None, description="Land-cover class raster (default mapping: ESA WorldCover)")
    landcover_map: dict[Int, str] | None = Field(None, description="Class -> fuel model (default: WorldCover table "
                                                  "in docs/fire-spread.md)")
    from_ndvi: Bool = Field(False, description="Fuel from NDVI classes (the satellite step's ndvi raster)")
    ndvi_classes: list[tuple[Float, str]] | None = Field(
        None, description="[[lower_ndvi, fuel], ...] ascending "
                          "(default: <0.1 NB9, 0.1 GR2, 0.3 GS2, 0.5 SH5, 0.65 TU5)")
    roads_burn: Bool = Field(True, description="False: road cells (road_mask from the roads step) do not burn")


class MoistureConfig(Section):
    """Fuel moisture, fractions of dry weight (0.06 = 6 %)."""

    scenario: str = Field("D2L2", description="Scott & Burgan (2005) scenario D1..D4 + L1..L4 (D1L1 = very dry)")
    dead_1h: Float | None = Field(None, ge=0, le=3, description="Override 1-h dead moisture")
    dead_10h: Float | None = Field(None, ge=0, le=3, description="Override 10-h dead moisture")
    dead_100h: Float | None = Field(None, ge=0, le=3, description="Override 100-h dead moisture")
    live_herb: Float | None = Field(None, ge=0, le=3, description="Override live herbaceous moisture")
    live_woody: Float | None = Field(None, ge=0, le=3, description="Override live woody moisture")


class WindStep(Section):
    """One period of a wind time series."""

    time: AwareDatetime = Field(description="Start of the period")
    from_deg: Float = Field(ge=0, le=360, description="Direction the wind blows from, deg clockwise from north")
    speed_mps: Float = Field(ge=0, description="Wind speed, m/s, at `height`")


class WindConfig(Section):
    """Wind: constant, a time series, or from the smoke plume."""

    from_deg: Float = Field(0.0, ge=0, le=360, description="Direction the wind blows from, deg clockwise from north")
    speed_mps: Float = Field(0.0, ge=0, description="Wind speed, m/s")
    height: Literal["10m", "20ft", "midflame"] = Field("10m", description="Measurement height of the speed")
    waf: Float | None = Field(None, gt=0, le=1, description="Wind adjustment factor (default: from fuel depth)")
    from_smoke: Bool = Field(False, description="Take the direction from the satellite step's smoke plume "
                             "(fire_summary.json wind_from_deg) when its confidence is high enough")
    min_smoke_confidence: Float = Field(0.3, ge=0, le=1, description="Minimum wind_confidence to use the plume")
    series: list[WindStep] = Field(default_factory=list, description="Time series (overrides from_deg/speed_mps)")


class EnsembleConfig(Section):
    """Ensemble of perturbed runs (members = 0: off)."""

    members: Int = Field(0, ge=0, le=1000, description="Number of members (0 = deterministic only)")
    seed: Int = Field(0, ge=0, description="Master seed (numpy SeedSequence)")
    wind_speed_sigma: Float = Field(0.2, ge=0, description="Sigma of ln(wind speed factor)")
    wind_direction_sd_deg: Float = Field(15.0, ge=0, description="SD of the wind direction offset, deg")
    adjustment_sigma: Float = Field(0.2, ge=0, description="Sigma of ln(spread adjustment factor)")
    probability_hours: list[Float] = Field(default_factory=lambda: [1.0, 3.0, 6.0],
                                           description="Write burn_probability_<H>h for these hours "
                                                       "after reference_time")
    bin_min: Float = Field(5.0, gt=0, description="Time resolution of the running aggregates, minutes")
    max_bins: Int = Field(288, ge=1, le=10000, description="At most this many bins (coarser bins for long "
                          "horizons): memory = 2 x (max_bins + 1) bytes per cell")


class CalibrationConfig(Section):
    """Calibrate the adjustment factor against a later observed perimeter, then restart from it."""

    perimeter: InputPath | None = Field(None, description="Observed perimeter polygons (vector file)")
    observed_at: AwareDatetime | None = Field(None, description="Time of the perimeter (default: reference_time)")
    from_firms: Bool = Field(False, description="Perimeter = footprints of the FIRMS hotspots before observed_at; "
                             "ignition = hotspots of the first `ignition_window_h`")
    ignition_window_h: Float = Field(24.0, gt=0, description="With from_firms: hours of hotspots used as ignition")
    restart: Bool = Field(True, description="Restart the forecast from the observed perimeter")
    bounds: tuple[Float, Float] = Field((0.05, 20.0), description="Search range of the factor")


class CAConfig(Section):
    """Parameters of the paper's cellular automaton (model: ca)."""

    spread_probability: Float = Field(0.6, ge=0, le=1,
                                      description="Probability of spreading to a candidate cell per step")
    step_s: Float = Field(60.0, gt=0, description="Duration of one step, seconds")
    rotation_std_deg: Float = Field(10.0, ge=0, description="SD of the random wind rotation per step, deg")
    drift_factor: Float = Field(0.1, ge=0, description="Source drift = factor x wind speed (Cruz & Alexander 2019)")
    initial_radius_m: Float | None = Field(None, ge=0,
                                           description="Initial fire radius (default: from the ignition area)")
    radius_growth_cells: Float = Field(1.0, ge=0, description="Fire radius growth per step, cells")
    seed: Int = Field(0, ge=0, description="Random seed")


class FireSpreadConfig(Section):
    """The `fire_spread` section of a workflow: one forecast."""

    model: Literal["rothermel", "ca"] = Field("rothermel", description="Physical model or the paper's CA")
    horizon_h: Float = Field(6.0, gt=0, le=24 * 30, description="Forecast horizon after reference_time, hours")
    isochrone_interval_min: Float = Field(60.0, gt=0, description="Time between isochrones / quicklook frames")
    adjustment: Float = Field(1.0, gt=0, description="Spread-rate adjustment factor (prior; calibration scales it)")
    stencil_radius: Int = Field(3, ge=1, le=6, description="Solver stencil radius (3 = 32 neighbours)")
    dem: InputPath | None = Field(None, description="DEM raster (m) for slope; default flat")
    ignition: IgnitionConfig = Field(default_factory=IgnitionConfig, description="Ignition sources")
    fuel: FuelConfig = Field(default_factory=FuelConfig, description="Fuel models")
    moisture: MoistureConfig = Field(default_factory=MoistureConfig, description="Fuel moisture")
    wind: WindConfig = Field(default_factory=WindConfig, description="Wind")
    ensemble: EnsembleConfig = Field(default_factory=EnsembleConfig, description="Ensemble")
    calibration: CalibrationConfig | None = Field(None, description="Calibration against a later perimeter")
    ca: CAConfig = Field(default_factory=CAConfig, description="Cellular-automaton parameters")
    quicklooks: Bool = Field(True, description="Write PNG frames and an animated GIF")

    @model_validator(mode="after")
    def _check(self) -> FireSpreadConfig:
        if self.calibration is not None and self.calibration.from_firms and self.ignition.firms is None:
            raise ValueError("calibration.from_firms needs ignition.firms (the hotspot file)")
        if self.calibration is not None and not self.calibration.from_firms and self.calibration.perimeter is None:
            raise ValueError("calibration needs a perimeter file or from_firms: true")
        return self
