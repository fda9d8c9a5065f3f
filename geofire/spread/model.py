"""Physical fire-spread model: Rothermel head rate + Anderson ellipse + minimum travel time.

Pipeline (per wind period):

1. fuel-model code per cell (:mod:`geofire.spread.fuels`), moisture, slope/aspect from a DEM;
2. for each fuel present: Rothermel no-wind rate and coefficients
   (:func:`geofire.spread.rothermel.surface_fire`);
3. mid-flame wind = WAF x 20-ft wind (10-m winds are divided by 1.15 first: Lawson & Armitage
   2008, "Weather guide for the Canadian Forest Fire Danger Rating System", and the
   1.15 factor of Turner & Lawson 1978); wind and slope factors combined as vectors give
   the head rate, its direction and the effective wind speed;
4. L/B from the effective mid-flame wind in mph (Anderson 1983), ellipse slowness, times a
   spread adjustment factor;
5. arrival times by :func:`geofire.spread.mtt.arrival_time`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from geofire.errors import ConfigError
from geofire.spread.fuels import get_fuel_model
from geofire.spread.rothermel import (
    FTMIN_PER_MPS,
    FuelMoisture,
    length_to_breadth,
    surface_fire,
    wind_adjustment_factor,
)

__all__ = ["WindPeriod", "WindSeries", "slope_from_dem", "SpreadInputs", "head_fire_field",
           "build_slowness", "spread_arrival", "WIND_10M_TO_20FT"]

log = logging.getLogger(__name__)

#: 20-ft wind = 10-m wind / 1.15 (Turner & Lawson 1978; Lawson & Armitage 2008).
WIND_10M_TO_20FT = 1.0 / 1.15
_FT_PER_M = 1.0 / 0.3048


@dataclass(frozen=True)
class WindPeriod:
    """Wind from ``start_min`` (minutes since the reference time) until the next period."""

    start_min: float
    from_deg: float
    speed_mps: float


@dataclass(frozen=True)
class WindSeries:
    """Spatially uniform wind, piecewise constant in time.

    Parameters
    ----------
    periods
        Wind periods in time order (at least one); each holds from its ``start_min`` until
        the next one starts (the first also before its start).
    height
        Where ``speed_mps`` is measured: ``"10m"`` (default: weather-station / reanalysis
        wind), ``"20ft"`` (US fire-weather convention), or ``"midflame"`` (used as is).
    waf
        Wind adjustment factor override; default per fuel model from its fuel-bed depth.

    Raises
    ------
    ConfigError
        If there is no period, the periods are out of order, a speed is negative or not
        finite, a direction is not finite, or ``height`` is unknown.
    """

    periods: tuple[WindPeriod, ...]
    height: str = "10m"
    waf: float | None = None

    def __post_init__(self) -> None:
        if not self.periods:
            raise ConfigError("the wind needs at least one period")
        starts = [p.start_min for p in self.periods]
        if starts != sorted(starts):
            raise ConfigError(f"wind periods must be in time order, got starts {starts}")
        for p in self.periods:
            if not (math.isfinite(p.speed_mps) and p.speed_mps >= 0 and math.isfinite(p.from_deg)):
                raise ConfigError(f"wind speed must be >= 0 m/s and direction finite, got {p}")
        if self.height not in ("10m", "20ft", "midflame"):
            raise ConfigError(f"wind height must be '10m', '20ft' or 'midflame', got {self.height!r}")

    @classmethod
    def constant(cls, from_deg: float, speed_mps: float, *, height: str = "10m",
                 waf: float | None = None) -> WindSeries:
        """A wind that does not change in time.

        Parameters
        ----------
        from_deg
            Direction the wind blows from, degrees clockwise from north.
        speed_mps
            Wind speed, m/s, measured at ``height``.
        height
            ``"10m"``, ``"20ft"`` or ``"midflame"`` (see the class).
        waf
            Wind adjustment factor override; default per fuel model.

        Returns
        -------
        WindSeries
            A series of one period covering all times.
        """
        return cls((WindPeriod(-math.inf, float(from_deg), float(speed_mps)),), height, waf)

    def perturbed(self, *, speed_factor: float = 1.0, direction_offset_deg: float = 0.0) -> WindSeries:
        return WindSeries(tuple(WindPeriod(p.start_min, p.from_deg + direction_offset_deg, p.speed_mps * speed_factor)
                                for p in self.periods), self.height, self.waf)

    def midflame_ftmin(self, speed_mps: float, fuel_depth_ft: float) -> float:
        if self.height == "midflame":
            return speed_mps * FTMIN_PER_MPS
        u20 = speed_mps * (WIND_10M_TO_20FT if self.height == "10m" else 1.0)
        waf = self.waf if self.waf is not None else wind_adjustment_factor(fuel_depth_ft)
        return u20 * waf * FTMIN_PER_MPS


def slope_from_dem(dem: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """(tan(slope), upslope direction in degrees clockwise from north) of a north-up DEM
    (metres) by central differences (``numpy.gradient``; NaNs become flat).

    Parameters
    ----------
    dem
        2-D elevation raster, metres, north-up; NaN cells are set to the mean elevation.
    cell_size
        Pixel size, metres.

    Returns
    -------
    tan_slope : numpy.ndarray
        tan(slope) per cell, float64 (rise over run).
    upslope_deg : numpy.ndarray
        Upslope direction per cell, degrees clockwise from north in [0, 360).

    Raises
    ------
    ConfigError
        If ``dem`` is not 2-D.
    """
    z = np.asarray(dem, dtype="float64")
    if z.ndim != 2:
        raise ConfigError(f"the DEM must be 2-D, got shape {z.shape}")
    z = np.where(np.isfinite(z), z, np.nanmean(z) if np.isfinite(z).any() else 0.0)
    dz_drow, dz_dcol = np.gradient(z, cell_size)
    dz_east, dz_north = dz_dcol, -dz_drow
    tan_slope = np.hypot(dz_east, dz_north)
    upslope = np.degrees(np.arctan2(dz_east, dz_north)) % 360.0
    return tan_slope, upslope


@dataclass
class SpreadInputs:
    """Everything the physical model needs on one grid (north-up, square cells).

    Parameters
    ----------
    fuel
        (H, W) integer fuel-model codes (:mod:`geofire.spread.fuels`).
    cell_size
        Pixel size, metres.
    moisture
        Dead and live fuel moisture, fractions of dry weight
        (:class:`geofire.spread.rothermel.FuelMoisture`).
    tan_slope
        (H, W) tan(slope), e.g. from :func:`slope_from_dem`; None = flat.
    upslope_deg
        (H, W) upslope direction, degrees clockwise from north.
    adjustment
        Spread-rate adjustment factor (> 0; scalar or (H, W)), e.g. calibrated.
    wind_limit
        Cap the effective mid-flame wind at ``0.9 I_R`` (Rothermel 1972).

    Raises
    ------
    ConfigError
        If ``fuel`` is not 2-D, a slope raster's shape differs from it, ``cell_size`` is not
        positive or ``adjustment`` is not positive.
    """

    fuel: np.ndarray  # int fuel-model codes (H, W)
    cell_size: float  # metres
    moisture: FuelMoisture = field(default_factory=FuelMoisture)
    tan_slope: np.ndarray | None = None
    upslope_deg: np.ndarray | None = None
    adjustment: float | np.ndarray = 1.0  # spread-rate adjustment factor (calibrated)
    wind_limit: bool = True

    def __post_init__(self) -> None:
        self.fuel = np.asarray(self.fuel)
        if self.fuel.ndim != 2:
            raise ConfigError(f"the fuel raster must be 2-D, got shape {self.fuel.shape}")
        for name in ("tan_slope", "upslope_deg"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != self.fuel.shape:
                raise ConfigError(f"{name} shape {np.shape(v)} differs from the fuel raster {self.fuel.shape}")
        if not self.cell_size > 0:
            raise ConfigError(f"cell_size must be > 0, got {self.cell_size}")
        if np.any(np.asarray(self.adjustment) <= 0):
            raise ConfigError("the spread adjustment factor must be > 0")


def head_fire_field(inp: SpreadInputs, wind_from_deg: float, speed_mps: float,
                    wind: WindSeries, rows: slice | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell (of the row block ``rows``, default all): head rate of spread (m/min), L/B,
    direction of maximum spread (deg). Without a DEM each fuel model is computed once."""
    rs = rows if rows is not None else slice(None)
    fuel = inp.fuel[rs]
    shape = fuel.shape
    ros = np.zeros(shape)
    lb = np.ones(shape)
    head = np.zeros(shape)
    wind_to = (wind_from_deg + 180.0) % 360.0
    for code in np.unique(fuel):
        fm = get_fuel_model(int(code))
        if not fm.burnable:
            continue
        sf = _surface_fire_cached(fm.code, inp.moisture)
        if not sf.burnable:
            continue
        m = fuel == code
        u = wind.midflame_ftmin(speed_mps, fm.depth_ft)
        if inp.tan_slope is None:
            r, d, ue = sf.head_spread(u, wind_towards_deg=wind_to, wind_limit=inp.wind_limit)
        else:
            tan_s = inp.tan_slope[rs][m]
            up = inp.upslope_deg[rs][m] if inp.upslope_deg is not None else np.zeros(tan_s.shape)
            r, d, ue = sf.head_spread(np.full(tan_s.shape, u), tan_slope=tan_s,
                                      wind_towards_deg=np.full(tan_s.shape, wind_to),
                                      upslope_deg=up, wind_limit=inp.wind_limit)
        ros[m] = np.asarray(r) * 0.3048  # ft/min -> m/min
        head[m] = d
        lb[m] = length_to_breadth(np.asarray(ue) / 88.0)  # ft/min -> mph
    return ros, lb, head


_SF_CACHE: dict[tuple[int, FuelMoisture], object] = {}


def _surface_fire_cached(code: int, moisture: FuelMoisture):
    key = (code, moisture)
    if key not in _SF_CACHE:
        if len(_SF_CACHE) > 4096:
            _SF_CACHE.clear()
        _SF_CACHE[key] = surface_fire(code, moisture)
    return _SF_CACHE[key]


def build_slowness(inp: SpreadInputs, wind: WindSeries, *,
                   block_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Slowness ``(P, 3, H, W)`` float32 and period start times (P,) for the solver, computed
    in row blocks of about a million cells to bound the temporary memory.

    Parameters
    ----------
    inp
        Fuel, moisture, terrain and adjustment on the grid.
    wind
        The wind; one slowness field per period.
    block_rows
        Rows per block; default about 2**20 cells per block.

    Returns
    -------
    slowness : numpy.ndarray
        (P, 3, H, W) float32 ellipse slowness coefficients (s0, sx, sy), min/m;
        ``s0 = inf`` in non-burnable cells.
    period_start : numpy.ndarray
        (P,) float64 period start times, minutes; the first is ``-inf``.
    """
    from geofire.spread.mtt import ellipse_slowness

    h, w = inp.fuel.shape
    step = block_rows or max(1, (1 << 20) // max(w, 1))
    adj = np.asarray(inp.adjustment, dtype="float64")
    out = np.empty((len(wind.periods), 3, h, w), dtype="float32")
    for i, p in enumerate(wind.periods):
        for r0 in range(0, h, step):
            rs = slice(r0, min(h, r0 + step))
            ros, lb, head = head_fire_field(inp, p.from_deg, p.speed_mps, wind, rows=rs)
            out[i, :, rs] = ellipse_slowness(ros, lb, head, adj[rs] if adj.ndim == 2 else adj)
    starts = np.array([p.start_min for p in wind.periods], dtype="float64")
    starts[0] = -np.inf
    return out, starts


def spread_arrival(inp: SpreadInputs, wind: WindSeries, start_time: np.ndarray, *, max_time_min: float,
                   stencil_radius: int = 3, any_angle: bool = True,
                   slowness: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Arrival time in minutes (float64, ``inf`` = not reached by ``max_time_min``).

    Parameters
    ----------
    inp
        Fuel, moisture, terrain and adjustment on the grid.
    wind
        The wind (its period starts in the same minutes as ``start_time``).
    start_time
        (H, W) minutes at which cells are burning (ignition / observed fire / already burned
        area); ``inf`` elsewhere.
    max_time_min
        Stop the spread at this time, minutes.
    stencil_radius
        Neighbourhood radius of the minimum-travel-time stencil, cells (3 = 32 neighbours).
    any_angle
        Use the any-angle anchors that remove the stencil's direction error.
    slowness
        Precomputed ``build_slowness(inp, wind)`` output, to reuse across runs.

    Returns
    -------
    numpy.ndarray
        (H, W) float64 arrival time, minutes; ``inf`` where not reached.
    """
    from geofire.spread.mtt import arrival_time

    s, starts = slowness if slowness is not None else build_slowness(inp, wind)
    return arrival_time(s, start_time, cell_size=inp.cell_size, period_start=starts, max_time=max_time_min,
                        stencil_radius=stencil_radius, any_angle=any_angle)
