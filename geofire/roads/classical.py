"""Classical (no-weights) road extractor for RGB or RGB+NIR imagery.

Road surfaces (asphalt, concrete, gravel, dirt) are unvegetated, rather grey and neither
black (shadow, water, burn scar) nor saturated; roads are *elongated*: long and narrow
connected shapes, whereas roofs and fields are compact. The extractor:

1. vegetation index: NDVI when a NIR band is given, else the excess-green index
   ExG = (2G - R - B) / (R + G + B) (Woebbecke et al. 1995); pixel is a candidate when the index
   is below ``veg_max`` (NDVI 0.2 / ExG 0.05);
2. brightness (mean of R, G, B in 0..1, after the 1-99 % stretch) within
   ``[bright_min, bright_max]`` (0, 0.95: dark asphalt must pass) and HSV-style saturation
   ``(max - min) / max`` below ``sat_max`` (0.30);
3. morphological opening then closing with a disc of ``open_m`` / ``close_m`` metres (removes
   specks, closes gaps left by cars and road markings);
4. shape filter per connected component: centreline length ``L`` = skeleton pixels x pixel
   size, mean width ``w = area / L``; keep components with ``w <= max_width_m`` (25 m),
   ``L >= min_length_m`` (30 m) and elongation ``L / w >= min_elongation`` (4).

The two colour thresholds were chosen on the *training* columns of the SpaceNet Vegas tile
(a grid of 12 settings), never on its held-out part; the shape thresholds are a priori (roads are
under 25 m wide, at least 30 m long). Output: a road "probability" that is 1 on kept components
and 0 elsewhere (a crisp mask; it plugs into the same tiled engine as the networks). Inputs are
0..255 (8-bit DN or stretched).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ClassicalParams", "ClassicalExtractor", "classical_road_mask"]


@dataclass(frozen=True)
class ClassicalParams:
    veg_max_ndvi: float = 0.2
    veg_max_exg: float = 0.05
    bright_min: float = 0.0
    bright_max: float = 0.95
    sat_max: float = 0.30
    open_m: float = 1.0
    close_m: float = 1.5
    max_width_m: float = 25.0
    min_length_m: float = 30.0
    min_elongation: float = 4.0


def _disc(radius_px: float) -> np.ndarray:
    r = max(0, int(round(radius_px)))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return (x * x + y * y) <= r * r + 0.5


def classical_road_mask(tile: np.ndarray, *, res_m: float, nir_index: int | None = 3,
                        params: ClassicalParams | None = None) -> np.ndarray:
    """Boolean road mask of a (C, H, W) tile in 0..255 (bands R, G, B[, ..., NIR at
    ``nir_index``])."""
    from scipy import ndimage
    from skimage.morphology import skeletonize

    p = params or ClassicalParams()
    t = np.asarray(tile, dtype=np.float32) / 255.0
    r, g, b = t[0], t[1], t[2]
    s = r + g + b
    with np.errstate(divide="ignore", invalid="ignore"):
        if nir_index is not None and nir_index < t.shape[0]:
            n = t[nir_index]
            veg = np.where(n + r > 0, (n - r) / (n + r), 0.0)
            low_veg = veg < p.veg_max_ndvi
        else:
            exg = np.where(s > 0, (2 * g - r - b) / s, 0.0)
            low_veg = exg < p.veg_max_exg
        bright = s / 3.0
        mx = np.maximum(np.maximum(r, g), b)
        mn = np.minimum(np.minimum(r, g), b)
        sat = np.where(mx > 0, (mx - mn) / mx, 0.0)
    cand = low_veg & (bright >= p.bright_min) & (bright <= p.bright_max) & (sat <= p.sat_max)
    if p.open_m > 0:
        cand = ndimage.binary_opening(cand, structure=_disc(p.open_m / res_m))
    if p.close_m > 0:
        cand = ndimage.binary_closing(cand, structure=_disc(p.close_m / res_m))
    lab, n_lab = ndimage.label(cand, structure=np.ones((3, 3)))
    if n_lab == 0:
        return np.zeros(cand.shape, bool)
    area = np.bincount(lab.ravel(), minlength=n_lab + 1).astype(np.float64) * res_m * res_m
    sk = skeletonize(cand)
    length = np.bincount(lab[sk], minlength=n_lab + 1).astype(np.float64) * res_m
    with np.errstate(divide="ignore", invalid="ignore"):
        width = np.where(length > 0, area / length, np.inf)
        elong = np.where(width > 0, length / width, 0.0)
    keep = (width <= p.max_width_m) & (length >= p.min_length_m) & (elong >= p.min_elongation)
    keep[0] = False
    return keep[lab]


@dataclass
class ClassicalExtractor:
    """Per-tile predictor for :func:`geofire.roads.infer.predict_raster`."""

    res_m: float
    nir_index: int | None = 3
    params: ClassicalParams | None = None

    def __call__(self, tile: np.ndarray) -> np.ndarray:
        return classical_road_mask(tile, res_m=self.res_m, nir_index=self.nir_index,
                                   params=self.params).astype(np.float32)
