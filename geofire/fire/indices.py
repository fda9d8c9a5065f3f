"""Spectral indices for vegetation and burn mapping (reflectance in, float32 out, NaN-safe).

Formulas (Sentinel-2 band numbers):

* NDVI  = (B08 - B04) / (B08 + B04)                    Rouse et al. (1974)
* NBR   = (NIR - B12) / (NIR + B12), NIR = B8A or B08   Key & Benson (2006), FIREMON LA
* NBR2  = (B11 - B12) / (B11 + B12)                    USGS Landsat spectral indices guide (2017)
* BAIS2 = (1 - sqrt(B06 * B07 * B8A / B04)) * ((B12 - B8A) / sqrt(B12 + B8A) + 1)
                                                      Filipponi (2018), Proc. ECRS-2, 2(7):364
* dNBR  = NBR_pre - NBR_post                           Key & Benson (2006)
* RdNBR = dNBR / sqrt(|NBR_pre|)                       Miller & Thode (2007), RSE 109:66-80
  (with NBR in the unscaled -1..1 form; |NBR_pre| floored at 0.001 as in Miller & Thode to
  avoid division by zero)
* RBR   = dNBR / (NBR_pre + 1.001)                     Parks, Dillon & Miller (2014), Remote
  Sens. 6:1827 (their dNBR/(NBR_pre/1000 + 1.001) with NBR x 1000, here unscaled)
* dNBR2 = NBR2_pre - NBR2_post                         the same difference of NBR2
* MIRBI = 10 B12 - 9.8 B11 + 2                         Trigg & Flasse (2001), IJRS 22:2641
* BAIM  = 1 / ((0.05 - NIR)^2 + (0.2 - B12)^2)         Martin, Gomez & Chuvieco (2006), Proc.
  5th Int. Workshop Remote Sens. GIS Forest Fire: the inverse squared distance to the char
  convergence point in NIR / long-SWIR space, built for Mediterranean burned areas
* NDSI  = (B03 - B11) / (B03 + B11)                    Dozier (1989), RSE 28:9
* NDWI  = (B03 - NIR) / (B03 + NIR)                    McFeeters (1996), IJRS 17:1425

USGS dNBR severity classes (Key & Benson 2006, FIREMON LA, dNBR x 1000 ranges -500..-251
enhanced regrowth high, -250..-101 enhanced regrowth low, -100..+99 unburned, +100..+269 low,
+270..+439 moderate-low, +440..+659 moderate-high, +660..+1300 high severity). Continuous
dNBR takes the class whose lower bound (-0.25, -0.10, 0.10, 0.27, 0.44, 0.66) it reaches.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from geofire.errors import MissingBandsError

__all__ = [
    "normalized_difference",
    "ndvi",
    "nbr",
    "nbr2",
    "bais2",
    "dnbr",
    "rdnbr",
    "rbr",
    "dnbr2",
    "mirbi",
    "baim",
    "ndsi",
    "ndwi",
    "dnbr_classes",
    "DNBR_CLASS_NAMES",
    "DNBR_BREAKS",
    "nir_band",
]

#: Lower bounds of the USGS classes 1..6 (class 0 below the first break).
DNBR_BREAKS = (-0.25, -0.10, 0.10, 0.27, 0.44, 0.66)
DNBR_CLASS_NAMES = (
    "enhanced regrowth, high",
    "enhanced regrowth, low",
    "unburned",
    "low severity",
    "moderate-low severity",
    "moderate-high severity",
    "high severity",
)


def _f(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype="float32")


def normalized_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(a - b) / (a + b); NaN where the sum is 0 or an input is NaN."""
    a, b = _f(a), _f(b)
    s = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / s
    out[s == 0] = np.nan
    return out


def _need(bands: Mapping[str, np.ndarray], names: list[str], what: str) -> None:
    if not all(n in bands for n in names):
        raise MissingBandsError(names, list(bands), what)


def nir_band(bands: Mapping[str, np.ndarray], prefer: str = "B8A") -> str:
    """The NIR band to use: ``prefer`` if present, else B8A, else B08."""
    for b in (prefer, "B8A", "B08"):
        if b in bands:
            return b
    raise MissingBandsError(["B8A"], list(bands), "a NIR band (B8A or B08)")


def ndvi(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    _need(bands, ["B04", "B08"], "NDVI")
    return normalized_difference(bands["B08"], bands["B04"])


def nbr(bands: Mapping[str, np.ndarray], nir: str = "B8A") -> np.ndarray:
    n = nir_band(bands, nir)
    _need(bands, [n, "B12"], "NBR")
    return normalized_difference(bands[n], bands["B12"])


def nbr2(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    _need(bands, ["B11", "B12"], "NBR2")
    return normalized_difference(bands["B11"], bands["B12"])


def bais2(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    _need(bands, ["B04", "B06", "B07", "B8A", "B12"], "BAIS2")
    b4, b6, b7, b8a, b12 = (_f(bands[k]) for k in ("B04", "B06", "B07", "B8A", "B12"))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (1.0 - np.sqrt(b6 * b7 * b8a / b4)) * ((b12 - b8a) / np.sqrt(b12 + b8a) + 1.0)
    out[~np.isfinite(out)] = np.nan
    return out.astype("float32")


def dnbr(nbr_pre: np.ndarray, nbr_post: np.ndarray) -> np.ndarray:
    return (_f(nbr_pre) - _f(nbr_post)).astype("float32")


def rdnbr(nbr_pre: np.ndarray, nbr_post: np.ndarray) -> np.ndarray:
    pre = _f(nbr_pre)
    d = dnbr(pre, nbr_post)
    return (d / np.sqrt(np.maximum(np.abs(pre), 0.001))).astype("float32")


def rbr(nbr_pre: np.ndarray, nbr_post: np.ndarray) -> np.ndarray:
    """Relativized burn ratio (Parks et al. 2014): dNBR / (NBR_pre + 1.001), NBR unscaled."""
    pre = _f(nbr_pre)
    return (dnbr(pre, nbr_post) / (pre + 1.001)).astype("float32")


def dnbr2(nbr2_pre: np.ndarray, nbr2_post: np.ndarray) -> np.ndarray:
    """dNBR2 = NBR2_pre - NBR2_post (NBR2 of each date from :func:`nbr2`)."""
    return (_f(nbr2_pre) - _f(nbr2_post)).astype("float32")


def mirbi(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    """Mid-infrared burn index (Trigg & Flasse 2001): 10 B12 - 9.8 B11 + 2 (reflectance)."""
    _need(bands, ["B11", "B12"], "MIRBI")
    return (10.0 * _f(bands["B12"]) - 9.8 * _f(bands["B11"]) + 2.0).astype("float32")


def baim(bands: Mapping[str, np.ndarray], nir: str = "B8A") -> np.ndarray:
    """BAIM (Martin et al. 2006): 1 / ((0.05 - NIR)^2 + (0.2 - B12)^2), reflectance in."""
    n = nir_band(bands, nir)
    _need(bands, [n, "B12"], "BAIM")
    d2 = (0.05 - _f(bands[n])) ** 2 + (0.2 - _f(bands["B12"])) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 1.0 / d2
    out[~np.isfinite(out)] = np.nan
    return out.astype("float32")


def ndsi(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    """Normalised difference snow index (B03 - B11)/(B03 + B11)."""
    _need(bands, ["B03", "B11"], "NDSI")
    return normalized_difference(bands["B03"], bands["B11"])


def ndwi(bands: Mapping[str, np.ndarray], nir: str = "B08") -> np.ndarray:
    """McFeeters NDWI (B03 - NIR)/(B03 + NIR), NIR = ``nir`` if present, else B8A / B08."""
    n = nir_band(bands, nir)
    _need(bands, ["B03", n], "NDWI")
    return normalized_difference(bands["B03"], bands[n])


def dnbr_classes(d: np.ndarray) -> np.ndarray:
    """USGS severity class 0..6 (see :data:`DNBR_CLASS_NAMES`); 255 where dNBR is NaN."""
    d = _f(d)
    cls = np.digitize(d, np.asarray(DNBR_BREAKS, dtype=d.dtype)).astype("uint8")
    cls[~np.isfinite(d)] = 255
    return cls
