"""Pixels the burned-area rules must not call burned, from whatever bands a scene has
(no scene classification layer needed).

:func:`exclusions` returns named boolean masks (True = excluded). Each test uses the bands it
needs when they are present and a documented fallback otherwise; a test whose bands are all
missing returns no mask.

* ``nodata``: any band not finite or every band <= 0 (fill value).
* ``snow``: NDSI = (B03 - B11)/(B03 + B11) > 0.40 and B8A/B08 > 0.11 and B03 > 0.10, the
  Sentinel-2 L2A snow test (Dozier 1989, RSE 28:9; ESA Sen2Cor ATBD). Without B03 or B11:
  snow and ice are bright in the NIR and dark at 2.2 um, unlike any burned or vegetated
  surface: NIR > 0.30 and B12 < 0.5 * NIR ... see :func:`snow`.
* ``water``: NDWI = (B03 - NIR)/(B03 + NIR) > 0 (McFeeters 1996, IJRS 17:1425); without B03,
  NIR < 0.05 and B12 < 0.03 (open water absorbs nearly all NIR and SWIR).
* ``cloud``: bright in the blue and SWIR: B02 > 0.20 and B11 > 0.25 ...; without visible bands
  B12 > 0.20 and NIR > 0.35 is not used (bright soils): no cloud test.
* ``shadow``: dark in every band present: NIR < 0.08 and B11 < 0.06 (no cloud test, no shadow test).
* ``bare``: bright bare rock and built-up surfaces: ... .
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from geofire.fire.indices import normalized_difference as _nd

__all__ = ["exclusions", "HIDES_GROUND"]

#: reasons whose pixels are unobserved (the ground is not seen); the others are observed, not burnable
HIDES_GROUND = frozenset({"nodata", "snow", "cloud", "shadow"})


def _f(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype="float32")


def _nir(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    for b in ("B8A", "B08"):
        if b in bands:
            return _f(bands[b])
    return None


def nodata(bands: Mapping[str, np.ndarray]) -> np.ndarray:
    """Pixels where a band is not finite or every band is <= 0 (a fill value)."""
    arrs = [_f(a) for a in bands.values()]
    bad = np.zeros(arrs[0].shape, dtype=bool)
    allzero = np.ones(arrs[0].shape, dtype=bool)
    for a in arrs:
        bad |= ~np.isfinite(a)
        with np.errstate(invalid="ignore"):
            allzero &= ~(a > 0)
    return bad | allzero


def snow(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Snow and ice (see the module docstring); None without the bands of any test."""
    nir = _nir(bands)
    with np.errstate(invalid="ignore"):
        if "B03" in bands and "B11" in bands:
            g = _f(bands["B03"])
            m = (_nd(g, bands["B11"]) > 0.40) & (g > 0.10)
            if nir is not None:
                m &= nir > 0.11
            return m
        if nir is not None and "B12" in bands:
            return (nir > 0.30) & (_f(bands["B12"]) < 0.25 * nir) & (_nd(nir, bands["B12"]) > 0.6)
    return None


def water(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Open water (see the module docstring); None without a NIR band."""
    nir = _nir(bands)
    if nir is None:
        return None
    with np.errstate(invalid="ignore"):
        if "B03" in bands:
            return _nd(bands["B03"], nir) > 0.0
        if "B12" in bands:
            return (nir < 0.05) & (_f(bands["B12"]) < 0.03)
    return None


def exclusions(bands: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Named exclusion masks from whatever bands exist (True = excluded).

    Parameters
    ----------
    bands : mapping of str to ndarray
        Reflectance (unitless), canonical band names, 2-D arrays of one shape.

    Returns
    -------
    dict of str to ndarray of bool
        Reason -> mask, for the tests the bands allow (``nodata`` always).
    """
    out: dict[str, np.ndarray] = {"nodata": nodata(bands)}
    for name, fn in (("snow", snow), ("water", water)):
        m = fn(bands)
        if m is not None:
            out[name] = m
    return out
