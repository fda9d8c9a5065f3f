"""Burned-area mask: a literature index + threshold, cleaned at a minimum mapping unit,
cloud-masked (cloud, cloud shadow, smoke and no-data pixels are *unobserved*, never unburned).

Block-wise use (a scene-wide statistic is fitted from a decimated sample first)::

    m = choose_method(set(post), set(pre) if pre else None)              # may raise MissingBandsError
    f = fit([sample_for_fit(b, pre=p, unobserved=u, method=m) for b, p, u in blocks], m)
    for b, p, u in blocks: blk = classify(b, pre=p, unobserved=u, method=m, fit=f)  # keep blk.raw, blk.valid
    codes = finalize(raw, valid, min_pixels=round(mmu_m2 / pixel_area_m2), seeds=active_fire)
    summary["burned_area"] = f.describe()

Methods (``method``):

* ``dnbr`` (a pre-fire scene with NIR + B12; change + post-fire confirmation): burned where
  dNBR >= 0.10, the lower bound of the "low severity" class of Key & Benson (2006, FIREMON
  Landscape Assessment), **and** the post-fire NBR is below the larger of 0.10 and the
  post-fire scene's own ``adaptive`` NBR threshold. The confirmation keeps harvests, haze
  and phenology (NBR falls, but the pixel does not look burned) out: on the five real
  Slovenia dates as 20 pre/post pairs plain dNBR >= 0.10 maps up to 7644 px burned, the
  confirmed rule none. Pre-fire snow, cloud, shadow and no data are unobserved too.
* ``adaptive`` (post-fire only, B11 + B12 and/or NIR + B12): a scene-adaptive threshold on
  the AOI's own histogram. For each post-fire index present (NBR2 = (B11 - B12)/(B11 + B12),
  NBR = (NIR - B12)/(NIR + B12)) a two-component Gaussian mixture is fitted by EM
  (Dempster et al. 1977) from Otsu's (1979) split of a decimated sample of observed,
  burnable pixels (guards applied). It is taken as a burned / unburned split only when
  (1) the separability M = |mu_u - mu_b| / (sd_u + sd_b) >= 1 (Kaufman & Remer 1994, IEEE
  TGRS 32:672; the index-selection statistic of Pereira 1999, IEEE TGRS 37:217, and
  Filipponi 2019, Remote Sens. 11:622), (2) the burned component's mean lies below the
  index's literature break (NBR2 < 0, NBR < 0.10), and (3) it holds >= 0.2 % of the sample.
  The most separable accepted index is used and the threshold is where the two posteriors
  cross (the Bayes boundary). The per-pixel confidence is a logistic of the index, 0.5 at
  the threshold, 0.95 at the burned mean, 0.05 at the unburned mean. No accepted split
  (no burn in the AOI, or one too small to form a mode): the literature break (NBR2 < 0,
  else NBR < 0.10). Why: a fixed post-fire break holds only where unburned land is far
  from it -- NBR < 0.10 calls dry grass, chaparral and oak land (post-fire NBR -0.1..0.2)
  burned; NBR2 < 0 misses the low-severity rim of boreal burns -- while the burn itself
  forms its own mode in a fire's AOI. Considered and not chosen: BAIS2 (Filipponi 2018;
  needs B04, B06, B07, B8A), MIRBI (Trigg & Flasse 2001) and BAIM (Martin et al. 2006)
  have no scene-independent break (:mod:`geofire.fire.indices` computes them); region growing from active-fire seeds is
  available through ``finalize(seeds=...)`` (a seeded patch is kept below the MMU).
* ``nbr2`` (B11 + B12): NBR2 < 0 (the 2.2 um reflectance exceeds the 1.6 um reflectance:
  vegetation and most soils reflect more at 1.6 um, charred surfaces raise the long SWIR,
  Trigg & Flasse 2001, IJRS 22:2641); a fixed literature rule.
* ``nbr`` (NIR + B12): NBR < 0.10 (Key & Benson 2006); a fixed literature rule.

Every method applies the guards of :mod:`geofire.fire.guards` (snow, cloud, shadow and no
data unobserved; water and bright bare ground not burnable).

``auto`` picks ``dnbr`` with a pre-fire scene, else ``adaptive``.

Cleaning: connected burned patches smaller than the minimum mapping unit (MMU, default
1 ha) are removed and unburned holes smaller than the MMU are filled (8-connectivity).

Output codes: 0 unburned, 1 burned, 255 unobserved.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import ndimage

from geofire.errors import ConfigError, MissingBandsError
from geofire.fire import guards, indices

__all__ = ["BurnedArea", "BurnBlock", "BurnFit", "apply_fit", "burned_area", "classify", "clean_mask", "choose_method",
           "finalize", "fit", "hidden_and_unburnable", "post_fire_indices", "sample_for_fit", "THRESHOLDS", "METHODS"]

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
        Threshold of the rule's index (index units).
    side : str
        ``"ge"``: burned where index >= threshold; ``"lt"``: burned where index < threshold.
    source : str
        ``literature`` (a published constant) or ``scene`` (fitted on the scene's own sample).
    n_samples : int
        Valid pixels in the sample.
    index : str
        The index the rule thresholds: ``dnbr``, ``nbr2`` or ``nbr``.
    burned_width, unburned_width : float
        Index units from the threshold to a confidence of 0.95 (burned side) and 0.05
        (unburned side); a logistic in between.
    confirm_threshold : float or None
        Change methods: the post-fire NBR must also be below this (the spectral
        confirmation); None: no confirmation.
    stats : tuple of (str, float)
        Further fitted statistics, reported by :meth:`describe`.
    """

    method: str
    threshold: float
    side: str
    source: str = "literature"
    n_samples: int = 0
    index: str = ""
    burned_width: float = 0.1
    unburned_width: float = 0.1
    confirm_threshold: float | None = None
    stats: tuple[tuple[str, float], ...] = ()

    def describe(self) -> dict[str, Any]:
        """The fit as plain JSON-ready values (for the run summary)."""
        out: dict[str, Any] = {"method": self.method, "index": self.index or self.method,
                               "threshold": round(float(self.threshold), 4),
                               "burned_if": ">=" if self.side == "ge" else "<", "threshold_source": self.source,
                               "n_samples": int(self.n_samples)}
        if self.confirm_threshold is not None:
            out["confirm_post_nbr_below"] = round(float(self.confirm_threshold), 4)
        out.update({k: round(float(v), 4) for k, v in self.stats})
        return out


@dataclass
class BurnBlock:
    """The burned-area rule on one block (before the minimum mapping unit).

    Parameters
    ----------
    raw : ndarray of bool
        Burned candidates (observed, burnable pixels only).
    valid : ndarray of bool
        Observed pixels (index finite, not unobserved, not under a guard that hides the
        ground: snow, cloud, shadow, no data).
    index : ndarray of float32
        The rule's index.
    confidence : ndarray of float32
        0..1 score of "burned" (0.5 at the threshold); 0 where not valid or not burnable.
    excluded : dict of str to ndarray of bool
        The guards' masks (:func:`geofire.fire.guards.exclusions`) of this block.
    """

    raw: np.ndarray
    valid: np.ndarray
    index: np.ndarray
    confidence: np.ndarray
    excluded: dict[str, np.ndarray] = field(default_factory=dict)


def _has_nir(present: Collection[str], nir: str) -> bool:
    return any(b in present for b in (nir, "B8A", "B08"))


def post_fire_indices(present: Collection[str], nir: str = "B8A") -> set[str]:
    """The post-fire indices the bands allow: ``nbr2`` (B11 + B12), ``nbr`` (NIR + B12).

    Parameters
    ----------
    present : collection of str
        Canonical band names (a mapping's keys work too).
    nir : str
        Preferred NIR band (``B8A`` or ``B08``; the other one serves too).

    Returns
    -------
    set of str
        A subset of ``{"nbr2", "nbr"}``.
    """
    out = {"nbr2"} if "B11" in present and "B12" in present else set()
    if _has_nir(present, nir) and "B12" in present:
        out.add("nbr")
    return out


def choose_method(present: Collection[str], pre_present: Collection[str] | None, method: str = "auto",
                  nir: str = "B8A") -> str:
    """The burned-area method for the bands present.

    ``auto``: ``dnbr`` when both scenes have NIR + B12, else ``adaptive`` (post-fire only,
    B11 + B12 or NIR + B12).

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
        No method can run on these bands (``auto``), or the chosen one cannot.
    """
    if method != "auto" and method not in THRESHOLDS:
        raise ConfigError(f"burned_area.method {method!r}: choose auto, {', '.join(THRESHOLDS)}")
    post = post_fire_indices(present, nir)
    post_ok = {"nbr2": "nbr2" in post, "nbr": "nbr" in post}
    post_ok["adaptive"] = post_ok["nbr2"] or post_ok["nbr"]
    post_ok["dnbr"] = (post_ok["nbr"] and pre_present is not None and _has_nir(pre_present, nir)
                       and "B12" in pre_present)
    if method == "auto":
        method = "dnbr" if post_ok["dnbr"] else "adaptive"
    if not post_ok[method]:
        need = {"nbr2": ["B11", "B12"], "nbr": [nir, "B12"], "adaptive": ["B12", "B11 or " + nir],
                "dnbr": [nir, "B12"]}[method]
        what = "the pre-fire scene too" if method == "dnbr" and post_ok["nbr"] else ""
        raise MissingBandsError(need, list(present),
                                f"burned area ({method}{'; ' + what if what else ''}; "
                                "B11 + B12 or NIR + B12 for a post-fire method)")
    return method


def _post_features(bands: Mapping[str, np.ndarray], nir: str) -> dict[str, np.ndarray]:
    """The post-fire indices the bands allow: ``nbr2`` (B11 + B12), ``nbr`` (NIR + B12)."""
    post = post_fire_indices(bands, nir)
    out: dict[str, np.ndarray] = {}
    if "nbr2" in post:
        out["nbr2"] = indices.nbr2(bands)
    if "nbr" in post:
        out["nbr"] = indices.nbr(bands, nir)
    return out


def _masks(bands: Mapping[str, np.ndarray], pre: Mapping[str, np.ndarray] | None, shape: tuple[int, ...],
           unobserved: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(hidden, not burnable, guard masks) of the post scene and, for a change, the pre scene."""
    excl = guards.exclusions(bands)
    hidden, unburnable = guards.split(excl, shape)
    if pre is not None:
        pre_excl = guards.exclusions(pre)
        pre_hidden, _ = guards.split(pre_excl, shape)
        hidden |= pre_hidden
        excl.update({f"pre_{k}": v for k, v in pre_excl.items() if k in guards.HIDES_GROUND})
    if unobserved is not None:
        hidden |= unobserved
    return hidden, unburnable & ~hidden, excl


def _features(bands: Mapping[str, np.ndarray], pre: Mapping[str, np.ndarray] | None, method: str,
              nir: str) -> dict[str, np.ndarray]:
    feats = _post_features(bands, nir)
    if method == "dnbr":
        if pre is None:
            raise ConfigError("burned_area.method dnbr needs a pre-fire scene")
        feats["dnbr"] = indices.dnbr(indices.nbr(pre, nir), feats["nbr"])
    elif method in ("nbr", "nbr2"):
        feats = {method: feats[method]} if method in feats else {method: _index_or_raise(bands, method, nir)}
    return feats


def _index_or_raise(bands: Mapping[str, np.ndarray], method: str, nir: str) -> np.ndarray:
    return indices.nbr2(bands) if method == "nbr2" else indices.nbr(bands, nir)


def sample_for_fit(bands: Mapping[str, np.ndarray], *, pre: Mapping[str, np.ndarray] | None = None,
                   unobserved: np.ndarray | None = None, method: str, max_pixels: int = 20000,
                   nir: str = "B8A") -> dict[str, np.ndarray]:
    """A regular decimated sample of one block's observed, burnable pixels, for :func:`fit`.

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
        1-D float32 arrays of equal length, one per index the method's fit uses
        (``nbr2``, ``nbr``, ``dnbr``), over pixels where all of them are finite.
    """
    feats = _features(bands, pre, method, nir)
    shape = next(iter(feats.values())).shape
    step = max(1, int(math.ceil(math.sqrt(int(np.prod(shape)) / max(1, max_pixels)))))
    sl = (slice(None, None, step), slice(None, None, step))
    sub_b = {k: np.asarray(v)[sl] for k, v in bands.items()}
    sub_p = {k: np.asarray(v)[sl] for k, v in pre.items()} if pre is not None else None
    sub_u = unobserved[sl] if unobserved is not None else None
    sub_f = {k: v[sl] for k, v in feats.items()}
    hidden, unburnable, _ = _masks(sub_b, sub_p, next(iter(sub_f.values())).shape, sub_u)
    ok = ~hidden & ~unburnable
    for v in sub_f.values():
        ok &= np.isfinite(v)
    return {k: v[ok].astype("float32") for k, v in sub_f.items()}


def _otsu(x: np.ndarray, bins: int = 256) -> float:
    """Otsu's (1979) threshold of ``x`` (between the 0.5 and 99.5 percentiles)."""
    lo, hi = np.percentile(x, [0.5, 99.5])
    if not hi > lo:
        return float(lo)
    h, edges = np.histogram(np.clip(x, lo, hi), bins=bins, range=(lo, hi))
    p = h.astype("float64") / h.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    m = np.cumsum(p * centres)
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (m[-1] * w0 - m) ** 2 / (w0 * (1.0 - w0))
    between[~np.isfinite(between)] = -1.0
    return float(edges[int(np.argmax(between)) + 1])


@dataclass(frozen=True)
class _Mixture:
    w: tuple[float, float]  # burned (low), unburned (high) weights
    mu: tuple[float, float]
    sd: tuple[float, float]

    @property
    def separability(self) -> float:
        return abs(self.mu[1] - self.mu[0]) / (self.sd[0] + self.sd[1])

    def crossing(self) -> float:
        """Index value between the means where the burned posterior is 0.5."""
        z = np.linspace(self.mu[0], self.mu[1], 1025)
        pb = self.w[0] * np.exp(-0.5 * ((z - self.mu[0]) / self.sd[0]) ** 2) / self.sd[0]
        pu = self.w[1] * np.exp(-0.5 * ((z - self.mu[1]) / self.sd[1]) ** 2) / self.sd[1]
        i = int(np.argmax(pb < pu)) if (pb < pu).any() else len(z) - 1
        return float(z[i])


def _mixture(x: np.ndarray, iters: int = 200) -> _Mixture | None:
    """Two-component 1-D Gaussian mixture by EM (Dempster et al. 1977), started from the
    two sides of Otsu's threshold; None when a side is empty."""
    x = x.astype("float64")
    t = _otsu(x)
    lo, hi = x[x < t], x[x >= t]
    if lo.size < 2 or hi.size < 2:
        return None
    w = np.array([lo.size, hi.size], float) / x.size
    mu = np.array([lo.mean(), hi.mean()])
    sd = np.maximum(np.array([lo.std(), hi.std()]), 1e-3)
    for _ in range(iters):
        dens = w[:, None] * np.exp(-0.5 * ((x[None, :] - mu[:, None]) / sd[:, None]) ** 2) / sd[:, None]
        tot = dens.sum(axis=0)
        tot[tot == 0] = 1e-300
        r = dens / tot
        nk = np.maximum(r.sum(axis=1), 1e-9)
        mu_new = (r * x).sum(axis=1) / nk
        sd = np.maximum(np.sqrt((r * (x[None, :] - mu_new[:, None]) ** 2).sum(axis=1) / nk), 1e-3)
        w = nk / x.size
        if np.max(np.abs(mu_new - mu)) < 1e-6:
            mu = mu_new
            break
        mu = mu_new
    if mu[0] > mu[1]:
        w, mu, sd = w[::-1], mu[::-1], sd[::-1]
    return _Mixture((float(w[0]), float(w[1])), (float(mu[0]), float(mu[1])), (float(sd[0]), float(sd[1])))


def _fit_post(samples: list[dict[str, np.ndarray]], order: tuple[str, ...]) -> tuple[BurnFit | None, dict[str, float]]:
    """The best accepted burned / unburned mixture over the post-fire indices in ``order``."""
    best: BurnFit | None = None
    stats: dict[str, float] = {}
    for name in order:
        if not samples or any(name not in s for s in samples):
            continue
        x = np.concatenate([s[name] for s in samples])
        if x.size > 200_000:  # a regular subsample keeps EM fast; the statistics do not need more
            x = x[:: int(math.ceil(x.size / 200_000))]
        mix = _mixture(x) if x.size >= 100 else None
        if mix is None:
            continue
        m = mix.separability
        stats.update({f"{name}_separability_m": m, f"{name}_burned_mean": mix.mu[0],
                      f"{name}_unburned_mean": mix.mu[1], f"{name}_burned_share": mix.w[0]})
        ok = (m >= MIN_SEPARABILITY and mix.mu[0] < POST_BREAKS[name] and mix.w[0] >= MIN_BURNED_SHARE
              and mix.w[0] * x.size >= 50)
        if not ok or (best is not None and m <= dict(best.stats)["separability_m"]):
            continue
        thr = mix.crossing()
        best = BurnFit(method="adaptive", threshold=thr, side="lt", source="scene", n_samples=int(x.size),
                       index=name, burned_width=max(thr - mix.mu[0], 1e-3), unburned_width=max(mix.mu[1] - thr, 1e-3),
                       stats=(("separability_m", m), ("burned_share", mix.w[0])))
    return best, stats


def fit(samples: list[dict[str, np.ndarray]], method: str) -> BurnFit:
    """Scene statistics and the threshold of ``method`` from the samples of every block.

    * ``nbr``, ``nbr2``: the literature threshold (:data:`THRESHOLDS`), nothing fitted.
    * ``adaptive``: a two-component Gaussian mixture on each post-fire index present
      (NBR2, NBR); a mixture is a burned / unburned split when its Kaufman & Remer
      separability M >= :data:`MIN_SEPARABILITY`, its low ("burned") component lies below
      the index's literature break (:data:`POST_BREAKS`) and holds >= :data:`MIN_BURNED_SHARE`
      of the sample. The most separable accepted index wins; the threshold is where the two
      components' posteriors cross. No accepted split: the literature break of NBR2 (else NBR).
    * ``dnbr``: dNBR >= 0.10, confirmed by the post-fire NBR below the larger of 0.10 and
      the adaptive NBR threshold of the post-fire scene (where it has a burned mode).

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
    n = int(sum(len(next(iter(s.values()))) for s in samples if s))
    if method in ("nbr", "nbr2"):
        thr, side = THRESHOLDS[method]
        return BurnFit(method=method, threshold=thr, side=side, n_samples=n, index=method)
    if method == "adaptive":
        best, stats = _fit_post(samples, ("nbr2", "nbr"))
        if best is not None:
            return replace(best, stats=tuple(sorted({**stats, **dict(best.stats)}.items())))
        name = "nbr2" if samples and all("nbr2" in s for s in samples) else "nbr"
        return BurnFit(method="adaptive", threshold=POST_BREAKS[name], side="lt", n_samples=n, index=name,
                       stats=tuple(sorted(stats.items())))
    thr, side = THRESHOLDS[method]
    post, stats = _fit_post(samples, ("nbr",))
    confirm = max(POST_BREAKS["nbr"], post.threshold) if post is not None else POST_BREAKS["nbr"]
    return BurnFit(method=method, threshold=thr, side=side, n_samples=n, index="dnbr", confirm_threshold=confirm,
                   stats=tuple(sorted(stats.items())))


def _confidence(idx: np.ndarray, thr: float, side: str, burned_width: float, unburned_width: float) -> np.ndarray:
    """Logistic score 0.5 at ``thr``, 0.95 ``burned_width`` beyond it, 0.05 ``unburned_width`` before it."""
    with np.errstate(invalid="ignore"):
        d = (idx - thr) if side == "ge" else (thr - idx)  # > 0 on the burned side
        k = np.where(d >= 0, math.log(19.0) / burned_width, math.log(19.0) / unburned_width)
        z = np.clip(np.nan_to_num(d * k, nan=-50.0), -50.0, 50.0)
    return (1.0 / (1.0 + np.exp(-z))).astype("float32")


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
        Candidates, observed pixels, index, confidence and the guards' masks.
    """
    feats = _features(bands, pre, method, nir)
    idx = feats[fit.index or method].astype("float32")
    hidden, unburnable, excl = _masks(bands, pre, idx.shape, unobserved)
    raw, valid, conf = apply_fit(idx, hidden, unburnable, fit=fit, threshold=threshold, post_nbr=feats.get("nbr"))
    return BurnBlock(raw=raw, valid=valid, index=idx, confidence=conf, excluded=excl)


def hidden_and_unburnable(bands: Mapping[str, np.ndarray], *,
                          unobserved: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pixels a single-image rule cannot see and those it may not call burned, from the
    guards (:mod:`geofire.fire.guards`): what :func:`apply_fit` needs besides the index, so
    that a block can be classified once the rule is fitted without its bands.

    Parameters
    ----------
    bands : mapping of str to ndarray
        Post-fire reflectance (unitless), one 2-D array per band.
    unobserved : ndarray of bool, optional
        Pixels not observed (cloud, smoke, no data).

    Returns
    -------
    tuple of ndarray of bool
        ``(hidden, unburnable)``; ``unburnable`` is False where ``hidden``.
    """
    shape = next(iter(bands.values())).shape
    hidden, unburnable, _ = _masks(bands, None, shape, unobserved)
    return hidden, unburnable


def apply_fit(idx: np.ndarray, hidden: np.ndarray, unburnable: np.ndarray, *, fit: BurnFit,
              threshold: float | None = None,
              post_nbr: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fitted rule on an index (the core of :func:`classify`).

    Parameters
    ----------
    idx : ndarray of float32
        The index the rule thresholds (``fit.index``); NaN where unknown.
    hidden, unburnable : ndarray of bool
        From :func:`hidden_and_unburnable` (or the pre- and post-fire guards).
    fit : BurnFit
        From :func:`fit`.
    threshold : float, optional
        Overrides the fitted threshold (index units).
    post_nbr : ndarray, optional
        The post-fire NBR, needed by a rule with a confirmation threshold (dNBR).

    Returns
    -------
    tuple of ndarray
        ``(raw, valid, confidence)``: the candidates, the observed pixels and the score of
        "burned" (float32, 0.5 at the threshold, 0 where not observed or not burnable).
    """
    thr = fit.threshold if threshold is None else float(threshold)
    valid = np.isfinite(idx) & ~hidden
    with np.errstate(invalid="ignore"):
        raw = (idx >= thr) if fit.side == "ge" else (idx < thr)
    conf = _confidence(idx, thr, fit.side, fit.burned_width, fit.unburned_width)
    if fit.confirm_threshold is not None:
        if post_nbr is None:
            raise ValueError(f"the {fit.method} rule confirms with the post-fire NBR: pass post_nbr")
        with np.errstate(invalid="ignore"):
            raw &= post_nbr < fit.confirm_threshold
        conf = np.minimum(conf, _confidence(post_nbr, fit.confirm_threshold, "lt", 0.1, 0.1))
    raw &= valid & ~unburnable
    conf[~valid | unburnable] = 0.0
    return raw, valid, conf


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
