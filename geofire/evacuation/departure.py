"""When households leave after the warning: departure-time curves from the evacuation literature.

* **Rayleigh** (Tweedie et al. 1986, "A methodology for estimating emergency evacuation
  times", The Social Science Journal 23(2): 189-204): the share departed ``t`` after the warning
  is ``F(t) = 1 - exp(-t^2 / (2 s^2))``; the mean delay is ``s * sqrt(pi / 2)``.
* **S-curve** (logistic; Radwan, Hobeika and Sivasailam 1985, ITE Journal 55(9): 25-30;
  reviewed in Murray-Tuite and Wolshon 2013, Transportation Research Part C 27: 25-45):
  ``F(t) = 1 / (1 + exp(-a (t - h)))`` with the half-loading time ``h`` = the mean delay and
  the slope ``a`` set so that 98 % have left by ``2 h`` (``a = ln(49) / h``); the curve is
  renormalised to start at 0 at the warning.
* **immediate**: everyone leaves at the warning.

The departures of ``n`` vehicles are the curve's quantiles at ``(i + 0.5) / n`` (deterministic:
the same inputs give the same plan).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

__all__ = ["Curve", "departure_delays", "share_departed"]

Curve = Literal["rayleigh", "s_curve", "immediate"]


def _s_slope(mean_delay_s: float) -> float:
    return math.log(49.0) / mean_delay_s


def share_departed(curve: Curve, t_s: np.ndarray, mean_delay_s: float) -> np.ndarray:
    """The share of households that have left ``t_s`` seconds after the warning.

    Parameters
    ----------
    curve
        ``rayleigh``, ``s_curve`` or ``immediate``.
    t_s
        Times after the warning, s.
    mean_delay_s
        Mean delay between warning and departure, s (> 0; ignored by ``immediate``).

    Returns
    -------
    numpy.ndarray
        ``F(t)`` in [0, 1] (0 before the warning).
    """
    t = np.maximum(np.asarray(t_s, float), 0.0)
    if curve == "immediate":
        return np.where(np.asarray(t_s, float) >= 0, 1.0, 0.0)
    if curve == "rayleigh":
        s = mean_delay_s / math.sqrt(math.pi / 2.0)
        return 1.0 - np.exp(-(t**2) / (2.0 * s * s))
    a, h = _s_slope(mean_delay_s), mean_delay_s
    f0 = 1.0 / (1.0 + math.exp(a * h))
    f = 1.0 / (1.0 + np.exp(-a * (t - h)))
    return (f - f0) / (1.0 - f0)


def departure_delays(curve: Curve, n: int, mean_delay_s: float) -> np.ndarray:
    """Departure delays after the warning of ``n`` vehicles: the curve's quantiles.

    Parameters
    ----------
    curve
        ``rayleigh``, ``s_curve`` or ``immediate``.
    n
        Number of vehicles.
    mean_delay_s
        Mean delay, s.

    Returns
    -------
    numpy.ndarray
        (n,) delays in s, ascending.
    """
    p = (np.arange(n) + 0.5) / max(n, 1)
    if curve == "immediate" or n == 0:
        return np.zeros(n)
    if curve == "rayleigh":
        s = mean_delay_s / math.sqrt(math.pi / 2.0)
        return s * np.sqrt(-2.0 * np.log1p(-p))
    a, h = _s_slope(mean_delay_s), mean_delay_s
    f0 = 1.0 / (1.0 + math.exp(a * h))
    f = f0 + p * (1.0 - f0)
    return np.maximum(h - np.log(1.0 / f - 1.0) / a, 0.0)
