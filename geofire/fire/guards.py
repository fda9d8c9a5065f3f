"""Pixels the burned-area rules must not call burned, from whatever bands a scene has
(no scene classification layer needed).

:func:`exclusions` returns named boolean masks (True = excluded). Each test uses the bands it
needs when they are present and a documented fallback otherwise; a test whose bands are all
missing returns no mask. Reflectance is unitless (0..1).

* ``nodata``: any band not finite, or every band <= 0 (a fill value).
* ``cloud``: with B02 and B11, bright in the blue *and* at 1.6 um: B02 > 0.20 and
  B11 > 0.20 and not snow (clouds scatter all wavelengths; snow is dark at 1.6 um; bare
  soils are dark in the blue, char is dark everywhere), plus cirrus B10 > 0.012 where B10
  (L1C) exists, the cirrus threshold of Sen2Cor (ESA Sen2Cor ATBD). With
  ``cloud_model="s2cloudless"``, the ten L1C bands it takes (B01, B02, B04, B05, B08, B8A,
  B09, B10, B11, B12) and the optional package installed (it bundles its LightGBM model;
  omnicloudmask downloads its weights at run time, so it is not offered), its probability
  > 0.4 (the package's default threshold) is added; opt-in, so results never depend on
  what happens to be installed.
  Without B02 a cloud cannot be told from bright bare ground by its spectrum: no cloud
  mask; the ``bare`` test below then keeps bright pixels out of the burned area.
* ``shadow``: cloud or terrain shadow, dark in every SWIR band present and in the NIR:
  B12 < 0.04 and B11 < 0.06 and NIR < 0.12 (shaded vegetation keeps its band ratios but
  loses brightness; char stays at B12 >= 0.05, Trigg & Flasse 2001). A geometric shadow
  projection needs the sun angles and a cloud height: not done.
* ``snow``: NDSI = (B03 - B11)/(B03 + B11) > 0.40 and B03 > 0.10 (and NIR > 0.11 where
  present), the MODIS / Sentinel-2 snow test (Dozier 1989, RSE 28:9; Hall et al. 1995,
  RSE 54:127). Without B03: snow is far brighter in the NIR than at 1.6 / 2.2 um, which no
  vegetated, bare or burned surface is: NIR > 0.30 and B11 < 0.25 NIR (or, without B11,
  NIR > 0.50 and B12 < 0.15 NIR: dense crops reach NIR 0.5 at B12 / NIR ~ 0.13). Without
  a NIR band either: a pixel dark at 1.6 um (B11 < 0.10) is excluded as possible snow,
  ice or water (char stays above: B11 >= 0.108 everywhere in the real BC C50929 burn).
* ``water``: NDWI = (B03 - NIR)/(B03 + NIR) > 0 (McFeeters 1996, IJRS 17:1425); without
  B03, B12 < 0.03 and NIR < 0.05 (or B11 < 0.05): open water absorbs the NIR and SWIR.
* ``bare``: bright bare rock, soil and built-up surfaces, and without B02 also clouds:
  NIR > 0.25 and B12 > 0.25 (char and ash stay below 0.2 in the NIR; Chuvieco et al. 2002,
  IJRS 23:5103, the char convergence point NIR 0.06); with B11 and B12 only: B11 > 0.40.

``snow``, ``cloud``, ``shadow`` and ``nodata`` hide the ground (:data:`HIDES_GROUND`): the
burned area calls them unobserved. ``water`` and ``bare`` are observed and not burnable.
"""

from __future__ import annotations

import importlib.util
import logging
from collections.abc import Mapping

import numpy as np

from geofire.fire.indices import normalized_difference as _nd

__all__ = ["exclusions", "HIDES_GROUND", "S2CLOUDLESS_BANDS", "s2cloudless_available"]

log = logging.getLogger(__name__)

#: reasons whose pixels are unobserved (the ground is not seen); the others are observed, not burnable
HIDES_GROUND = frozenset({"nodata", "snow", "cloud", "shadow"})

#: the L1C bands the s2cloudless model takes, in its order
S2CLOUDLESS_BANDS = ("B01", "B02", "B04", "B05", "B08", "B8A", "B09", "B10", "B11", "B12")


def _f(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype="float32")


def _nir(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    for b in ("B8A", "B08"):
        if b in bands:
            return _f(bands[b])
    return None


def s2cloudless_available() -> bool:
    """Whether the optional ``s2cloudless`` package can be imported."""
    return importlib.util.find_spec("s2cloudless") is not None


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
        if nir is not None and "B11" in bands:
            return (nir > 0.30) & (_f(bands["B11"]) < 0.25 * nir)
        if nir is not None and "B12" in bands:
            return (nir > 0.50) & (_f(bands["B12"]) < 0.15 * nir)
        if "B11" in bands:
            return _f(bands["B11"]) < 0.10
    return None


def water(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Open water (see the module docstring); None without the bands of any test."""
    nir = _nir(bands)
    with np.errstate(invalid="ignore"):
        if "B03" in bands and nir is not None:
            return _nd(bands["B03"], nir) > 0.0
        if "B12" in bands and (nir is not None or "B11" in bands):
            dark = nir < 0.05 if nir is not None else _f(bands["B11"]) < 0.05
            return dark & (_f(bands["B12"]) < 0.03)
    return None


def cloud(bands: Mapping[str, np.ndarray], snow_mask: np.ndarray | None = None,
          cloud_model: str | None = None) -> np.ndarray | None:
    """Opaque cloud and cirrus (see the module docstring); None without B02 + B11 or B10."""
    m: np.ndarray | None = None
    with np.errstate(invalid="ignore"):
        if "B02" in bands and "B11" in bands:
            m = (_f(bands["B02"]) > 0.20) & (_f(bands["B11"]) > 0.20)
            if snow_mask is not None:
                m &= ~snow_mask
        if "B10" in bands:
            ci = _f(bands["B10"]) > 0.012
            m = ci if m is None else m | ci
    if cloud_model == "s2cloudless" and all(b in bands for b in S2CLOUDLESS_BANDS) and s2cloudless_available():
        prob = _s2cloudless_probability(bands)
        if prob is not None:
            m = prob > 0.4 if m is None else m | (prob > 0.4)
    return m


def _s2cloudless_probability(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """s2cloudless cloud probability (0..1), None when the model cannot run."""
    try:
        from s2cloudless import S2PixelCloudDetector
    except ImportError:  # pragma: no cover - checked by s2cloudless_available
        return None
    stack = np.stack([_f(bands[b]) for b in S2CLOUDLESS_BANDS], axis=-1)[np.newaxis]
    try:
        det = S2PixelCloudDetector(threshold=0.4, average_over=0, dilation_size=0, all_bands=False)
        return np.asarray(det.get_cloud_probability_maps(np.nan_to_num(stack, nan=0.0)))[0].astype("float32")
    except Exception as exc:  # the optional model failed: the spectral tests stand alone
        log.warning("s2cloudless could not run (%s): spectral cloud test only", exc)
        return None


def shadow(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Dark shadow (see the module docstring); None without B12 and a NIR or B11 band."""
    nir = _nir(bands)
    if "B12" not in bands or (nir is None and "B11" not in bands):
        return None
    with np.errstate(invalid="ignore"):
        m = _f(bands["B12"]) < 0.04
        if "B11" in bands:
            m &= _f(bands["B11"]) < 0.06
        if nir is not None:
            m &= nir < 0.12
    return m


def bare(bands: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Bright bare ground, built-up and (without B02) cloud; None without the bands."""
    nir = _nir(bands)
    with np.errstate(invalid="ignore"):
        if nir is not None and "B12" in bands:
            return (nir > 0.25) & (_f(bands["B12"]) > 0.25)
        if "B11" in bands and "B12" in bands:
            return _f(bands["B11"]) > 0.40
    return None


def exclusions(bands: Mapping[str, np.ndarray], *, cloud_model: str | None = None) -> dict[str, np.ndarray]:
    """Named exclusion masks from whatever bands exist (True = excluded).

    Parameters
    ----------
    bands : mapping of str to ndarray
        Reflectance (unitless), canonical band names, 2-D arrays of one shape.
    cloud_model : str, optional
        ``"s2cloudless"``: add the s2cloudless probability test where it can run.

    Returns
    -------
    dict of str to ndarray of bool
        Reason -> mask for the tests the bands allow (``nodata`` always; then ``snow``,
        ``cloud``, ``shadow``, ``water``, ``bare`` where their bands exist). A pixel may be
        in several masks.
    """
    out: dict[str, np.ndarray] = {"nodata": nodata(bands)}
    sn = snow(bands)
    found = {"snow": sn, "cloud": cloud(bands, sn, cloud_model), "shadow": shadow(bands), "water": water(bands),
             "bare": bare(bands)}
    out.update({k: v for k, v in found.items() if v is not None})
    if "water" in out and sn is not None:
        out["water"] = out["water"] & ~sn  # snow is bright in the green too: it is snow, not water
    return out


def split(excl: Mapping[str, np.ndarray], shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(hides the ground, observed but not burnable) of :func:`exclusions`' masks."""
    hidden = np.zeros(shape, dtype=bool)
    unburnable = np.zeros(shape, dtype=bool)
    for k, m in excl.items():
        if k in HIDES_GROUND:
            hidden |= m
        else:
            unburnable |= m
    return hidden, unburnable & ~hidden
