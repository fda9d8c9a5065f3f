"""Ensembles of the physical model and calibration of the spread adjustment factor.

Ensemble members perturb the wind speed (log-normal factor), the wind direction (normal
offset) and the spread adjustment factor (log-normal), each member drawing from its own child
of one ``numpy.random.SeedSequence``, so results are reproducible and independent of the
number of workers. Aggregates are *running*: a per-cell histogram of arrival times on fixed
bins (uint16 counts), from which P(burned by t) and arrival quantiles are read; no member's
raster is kept.

Quantiles: the empirical CDF per cell is known exactly at the bin edges; between edges it is
linearly interpolated, so a quantile is exact to within one bin (default 5 min; longer spans
use coarser bins so that at most ``max_bins`` = 288 are kept: 578 bytes per cell).

Calibration: the scalar adjustment factor that maximises the IoU between the modelled burned
area at the observation time and an observed perimeter (log-spaced scan, then a finer scan
around the best value); the run can then restart from the observed perimeter.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from geofire.errors import ConfigError
from geofire.spread.model import SpreadInputs, WindSeries, spread_arrival

__all__ = ["EnsembleSpec", "EnsembleResult", "run_ensemble", "iou", "CalibrationResult",
           "calibrate_adjustment", "restart_start_time"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EnsembleSpec:
    """Ensemble size and perturbations.

    Defaults follow typical forecast-wind uncertainty (about +-20 % speed, 15 deg direction).

    Parameters
    ----------
    members
        Number of members, 1 to 65535.
    seed
        Seed of the ``numpy.random.SeedSequence`` the members draw from.
    wind_speed_sigma
        Sigma of ln(speed factor), >= 0.
    wind_direction_sd_deg
        Standard deviation of the direction offset, degrees, >= 0.
    adjustment_sigma
        Sigma of ln(adjustment factor), >= 0.
    bin_min
        Width of the arrival-time histogram bins, minutes (widened for long spans).
    max_bins
        Most histogram bins kept per cell (bounds the memory: 2 bytes per bin and cell).

    Raises
    ------
    ConfigError
        If a value is out of the ranges above.
    """

    members: int = 20
    seed: int = 0
    wind_speed_sigma: float = 0.2
    wind_direction_sd_deg: float = 15.0
    adjustment_sigma: float = 0.2
    bin_min: float = 5.0
    max_bins: int = 288

    def __post_init__(self) -> None:
        if self.members < 1 or self.members > 65535:
            raise ConfigError(f"ensemble members must be 1..65535, got {self.members}")
        if min(self.wind_speed_sigma, self.wind_direction_sd_deg, self.adjustment_sigma) < 0:
            raise ConfigError("ensemble perturbation sizes must be >= 0")
        if not self.bin_min > 0:
            raise ConfigError(f"ensemble bin_min must be > 0, got {self.bin_min}")
        if self.max_bins < 1:
            raise ConfigError(f"ensemble max_bins must be >= 1, got {self.max_bins}")

    def member_parameters(self) -> list[dict[str, float]]:
        """Per member: speed factor, direction offset (deg), adjustment factor."""
        out = []
        for child in np.random.SeedSequence(self.seed).spawn(self.members):
            rng = np.random.default_rng(child)
            z = rng.standard_normal(3)
            out.append({"speed_factor": float(math.exp(self.wind_speed_sigma * z[0])),
                        "direction_offset_deg": float(self.wind_direction_sd_deg * z[1]),
                        "adjustment_factor": float(math.exp(self.adjustment_sigma * z[2]))})
        return out


@dataclass
class EnsembleResult:
    """Aggregates of an ensemble run (times in minutes since the reference time)."""

    members: int
    edges: np.ndarray  # bin edges (K+1,)
    counts: np.ndarray  # uint16 (K+1, H, W): members arrived by edges[k] (cumulative)
    parameters: list[dict[str, float]] = field(default_factory=list)

    def burn_probability(self, t_min: float) -> np.ndarray:
        """P(burned by ``t_min``) per cell (float32, linear in time between bin edges)."""
        k = np.searchsorted(self.edges, t_min, side="right") - 1
        if k < 0:
            return np.zeros(self.counts.shape[1:], dtype="float32")
        if k >= len(self.edges) - 1:
            return (self.counts[-1] / self.members).astype("float32")
        f = (t_min - self.edges[k]) / (self.edges[k + 1] - self.edges[k])
        c = (1 - f) * self.counts[k] + f * self.counts[k + 1]
        return (c / self.members).astype("float32")

    def quantile(self, q: float) -> np.ndarray:
        """Arrival-time quantile ``q`` per cell (float32 minutes, NaN where fewer than
        ``q`` of the members arrive within the horizon)."""
        if not 0 < q < 1:
            raise ConfigError(f"quantile must be in (0, 1), got {q}")
        need = q * self.members
        cum = self.counts
        reached = cum[-1] >= need
        # first edge index with cum >= need
        k = np.argmax(cum >= need, axis=0)
        k0 = np.maximum(k - 1, 0)
        c1 = np.take_along_axis(cum, k[None], 0)[0].astype("float64")
        c0 = np.take_along_axis(cum, k0[None], 0)[0].astype("float64")
        e1, e0 = self.edges[k], self.edges[k0]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(c1 > c0, (need - c0) / (c1 - c0), 1.0)
        t = np.where(k == 0, self.edges[0], e0 + np.clip(frac, 0, 1) * (e1 - e0))
        return np.where(reached, t, np.nan).astype("float32")


def run_ensemble(inp: SpreadInputs, wind: WindSeries, start_time: np.ndarray, *, max_time_min: float,
                 spec: EnsembleSpec, stencil_radius: int = 3,
                 progress: Callable[[int, int], None] | None = None) -> EnsembleResult:
    """Run ``spec.members`` perturbed members, keeping only running counts.

    Parameters
    ----------
    inp
        The unperturbed model inputs.
    wind
        The unperturbed wind.
    start_time
        (H, W) minutes at which cells are burning; ``inf`` elsewhere.
    max_time_min
        End of the forecast, minutes.
    spec
        Ensemble size and perturbations.
    stencil_radius
        Neighbourhood radius of the minimum-travel-time stencil, cells.
    progress
        Callable given (members done, members) after each member.

    Returns
    -------
    EnsembleResult
        Cumulative per-cell arrival histograms on the bin edges, and the member parameters.

    Raises
    ------
    ConfigError
        If no cell has a finite start time.
    """
    finite = start_time[np.isfinite(start_time)]
    if finite.size == 0:
        raise ConfigError("no ignition for the ensemble: every start time is infinite")
    t_lo = float(finite.min())
    span = max(max_time_min - t_lo, 1e-9)
    bin_min = max(spec.bin_min, span / spec.max_bins)  # bound the memory: (max_bins+1) x 2 bytes per cell
    if bin_min > spec.bin_min:
        log.info("ensemble: %.0f min span -> bins of %.1f min (max_bins=%d)", span, bin_min, spec.max_bins)
    t_lo = math.floor(t_lo / bin_min) * bin_min
    n_bins = max(1, math.ceil((max_time_min - t_lo) / bin_min - 1e-9))
    edges = t_lo + bin_min * np.arange(n_bins + 1, dtype="float64")
    hist = np.zeros((n_bins + 1, *start_time.shape), dtype="uint16")
    params = spec.member_parameters()
    base_adj = np.asarray(inp.adjustment)
    for i, p in enumerate(params):
        w = wind.perturbed(speed_factor=p["speed_factor"], direction_offset_deg=p["direction_offset_deg"])
        member = replace(inp, adjustment=base_adj * p["adjustment_factor"])
        a = spread_arrival(member, w, start_time, max_time_min=max_time_min, stencil_radius=stencil_radius)
        m = np.isfinite(a)
        # bin index: first edge >= arrival
        idx = np.clip(np.ceil((a[m] - t_lo) / bin_min).astype("int64"), 0, n_bins)
        rows, cols = np.nonzero(m)
        np.add.at(hist, (idx, rows, cols), 1)
        if progress is not None:
            progress(i + 1, spec.members)
    np.cumsum(hist, axis=0, out=hist)
    return EnsembleResult(spec.members, edges, hist, params)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean rasters (1.0 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


@dataclass(frozen=True)
class CalibrationResult:
    factor: float  # calibrated adjustment (multiplies the prior adjustment)
    iou_before: float  # with factor 1
    iou_after: float
    scanned: tuple[tuple[float, float], ...]  # (factor, IoU) pairs evaluated


def calibrate_adjustment(inp: SpreadInputs, wind: WindSeries, start_time: np.ndarray, observed: np.ndarray,
                         observed_at_min: float, *, bounds: Sequence[float] = (0.05, 20.0), n_coarse: int = 19,
                         n_fine: int = 9, stencil_radius: int = 3) -> CalibrationResult:
    """Find the adjustment factor ``f`` maximising IoU(arrival(f) <= t_obs, observed).

    The modelled burned area at ``observed_at_min`` includes the cells already burning at the
    start. Ties go to the factor closest to 1 (the prior).

    Parameters
    ----------
    inp
        Model inputs; ``f`` multiplies their ``adjustment``.
    wind
        The wind.
    start_time
        (H, W) minutes at which cells are burning; ``inf`` elsewhere.
    observed
        (H, W) boolean observed burned area.
    observed_at_min
        Observation time, minutes (after the earliest start time).
    bounds
        (low, high) range of ``f``, with 0 < low < 1 < high.
    n_coarse
        Number of log-spaced factors of the first scan.
    n_fine
        Number of factors of each of the two finer scans around the best one.
    stencil_radius
        Neighbourhood radius of the minimum-travel-time stencil, cells.

    Returns
    -------
    CalibrationResult
        The best factor, the IoU with factor 1 and with it, and every (factor, IoU) scanned.

    Raises
    ------
    ConfigError
        If ``observed`` does not match the grid or is empty, ``observed_at_min`` is not after
        the ignition, or ``bounds`` is invalid.
    """
    obs = np.asarray(observed, dtype=bool)
    if obs.shape != start_time.shape:
        raise ConfigError(f"observed perimeter raster {obs.shape} does not match the grid {start_time.shape}")
    if not obs.any():
        raise ConfigError("the observed perimeter covers no cell of the grid; check its CRS and extent")
    finite = start_time[np.isfinite(start_time)]
    if finite.size and observed_at_min <= finite.min():
        raise ConfigError(f"the observed perimeter time ({observed_at_min:.0f} min) is not after the ignition "
                          f"({finite.min():.0f} min); calibration needs a later observation")
    lo, hi = float(bounds[0]), float(bounds[1])
    if not 0 < lo < 1 < hi:
        raise ConfigError(f"calibration bounds must satisfy 0 < low < 1 < high, got {bounds}")
    base = np.asarray(inp.adjustment)
    cache: dict[float, float] = {}

    def score(f: float) -> float:
        f = float(f)
        if f not in cache:
            a = spread_arrival(replace(inp, adjustment=base * f), wind, start_time, max_time_min=observed_at_min,
                               stencil_radius=stencil_radius)
            cache[f] = iou(a <= observed_at_min, obs)
        return cache[f]

    before = score(1.0)
    grid = np.exp(np.linspace(math.log(lo), math.log(hi), n_coarse))
    for f in grid:
        score(f)
    best = max(cache, key=lambda f: (cache[f], -abs(math.log(f))))
    step = (math.log(hi) - math.log(lo)) / (n_coarse - 1)
    for _level in range(2):  # two successively finer scans around the best factor
        for f in np.exp(np.linspace(math.log(best) - step, math.log(best) + step, n_fine)):
            if lo <= f <= hi:
                score(f)
        best = max(cache, key=lambda f: (cache[f], -abs(math.log(f))))
        step /= (n_fine - 1) / 2
    log.info("calibrated spread adjustment factor %.3g: IoU %.3f -> %.3f", best, before, cache[best])
    return CalibrationResult(best, before, cache[best], tuple(sorted(cache.items())))


def restart_start_time(observed: np.ndarray, observed_at_min: float,
                       previous: np.ndarray | None = None) -> np.ndarray:
    """Start-time raster for a restart from an observed perimeter: observed cells burn at the
    observation time (earlier known ignitions inside keep their times)."""
    obs = np.asarray(observed, dtype=bool)
    t0 = np.full(obs.shape, np.inf)
    t0[obs] = observed_at_min
    if previous is not None:
        t0 = np.where(obs & np.isfinite(previous), np.minimum(previous, observed_at_min), t0)
    return t0
