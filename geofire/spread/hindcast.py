"""Hindcast against time-stamped hotspots (NASA FIRMS): calibrate on the first days, predict
the next days, score the prediction by the later hotspots.

Protocol (:func:`firms_hindcast`):

1. ignition: hotspots in ``[start, start + ignition_window)``, each a disc of radius
   ``footprint_m`` (MODIS pixels are ~1 km at nadir, so 500 m) burning from its time;
2. observed burned area at ``calib_end``: discs around every hotspot in ``[start, calib_end)``;
3. the spread adjustment factor is calibrated to that observation (IoU before/after);
4. restart from the observed area at ``calib_end`` and run the ensemble up to ``eval_end``
   with the calibrated factor;
5. score: a later hotspot (time in ``(calib_end, eval_end]``) is *hit* when a cell within
   ``footprint_m`` of it is inside the predicted P50 perimeter at the hotspot's time, i.e.
   ``P50 arrival <= hotspot time``; the **no-growth baseline** keeps the observed area of step 2.

Both fractions, and the predicted and baseline areas (a perimeter that covers everything hits
everything), are returned; ``details["near"]`` repeats the scores for the later hotspots within
``near_m`` of the observed area (the same fires; far hotspots are new ignitions no spread model
can predict).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from datetime import datetime, timedelta

import numpy as np

from geofire.errors import InputDataError
from geofire.grid import GeoGrid
from geofire.spread.ensemble import (
    EnsembleSpec,
    calibrate_adjustment,
    restart_start_time,
    run_ensemble,
)
from geofire.spread.ignition import start_from_points
from geofire.spread.model import SpreadInputs, WindSeries

__all__ = ["HindcastResult", "firms_hindcast"]

log = logging.getLogger(__name__)


@dataclass
class HindcastResult:
    calibrated_factor: float
    iou_before: float
    iou_after: float
    n_later: int
    hit_fraction_p50: float
    hit_fraction_baseline: float
    area_p50_km2: float
    area_baseline_km2: float
    details: dict = field(default_factory=dict)


def _disc_dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    r = int(math.ceil(radius_cells))
    if r <= 0:
        return mask
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return binary_dilation(mask, structure=(xx**2 + yy**2) <= radius_cells**2 + 1e-9)


def firms_hindcast(hotspots, grid: GeoGrid, *, start: datetime, calib_end: datetime, eval_end: datetime,
                   fuel: str | int = "TU5", moisture=None, wind: WindSeries | None = None,
                   ignition_window: timedelta = timedelta(days=1), footprint_m: float = 500.0,
                   ensemble: EnsembleSpec | None = None, near_m: float = 10_000.0) -> HindcastResult:
    """Run the protocol above on ``hotspots`` (GeoDataFrame from
    :func:`geofire.spread.ignition.read_firms`, in the grid CRS). Times in the model are
    minutes since ``start``."""
    from geofire.spread.rothermel import FuelMoisture

    if not (start < calib_end < eval_end):
        raise InputDataError(f"need start < calib_end < eval_end, got {start}, {calib_end}, {eval_end}")
    moisture = moisture or FuelMoisture.scenario("D1L1")
    wind = wind or WindSeries.constant(270.0, 5.0)
    spec = ensemble or EnsembleSpec(members=20, seed=2019, wind_direction_sd_deg=30.0)

    def mins(ts) -> np.ndarray:
        return np.array([(t - start).total_seconds() / 60.0 for t in ts], dtype="float64")

    x = hotspots.geometry.x.to_numpy()
    y = hotspots.geometry.y.to_numpy()
    t = mins(hotspots["time"].dt.to_pydatetime())
    t_cal = (calib_end - start).total_seconds() / 60.0
    t_end = (eval_end - start).total_seconds() / 60.0
    ign = (t >= 0) & (t < ignition_window.total_seconds() / 60.0)
    cal = (t >= 0) & (t < t_cal)
    later = (t > t_cal) & (t <= t_end)
    rows, cols = grid.index(x, y)
    inside = grid.contains_pixel(rows, cols)
    if not (ign & inside).any():
        raise InputDataError(f"no hotspot inside the grid between {start} and {start + ignition_window}")
    start_time = start_from_points(grid, x[ign], y[ign], t[ign], radius_m=footprint_m)
    observed = np.isfinite(start_from_points(grid, x[cal], y[cal], np.zeros(int(cal.sum())), radius_m=footprint_m))
    inp = SpreadInputs(np.full(grid.shape, _code(fuel), dtype="int16"), grid.cell_size, moisture)
    calib = calibrate_adjustment(inp, wind, start_time, observed, t_cal)
    # restart from the observation with the calibrated factor
    inp2 = SpreadInputs(inp.fuel, inp.cell_size, moisture, adjustment=calib.factor)
    t0 = restart_start_time(observed, t_cal)
    ens = run_ensemble(inp2, wind, t0, max_time_min=t_end, spec=spec)
    p50 = ens.quantile(0.5)
    r_f = footprint_m / grid.cell_size
    sel = later & inside
    hits_model = np.zeros(int(sel.sum()), dtype=bool)
    hits_base = np.zeros_like(hits_model)
    base_near = _disc_dilate(observed, r_f)
    # a hotspot is hit if some cell within the footprint has P50 arrival <= its time:
    # min-filter P50 over the footprint disc
    from scipy.ndimage import minimum_filter

    rr = int(math.ceil(r_f))
    yy, xx = np.mgrid[-rr:rr + 1, -rr:rr + 1]
    fp = (xx**2 + yy**2) <= r_f**2 + 1e-9
    p50_min = minimum_filter(np.where(np.isnan(p50), np.inf, p50), footprint=fp, mode="constant", cval=np.inf)
    for i, (r, c, tt) in enumerate(zip(rows[sel], cols[sel], t[sel], strict=False)):
        hits_model[i] = p50_min[r, c] <= tt
        hits_base[i] = base_near[r, c]
    n = int(sel.sum())
    # the same scores restricted to later hotspots near (<= near_m) the observed fire
    from scipy.ndimage import distance_transform_edt

    dist_m = distance_transform_edt(~observed) * grid.cell_size
    near = dist_m[rows[sel], cols[sel]] <= near_m
    near_scores = {"near_m": near_m, "n": int(near.sum()),
                   "hit_fraction_p50": float(hits_model[near].mean()) if near.any() else float("nan"),
                   "hit_fraction_baseline": float(hits_base[near].mean()) if near.any() else float("nan")}
    cell_km2 = grid.res[0] * grid.res[1] / 1e6
    res = HindcastResult(
        calibrated_factor=calib.factor, iou_before=calib.iou_before, iou_after=calib.iou_after, n_later=n,
        hit_fraction_p50=float(hits_model.mean()) if n else float("nan"),
        hit_fraction_baseline=float(hits_base.mean()) if n else float("nan"),
        area_p50_km2=float((np.isfinite(p50) & (p50 <= t_end)).sum() * cell_km2),
        area_baseline_km2=float(observed.sum() * cell_km2),
        details={"n_ignition": int((ign & inside).sum()), "n_calibration": int((cal & inside).sum()),
                 "near": near_scores, "scanned": calib.scanned, "members": spec.members, "p50": p50,
                 "observed": observed},
    )
    log.info("FIRMS hindcast: %d later hotspots, P50 hit %.2f vs no-growth %.2f", n, res.hit_fraction_p50,
             res.hit_fraction_baseline)
    return res


def _code(fuel: str | int) -> int:
    from geofire.spread.fuels import get_fuel_model

    return get_fuel_model(fuel).code
