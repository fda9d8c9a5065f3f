"""Synthetic UAV 4-band (R, G, B, NIR) orthomosaic at 0.5 m over 1 km x 1 km of the demo world,
with its ground-truth road mask and road centrelines.

The scene is rendered from the same world as the Sentinel-2 scene (cover, burn scar, fire
front, roads) with textures at the UAV's scale: tree crowns shaded by the sun and casting
shadows, dry grass, purple-brown soil, village roofs with building shadows, grey asphalt and
concrete roads (low NDVI) and unpaved tracks with grass on the centre strip and verges and
tree crowns overhanging them (higher NDVI, partly hidden). Reflectances of the typical spectra
of :mod:`geofire.synth.spectra` at the R/G/B/NIR bands of a multispectral UAV camera; stored
as uint8 with reflectance = DN / 255.

The road mask is the full carriageway (centreline buffered by half the road width), also
under overhanging canopy, as in the DeepGlobe / SpaceNet road labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import LineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from geofire.synth import world as S
from geofire.synth.noise import smooth_noise

RES = 0.5
DN_SCALE = 1.0 / 255.0

#                       R      G      B      NIR
_RGBN: dict[str, tuple[float, float, float, float]] = {
    "crown":    (0.035, 0.065, 0.032, 0.40),
    "gap":      (0.025, 0.035, 0.022, 0.16),
    "grass":    (0.095, 0.110, 0.060, 0.30),
    "shrub":    (0.045, 0.075, 0.035, 0.34),
    "bare":     (0.210, 0.160, 0.120, 0.26),
    "water":    (0.035, 0.055, 0.050, 0.02),
    "yard":     (0.200, 0.190, 0.180, 0.24),
    "burned":   (0.050, 0.048, 0.046, 0.08),
    "ash":      (0.220, 0.215, 0.205, 0.22),
    "flame":    (0.950, 0.550, 0.150, 0.85),
    "asphalt":  (0.110, 0.110, 0.120, 0.14),
    "concrete": (0.240, 0.230, 0.220, 0.26),
    "marking":  (0.600, 0.600, 0.580, 0.55),
    "soil":     (0.190, 0.160, 0.120, 0.25),
}
_ROOFS = [(0.26, 0.26, 0.25, 0.28), (0.10, 0.17, 0.27, 0.20), (0.27, 0.13, 0.09, 0.30), (0.12, 0.12, 0.13, 0.15)]


@dataclass
class UAVResult:
    image: np.ndarray          # uint8 (4, H, W): R, G, B, NIR
    road_mask: np.ndarray      # uint8 (H, W): 1 road
    lines: list[dict[str, Any]]  # clipped centrelines (local coords) with attributes
    n_buildings: int
    footprint: tuple[float, float, float] = S.UAV_FOOTPRINT  # (u0, v0, size) local m


def _c(name: str) -> np.ndarray:
    return np.asarray(_RGBN[name], dtype="float32")[:, None]


def _paint(img: np.ndarray, mask: np.ndarray, colour: Any, scale: Any = 1.0) -> None:
    col = np.asarray(colour, dtype="float32").reshape(4, 1)
    sc = np.broadcast_to(np.asarray(scale, dtype="float32"), mask.shape)[mask]
    img[:, mask] = col * sc[None, :]


def _hillshade(h: np.ndarray, res: float, az: float, el: float) -> np.ndarray:
    gy, gx = np.gradient(h, res)
    dzdx, dzdn = gx, -gy
    slope = np.arctan(np.hypot(dzdx, dzdn))
    aspect = np.arctan2(-dzdx, -dzdn)
    zen = math.radians(90 - el)
    return np.clip(np.cos(zen) * np.cos(slope) + np.sin(zen) * np.sin(slope) * np.cos(math.radians(az) - aspect), 0, 1)


def _cast_shadow(h: np.ndarray, res: float, az: float, el: float, max_dist: float = 6.0) -> np.ndarray:
    """Pixels shadowed by a height field ``h`` (m): some pixel towards the sun, ``d`` metres
    away, is higher than ``h + d tan(el)``."""
    sx, sy = math.sin(math.radians(az)), math.cos(math.radians(az))
    tan_el = math.tan(math.radians(el))
    shade = np.zeros(h.shape, dtype=bool)
    for d in np.arange(res, max_dist + 1e-9, res):
        dc, dr = int(round(sx * d / res)), int(round(-sy * d / res))
        shifted = np.roll(h, (-dr, -dc), axis=(0, 1))
        shade |= shifted > h + d * tan_el
    return shade


def _raster(geoms: list[tuple[BaseGeometry, int]], grid: Any, all_touched: bool = False) -> np.ndarray:
    from rasterio.features import rasterize

    geoms = [(g, v) for g, v in geoms if not g.is_empty]
    if not geoms:
        return np.zeros(grid.shape, dtype="uint8")
    return rasterize(geoms, out_shape=grid.shape, transform=grid.transform, fill=0, dtype="uint8",
                     all_touched=all_touched)


def _map_geom(g: BaseGeometry) -> BaseGeometry:
    from shapely import affinity

    return affinity.translate(g, S.SCENE_X0, S.SCENE_Y0)


def _buildings(world: S.World, rng: np.random.Generator, road_buf: BaseGeometry, footprint: Polygon
               ) -> list[tuple[Polygon, int, float]]:
    """Rectangular houses in the villages inside ``footprint`` (local coords), aligned with the
    nearest street, clear of the roads and of each other: (polygon, roof type, height m)."""
    from shapely import affinity

    streets = [LineString(w.coords) for w in world.roads if w.highway in ("residential", "tertiary", "unclassified")]
    out: list[tuple[Polygon, int, float]] = []
    placed: list[Polygon] = []
    for t, s, rad in world.villages.values():
        cu, cv = S.tsp(t, s)
        if not footprint.buffer(rad).contains(Polygon([(cu, cv), (cu + 1, cv), (cu, cv + 1)])):
            continue
        for _ in range(400):
            r = rad * math.sqrt(rng.uniform(0, 0.9))
            th = rng.uniform(0, 2 * math.pi)
            pu, pv = cu + r * math.cos(th), cv + r * math.sin(th)
            w, d = rng.uniform(8, 16), rng.uniform(6, 11)
            near = min(streets, key=lambda ln: ln.distance(S.point((pu, pv))))
            pos = near.project(S.point((pu, pv)))
            a = near.interpolate(max(pos - 2, 0))
            b = near.interpolate(min(pos + 2, near.length))
            ang = math.degrees(math.atan2(b.y - a.y, b.x - a.x))
            poly = affinity.rotate(box(pu - w / 2, pv - d / 2, pu + w / 2, pv + d / 2), ang, origin=(pu, pv))
            if not footprint.contains(poly) or poly.distance(road_buf) < 2.0:
                continue
            if any(poly.distance(q) < 2.5 for q in placed):
                continue
            placed.append(poly)
            out.append((poly, int(rng.integers(0, len(_ROOFS))), float(rng.uniform(5, 9))))
    return out


def _world_fields(world: S.World, grid: Any, rows: int = 250) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cover, burned and fire intensity of the world on ``grid``, evaluated in row chunks to
    keep the float64 temporaries small."""
    H, W = grid.shape
    cov = np.empty((H, W), dtype="uint8")
    burned = np.empty((H, W), dtype=bool)
    fire = np.empty((H, W), dtype="float32")
    cols = np.arange(W)
    for r0 in range(0, H, rows):
        rr, cc = np.meshgrid(np.arange(r0, min(H, r0 + rows)), cols, indexing="ij")
        u, v = S.to_local(*grid.pixel_to_map(rr, cc))
        z = world.elevation(u, v)
        c = world.cover(u, v, z)
        cov[r0:r0 + rows] = c
        burned[r0:r0 + rows] = world.burned(u, v, c)
        fire[r0:r0 + rows] = world.fire_intensity(u, v)
    return cov, burned, fire


def render(world: S.World, sun_az: float, sun_el: float,
           footprint: tuple[float, float, float] | None = None) -> UAVResult:
    """Render the ortho over ``footprint`` = (u0, v0, size) in local metres (default: the
    demo's UAV footprint)."""
    fp = footprint or S.UAV_FOOTPRINT
    grid = S.uav_grid(RES, fp)
    H, W = grid.shape
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, 0x0A5]))
    cov, burned, fire = _world_fields(world, grid)

    crown = smooth_noise(rng, (H, W), 3.5) + 0.45 * smooth_noise(rng, (H, W), 1.5)
    fine = smooth_noise(rng, (H, W), 1.0)
    soiln = smooth_noise(rng, (H, W), 2.5)
    patch = smooth_noise(rng, (H, W), 6.0)
    flick = smooth_noise(rng, (H, W), 2.0)

    img = np.zeros((4, H, W), dtype="float32")
    # -- vegetation and ground
    canopy_h = 12.0 * np.clip(crown + 0.35, 0.0, 1.4)             # crown heights, m
    forest = cov == 1
    is_crown = forest & (crown > -0.35)
    hs = _hillshade(canopy_h, RES, sun_az, sun_el)
    lit = 0.55 + 0.7 * hs
    _paint(img, forest, _RGBN["gap"], 0.9 + 0.2 * fine)
    _paint(img, is_crown, _RGBN["crown"], lit * (1 + 0.08 * fine))
    grass = cov == 2
    _paint(img, grass, _RGBN["grass"], 1 + 0.15 * fine + 0.08 * patch)
    shrub = grass & (crown > 1.25)
    _paint(img, shrub, _RGBN["shrub"], lit)
    _paint(img, cov == 3, _RGBN["bare"], 1 + 0.12 * soiln + 0.05 * fine)
    _paint(img, cov == 4, _RGBN["water"], 1 + 0.05 * fine)
    vil = cov == 5
    _paint(img, vil, _RGBN["yard"], 1 + 0.08 * fine)
    garden = vil & (patch > 0.4)
    _paint(img, garden, _RGBN["grass"], 1 + 0.15 * fine)
    vtree = vil & (crown > 1.0)
    _paint(img, vtree, _RGBN["crown"], lit)

    # -- shadows of trees (on everything but water)
    tree_h = np.where(is_crown | shrub | vtree, canopy_h, 0.0)
    tree_shadow = _cast_shadow(tree_h, RES, sun_az, sun_el) & ~(cov == 4)

    # -- roads
    road_buf_paved: list[BaseGeometry] = []
    road_buf_track: list[BaseGeometry] = []
    centre: list[tuple[BaseGeometry, int]] = []
    marks: list[tuple[BaseGeometry, int]] = []
    for w in world.roads:
        ln = LineString(w.coords)
        poly = ln.buffer(w.width_m / 2, cap_style="flat" if w.highway != "residential" else "round")
        (road_buf_paved if w.paved else road_buf_track).append(poly)
        if not w.paved:
            centre.append((_map_geom(ln), 1))
        if w.highway in ("tertiary", "unclassified", "secondary"):
            L = ln.length
            for s0 in np.arange(2.0, L - 3.0, 9.0):
                from shapely.ops import substring

                marks.append((_map_geom(substring(ln, s0, s0 + 3.0).buffer(0.3, cap_style="flat")), 1))
    from shapely import union_all

    paved_u, track_u = union_all(road_buf_paved), union_all(road_buf_track)
    m_paved = _raster([(_map_geom(paved_u), 1)], grid).astype(bool)
    m_track = _raster([(_map_geom(track_u), 1)], grid).astype(bool) & ~m_paved
    concrete = [(_map_geom(LineString(w.coords).buffer(w.width_m / 2)), 1)
                for w in world.roads if w.surface == "concrete"]
    m_concrete = _raster(concrete, grid).astype(bool) & m_paved
    _paint(img, m_paved, _RGBN["asphalt"], 1 + 0.06 * fine)
    _paint(img, m_concrete, _RGBN["concrete"], 1 + 0.05 * fine)
    m_marks = _raster(marks, grid).astype(bool) & m_paved & ~m_concrete
    _paint(img, m_marks, _RGBN["marking"], 1.0)

    from scipy.ndimage import distance_transform_edt

    cl = _raster(centre, grid, all_touched=True).astype(bool)
    dist = distance_transform_edt(~cl) * RES if cl.any() else np.full((H, W), 99.0)
    _paint(img, m_track, _RGBN["soil"], 1 + 0.12 * soiln)
    # grass on the centre strip and verges, in patches along the track (vegetation-overgrown)
    grassy = m_track & ((dist < 0.35) | (dist > 1.05) | (patch + 0.6 * fine > 0.2))
    _paint(img, grassy, _RGBN["grass"], 1 + 0.15 * fine)
    # canopy overhanging tracks (and a little over paved roads) in the forest
    over_t = m_track & forest & (crown > 0.35)
    over_p = m_paved & forest & (crown > 1.15)
    _paint(img, over_t | over_p, _RGBN["crown"], lit)

    # -- buildings
    footprint = box(fp[0], fp[1], fp[0] + fp[2], fp[1] + fp[2])
    blds = _buildings(world, rng, union_all([paved_u, track_u]), footprint)
    shadow_geoms, roof_geoms = [], []
    sx, sy = -math.sin(math.radians(sun_az)), -math.cos(math.radians(sun_az))
    for poly, roof, hgt in blds:
        L = hgt / math.tan(math.radians(sun_el))
        from shapely import affinity

        sweep = union_all([affinity.translate(poly, sx * L * f, sy * L * f) for f in np.linspace(0, 1, 6)])
        shadow_geoms.append((_map_geom(sweep), 1))
        roof_geoms.append((_map_geom(poly), roof + 1))
    bshadow = _raster(shadow_geoms, grid).astype(bool)
    roofs = _raster(roof_geoms, grid)
    shade = (tree_shadow & ~is_crown) | bshadow
    img[:, shade & (roofs == 0)] *= 0.45
    for k, col in enumerate(_ROOFS, start=1):
        _paint(img, roofs == k, col, 1 + 0.04 * fine)

    # -- fire: burn scar, ash, flames (over everything that burns: not the carriageway of a
    # paved road nor the bare soil of a track, so roads stay visible through the scar, as in
    # post-fire imagery; the grass strips of tracks and any overhanging crowns do burn)
    burned = burned & ~(m_paved & ~over_p) & ~(m_track & ~grassy & ~over_t)
    _paint(img, burned, _RGBN["burned"], 1 + 0.25 * soiln)
    _paint(img, burned & (fine > 1.4), _RGBN["ash"], 1 + 0.1 * fine)
    flames = burned & (fire * (1 + 0.4 * flick) > 0.35)
    glow = np.clip(fire * (1 + 0.4 * flick), 0, 1)
    _paint(img, flames, _RGBN["flame"], 0.7 + 0.3 * glow)

    image = np.empty(img.shape, dtype="uint8")
    for b in range(img.shape[0]):
        band = img[b] + 0.004 * rng.standard_normal((H, W), dtype=np.float32)
        image[b] = np.clip(np.round(band / DN_SCALE), 0, 255).astype("uint8")

    mask = (m_paved | m_track).astype("uint8")
    lines: list[dict[str, Any]] = []
    for w in S.split_at_junctions(world.roads):
        part = LineString(w.coords).intersection(footprint)
        for g in ([part] if isinstance(part, LineString) else list(getattr(part, "geoms", []))):
            if g.is_empty or g.length < 1.0:
                continue
            lines.append({"geometry": g, "name": w.name, "highway": w.highway, "surface": w.surface,
                          "condition": w.condition, "width_m": w.width_m})
    return UAVResult(image, mask, lines, len(blds), fp)


__all__ = ["UAVResult", "render", "RES", "DN_SCALE"]
