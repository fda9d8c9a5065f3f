"""Synthetic aerial road scenes for training and testing the road segmenters.

Not a physical simulator: a procedural generator that reproduces what matters to a road
segmenter at 0.3-1 m: smooth land-cover fields (vegetation with high NIR, bare soil, desert),
texture noise, road polylines of 3-12 m width in asphalt / concrete / dirt colours with low
NIR, compact bright building roofs (low NDVI, *not* elongated), tree crowns and their shadows
partly covering roads, parked cars. Returns RGB+NIR in 0..255, the truth mask and the
centrelines (pixel coordinates), all from a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

__all__ = ["Scene", "make_scene"]


@dataclass
class Scene:
    image: np.ndarray  # (4, H, W) float32 0..255: R, G, B, NIR
    mask: np.ndarray  # (H, W) uint8 1 = road
    centrelines: list[np.ndarray]  # each (n, 2) float (col, row) pixel coordinates (centre convention)
    widths_px: list[float]


def _field(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    f = ndimage.gaussian_filter(rng.standard_normal(shape).astype(np.float32), sigma)
    f -= f.mean()
    s = f.std()
    return f / s if s > 0 else f


def _polyline(rng: np.random.Generator, H: int, W: int, straight: bool) -> np.ndarray:
    # start on an edge, random heading into the image, random-walk curvature
    side = rng.integers(4)
    if side == 0:
        p, ang = np.array([rng.uniform(0, W), -5.0]), rng.uniform(0.25, 0.75) * np.pi
    elif side == 1:
        p, ang = np.array([W + 5.0, rng.uniform(0, H)]), rng.uniform(0.75, 1.25) * np.pi
    elif side == 2:
        p, ang = np.array([rng.uniform(0, W), H + 5.0]), rng.uniform(1.25, 1.75) * np.pi
    else:
        p, ang = np.array([-5.0, rng.uniform(0, H)]), rng.uniform(-0.25, 0.25) * np.pi
    pts = [p.copy()]
    step = max(H, W) / 40.0
    curv = 0.0 if straight else rng.uniform(0.02, 0.12)
    for _ in range(200):
        ang += rng.normal(0, curv)
        p = p + step * np.array([np.cos(ang), np.sin(ang)])
        pts.append(p.copy())
        if not (-20 <= p[0] <= W + 20 and -20 <= p[1] <= H + 20):
            break
    return np.array(pts)


def _vegetation_fraction(rng: np.random.Generator, kind: str, veg: np.ndarray) -> np.ndarray:
    """Fraction of vegetation cover per pixel (0..1) for a scene ``kind`` from the smooth field ``veg``."""
    if kind == "rural":
        return ndimage.gaussian_filter((veg > rng.uniform(-0.8, 0.3)).astype(np.float32), 3)
    if kind == "desert":
        return 0.15 * ndimage.gaussian_filter((veg > 1.2).astype(np.float32), 2)
    if kind == "forest":
        return ndimage.gaussian_filter((veg > rng.uniform(-2.0, -0.8)).astype(np.float32), 3)
    return 0.5 * ndimage.gaussian_filter((veg > 0.0).astype(np.float32), 3)


def _land_cover(rng: np.random.Generator, kind: str, H: int, W: int,
                px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soil / vegetation background: the (4, H, W) image, the texture field and the shrub layer."""
    sig = max(H, W) / 8.0
    veg = _field(rng, (H, W), sig)
    tex = _field(rng, (H, W), 1.5)
    vfrac = _vegetation_fraction(rng, kind, veg)
    soil = np.array(rng.choice([[170, 140, 105], [150, 125, 95], [190, 165, 130], [120, 105, 85]]), np.float32)
    soil = soil * rng.uniform(0.85, 1.1)
    green = np.array([60, 95, 45], np.float32) * rng.uniform(0.8, 1.2)
    img = np.empty((4, H, W), np.float32)
    soil_nir = soil.mean() * 1.15
    veg_nir = 190.0 * rng.uniform(0.85, 1.1)
    for c in range(3):
        img[c] = soil[c] * (1 - vfrac) + green[c] * vfrac
    img[3] = soil_nir * (1 - vfrac) + veg_nir * vfrac
    img *= (1.0 + 0.08 * tex)[None]
    # small shrubs
    n_shrub = int(rng.integers(20, 300)) if kind != "suburban" else int(rng.integers(10, 80))
    shrubs = np.zeros((H, W), np.float32)
    for _ in range(n_shrub):
        cv2.circle(shrubs, (int(rng.uniform(0, W)), int(rng.uniform(0, H))), int(rng.uniform(0.8, 3.0) * px), 1.0, -1)
    return img, tex, shrubs


def _street_grid(rng: np.random.Generator, H: int, W: int, px: float) -> tuple[list[np.ndarray], list[float]]:
    """A rough grid of suburban streets: their centrelines and widths (pixels)."""
    lines: list[np.ndarray] = []
    ang = rng.uniform(0, np.pi / 2)
    spacing = rng.uniform(60, 120) * px
    d = np.array([np.cos(ang), np.sin(ang)])
    nrm = np.array([-d[1], d[0]])
    ctr = np.array([W / 2, H / 2])
    L = 1.5 * max(H, W)
    for k in range(-4, 5):
        for dd, nn in ((d, nrm), (nrm, d)):
            off = ctr + nn * (k * spacing + rng.uniform(-5, 5))
            lines.append(np.array([off - dd * L / 2, off + dd * L / 2]))
    lines = lines[: 2 * 9]
    widths = [float(rng.uniform(6, 10) * px) for _ in lines]
    return lines, widths


def _road_lines(rng: np.random.Generator, kind: str, H: int, W: int, px: float,
                n_roads: int | None) -> tuple[list[np.ndarray], list[float]]:
    """Centrelines (pixel coordinates) and widths (pixels) of the scene's roads."""
    lines: list[np.ndarray] = []
    widths: list[float] = []
    nr = n_roads if n_roads is not None else int(rng.integers(2, 6))
    if kind == "suburban":
        lines, widths = _street_grid(rng, H, W, px)
    for _ in range(nr):
        lines.append(_polyline(rng, H, W, straight=bool(rng.random() < 0.3)))
        widths.append(float(rng.uniform(3, 7 if kind == "forest" else 12) * px))
    return lines, widths


def _paint_roads(rng: np.random.Generator, lines: list[np.ndarray], widths: list[float], H: int,
                 W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rasterise the roads: the truth mask, the road colours (3, H, W), road NIR and the road cover."""
    mask = np.zeros((H, W), np.uint8)
    road_layer = np.zeros((3, H, W), np.float32)
    road_nir = np.zeros((H, W), np.float32)
    cover = np.zeros((H, W), np.float32)
    for pts, w in zip(lines, widths, strict=True):
        surf = rng.choice(["asphalt", "concrete", "dirt"], p=[0.5, 0.2, 0.3])
        base_col = {"asphalt": [95, 95, 100], "concrete": [185, 182, 175], "dirt": [175, 150, 120]}[surf]
        col = np.array(base_col, np.float32) * rng.uniform(0.8, 1.15)
        nir = {"asphalt": 85.0, "concrete": 170.0, "dirt": 150.0}[surf]
        lm = np.zeros((H, W), np.uint8)
        cv2.polylines(lm, [np.round(pts * 8).astype(np.int32)], False, 1, thickness=max(1, int(round(w))),
                      lineType=cv2.LINE_8, shift=3)
        sel = lm > 0
        mask[sel] = 1
        for c in range(3):
            road_layer[c][sel] = col[c]
        road_nir[sel] = nir
        cover[sel] = 1.0
        if surf == "dirt" and w >= 5 and rng.random() < 0.6:
            # grass on the centre strip of a track (the tyres keep two ruts bare)
            strip = np.zeros((H, W), np.uint8)
            cv2.polylines(strip, [np.round(pts * 8).astype(np.int32)], False, 1,
                          thickness=max(1, int(round(0.3 * w))), lineType=cv2.LINE_8, shift=3)
            st = strip > 0
            for c, v in enumerate((75, 100, 50)):
                road_layer[c][st] = v
            road_nir[st] = 170.0
    return mask, road_layer, road_nir, cover


def _add_buildings(rng: np.random.Generator, img: np.ndarray, kind: str, road_dist: np.ndarray,
                   px: float) -> None:
    """Paint compact bright roofs away from the roads into ``img`` (in place)."""
    H, W = road_dist.shape
    nb = int(rng.integers(0, 6)) if kind != "suburban" else int(rng.integers(15, 45))
    for _ in range(nb):
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        bw, bh = rng.uniform(8, 30) * px, rng.uniform(8, 25) * px
        if road_dist[int(min(cy, H - 1)), int(min(cx, W - 1))] < 0.6 * max(bw, bh) + 2 * px:
            continue
        box = cv2.boxPoints(((cx, cy), (bw, bh), rng.uniform(0, 90))).astype(np.int32)
        roof = np.array(rng.choice([[200, 200, 205], [170, 90, 70], [140, 140, 150], [220, 215, 200]]), np.float32)
        bmask = np.zeros((H, W), np.uint8)
        cv2.fillPoly(bmask, [box], 1)
        sel = bmask > 0
        for c in range(3):
            img[c][sel] = roof[c] * rng.uniform(0.9, 1.05)
        img[3][sel] = roof.mean() * 0.9


def _add_trees(rng: np.random.Generator, img: np.ndarray, kind: str, shrubs: np.ndarray, tex: np.ndarray,
               road_dist: np.ndarray, px: float) -> None:
    """Paint tree crowns (over everything) and their south-east shadows into ``img`` (in place)."""
    H, W = road_dist.shape
    n_tree = {"desert": int(rng.integers(0, 15)),
              "forest": int(rng.integers(600, 2000))}.get(kind, int(rng.integers(5, 120)))
    crowns = shrubs.copy()
    for _ in range(n_tree):
        cx, cy = int(rng.uniform(0, W)), int(rng.uniform(0, H))
        if kind == "forest" and road_dist[min(cy, H - 1), min(cx, W - 1)] < 2 * px and rng.random() < 0.85:
            continue  # most crowns stand off the road; some overhang it
        cv2.circle(crowns, (cx, cy), int(rng.uniform(2, 5) * px), float(rng.uniform(0.7, 1.0)), -1)
    sh = ndimage.shift(crowns, (2.5 * px, 2.5 * px), order=0) * (1 - crowns)
    for c in range(3):
        img[c] *= 1 - 0.45 * sh
    img[3] *= 1 - 0.35 * sh
    tgreen = np.array([40, 75, 35], np.float32)
    for c in range(3):
        img[c] = np.where(crowns > 0, tgreen[c] * crowns * (1 + 0.15 * tex), img[c])
    img[3] = np.where(crowns > 0, 200.0 * (1 + 0.1 * tex), img[3])


def _add_cars(rng: np.random.Generator, img: np.ndarray, mask: np.ndarray, px: float) -> None:
    """Paint parked cars (small coloured boxes) on road pixels of ``img`` (in place)."""
    n_car = int(rng.integers(0, 25))
    ys, xs = np.nonzero(mask)
    for _ in range(n_car if len(xs) else 0):
        i = int(rng.integers(len(xs)))
        colr = rng.uniform(20, 240, 3)
        x0, y0 = int(xs[i]), int(ys[i])
        r = max(1, int(1.0 * px))
        img[:3, max(0, y0 - r):y0 + r, max(0, x0 - 2 * r):x0 + 2 * r] = colr[:, None, None]


def make_scene(size: int | tuple[int, int] = 512, *, seed: int = 0, res_m: float = 0.5,
               kind: str | None = None, n_roads: int | None = None) -> Scene:
    """One synthetic scene, fully determined by its arguments.

    Parameters
    ----------
    size : int or tuple of int
        Side (pixels) of a square scene, or its (rows, cols).
    seed : int
        Seed of the random generator; the same seed gives the same scene.
    res_m : float
        Ground resolution (metres per pixel).
    kind : str or None
        'rural' (vegetation), 'desert' (bare soil, Vegas-like), 'suburban' (grid + buildings),
        'forest', or None (chosen from the seed).
    n_roads : int or None
        Number of random roads (besides a suburban street grid); None: 2 to 5 from the seed.

    Returns
    -------
    Scene
        The RGB+NIR image (0..255), the road mask, the centrelines (pixel coordinates) and the
        road widths (pixels).
    """
    rng = np.random.default_rng(seed)
    H, W = (size, size) if isinstance(size, int) else size
    kind = kind or ["rural", "desert", "suburban", "forest", "forest"][int(rng.integers(5))]
    px = 1.0 / res_m  # pixels per metre
    img, tex, shrubs = _land_cover(rng, kind, H, W, px)
    lines, widths = _road_lines(rng, kind, H, W, px, n_roads)
    mask, road_layer, road_nir, cover = _paint_roads(rng, lines, widths, H, W)
    tex2 = 1.0 + 0.05 * _field(rng, (H, W), 1.0)
    for c in range(3):
        img[c] = np.where(cover > 0, road_layer[c] * tex2, img[c])
    img[3] = np.where(cover > 0, road_nir * tex2, img[3])
    # road markings on some asphalt (thin bright centre line)
    # buildings: compact bright roofs away from roads
    road_dist = ndimage.distance_transform_edt(mask == 0)
    _add_buildings(rng, img, kind, road_dist, px)
    # trees over everything (crowns may cover road edges), shadows to the south-east
    _add_trees(rng, img, kind, shrubs, tex, road_dist, px)
    # cars on roads
    _add_cars(rng, img, mask, px)
    noise = rng.normal(0, rng.uniform(2, 6), img.shape).astype(np.float32)
    img = np.clip(img + noise, 0, 255).astype(np.float32)
    cl = [np.asarray(p, dtype=np.float64) - 0.0 for p in lines]
    return Scene(image=img, mask=mask, centrelines=cl, widths_px=widths)
