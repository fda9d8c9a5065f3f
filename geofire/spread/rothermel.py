"""Rothermel (1972) surface rate of spread, wind adjustment and fire-shape (L/B) relations.

Equations follow Rothermel (1972, USDA For. Serv. RP INT-115) with the revisions of Albini
(1976, GTR INT-30: size-class weighting of net loads, live-fuel moisture of extinction) as
used by BehavePlus and summarised by Andrews (2018, GTR RMRS-371, Tables 5-7). Internally
the model works in its native units (ft, lb, Btu, min); the public helpers also take and
return SI (m/min, m/s).

Sign conventions: directions are degrees clockwise from north; ``wind_towards_deg`` is where
the wind blows to (= ``wind_from_deg + 180``); ``upslope_deg`` the direction of steepest ascent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from geofire.errors import ConfigError
from geofire.spread.fuels import TONS_PER_ACRE_TO_LB_PER_FT2, FuelModel, get_fuel_model

__all__ = [
    "FuelMoisture", "SurfaceFire", "surface_fire", "length_to_breadth", "eccentricity",
    "wind_adjustment_factor", "FT_PER_M", "MPH_PER_MPS", "FTMIN_PER_MPS",
]

FT_PER_M = 1.0 / 0.3048
MPH_PER_MPS = 3600.0 / 1609.344
FTMIN_PER_MPS = 60.0 * FT_PER_M
_RHO_P = 32.0  # oven-dry particle density, lb/ft3 (Rothermel 1972)
_S_T = 0.0555  # total mineral content
_S_E = 0.010  # effective (silica-free) mineral content
_SAV_10H, _SAV_100H = 109.0, 30.0


@dataclass(frozen=True)
class FuelMoisture:
    """Fuel moisture contents as fractions of dry weight (0.06 = 6 %)."""

    dead_1h: float = 0.06
    dead_10h: float = 0.07
    dead_100h: float = 0.08
    live_herb: float = 0.60
    live_woody: float = 0.90

    #: Scott & Burgan (2005, Table 4) moisture scenarios: D1..D4 dead (1/10/100-h) and L1..L4
    #: live (herb/woody), combined as e.g. "D1L1" (very low dead, fully cured herb).
    @classmethod
    def scenario(cls, name: str) -> FuelMoisture:
        dead = {"D1": (0.03, 0.04, 0.05), "D2": (0.06, 0.07, 0.08), "D3": (0.09, 0.10, 0.11),
                "D4": (0.12, 0.13, 0.14)}
        live = {"L1": (0.30, 0.60), "L2": (0.60, 0.90), "L3": (0.90, 1.20), "L4": (1.20, 1.50)}
        n = name.upper()
        if len(n) != 4 or n[:2] not in dead or n[2:] not in live:
            raise ConfigError(f"unknown moisture scenario {name!r}; use D1..D4 followed by L1..L4, e.g. 'D2L2'")
        return cls(*dead[n[:2]], *live[n[2:]])

    def __post_init__(self) -> None:
        for k in ("dead_1h", "dead_10h", "dead_100h", "live_herb", "live_woody"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0.0 <= v <= 3.0):
                raise ConfigError(f"fuel moisture {k}={v} must be a fraction of dry weight in [0, 3] "
                                  "(0.06 means 6 %)")


def length_to_breadth(midflame_wind_mph: float | np.ndarray) -> float | np.ndarray:
    """Fire length-to-breadth ratio of Anderson (1983, RP INT-305), mid-flame wind in **mph**:

    ``L/B = min(8, 0.936 exp(0.1147 U) + 0.461 exp(-0.0692 U) - 0.397)``.

    At U = 3.62 mph this gives 1.380. (Other published variants use 0.2566 and 0.1548 with
    U in m/s; feeding mph into those, as ELMFIRE's verification case does, gives 2.236.)
    """
    u = np.maximum(np.asarray(midflame_wind_mph, dtype="float64"), 0.0)
    lb = np.minimum(8.0, 0.936 * np.exp(0.1147 * u) + 0.461 * np.exp(-0.0692 * u) - 0.397)
    lb = np.maximum(lb, 1.0)
    return float(lb) if np.ndim(lb) == 0 else lb


def eccentricity(lb: float | np.ndarray) -> float | np.ndarray:
    """Ellipse eccentricity ``sqrt(1 - 1/LB^2)``."""
    lbv = np.maximum(np.asarray(lb, dtype="float64"), 1.0)
    e = np.sqrt(1.0 - 1.0 / lbv**2)
    return float(e) if np.ndim(e) == 0 else e


def wind_adjustment_factor(fuel_depth_ft: float, *, canopy_cover: float = 0.0, canopy_height_ft: float = 0.0,
                           crown_ratio: float = 0.0) -> float:
    """Wind adjustment factor from the 20-ft wind to mid-flame height.

    Unsheltered (canopy cover <= 5 %): ``1.83 / ln((20 + 0.36 H) / (0.13 H))`` with H the fuel-bed
    depth in ft (Albini & Baughman 1979; Andrews 2012, GTR RMRS-266, eq. 6). Sheltered:
    ``0.555 / (sqrt(f H_c) ln((20 + 0.36 H_c) / (0.13 H_c)))`` with crown fill
    ``f = cc * crown_ratio / 3`` (Andrews 2012, eq. 7).
    """
    if canopy_cover > 0.05 and canopy_height_ft > 0:
        f = canopy_cover * max(crown_ratio, 1e-6) / 3.0
        hc = canopy_height_ft
        return 0.555 / (math.sqrt(f * hc) * math.log((20.0 + 0.36 * hc) / (0.13 * hc)))
    h = fuel_depth_ft
    if h <= 0:
        return 0.0
    return 1.83 / math.log((20.0 + 0.36 * h) / (0.13 * h))


def _size_class(sav: float) -> int:
    """Albini (1976) SAV size classes used for the g_ij weights."""
    for i, lim in enumerate((1200.0, 192.0, 96.0, 48.0, 16.0)):
        if sav >= lim:
            return i
    return 5


@dataclass(frozen=True)
class SurfaceFire:
    """No-wind, no-slope Rothermel fire for one fuel model and moisture, plus the wind and
    slope coefficients to scale it (Rothermel 1972 eqs. 47-53; Andrews 2018 Table 7)."""

    fuel: FuelModel
    ros0_ftmin: float
    reaction_intensity: float  # Btu/ft2/min
    sigma: float  # characteristic SAV, 1/ft
    beta: float  # packing ratio
    beta_ratio: float  # beta / beta_op
    wind_c: float
    wind_b: float
    wind_e: float
    depth_ft: float

    @property
    def burnable(self) -> bool:
        return self.ros0_ftmin > 0

    def phi_wind(self, midflame_wind_ftmin: float | np.ndarray) -> float | np.ndarray:
        """Wind factor ``C U^B (beta/beta_op)^-E`` (U in ft/min)."""
        u = np.maximum(np.asarray(midflame_wind_ftmin, dtype="float64"), 0.0)
        out = self.wind_c * u**self.wind_b * self.beta_ratio ** (-self.wind_e)
        return float(out) if np.ndim(out) == 0 else out

    def phi_slope(self, tan_slope: float | np.ndarray) -> float | np.ndarray:
        """Slope factor ``5.275 beta^-0.3 tan^2(slope)``."""
        t = np.asarray(tan_slope, dtype="float64")
        out = 5.275 * self.beta ** (-0.3) * t * t
        return float(out) if np.ndim(out) == 0 else out

    def wind_for_phi(self, phi: float | np.ndarray) -> float | np.ndarray:
        """Inverse of :meth:`phi_wind`: the (effective) wind speed in ft/min giving ``phi``."""
        p = np.maximum(np.asarray(phi, dtype="float64"), 0.0)
        out = (p * self.beta_ratio**self.wind_e / self.wind_c) ** (1.0 / self.wind_b)
        return float(out) if np.ndim(out) == 0 else out

    def head_spread(self, midflame_wind_ftmin: float | np.ndarray, *, tan_slope: float | np.ndarray = 0.0,
                    wind_towards_deg: float | np.ndarray = 0.0, upslope_deg: float | np.ndarray = 0.0,
                    wind_limit: bool = True) -> tuple[Any, Any, Any]:
        """Head fire: (rate of spread ft/min, direction of maximum spread deg, effective
        mid-flame wind ft/min). Wind and slope factors are added as vectors (Rothermel 1983,
        GTR INT-143; BehavePlus's direction of maximum spread); with ``wind_limit`` the
        effective wind is capped at ``0.9 I_R`` (Rothermel 1972)."""
        return _head(self, np.asarray(midflame_wind_ftmin, dtype="float64"), np.asarray(tan_slope, dtype="float64"),
                     np.asarray(wind_towards_deg, dtype="float64"), np.asarray(upslope_deg, dtype="float64"),
                     wind_limit)


def _head(sf: SurfaceFire, u: np.ndarray, tan_slope: np.ndarray, wind_to: np.ndarray, upslope: np.ndarray,
          wind_limit: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised head-fire computation (see :meth:`SurfaceFire.head_spread`)."""
    if not sf.burnable:
        z = np.zeros(np.broadcast(u, tan_slope, wind_to, upslope).shape)
        return (z, z, z) if z.ndim else (0.0, 0.0, 0.0)  # type: ignore[return-value]
    pw = np.asarray(sf.phi_wind(u))
    ps = np.asarray(sf.phi_slope(tan_slope))
    aw, asl = np.radians(wind_to), np.radians(upslope)
    x = pw * np.sin(aw) + ps * np.sin(asl)
    y = pw * np.cos(aw) + ps * np.cos(asl)
    phi = np.hypot(x, y)
    direction = np.degrees(np.arctan2(x, y)) % 360.0
    ue = np.asarray(sf.wind_for_phi(phi))
    if wind_limit:
        ulim = 0.9 * sf.reaction_intensity
        over = ue > ulim
        if np.any(over):
            ue = np.where(over, ulim, ue)
            phi = np.where(over, np.asarray(sf.phi_wind(ulim)), phi)
    ros = sf.ros0_ftmin * (1.0 + phi)
    if ros.ndim == 0:
        return float(ros), float(direction), float(ue)  # type: ignore[return-value]
    return ros, direction, ue


def surface_fire(fuel: FuelModel | str | int, moisture: FuelMoisture | None = None) -> SurfaceFire:
    """Rothermel no-wind/no-slope spread for ``fuel`` at ``moisture`` (default
    :class:`FuelMoisture`)."""
    fm = get_fuel_model(fuel)
    m = moisture or FuelMoisture()
    if not fm.burnable:
        return SurfaceFire(fm, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    k = TONS_PER_ACRE_TO_LB_PER_FT2
    w1, w10, w100, wlh, wlw = (x * k for x in fm.load_tpa)
    s1, sh, sw = fm.sav
    wdh = 0.0
    if fm.dynamic and wlh > 0:
        # herb curing (Scott & Burgan 2005, p. 11): 30 % moisture -> fully cured, 120 % -> green
        cured = min(1.0, max(0.0, 1.0 - (m.live_herb - 0.30) / 0.90))
        wdh, wlh = wlh * cured, wlh * (1.0 - cured)
    dead = [(w1, s1, m.dead_1h), (w10, _SAV_10H, m.dead_10h), (w100, _SAV_100H, m.dead_100h), (wdh, sh, m.dead_1h)]
    live = [(wlh, sh, m.live_herb), (wlw, sw, m.live_woody)]
    dead = [c for c in dead if c[0] > 0 and c[1] > 0]
    live = [c for c in live if c[0] > 0 and c[1] > 0]
    cats = [c for c in (dead, live) if c]
    area = [[w * s / _RHO_P for w, s, _ in cat] for cat in cats]
    a_i = [sum(a) for a in area]
    a_t = sum(a_i)
    f_ij = [[a / ai for a in ar] for ar, ai in zip(area, a_i, strict=False)]
    f_i = [ai / a_t for ai in a_i]
    sigma_i = [sum(f * s for f, (_, s, _) in zip(fij, cat, strict=False)) for fij, cat in zip(f_ij, cats, strict=False)]
    sigma = sum(f * s for f, s in zip(f_i, sigma_i, strict=False))
    total_load = w1 + w10 + w100 + wdh + wlh + wlw
    rho_b = total_load / fm.depth_ft
    beta = rho_b / _RHO_P
    beta_op = 3.348 * sigma ** (-0.8189)
    beta_ratio = beta / beta_op
    gamma_max = sigma**1.5 / (495.0 + 0.0594 * sigma**1.5)
    a_exp = 133.0 * sigma ** (-0.7913)
    gamma = gamma_max * beta_ratio**a_exp * math.exp(a_exp * (1.0 - beta_ratio))
    # moisture of extinction: dead from the model, live from Albini (1976) eq. (88 revised)
    mx_dead = fm.mx_dead_pct / 100.0
    mx = [mx_dead, mx_dead]
    if live and dead:
        dfac = sum(w * math.exp(-138.0 / s) for w, s, _ in dead)
        lfac = sum(w * math.exp(-500.0 / s) for w, s, _ in live)
        mf_dead = sum(w * math.exp(-138.0 / s) * mo for w, s, mo in dead) / dfac
        mx[1] = max(mx_dead, 2.9 * (dfac / lfac) * (1.0 - mf_dead / mx_dead) - 0.226)
    cat_mx = [mx[0] if cat is dead else mx[1] for cat in cats]
    eta_s = min(1.0, 0.174 * _S_E ** (-0.19))
    ir = 0.0
    heat_sink = 0.0
    for cat, fij, fi, mxi in zip(cats, f_ij, f_i, cat_mx, strict=False):
        classes = [_size_class(s) for _, s, _ in cat]
        g = [sum(f for f, c2 in zip(fij, classes, strict=False) if c2 == c) for c in classes]
        wn = sum(gj * w * (1.0 - _S_T) for gj, (w, _, _) in zip(g, cat, strict=False))
        mf = sum(f * mo for f, (_, _, mo) in zip(fij, cat, strict=False))
        r = min(1.0, mf / mxi) if mxi > 0 else 1.0
        eta_m = 1.0 - 2.59 * r + 5.11 * r**2 - 3.52 * r**3
        ir += wn * fm.heat_btu_lb * eta_m * eta_s
        heat_sink += fi * sum(f * math.exp(-138.0 / s) * (250.0 + 1116.0 * mo)
                              for f, (_, s, mo) in zip(fij, cat, strict=False))
    ir *= gamma
    xi = math.exp((0.792 + 0.681 * sigma**0.5) * (beta + 0.1)) / (192.0 + 0.2595 * sigma)
    ros0 = ir * xi / (rho_b * heat_sink) if heat_sink > 0 else 0.0
    c = 7.47 * math.exp(-0.133 * sigma**0.55)
    b = 0.02526 * sigma**0.54
    e = 0.715 * math.exp(-3.59e-4 * sigma)
    return SurfaceFire(fm, max(ros0, 0.0), ir, sigma, beta, beta_ratio, c, b, e, fm.depth_ft)
