"""A fire-spread forecast from a workflow's ``fire_spread`` section, in one call.

:func:`forecast` gathers the ignition (the satellite stage's detected fire and fire source,
points, polygons, NASA FIRMS hotspots), the fuel (raster, land cover, NDVI classes or one
model), moisture, slope and wind; runs the physical model (Rothermel + elliptical minimum
travel time, :mod:`geofire.spread.model`) or the paper's cellular automaton
(:mod:`geofire.spread.ca`); optionally calibrates the spread adjustment factor against a
later perimeter and runs an ensemble; and writes under ``out_dir``:

* ``rasters/fire_arrival.tif`` (float32 minutes since the reference time, NaN never);
  with an ensemble ``rasters/fire_arrival_p10/_p50/_p90.tif`` and ``burn_probability_<H>h.tif``;
* ``work/fire_spread.gpkg`` (layer ``fire_isochrones``, ISO UTC ``valid_at``);
* ``work/fire_spread.json`` (what was used: ignition, fuel, wind, calibration, ensemble);
* PNG frames and a GIF in ``quicklooks/``.

See docs/fire-spread.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from geofire import products as P
from geofire.aoi import to_crs
from geofire.errors import InputDataError, MissingBandsError
from geofire.grid import GeoGrid, open_raster, read_to_grid, write_raster
from geofire.jsonio import read_json_input, write_json
from geofire.roads.condition import ndvi_from_s2_stack
from geofire.spread import fuels
from geofire.spread.ca import CellularAutomaton
from geofire.spread.config import FireSpreadConfig
from geofire.spread.ensemble import (
    EnsembleSpec,
    calibrate_adjustment,
    restart_start_time,
    run_ensemble,
)
from geofire.spread.fuels import NONBURNABLE_CODES
from geofire.spread.ignition import (
    combine_start,
    read_firms,
    start_from_geometries,
    start_from_mask,
    start_from_points,
)
from geofire.spread.model import (
    SpreadInputs,
    WindPeriod,
    WindSeries,
    build_slowness,
    slope_from_dem,
    spread_arrival,
)
from geofire.spread.outputs import isochrones, quicklook_frames, write_isochrones
from geofire.spread.rothermel import FuelMoisture
from geofire.vectors import list_layers, read_vectors

__all__ = ["forecast", "forecast_grid"]

log = logging.getLogger(__name__)

#: An input (DEM, fuel) with values on less than this fraction of the grid is reported: a
#: warning, and its coverage in the forecast summary.
MIN_COVERAGE = 0.9


@dataclass
class _Run:
    """What one forecast reads and where it writes (the products are read lazily, by name,
    so a caller that tracks reads sees exactly what the forecast used)."""

    inputs: Mapping[str, Path]
    reference_time: datetime
    out_dir: Path
    synthetic: bool = False
    progress: Callable[[str], None] = field(default=lambda msg: None)
    name: str = ""

    def path(self, relative: str) -> Path:
        p = self.out_dir / relative
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def forecast_grid(inputs: Mapping[str, Path], fallback: GeoGrid) -> GeoGrid:
    """The grid a forecast runs on: the satellite band stack's when there is one.

    Parameters
    ----------
    inputs
        Products by name (:mod:`geofire.products`); ``s2_stack`` is used when present.
    fallback
        The grid without a band stack (the AOI at the workflow resolution).

    Returns
    -------
    geofire.grid.GeoGrid
    """
    if P.S2_STACK in inputs:
        return GeoGrid.from_file(inputs[P.S2_STACK])
    return fallback


def forecast(config: FireSpreadConfig, *, grid: GeoGrid, reference_time: datetime, out_dir: str | Path,
             inputs: Mapping[str, Path] | None = None, synthetic: bool = False,
             progress: Callable[[str], None] | None = None, name: str = "") -> dict[str, Path]:
    """Run one fire-spread forecast and write its products.

    Parameters
    ----------
    config
        The forecast's parameters (a workflow's ``fire_spread`` section).
    grid
        The grid to forecast on (processing CRS, metres); see :func:`forecast_grid`.
    reference_time
        Clock origin (timezone-aware): the arrival rasters store minutes since it.
    out_dir
        Folder the products are written under (``rasters/``, ``work/``, ``quicklooks/``).
    inputs
        Products of earlier stages by name (:mod:`geofire.products`), all optional:
        ``active_fire``, ``burned_area``, ``fire_vectors``, ``fire_summary`` (ignition and the
        smoke-plume wind), ``ndvi`` or ``s2_stack`` (fuel from NDVI), ``road_mask``
        (roads that do not burn).
    synthetic
        Mark every output as synthetic.
    progress
        Called with one-line status messages.
    name
        The workflow (or place) name, in the quicklooks' titles.

    Returns
    -------
    dict of str to pathlib.Path
        The files written, by product name (``fire_arrival``, ``fire_spread_vectors``,
        ``fire_spread_summary`` and, with an ensemble, the quantiles and burn probabilities).

    Raises
    ------
    geofire.errors.InputDataError
        No ignition, an ignition outside the grid, or an unreadable input.
    """
    run = _Run(inputs or {}, reference_time, Path(out_dir), synthetic, progress or (lambda msg: None), name)
    return _forecast(run, config, grid)


# ---- ignition, fuel, wind ----------------------------------------------------------------------------------


def _minutes(t: datetime, ref: datetime) -> float:
    return (t - ref).total_seconds() / 60.0


def _read_mask(path: Path, grid: GeoGrid) -> np.ndarray:
    # masks code 1 = yes; 0 = no and 255 = unobserved (cloud/smoke): only 1 ignites
    return read_to_grid(path, grid, bands=[1], resampling="nearest")[0] == 1


def _summary(ctx: _Run) -> dict[str, Any]:
    p = ctx.inputs.get(P.FIRE_SUMMARY)
    if p is None or not Path(p).exists():
        return {}
    summary: dict[str, Any] = read_json_input(p, "the satellite fire summary")
    return summary


def _parse_time(s: str | None, fallback: datetime, what: str = "time") -> datetime:
    if not s:
        return fallback

    try:
        t = datetime.fromisoformat(str(s).replace("Z", "+00:00"))
    except ValueError as exc:
        raise InputDataError(f"{what}: {s!r} is not an ISO 8601 time (e.g. 2026-08-01T14:30:00Z)") from exc
    if t.tzinfo is None:
        raise InputDataError(f"{what}: {s!r} has no time zone; add one (e.g. 'Z' for UTC)")
    return t


#: One ignition source: start times (minutes, inf = not burning) and what it was, in words.
_Source = tuple[np.ndarray, str]


def _ignition(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid, firms: Any) -> tuple[np.ndarray, list[str]]:
    """Start times of every ignition source combined (earliest wins), and what was used."""
    ig = cfg.ignition
    sources: list[_Source] = []
    if ig.use_satellite:
        sources += _satellite_ignition(ctx, cfg, grid)
    if ig.points:
        sources.append(_point_ignition(ctx, cfg, grid))
    if ig.polygons is not None:
        sources.append(_polygon_ignition(ctx, cfg, grid))
    if firms is not None and len(firms) and ig.firms is not None:
        t = ((firms["time"] - ctx.reference_time).dt.total_seconds() / 60.0).to_numpy()
        sources.append((start_from_points(grid, firms.geometry.x, firms.geometry.y, t, radius_m=ig.firms.footprint_m),
                        f"{len(firms)} FIRMS hotspot(s)"))
    if not sources:
        raise InputDataError("fire_spread: no ignition. Give fire_spread.ignition.points / polygons / firms, or run "
                             "the satellite step (ignition.use_satellite) on a scene with detected fire.")
    used = [what for _, what in sources]
    t0 = combine_start(*(t for t, _ in sources))
    if not np.isfinite(t0).any():
        raise InputDataError(f"fire_spread: the ignition sources ({', '.join(used)}) fall outside the grid "
                             f"{tuple(round(b) for b in grid.bounds)} ({grid.crs.to_string()}); "
                             "check coordinates and CRS")
    return t0, used


def _satellite_ignition(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid) -> list[_Source]:
    """The satellite stage's fire at its observation time: the product rasters, else the
    polygons of the fire GeoPackage, else the fire source point."""
    ref = ctx.reference_time
    summ = _summary(ctx)
    t_obs = _minutes(_parse_time(summ.get("observed_at"), ref, "fire_summary observed_at"), ref)
    out: list[_Source] = []
    for name in (P.ACTIVE_FIRE, P.BURNED_AREA):
        if name in ctx.inputs and Path(ctx.inputs[name]).suffix.lower() in (".tif", ".tiff"):
            m = _read_mask(ctx.inputs[name], grid)
            if m.any():
                out.append((start_from_mask(m, t_obs), f"satellite {name} ({int(m.sum())} cells)"))
    if not out and P.FIRE_VECTORS in ctx.inputs:
        gpkg = Path(ctx.inputs[P.FIRE_VECTORS])
        layers = set(list_layers(gpkg)) if gpkg.exists() else set()
        for name in (P.ACTIVE_FIRE, P.BURNED_AREA):
            if name in layers:
                df = read_vectors(gpkg, f"satellite {name} polygons", layer=name, require_crs=False)
                if len(df) and df.crs is not None:
                    df = df.to_crs(grid.crs)
                    out.append((start_from_geometries(grid, df.geometry, [t_obs] * len(df)),
                                f"satellite {name} polygons ({len(df)})"))
    src = summ.get("fire_source")
    if not out and src and src.get("x") is not None:
        out.append((start_from_points(grid, [src["x"]], [src["y"]], [t_obs], radius_m=cfg.ignition.radius_m),
                    "satellite fire source"))
    return out


def _point_ignition(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid) -> _Source:
    ref = ctx.reference_time
    xs, ys, ts = [], [], []
    for p in cfg.ignition.points:
        if p.lon is not None:
            pt = to_crs(shapely.Point(p.lon, p.lat), "EPSG:4326", grid.crs)
            xs.append(pt.x)
            ys.append(pt.y)
        else:
            xs.append(p.x)
            ys.append(p.y)
        ts.append(_minutes(p.time or ref, ref))
    return (start_from_points(grid, xs, ys, ts, radius_m=cfg.ignition.radius_m),
            f"{len(cfg.ignition.points)} point(s)")


def _polygon_ignition(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid) -> _Source:
    ig, ref = cfg.ignition, ctx.reference_time
    assert ig.polygons is not None
    df = read_vectors(ig.polygons, "ignition polygons", crs=grid.crs)
    if ig.polygons_time_field:
        if ig.polygons_time_field not in df.columns:
            raise InputDataError(f"{ig.polygons}: no attribute {ig.polygons_time_field!r} "
                                 f"(has {list(df.columns)})")
        what = f"{ig.polygons}: attribute {ig.polygons_time_field!r}"
        ts = [_minutes(_parse_time(str(v), ref, what), ref) for v in df[ig.polygons_time_field]]
    else:
        ts = [_minutes(ig.polygons_time or ref, ref)] * len(df)
    return start_from_geometries(grid, df.geometry, ts), f"{len(df)} polygon(s) from {Path(ig.polygons).name}"


def _fuel(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid) -> tuple[np.ndarray, str, float | None]:
    fc = cfg.fuel
    if fc.raster is not None:
        codes = read_to_grid(fc.raster, grid, bands=[1], resampling="nearest", dtype="int32")[0]
        coverage = _coverage(codes != 0, fc.raster, grid, "fire_spread.fuel.raster")
        for c in np.unique(codes):
            if c != 0:  # 0 = nodata / outside: not burnable
                fuels.get_fuel_model(int(c))  # raises ConfigError naming an unknown code
        codes = np.where(codes == 0, 99, codes).astype("int16")
        src = f"fuel raster {Path(fc.raster).name}"
    elif fc.landcover is not None:
        classes = read_to_grid(fc.landcover, grid, bands=[1], resampling="nearest", dtype="int32")[0]
        mapping: dict[int, int | str] = dict(fc.landcover_map or fuels.WORLDCOVER_TO_FUEL)
        # 0 = nodata / outside the file (and WorldCover's "no data"), unless the mapping has a class 0
        valid = (classes != 0) if 0 not in mapping else np.isfinite(
            read_to_grid(fc.landcover, grid, bands=[1], resampling="nearest")[0])
        coverage = _coverage(valid, fc.landcover, grid, "fire_spread.fuel.landcover")
        codes = fuels.fuel_codes_from_classes(classes, mapping,
                                              default=fc.model, what=str(fc.landcover))
        src = f"land cover {Path(fc.landcover).name}"
    elif fc.from_ndvi:
        ndvi = None
        if P.NDVI in ctx.inputs:
            ndvi_path = ctx.inputs[P.NDVI]
            ndvi = read_to_grid(ndvi_path, grid, bands=[1])[0]
        elif P.S2_STACK in ctx.inputs:
            ndvi_path = ctx.inputs[P.S2_STACK]
            ndvi = _ndvi_from_stack(ndvi_path, grid)
        if ndvi is None:
            raise InputDataError("fire_spread.fuel.from_ndvi: no NDVI available (needs the satellite step's ndvi "
                                 "raster or s2_stack with B04 and B08)")
        coverage = _coverage(np.isfinite(ndvi), ndvi_path, grid, "fire_spread.fuel.from_ndvi: NDVI of")
        classes = tuple((float(b), f) for b, f in (fc.ndvi_classes or fuels.DEFAULT_NDVI_FUEL_CLASSES))
        codes = fuels.fuel_codes_from_ndvi(ndvi, classes)
        src = "NDVI classes"
    else:
        codes = np.full(grid.shape, fuels.get_fuel_model(fc.model).code, dtype="int16")
        src = f"uniform {fc.model}"
        coverage = None
    if not fc.roads_burn and P.ROAD_MASK in ctx.inputs:
        roads = _read_mask(ctx.inputs[P.ROAD_MASK], grid)
        codes = np.where(roads, 91, codes).astype("int16")
        src += " (roads do not burn)"
    return codes, src, coverage


def _lonlat_bounds(bounds: tuple[float, float, float, float], crs: Any) -> str:
    from rasterio.warp import transform_bounds

    w, s, e, n = transform_bounds(crs, "EPSG:4326", *bounds)
    return f"lon {w:.4f}..{e:.4f}, lat {s:.4f}..{n:.4f}"


def _coverage(valid: np.ndarray, path: str | Path, grid: GeoGrid, what: str, *,
              elsewhere: str = "not burnable") -> float:
    """Fraction of the grid where an input raster has values; an error when it has none.

    Parameters
    ----------
    valid
        Boolean array on ``grid``: True where the input has a value.
    path
        The input file (named in the messages).
    grid
        The forecast grid.
    what
        The workflow field the file comes from, e.g. ``"fire_spread.dem"``.
    elsewhere
        What the cells without a value become, for the warning.

    Returns
    -------
    float
        The covered fraction of the grid's cells, in (0, 1]; below :data:`MIN_COVERAGE` a
        warning is logged.

    Raises
    ------
    geofire.errors.InputDataError
        If the input has no value on the grid (it does not overlap it, or is all nodata there).
    """
    from rasterio.warp import transform_bounds

    frac = float(np.count_nonzero(valid)) / valid.size
    if frac > 0 and frac >= MIN_COVERAGE:
        return frac
    with open_raster(path) as ds:
        file_bounds, file_crs = tuple(ds.bounds), ds.crs
    where = (f"the file covers {_lonlat_bounds(file_bounds, file_crs)}, the grid "
             f"{_lonlat_bounds(grid.bounds, grid.crs)}") if file_crs is not None else (
             f"the file has no CRS; the grid covers {_lonlat_bounds(grid.bounds, grid.crs)}")
    if frac == 0:
        gx0, gy0, gx1, gy1 = grid.bounds
        fx0, fy0, fx1, fy1 = (transform_bounds(file_crs, grid.crs, *file_bounds)
                              if file_crs is not None else file_bounds)
        overlaps = fx0 < gx1 and gx0 < fx1 and fy0 < gy1 and gy0 < fy1
        why = "has only nodata on the forecast grid" if overlaps else "does not overlap the forecast grid"
        raise InputDataError(f"{what} {path} {why} ({where}); give a raster that covers the AOI")
    log.warning("%s %s has values on only %.0f %% of the forecast grid (%s); the rest is treated as %s",
                what, path, 100 * frac, where, elsewhere)
    return frac


def _ndvi_from_stack(path: Path, grid: GeoGrid) -> np.ndarray | None:
    """NDVI from the satellite step's band stack (the roads stage's helper: NaN where
    NIR + Red <= 0), or None when the stack has no B04/B08."""

    try:
        return ndvi_from_s2_stack(path, grid)
    except MissingBandsError:
        return None


def _wind(ctx: _Run, cfg: FireSpreadConfig) -> tuple[Any, str]:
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


def _moisture(cfg: FireSpreadConfig):
    m = FuelMoisture.scenario(cfg.moisture.scenario)
    over = {k: v for k, v in cfg.moisture.model_dump().items() if k != "scenario" and v is not None}
    return replace(m, **over)


def _firms(cfg: FireSpreadConfig, grid: GeoGrid, ref: datetime):
    fc = cfg.ignition.firms
    if fc is None:
        return None, None

    g = read_firms(fc.path, grid.crs, min_confidence=fc.min_confidence)
    until = fc.until or ref
    sel = g["time"] <= until
    if fc.start is not None:
        sel &= g["time"] >= fc.start
    return g[sel].reset_index(drop=True), g


def _isochrone_times(cfg: FireSpreadConfig, t0: np.ndarray) -> list[float]:
    horizon = cfg.horizon_h * 60.0
    n = int(math.floor(horizon / cfg.isochrone_interval_min + 1e-9))
    times = [k * cfg.isochrone_interval_min for k in range(1, n + 1)]
    if np.isfinite(t0).any() and np.nanmin(np.where(np.isfinite(t0), t0, np.nan)) <= 0:
        times = [0.0, *times]
    return times


# ---- the forecast ---------------------------------------------------------------------------------


def _forecast(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid) -> dict[str, Path]:
    ref = ctx.reference_time
    firms, _ = _firms(cfg, grid, ref)
    ctx.progress("fire_spread: ignition, fuel, wind")
    t0, ign_used = _ignition(ctx, cfg, grid, _ignition_hotspots(cfg, firms))
    fuel, fuel_src, fuel_coverage = _fuel(ctx, cfg, grid)
    wind, wind_note = _wind(ctx, cfg)
    summary: dict[str, Any] = {"model": cfg.model, "reference_time": ref.strftime("%Y-%m-%dT%H:%M:%SZ"),
                               "horizon_h": cfg.horizon_h, "ignition": ign_used, "fuel": fuel_src, "wind": wind_note,
                               "grid": {"shape": list(grid.shape), "cell_size_m": grid.cell_size,
                                        "crs": grid.crs.to_string()}}
    if fuel_coverage is not None:
        summary["fuel_coverage"] = round(fuel_coverage, 4)
    tags = {"UNITS": "minutes since reference_time", "REFERENCE_TIME": summary["reference_time"],
            "MODEL": cfg.model, "SYNTHETIC": str(bool(ctx.synthetic))}
    outputs: dict[str, Path] = {}
    if cfg.model == "ca":
        arrival = _run_ca(cfg, grid, fuel, t0, wind)
        summary["ca"] = cfg.ca.model_dump()
    else:
        arrival, t0 = _run_rothermel(ctx, cfg, grid, fuel, t0, wind, firms, summary, tags, outputs)
    outputs[P.FIRE_ARRIVAL] = write_raster(ctx.path("rasters/fire_arrival.tif"), arrival, grid,
                                           descriptions=["fire_arrival"], tags=tags)
    times = _isochrone_times(cfg, t0)
    iso = isochrones(arrival, grid, times, ref)
    outputs[P.FIRE_SPREAD_VECTORS] = write_isochrones(ctx.path("work/fire_spread.gpkg"), iso)
    if cfg.quicklooks:
        ctx.progress("fire_spread: quicklooks")
        quicklook_frames(arrival, grid, times, ctx.path("quicklooks"), ref, synthetic=ctx.synthetic, name=ctx.name)
    summary["burned_area_ha"] = float(np.isfinite(arrival).sum() * grid.res[0] * grid.res[1] / 1e4)
    summary["isochrones"] = len(iso)
    outputs[P.FIRE_SPREAD_SUMMARY] = write_json(ctx.path("work/fire_spread.json"), summary)
    return outputs


def _ignition_hotspots(cfg: FireSpreadConfig, firms: Any) -> Any:
    """The hotspots that ignite: with FIRMS calibration only those of the first window (the
    later ones are the perimeter the spread is calibrated against)."""
    cc = cfg.calibration
    if cc is None or not cc.from_firms or firms is None or not len(firms):
        return firms
    t_first = firms["time"].min()
    return firms[firms["time"] < t_first + timedelta(hours=cc.ignition_window_h)]


def _run_rothermel(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid, fuel: np.ndarray, t0: np.ndarray, wind: Any,
                   firms: Any, summary: dict[str, Any], tags: dict[str, Any],
                   outputs: dict[str, Path]) -> tuple[np.ndarray, np.ndarray]:
    """The physical model (calibrated and with an ensemble when configured): the arrival
    raster and the start times it ran from (a calibration may restart them)."""
    tan_s = up = None
    if cfg.dem is not None:
        dem = read_to_grid(cfg.dem, grid, bands=[1])[0]
        coverage = _coverage(np.isfinite(dem), cfg.dem, grid, "fire_spread.dem", elsewhere="flat ground")
        tan_s, up = slope_from_dem(dem, grid.cell_size)
        summary["dem"] = Path(cfg.dem).name
        summary["dem_coverage"] = round(coverage, 4)
    inp = SpreadInputs(fuel, grid.cell_size, _moisture(cfg), tan_s, up, adjustment=cfg.adjustment)
    if cfg.calibration is not None:
        ctx.progress("fire_spread: calibrating the adjustment factor")
        inp, t0, summary["calibration"] = _calibrate(ctx, cfg, grid, inp, wind, t0, firms)
    ctx.progress("fire_spread: arrival times")
    horizon = cfg.horizon_h * 60.0
    arr = spread_arrival(inp, wind, t0, max_time_min=horizon, stencil_radius=cfg.stencil_radius,
                         slowness=build_slowness(inp, wind))
    if cfg.ensemble.members > 0:
        summary["ensemble"] = _ensemble(ctx, cfg, grid, inp, wind, t0, tags, outputs)
    return np.where(np.isfinite(arr), arr, np.nan).astype("float32"), t0


def _ensemble(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid, inp: SpreadInputs, wind: Any, t0: np.ndarray,
              tags: dict[str, Any], outputs: dict[str, Path]) -> dict[str, Any]:
    """Run the ensemble; write its arrival quantiles and burn probabilities into ``outputs``."""
    e = cfg.ensemble
    horizon = cfg.horizon_h * 60.0
    spec = EnsembleSpec(e.members, e.seed, e.wind_speed_sigma, e.wind_direction_sd_deg, e.adjustment_sigma,
                        e.bin_min, e.max_bins)
    res = run_ensemble(inp, wind, t0, max_time_min=horizon, spec=spec, stencil_radius=cfg.stencil_radius,
                       progress=lambda i, n: ctx.progress(f"fire_spread: ensemble member {i}/{n}"))
    for q, name in ((0.1, P.FIRE_ARRIVAL_P10), (0.5, P.FIRE_ARRIVAL_P50), (0.9, P.FIRE_ARRIVAL_P90)):
        outputs[name] = write_raster(ctx.path(f"rasters/{name}.tif"), res.quantile(q), grid,
                                     descriptions=[name], tags={**tags, "QUANTILE": q, "MEMBERS": e.members})
    for h in e.probability_hours:
        if h * 60.0 > horizon + 1e-9:
            log.warning("ensemble.probability_hours: %g h is beyond horizon_h=%g; skipped", h, cfg.horizon_h)
            continue
        name = P.burn_probability(h)
        outputs[name] = write_raster(ctx.path(f"rasters/{name}.tif"), res.burn_probability(h * 60.0), grid,
                                     descriptions=[name], tags={**tags, "UNITS": "probability",
                                                                "HOURS": h, "MEMBERS": e.members})
    return {"members": e.members, "seed": e.seed, "parameters": res.parameters}


def _calibrate(ctx: _Run, cfg: FireSpreadConfig, grid: GeoGrid, inp: Any, wind: Any, t0: np.ndarray, firms: Any):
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
        df = read_vectors(cc.perimeter, "observed perimeter polygons")
        observed = np.isfinite(start_from_geometries(grid, df.to_crs(grid.crs).geometry, [0.0] * len(df)))
        what = Path(cc.perimeter).name

    res = calibrate_adjustment(inp, wind, t0, observed, t_obs, bounds=cc.bounds, stencil_radius=cfg.stencil_radius)
    inp2 = replace(inp, adjustment=np.asarray(inp.adjustment) * res.factor)
    t_new = restart_start_time(observed, t_obs, previous=t0) if cc.restart else t0
    info = {"observed": what, "observed_at": t_obs_dt.strftime("%Y-%m-%dT%H:%M:%SZ"), "factor": res.factor,
            "iou_before": res.iou_before, "iou_after": res.iou_after, "restarted": cc.restart}
    return inp2, t_new, info


def _run_ca(cfg: FireSpreadConfig, grid: GeoGrid, fuel: np.ndarray, t0: np.ndarray, wind: Any) -> np.ndarray:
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

