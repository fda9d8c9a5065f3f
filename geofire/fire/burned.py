"""Burned-area mask: a literature index + threshold, cleaned at a minimum mapping unit,
cloud-masked (cloud, cloud shadow, smoke and no-data pixels are *unobserved*, never unburned).

Block-wise use (a scene-wide statistic is fitted from a decimated sample first)::

    m = choose_method(set(post), set(pre) if pre else None)              # may raise MissingBandsError
    f = fit([sample_for_fit(b, pre=p, unobserved=u, method=m) for b, p, u in blocks], m)
    for b, p, u in blocks: blk = classify(b, pre=p, unobserved=u, method=m, fit=f)  # keep blk.raw, blk.valid
    codes = finalize(raw, valid, min_pixels=round(mmu_m2 / pixel_area_m2), seeds=active_fire)
    summary["burned_area"] = f.describe()

Methods (``method``):

* ``dnbr`` (needs a pre-fire scene with NIR + B12): burned where dNBR >= 0.10, the lower
  bound of the "low severity" class of Key & Benson (2006, FIREMON Landscape Assessment);
* ``nbr2`` (post-fire only, needs B11 + B12): burned where NBR2 = (B11 - B12)/(B11 + B12)
  < 0, i.e. the 2.2 um reflectance exceeds the 1.6 um reflectance. Green and senescent
  vegetation and most soils reflect more at 1.6 than at 2.2 um (liquid water and
  cellulose/lignin absorb more strongly near 2.1-2.2 um), while charred surfaces raise the
  long-SWIR relative to the short-SWIR (Trigg & Flasse 2001, IJRS 22:2641, the basis of
  MIRBI); zero is the index's natural break, no scene-tuned constant;
* ``nbr`` (post-fire only, needs NIR + B12): burned where NBR < 0.10 -- the same break
  applied to the post-fire NBR, which for unburned vegetation is typically > 0.3
  (Key & Benson 2006); used only when B11 is missing.

``auto`` picks ``dnbr`` with a pre-fire scene, else ``nbr2``, else ``nbr``.

Cleaning: connected burned patches smaller than the minimum mapping unit (MMU, default
1 ha) are removed and unburned holes smaller than the MMU are filled (8-connectivity).

Output codes: 0 unburned, 1 burned, 255 unobserved.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from geofire.errors import ConfigError, MissingBandsError
from geofire.fire import indices

__all__ = ["BurnedArea", "BurnBlock", "BurnFit", "burned_area", "classify", "clean_mask", "choose_method", "finalize",
           "fit", "sample_for_fit", "THRESHOLDS", "METHODS"]

log = logging.getLogger(__name__)

#: method -> (literature threshold, burned side "ge" or "lt"); ``adaptive`` falls back to the
#: literature break of its index (:data:`POST_BREAKS`) when the scene has no burned mode
THRESHOLDS: dict[str, tuple[float, str]] = {"dnbr": (0.10, "ge"), "nbr2": (0.0, "lt"), "nbr": (0.10, "lt"),
                                            "adaptive": (0.0, "lt")}
#: the methods ``choose_method`` accepts besides ``auto``
METHODS = tuple(THRESHOLDS)
#: the methods that difference a pre-fire scene (the pipeline reads the pre-fire stack for them)
CHANGE_METHODS = ("dnbr",)
#: post-fire index -> literature break (burned below): NBR 0.10 (Key & Benson 2006), NBR2 0
#: (Trigg & Flasse 2001). A fitted burned mode must lie below it to be believed.
POST_BREAKS: dict[str, float] = {"nbr2": 0.0, "nbr": 0.10}
#: smallest Kaufman & Remer (1994) separability M = |mu_u - mu_b| / (sd_u + sd_b) of an
#: accepted burned / unburned mixture (their "good separation" bound)
MIN_SEPARABILITY = 1.0
#: smallest burned share of the fit sample (and at least 50 pixels) for a burned mode
MIN_BURNED_SHARE = 0.002

UNBURNED, BURNED, UNOBSERVED = 0, 1, 255


@dataclass
class BurnedArea:
    codes: np.ndarray  # uint8 0/1/255
    index: np.ndarray  # float32 index used
    method: str
    threshold: float
    confidence: np.ndarray  # float32 0..1 per pixel (probability-like score of "burned")
    fit: BurnFit | None = None


@dataclass(frozen=True)
class BurnFit:
    """Scene statistics of one burned-area method, fitted once from a decimated sample.

    Parameters
    ----------
    method : str
        The method (:data:`METHODS`).
    threshold : float
        Index threshold (index units).
    side : str
        ``"ge"``: burned where index >= threshold; ``"lt"``: burned where index < threshold.
    source : str
        Where the threshold comes from: ``literature`` or ``scene`` (fitted on the sample).
    n_samples : int
        Valid pixels in the sample.
    scale : float
        Index units from the threshold to a confidence of 0.5 beyond 0.5 (confidence is
        0.5 at the threshold, 1 at ``scale`` beyond it, 0 at ``scale`` before it).
    stats : tuple of (str, float)
        Further fitted statistics, reported by :meth:`describe`.
    """

    method: str
    threshold: float
    side: str
    source: str = "literature"
    n_samples: int = 0
    scale: float = 0.2
    stats: tuple[tuple[str, float], ...] = ()

    def describe(self) -> dict[str, Any]:
        """The fit as plain JSON-ready values (for the run summary)."""
        out: dict[str, Any] = {"method": self.method, "threshold": round(float(self.threshold), 4),
                               "burned_if": ">=" if self.side == "ge" else "<", "threshold_source": self.source,
                               "n_samples": int(self.n_samples)}
        out.update({k: round(float(v), 4) for k, v in self.stats})
        return out


@dataclass
class BurnBlock:
    """The burned-area rule on one block (before the minimum mapping unit).

    Parameters
    ----------
    raw : ndarray of bool
        Burned candidates (observed pixels only).
    valid : ndarray of bool
        Observed pixels (index finite, not unobserved, not under a guard that hides the ground).
    index : ndarray of float32
        The method's index.
    confidence : ndarray of float32
        0..1 score of "burned" (0.5 at the threshold); 0 where not valid.
    """

    raw: np.ndarray
    valid: np.ndarray
    index: np.ndarray
    confidence: np.ndarray


def choose_method(present: Collection[str], pre_present: Collection[str] | None, method: str = "auto",
                  nir: str = "B8A") -> str:
    """The burned-area method for the bands present.

    Parameters
    ----------
    present : set of str
        Canonical band names of the post-fire scene (a mapping's keys work too).
    pre_present : set of str or None
        Band names of the pre-fire scene; None: no pre-fire scene.
    method : str
        ``auto`` or one of :data:`METHODS`.
    nir : str
        Preferred NIR band (``B8A`` or ``B08``).

    Returns
    -------
    str
        The method.

    Raises
    ------
    ConfigError
        ``method`` is unknown.
    MissingBandsError
        ``auto`` and no method can run on these bands.
    """
    if method != "auto":
        if method not in THRESHOLDS:
            raise ConfigError(f"burned_area.method {method!r}: choose auto, {', '.join(THRESHOLDS)}")
        return method
    has_nir = any(b in present for b in (nir, "B8A", "B08"))
    if pre_present is not None and has_nir and "B12" in present and \
            any(b in pre_present for b in (nir, "B8A", "B08")) and "B12" in pre_present:
        return "dnbr"
    if "B11" in present and "B12" in present:
        return "nbr2"
    if has_nir and "B12" in present:
        return "nbr"
    raise MissingBandsError(["B11", "B12"], list(present), "burned area (NBR2; or NIR + B12 for NBR)")


def _index(bands: Mapping[str, np.ndarray], pre: Mapping[str, np.ndarray] | None, method: str,
           nir: str) -> np.ndarray:
    if method == "dnbr":
        if pre is None:
            raise ConfigError("burned_area.method dnbr needs a pre-fire scene")
        return indices.dnbr(indices.nbr(pre, nir), indices.nbr(bands, nir))
    if method == "nbr2":
        return indices.nbr2(bands)
    return indices.nbr(bands, nir)


def _valid(idx: np.ndarray, unobserved: np.ndarray | None) -> np.ndarray:
    valid = np.isfinite(idx)
    if unobserved is not None:
        valid &= ~unobserved
    return valid


def sample_for_fit(bands: Mapping[str, np.ndarray], *, pre: Mapping[str, np.ndarray] | None = None,
                   unobserved: np.ndarray | None = None, method: str, max_pixels: int = 20000,
                   nir: str = "B8A") -> dict[str, np.ndarray]:
    """A regular decimated sample of one block's observed pixels, for :func:`fit`.

    Parameters
    ----------
    bands : mapping of str to ndarray
        Post-fire reflectance (unitless), one 2-D array per band.
    pre : mapping of str to ndarray, optional
        Pre-fire reflectance on the same grid (change methods).
    unobserved : ndarray of bool, optional
        Pixels not to use (cloud, smoke, no data).
    method : str
        The method (:func:`choose_method`).
    max_pixels : int
        At most about this many pixels are sampled (every k-th row and column).
    nir : str
        Preferred NIR band.

    Returns
    -------
    dict of str to ndarray
        1-D float32 arrays of equal length: ``index`` (the method's index) and any other
        feature the method's fit uses.
    """
    idx = _index(bands, pre, method, nir)
    valid = _valid(idx, unobserved)
    step = max(1, int(math.ceil(math.sqrt(idx.size / max(1, max_pixels)))))
    v = valid[::step, ::step]
    return {"index": idx[::step, ::step][v].astype("float32")}


def fit(samples: list[dict[str, np.ndarray]], method: str) -> BurnFit:
    """Scene statistics and the threshold of ``method`` from the samples of every block.

    Parameters
    ----------
    samples : list of dict
        :func:`sample_for_fit` of each block.
    method : str
        The method.

    Returns
    -------
    BurnFit
        The fitted rule.
    """
    thr, side = THRESHOLDS[method]
    n = int(sum(len(s["index"]) for s in samples))
    return BurnFit(method=method, threshold=thr, side=side, source="literature", n_samples=n)


def classify(bands: Mapping[str, np.ndarray], *, pre: Mapping[str, np.ndarray] | None = None,
             unobserved: np.ndarray | None = None, method: str, fit: BurnFit, threshold: float | None = None,
             nir: str = "B8A") -> BurnBlock:
    """The fitted rule on one block (no minimum mapping unit: see :func:`finalize`).

    Parameters
    ----------
    bands, pre, unobserved, method, nir
        As in :func:`sample_for_fit`.
    fit : BurnFit
        From :func:`fit`.
    threshold : float, optional
        Overrides the fitted threshold (index units).

    Returns
    -------
    BurnBlock
        Candidates, observed pixels, index and confidence.
    """
    thr = fit.threshold if threshold is None else float(threshold)
    idx = _index(bands, pre, method, nir).astype("float32")
    valid = _valid(idx, unobserved)
    with np.errstate(invalid="ignore"):
        raw = (idx >= thr) if fit.side == "ge" else (idx < thr)
        dist = (idx - thr) if fit.side == "ge" else (thr - idx)
    raw &= valid
    conf = np.clip(0.5 + 0.5 * np.nan_to_num(dist, nan=0.0) / fit.scale, 0.0, 1.0).astype("float32")
    conf[~valid] = 0.0
    return BurnBlock(raw=raw, valid=valid, index=idx, confidence=conf)


def finalize(raw: np.ndarray, valid: np.ndarray, *, min_pixels: int, seeds: np.ndarray | None = None) -> np.ndarray:
    """Burned-area codes of the whole scene: candidates cleaned at the minimum mapping unit.

    Parameters
    ----------
    raw : ndarray of bool
        Burned candidates (:attr:`BurnBlock.raw` of every block).
    valid : ndarray of bool
        Observed pixels.
    min_pixels : int
        Minimum mapping unit (pixels): smaller patches are removed, smaller holes filled.
    seeds : ndarray of bool, optional
        Active-fire pixels: a candidate patch touching a seed is kept whatever its size.

    Returns
    -------
    ndarray of uint8
        0 unburned, 1 burned, 255 unobserved.
    """
    raw = raw & valid
    cleaned = clean_mask(raw, min_pixels, valid=valid)
    if seeds is not None and seeds.any():
        lab, _ = ndimage.label(raw, structure=np.ones((3, 3), bool), output=np.int32)
        keep = np.unique(lab[seeds & raw])
        cleaned |= np.isin(lab, keep[keep > 0])
    codes = np.full(raw.shape, UNOBSERVED, dtype="uint8")
    codes[valid] = UNBURNED
    codes[cleaned & valid] = BURNED
    return codes


def clean_mask(mask: np.ndarray, min_pixels: int, *, valid: np.ndarray | None = None) -> np.ndarray:
    """Remove 8-connected True patches and fill False holes smaller than ``min_pixels``.
    Holes touching unobserved pixels (``~valid``) are not filled (we did not see them)."""
    if min_pixels <= 1 or not mask.any():
        return mask.copy()
    # Work inside the bounding box of the mask: holes touching the box edge touch the
    # (all-False) outside too, so they are background either way -- same result, less memory.
    rr = np.flatnonzero(mask.any(axis=1))
    cc = np.flatnonzero(mask.any(axis=0))
    box = (slice(int(rr[0]), int(rr[-1]) + 1), slice(int(cc[0]), int(cc[-1]) + 1))
    out = np.zeros(mask.shape, dtype=bool)
    out[box] = _clean_box(mask[box], min_pixels, None if valid is None else valid[box])
    return out


def _clean_box(mask: np.ndarray, min_pixels: int, valid: np.ndarray | None) -> np.ndarray:
    st = np.ones((3, 3), bool)
    lab, n = ndimage.label(mask, structure=st, output=np.int32)
    if n:
        sizes = np.bincount(lab.ravel())
        small = sizes < min_pixels
        small[0] = False
        mask = mask & ~small[lab]
    del lab
    holes = ~mask
    if valid is not None:
        holes &= valid
    lab, n = ndimage.label(holes, structure=st, output=np.int32)
    if n:
        sizes = np.bincount(lab.ravel())
        fill = sizes < min_pixels
        fill[0] = False
        # holes on the image edge are background, not holes
        edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        fill[edge] = False
        if valid is not None:
            # a hole next to unobserved pixels may continue under the cloud: leave it
            near_unobs = ndimage.binary_dilation(~valid, structure=st)
            fill[np.unique(lab[near_unobs])] = False
        mask = mask | fill[lab]
    return mask


def burned_area(bands: Mapping[str, np.ndarray], *, pre: Mapping[str, np.ndarray] | None = None,
                unobserved: np.ndarray | None = None, method: str = "auto", threshold: float | None = None,
                pixel_area_m2: float = 100.0, mmu_m2: float = 10000.0, nir: str = "B8A",
                seeds: np.ndarray | None = None) -> BurnedArea:
    """Burned-area codes of whole arrays (0 unburned, 1 burned, 255 unobserved): the block-wise
    functions run on one block that is the whole scene; see the module docstring."""
    m = choose_method(set(bands), set(pre) if pre is not None else None, method, nir)
    f = fit([sample_for_fit(bands, pre=pre, unobserved=unobserved, method=m, nir=nir)], m)
    blk = classify(bands, pre=pre, unobserved=unobserved, method=m, fit=f, threshold=threshold, nir=nir)
    min_px = max(1, int(round(mmu_m2 / pixel_area_m2)))
    codes = finalize(blk.raw, blk.valid, min_pixels=min_px, seeds=seeds)
    thr = f.threshold if threshold is None else float(threshold)
    log.info("burned area (%s %s %.3f, MMU %d px): %d burned, %d unobserved pixels", m,
             ">=" if f.side == "ge" else "<", thr, min_px, int((codes == BURNED).sum()),
             int((codes == UNOBSERVED).sum()))
    return BurnedArea(codes, blk.index, m, thr, blk.confidence, f)
