"""Workflow stage 'fire_spread': when the fire reaches each place.

Step ``fire_spread`` (section ``fire_spread``) builds the ignition (detected fire from the
satellite step, FIRMS hotspots, points, polygons), fuel, moisture, slope and wind, runs the
physical model (Rothermel + elliptical minimum travel time, :mod:`geofire.spread.model`) or
the paper's cellular automaton (:mod:`geofire.spread.ca`), optionally calibrates the spread
adjustment factor against a later perimeter and runs an ensemble, and writes:

* ``fire_arrival`` -> ``rasters/fire_arrival.tif`` (float32 minutes since reference_time, NaN never)
* with an ensemble: ``fire_arrival_p10/_p50/_p90`` and ``burn_probability_<H>h``
* ``fire_spread_vectors`` -> ``work/fire_spread.gpkg`` (layer ``fire_isochrones``, ISO UTC ``valid_at``)
* ``fire_spread_summary`` -> ``work/fire_spread.json``; PNG frames + GIF in ``quicklooks/``.

See docs/fire-spread.md.
"""

from __future__ import annotations

import json
import logging
import math
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import AwareDatetime, Field, model_validator

from geofire.workflow.base import InputPath, Section, Step

if TYPE_CHECKING:
    import numpy as np

    from geofire.grid import GeoGrid
    from geofire.workflow.base import StepContext
    from geofire.workflow.schema import Workflow

__all__ = ["Config", "STEPS"]

log = logging.getLogger(__name__)


class IgnitionPoint(Section):
    """A point ignition: lon/lat (WGS 84) or x/y (processing CRS)."""

    lon: float | None = Field(None, ge=-180, le=180, description="Longitude, degrees (WGS 84)")
    lat: float | None = Field(None, ge=-90, le=90, description="Latitude, degrees (WGS 84)")
    x: float | None = Field(None, description="Easting in the processing CRS (m)")
    y: float | None = Field(None, description="Northing in the processing CRS (m)")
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
    min_confidence: float = Field(0.0, ge=0, le=100, description="Drop hotspots with lower confidence (MODIS 0-100)")
    footprint_m: float = Field(500.0, ge=0, description="Radius burning around each hotspot, m (MODIS pixel ~1 km)")


class IgnitionConfig(Section):
    """Where and when the fire burns at the start. All sources are combined (earliest time wins)."""

    use_satellite: bool = Field(True, description="Use the satellite step's active fire and burned area (at its "
                                "observed_at; burned area counts as already burned) and its fire source")
    points: list[IgnitionPoint] = Field(default_factory=list, description="Point ignitions")
    radius_m: float = Field(0.0, ge=0, description="Radius burning around each point ignition, m")
    polygons: InputPath | None = Field(None, description="Vector file of burning / burned polygons")
    polygons_time: AwareDatetime | None = Field(None, description="Time of the polygons (default: reference_time)")
    polygons_time_field: str | None = Field(None, description="Attribute with each polygon's ISO time instead")
    firms: FirmsConfig | None = Field(None, description="FIRMS hotspots as ignitions")


class FuelConfig(Section):
    """Fuel models per cell. Priority: raster > landcover > NDVI (if from_ndvi) > uniform model."""

    model: str = Field("GR2", description="Uniform fuel model (Anderson FM1..FM13, Scott & Burgan GR1..SB4, NB*)")
    raster: InputPath | None = Field(None, description="Raster of fuel-model codes (1-13, 91-99, 101-204)")
    landcover: InputPath | None = Field(None, description="Land-cover class raster (default mapping: ESA WorldCover)")
    landcover_map: dict[int, str] | None = Field(None, description="Class -> fuel model (default: WorldCover table "
                                                  "in docs/fire-spread.md)")
    from_ndvi: bool = Field(False, description="Fuel from NDVI classes (the satellite step's ndvi raster)")
    ndvi_classes: list[tuple[float, str]] | None = Field(
        None, description="[[lower_ndvi, fuel], ...] ascending (default: <0.1 NB9, 0.1 GR2, 0.3 GS2, 0.5 SH5, 0.65 TU5)")
    roads_burn: bool = Field(True, description="False: road cells (road_mask from the roads step) do not burn")


class MoistureConfig(Section):
    """Fuel moisture, fractions of dry weight (0.06 = 6 %)."""

    scenario: str = Field("D2L2", description="Scott & Burgan (2005) scenario D1..D4 + L1..L4 (D1L1 = very dry)")
    dead_1h: float | None = Field(None, ge=0, le=3, description="Override 1-h dead moisture")
    dead_10h: float | None = Field(None, ge=0, le=3, description="Override 10-h dead moisture")
    dead_100h: float | None = Field(None, ge=0, le=3, description="Override 100-h dead moisture")
    live_herb: float | None = Field(None, ge=0, le=3, description="Override live herbaceous moisture")
    live_woody: float | None = Field(None, ge=0, le=3, description="Override live woody moisture")


class WindStep(Section):
    """One period of a wind time series."""

    time: AwareDatetime = Field(description="Start of the period")
    from_deg: float = Field(ge=0, le=360, description="Direction the wind blows from, deg clockwise from north")
    speed_mps: float = Field(ge=0, description="Wind speed, m/s, at `height`")


class WindConfig(Section):
    """Wind: constant, a time series, or from the smoke plume."""

    from_deg: float = Field(0.0, ge=0, le=360, description="Direction the wind blows from, deg clockwise from north")
    speed_mps: float = Field(0.0, ge=0, description="Wind speed, m/s")
    height: Literal["10m", "20ft", "midflame"] = Field("10m", description="Measurement height of the speed")
    waf: float | None = Field(None, gt=0, le=1, description="Wind adjustment factor (default: from fuel depth)")
    from_smoke: bool = Field(False, description="Take the direction from the satellite step's smoke plume "
                             "(fire_summary.json wind_from_deg) when its confidence is high enough")
    min_smoke_confidence: float = Field(0.3, ge=0, le=1, description="Minimum wind_confidence to use the plume")
    series: list[WindStep] = Field(default_factory=list, description="Time series (overrides from_deg/speed_mps)")


class EnsembleConfig(Section):
    """Ensemble of perturbed runs (members = 0: off)."""

    members: int = Field(0, ge=0, le=1000, description="Number of members (0 = deterministic only)")
    seed: int = Field(0, ge=0, description="Master seed (numpy SeedSequence)")
    wind_speed_sigma: float = Field(0.2, ge=0, description="Sigma of ln(wind speed factor)")
    wind_direction_sd_deg: float = Field(15.0, ge=0, description="SD of the wind direction offset, deg")
    adjustment_sigma: float = Field(0.2, ge=0, description="Sigma of ln(spread adjustment factor)")
    probability_hours: list[float] = Field(default_factory=lambda: [1.0, 3.0, 6.0],
                                           description="Write burn_probability_<H>h for these hours after reference_time")
    bin_min: float = Field(5.0, gt=0, description="Time resolution of the running aggregates, minutes")
    max_bins: int = Field(288, ge=1, le=10000, description="At most this many bins (coarser bins for long "
                          "horizons): memory = 2 x (max_bins + 1) bytes per cell")


class CalibrationConfig(Section):
    """Calibrate the adjustment factor against a later observed perimeter, then restart from it."""

    perimeter: InputPath | None = Field(None, description="Observed perimeter polygons (vector file)")
    observed_at: AwareDatetime | None = Field(None, description="Time of the perimeter (default: reference_time)")
    from_firms: bool = Field(False, description="Perimeter = footprints of the FIRMS hotspots before observed_at; "
                             "ignition = hotspots of the first `ignition_window_h`")
    ignition_window_h: float = Field(24.0, gt=0, description="With from_firms: hours of hotspots used as ignition")
    restart: bool = Field(True, description="Restart the forecast from the observed perimeter")
    bounds: tuple[float, float] = Field((0.05, 20.0), description="Search range of the factor")


class CAConfig(Section):
    """Parameters of the paper's cellular automaton (model: ca)."""

    spread_probability: float = Field(0.6, ge=0, le=1, description="Probability of spreading to a candidate cell per step")
    step_s: float = Field(60.0, gt=0, description="Duration of one step, seconds")
    rotation_std_deg: float = Field(10.0, ge=0, description="SD of the random wind rotation per step, deg")
    drift_factor: float = Field(0.1, ge=0, description="Source drift = factor x wind speed (Cruz & Alexander 2019)")
    initial_radius_m: float | None = Field(None, ge=0, description="Initial fire radius (default: from the ignition area)")
    radius_growth_cells: float = Field(1.0, ge=0, description="Fire radius growth per step, cells")
    seed: int = Field(0, ge=0, description="Random seed")


class Config(Section):
    """The `fire_spread` section of a workflow."""

    model: Literal["rothermel", "ca"] = Field("rothermel", description="Physical model or the paper's CA")
    horizon_h: float = Field(6.0, gt=0, le=24 * 30, description="Forecast horizon after reference_time, hours")
    isochrone_interval_min: float = Field(60.0, gt=0, description="Time between isochrones / quicklook frames")
    adjustment: float = Field(1.0, gt=0, description="Spread-rate adjustment factor (prior; calibration scales it)")
    stencil_radius: int = Field(3, ge=1, le=6, description="Solver stencil radius (3 = 32 neighbours)")
    dem: InputPath | None = Field(None, description="DEM raster (m) for slope; default flat")
    ignition: IgnitionConfig = Field(default_factory=IgnitionConfig, description="Ignition sources")
    fuel: FuelConfig = Field(default_factory=FuelConfig, description="Fuel models")
    moisture: MoistureConfig = Field(default_factory=MoistureConfig, description="Fuel moisture")
    wind: WindConfig = Field(default_factory=WindConfig, description="Wind")
    ensemble: EnsembleConfig = Field(default_factory=EnsembleConfig, description="Ensemble")
    calibration: CalibrationConfig | None = Field(None, description="Calibration against a later perimeter")
    ca: CAConfig = Field(default_factory=CAConfig, description="Cellular-automaton parameters")
    quicklooks: bool = Field(True, description="Write PNG frames and an animated GIF")

    @model_validator(mode="after")
    def _check(self) -> Config:
        if self.calibration is not None and self.calibration.from_firms and self.ignition.firms is None:
            raise ValueError("calibration.from_firms needs ignition.firms (the hotspot file)")
        if self.calibration is not None and not self.calibration.from_firms and self.calibration.perimeter is None:
            raise ValueError("calibration needs a perimeter file or from_firms: true")
        return self


# ---- helpers ----------------------------------------------------------------------------------


def _minutes(t: datetime, ref: datetime) -> float:
    return (t - ref).total_seconds() / 60.0


def _grid(ctx: StepContext) -> GeoGrid:
    from geofire.grid import GeoGrid

    if "s2_stack" in ctx.inputs:
        return GeoGrid.from_file(ctx.inputs["s2_stack"])
    return ctx.aoi.grid(ctx.workflow.resolution_m, ctx.workflow.margin_m)


def _read_mask(path: Path, grid: GeoGrid) -> np.ndarray:
    from geofire.grid import read_to_grid

    # masks code 1 = yes; 0 = no and 255 = unobserved (cloud/smoke): only 1 ignites
    return read_to_grid(path, grid, bands=[1], resampling="nearest")[0] == 1


def _summary(ctx: StepContext) -> dict[str, Any]:
    p = ctx.inputs.get("fire_summary")
    if p is None or not Path(p).exists():
        return {}
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError) as exc:
        from geofire.errors import InputDataError

        raise InputDataError(f"{p}: cannot read the satellite fire summary ({exc})") from exc


def _read_vectors(path: Path, what: str) -> Any:
    """A vector file as a GeoDataFrame; unreadable or CRS-less files are InputDataErrors."""
    import geopandas as gpd

    from geofire.errors import InputDataError

    try:
        df = gpd.read_file(path)
    except Exception as exc:
        raise InputDataError(f"{path}: cannot read the {what} ({exc})") from exc
    if df.crs is None:
        raise InputDataError(f"{path}: the {what} have no CRS")
    return df


def _parse_time(s: str | None, fallback: datetime, what: str = "time") -> datetime:
    if not s:
        return fallback
    from geofire.errors import InputDataError

    try:
        t = datetime.fromisoformat(str(s).replace("Z", "+00:00"))
    except ValueError as exc:
        raise InputDataError(f"{what}: {s!r} is not an ISO 8601 time (e.g. 2026-08-01T14:30:00Z)") from exc
    if t.tzinfo is None:
        raise InputDataError(f"{what}: {s!r} has no time zone; add one (e.g. 'Z' for UTC)")
    return t


def _ignition(ctx: StepContext, cfg: Config, grid: GeoGrid, firms: Any) -> tuple[np.ndarray, list[str]]:
    import numpy as np

    from geofire.aoi import to_crs
    from geofire.spread.ignition import (
        combine_start,
        start_from_geometries,
        start_from_mask,
        start_from_points,
    )

    ref = ctx.reference_time
    ig = cfg.ignition
    parts: list[np.ndarray] = []
    used: list[str] = []
    if ig.use_satellite:
        summ = _summary(ctx)
        t_obs = _minutes(_parse_time(summ.get("observed_at"), ref, "fire_summary observed_at"), ref)
        for name in ("active_fire", "burned_area"):
            if name in ctx.inputs and Path(ctx.inputs[name]).suffix.lower() in (".tif", ".tiff"):
                m = _read_mask(ctx.inputs[name], grid)
                if m.any():
                    parts.append(start_from_mask(m, t_obs))
                    used.append(f"satellite {name} ({int(m.sum())} cells)")
        if not used and "fire_vectors" in ctx.inputs:
            # no product rasters: the polygons of the fire GeoPackage
            import geopandas as gpd
            import pyogrio

            gpkg = Path(ctx.inputs["fire_vectors"])
            layers = {row[0] for row in pyogrio.list_layers(gpkg)} if gpkg.exists() else set()
            for name in ("active_fire", "burned_area"):
                if name in layers:
                    df = gpd.read_file(gpkg, layer=name)
                    if len(df) and df.crs is not None:
                        df = df.to_crs(grid.crs)
                        parts.append(start_from_geometries(grid, df.geometry, [t_obs] * len(df)))
                        used.append(f"satellite {name} polygons ({len(df)})")
        src = summ.get("fire_source")
        if not used and src and src.get("x") is not None:
            parts.append(start_from_points(grid, [src["x"]], [src["y"]], [t_obs], radius_m=ig.radius_m))
            used.append("satellite fire source")
    if ig.points:
        import shapely

        xs, ys, ts = [], [], []
        for p in ig.points:
            if p.lon is not None:
                pt = to_crs(shapely.Point(p.lon, p.lat), "EPSG:4326", grid.crs)
                xs.append(pt.x)
                ys.append(pt.y)
            else:
                xs.append(p.x)
                ys.append(p.y)
            ts.append(_minutes(p.time or ref, ref))
        parts.append(start_from_points(grid, xs, ys, ts, radius_m=ig.radius_m))
        used.append(f"{len(ig.points)} point(s)")
    if ig.polygons is not None:
        from geofire.errors import InputDataError

        df = _read_vectors(ig.polygons, "ignition polygons").to_crs(grid.crs)
        if ig.polygons_time_field:
            if ig.polygons_time_field not in df.columns:
                raise InputDataError(f"{ig.polygons}: no attribute {ig.polygons_time_field!r} "
                                     f"(has {list(df.columns)})")
            what = f"{ig.polygons}: attribute {ig.polygons_time_field!r}"
            ts = [_minutes(_parse_time(str(v), ref, what), ref) for v in df[ig.polygons_time_field]]
        else:
            ts = [_minutes(ig.polygons_time or ref, ref)] * len(df)
        parts.append(start_from_geometries(grid, df.geometry, ts))
        used.append(f"{len(df)} polygon(s) from {Path(ig.polygons).name}")
    if firms is not None and len(firms) and ig.firms is not None:
        t = ((firms["time"] - ref).dt.total_seconds() / 60.0).to_numpy()
        parts.append(start_from_points(grid, firms.geometry.x, firms.geometry.y, t, radius_m=ig.firms.footprint_m))
        used.append(f"{len(firms)} FIRMS hotspot(s)")
    if not parts:
        from geofire.errors import InputDataError

        raise InputDataError("fire_spread: no ignition. Give fire_spread.ignition.points / polygons / firms, or run "
                             "the satellite step (ignition.use_satellite) on a scene with detected fire.")
    t0 = combine_start(*parts)
    if not np.isfinite(t0).any():
        from geofire.errors import InputDataError

        raise InputDataError(f"fire_spread: the ignition sources ({', '.join(used)}) fall outside the grid "
                             f"{tuple(round(b) for b in grid.bounds)} ({grid.crs.to_string()}); check coordinates and CRS")
    return t0, used


def _fuel(ctx: StepContext, cfg: Config, grid: GeoGrid) -> tuple[np.ndarray, str]:
    import numpy as np

    from geofire.grid import read_to_grid
    from geofire.spread import fuels

    fc = cfg.fuel
    if fc.raster is not None:
        codes = read_to_grid(fc.raster, grid, bands=[1], resampling="nearest", dtype="int32")[0]
        for c in np.unique(codes):
            if c != 0:  # 0 = nodata / outside: not burnable
                fuels.get_fuel_model(int(c))  # raises ConfigError naming an unknown code
        codes = np.where(codes == 0, 99, codes).astype("int16")
        src = f"fuel raster {Path(fc.raster).name}"
    elif fc.landcover is not None:
        classes = read_to_grid(fc.landcover, grid, bands=[1], resampling="nearest", dtype="int32")[0]
        mapping: dict[int, int | str] = dict(fc.landcover_map or fuels.WORLDCOVER_TO_FUEL)
        codes = fuels.fuel_codes_from_classes(classes, mapping,
                                              default=fc.model, what=str(fc.landcover))
        src = f"land cover {Path(fc.landcover).name}"
    elif fc.from_ndvi:
        ndvi = None
        if "ndvi" in ctx.inputs:
            ndvi = read_to_grid(ctx.inputs["ndvi"], grid, bands=[1])[0]
        elif "s2_stack" in ctx.inputs:
            ndvi = _ndvi_from_stack(ctx.inputs["s2_stack"], grid)
        if ndvi is None:
            from geofire.errors import InputDataError

            raise InputDataError("fire_spread.fuel.from_ndvi: no NDVI available (needs the satellite step's ndvi "
                                 "raster or s2_stack with B04 and B08)")
        classes = tuple((float(b), f) for b, f in (fc.ndvi_classes or fuels.DEFAULT_NDVI_FUEL_CLASSES))
        codes = fuels.fuel_codes_from_ndvi(ndvi, classes)
        src = "NDVI classes"
    else:
        codes = np.full(grid.shape, fuels.get_fuel_model(fc.model).code, dtype="int16")
        src = f"uniform {fc.model}"
    if not fc.roads_burn and "road_mask" in ctx.inputs:
        roads = _read_mask(ctx.inputs["road_mask"], grid)
        codes = np.where(roads, 91, codes).astype("int16")
        src += " (roads do not burn)"
    return codes, src


def _ndvi_from_stack(path: Path, grid: GeoGrid) -> np.ndarray | None:
    """NDVI from the satellite step's band stack (the roads stage's helper: NaN where
    NIR + Red <= 0), or None when the stack has no B04/B08."""
    from geofire.errors import MissingBandsError
    from geofire.roads.condition import ndvi_from_s2_stack

    try:
        return ndvi_from_s2_stack(path, grid)
    except MissingBandsError:
        return None


def _wind(ctx: StepContext, cfg: Config) -> tuple[Any, str]:
    from geofire.spread.model import WindPeriod, WindSeries

    wc = cfg.wind
    ref = ctx.reference_time
    if wc.series:
        steps = sorted(wc.series, key=lambda s: s.time)
        periods = tuple(WindPeriod(_minutes(s.time, ref), s.from_deg, s.speed_mps) for s in steps)
        return WindSeries(periods, wc.height, wc.waf), f"time series of {len(periods)} period(s)"
    direction, note = wc.from_deg, "constant"
    if wc.from_smoke:
        summ = _summary(ctx)
        wd, conf = summ.get("wind_from_deg"), summ.get("wind_confidence") or 0.0
        if wd is not None and conf >= wc.min_smoke_confidence:
            direction, note = float(wd), f"from smoke plume (confidence {conf:.2f})"
        else:
            log.warning("wind.from_smoke: no plume direction with confidence >= %.2f; using from_deg=%.0f",
                        wc.min_smoke_confidence, wc.from_deg)
            note = "constant (no usable smoke plume)"
    return WindSeries.constant(direction, wc.speed_mps, height=wc.height, waf=wc.waf), note


def _moisture(cfg: Config):
    from dataclasses import replace

    from geofire.spread.rothermel import FuelMoisture

    m = FuelMoisture.scenario(cfg.moisture.scenario)
    over = {k: v for k, v in cfg.moisture.model_dump().items() if k != "scenario" and v is not None}
    return replace(m, **over)


def _firms(cfg: Config, grid: GeoGrid, ref: datetime):
    fc = cfg.ignition.firms
    if fc is None:
        return None, None
    from geofire.spread.ignition import read_firms

    g = read_firms(fc.path, grid.crs, min_confidence=fc.min_confidence)
    until = fc.until or ref
    sel = g["time"] <= until
    if fc.start is not None:
        sel &= g["time"] >= fc.start
    return g[sel].reset_index(drop=True), g


def _isochrone_times(cfg: Config, t0: np.ndarray) -> list[float]:
    import numpy as np

    horizon = cfg.horizon_h * 60.0
    n = int(math.floor(horizon / cfg.isochrone_interval_min + 1e-9))
    times = [k * cfg.isochrone_interval_min for k in range(1, n + 1)]
    if np.isfinite(t0).any() and np.nanmin(np.where(np.isfinite(t0), t0, np.nan)) <= 0:
        times = [0.0, *times]
    return times


# ---- the step ---------------------------------------------------------------------------------


def run_fire_spread(ctx: StepContext) -> dict[str, Path]:
    """The ``fire_spread`` step (see the module docstring)."""
    import numpy as np

    from geofire.grid import write_raster
    from geofire.spread.outputs import isochrones, quicklook_frames, write_isochrones

    cfg: Config = ctx.workflow.fire_spread  # type: ignore[assignment]
    ref = ctx.reference_time
    grid = _grid(ctx)
    horizon = cfg.horizon_h * 60.0
    firms, firms_all = _firms(cfg, grid, ref)
    calib_cfg = cfg.calibration
    firms_ign = firms
    if calib_cfg is not None and calib_cfg.from_firms and firms is not None and len(firms):
        t_first = firms["time"].min()
        firms_ign = firms[firms["time"] < t_first + _td(hours=calib_cfg.ignition_window_h)]
    ctx.progress("fire_spread: ignition, fuel, wind")
    t0, ign_used = _ignition(ctx, cfg, grid, firms_ign)
    fuel, fuel_src = _fuel(ctx, cfg, grid)
    wind, wind_note = _wind(ctx, cfg)
    summary: dict[str, Any] = {"model": cfg.model, "reference_time": ref.strftime("%Y-%m-%dT%H:%M:%SZ"),
                               "horizon_h": cfg.horizon_h, "ignition": ign_used, "fuel": fuel_src, "wind": wind_note,
                               "grid": {"shape": list(grid.shape), "cell_size_m": grid.cell_size,
                                        "crs": grid.crs.to_string()}}
    outputs: dict[str, Path] = {}
    tags = {"UNITS": "minutes since reference_time", "REFERENCE_TIME": summary["reference_time"],
            "MODEL": cfg.model, "SYNTHETIC": str(bool(ctx.workflow.synthetic))}

    if cfg.model == "ca":
        arrival = _run_ca(cfg, grid, fuel, t0, wind)
        summary["ca"] = cfg.ca.model_dump()
    else:
        from geofire.spread.model import (
            SpreadInputs,
            build_slowness,
            slope_from_dem,
            spread_arrival,
        )

        tan_s = up = None
        if cfg.dem is not None:
            from geofire.grid import read_to_grid

            dem = read_to_grid(cfg.dem, grid, bands=[1])[0]
            tan_s, up = slope_from_dem(dem, grid.cell_size)
            summary["dem"] = Path(cfg.dem).name
        inp = SpreadInputs(fuel, grid.cell_size, _moisture(cfg), tan_s, up, adjustment=cfg.adjustment)
        if calib_cfg is not None:
            ctx.progress("fire_spread: calibrating the adjustment factor")
            inp, t0, calib = _calibrate(ctx, cfg, grid, inp, wind, t0, firms)
            summary["calibration"] = calib
        ctx.progress("fire_spread: arrival times")
        slow = build_slowness(inp, wind)
        arr = spread_arrival(inp, wind, t0, max_time_min=horizon, stencil_radius=cfg.stencil_radius, slowness=slow)
        arrival = np.where(np.isfinite(arr), arr, np.nan).astype("float32")
        if cfg.ensemble.members > 0:
            from geofire.spread.ensemble import EnsembleSpec, run_ensemble

            e = cfg.ensemble
            spec = EnsembleSpec(e.members, e.seed, e.wind_speed_sigma, e.wind_direction_sd_deg, e.adjustment_sigma,
                                e.bin_min, e.max_bins)
            res = run_ensemble(inp, wind, t0, max_time_min=horizon, spec=spec, stencil_radius=cfg.stencil_radius,
                               progress=lambda i, n: ctx.progress(f"fire_spread: ensemble member {i}/{n}"))
            for q, name in ((0.1, "fire_arrival_p10"), (0.5, "fire_arrival_p50"), (0.9, "fire_arrival_p90")):
                outputs[name] = write_raster(ctx.path(f"rasters/{name}.tif"), res.quantile(q), grid,
                                             descriptions=[name], tags={**tags, "QUANTILE": q, "MEMBERS": e.members})
            for h in e.probability_hours:
                if h * 60.0 > horizon + 1e-9:
                    log.warning("ensemble.probability_hours: %g h is beyond horizon_h=%g; skipped", h, cfg.horizon_h)
                    continue
                name = f"burn_probability_{h:g}h"
                outputs[name] = write_raster(ctx.path(f"rasters/{name}.tif"), res.burn_probability(h * 60.0), grid,
                                             descriptions=[name], tags={**tags, "UNITS": "probability",
                                                                        "HOURS": h, "MEMBERS": e.members})
            summary["ensemble"] = {"members": e.members, "seed": e.seed, "parameters": res.parameters}
    outputs["fire_arrival"] = write_raster(ctx.path("rasters/fire_arrival.tif"), arrival, grid,
                                           descriptions=["fire_arrival"], tags=tags)
    times = _isochrone_times(cfg, t0)
    iso = isochrones(arrival, grid, times, ref)
    outputs["fire_spread_vectors"] = write_isochrones(ctx.path("work/fire_spread.gpkg"), iso)
    if cfg.quicklooks:
        ctx.progress("fire_spread: quicklooks")
        frames, _gif = quicklook_frames(arrival, grid, times, ctx.path("quicklooks"), ref,
                                        synthetic=ctx.workflow.synthetic)
    burnt = np.isfinite(arrival)
    summary["burned_area_ha"] = float(burnt.sum() * grid.res[0] * grid.res[1] / 1e4)
    summary["isochrones"] = len(iso)
    from geofire.grid import atomic_output

    sp = ctx.path("work/fire_spread.json")
    with atomic_output(sp) as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=_json_default))
    outputs["fire_spread_summary"] = sp
    return outputs


def _td(**kw: float):
    from datetime import timedelta

    return timedelta(**kw)


def _json_default(o: Any) -> Any:
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


def _calibrate(ctx: StepContext, cfg: Config, grid: GeoGrid, inp: Any, wind: Any, t0: np.ndarray, firms: Any):
    import numpy as np

    from geofire.spread.ensemble import calibrate_adjustment, restart_start_time
    from geofire.spread.ignition import start_from_geometries, start_from_points

    cc = cfg.calibration
    assert cc is not None
    ref = ctx.reference_time
    t_obs_dt = cc.observed_at or ref
    t_obs = _minutes(t_obs_dt, ref)
    if cc.from_firms:
        assert cfg.ignition.firms is not None  # checked by Config._check
        sel = firms["time"] <= t_obs_dt
        f = firms[sel]
        observed = np.isfinite(start_from_points(grid, f.geometry.x, f.geometry.y, np.zeros(len(f)),
                                                 radius_m=cfg.ignition.firms.footprint_m))
        what = f"{len(f)} FIRMS hotspots up to {t_obs_dt.isoformat()}"
    else:
        assert cc.perimeter is not None  # checked by Config._check
        df = _read_vectors(cc.perimeter, "observed perimeter polygons")
        observed = np.isfinite(start_from_geometries(grid, df.to_crs(grid.crs).geometry, [0.0] * len(df)))
        what = Path(cc.perimeter).name
    from dataclasses import replace

    res = calibrate_adjustment(inp, wind, t0, observed, t_obs, bounds=cc.bounds, stencil_radius=cfg.stencil_radius)
    inp2 = replace(inp, adjustment=np.asarray(inp.adjustment) * res.factor)
    t_new = restart_start_time(observed, t_obs, previous=t0) if cc.restart else t0
    info = {"observed": what, "observed_at": t_obs_dt.strftime("%Y-%m-%dT%H:%M:%SZ"), "factor": res.factor,
            "iou_before": res.iou_before, "iou_after": res.iou_after, "restarted": cc.restart}
    return inp2, t_new, info


def _run_ca(cfg: Config, grid: GeoGrid, fuel: np.ndarray, t0: np.ndarray, wind: Any) -> np.ndarray:
    import numpy as np

    from geofire.spread.ca import CellularAutomaton
    from geofire.spread.fuels import NONBURNABLE_CODES

    c = cfg.ca
    flammable = ~np.isin(fuel, list(NONBURNABLE_CODES))
    finite = np.isfinite(t0)
    t_start = float(t0[finite].min())
    rows, cols = np.nonzero(finite)
    rc = (float(rows.mean()), float(cols.mean()))
    if c.initial_radius_m is not None:
        radius = c.initial_radius_m / grid.cell_size
    else:
        radius = max(0.5, math.sqrt(finite.sum() / math.pi))
    periods = list(wind.periods)

    def period_at(t_min: float) -> Any:
        started = [p for p in periods if p.start_min <= t_min]
        return started[-1] if started else periods[0]

    p0 = period_at(t_start)
    model = CellularAutomaton(flammable, spread_probability=c.spread_probability, wind_from_deg=p0.from_deg,
                              wind_speed_mps=p0.speed_mps, fire_rc=rc, initial_radius_cells=radius,
                              rotation_std_deg=c.rotation_std_deg, seed=c.seed, cell_size_m=grid.cell_size,
                              step_duration_s=c.step_s, drift_factor=c.drift_factor,
                              radius_growth_cells=c.radius_growth_cells)
    n_steps = int(math.ceil((cfg.horizon_h * 60.0 - t_start) * 60.0 / c.step_s))
    current = p0
    for k in range(max(0, n_steps)):
        # each step runs under the wind period in force at its start (the wind series of the
        # workflow, as the Rothermel model uses it)
        p = period_at(t_start + k * c.step_s / 60.0)
        if p is not current:
            model.set_wind(p.from_deg, p.speed_mps)
            current = p
        model.step()
    out = model.arrival_minutes() + np.float32(t_start)
    # the ignition cells themselves burn from their own time
    out = np.where(finite, np.minimum(np.nan_to_num(out, nan=np.inf), t0), out).astype("float32")
    return out


def _input_files(wf: Workflow) -> list[Path]:
    c = wf.fire_spread
    if c is None:
        return []
    files = [c.dem, c.fuel.raster, c.fuel.landcover, c.ignition.polygons,
             c.ignition.firms.path if c.ignition.firms else None,
             c.calibration.perimeter if c.calibration else None]
    return [Path(f) for f in files if f is not None]


STEPS: list[Step] = [
    Step("fire_spread", run_fire_spread, sections=("fire_spread",),
         optional=("fire_vectors", "fire_summary", "active_fire", "burned_area", "ndvi", "s2_stack", "road_mask"),
         input_files=_input_files, enabled=lambda wf: wf.fire_spread is not None,
         satellite_dependent=True,
         description="Fire arrival times (Rothermel + elliptical MTT or the paper's CA), ensembles, isochrones"),
]
