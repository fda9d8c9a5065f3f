"""Training windows for road segmentation: UAV orthos of the demo generator over footprints
*outside* the demo's 1 km UAV footprint, with extra random roads.

The world's road layout does not depend on the seed (:func:`geofire.synth.world.build_roads`)
and all its unpaved tracks lie inside the demo footprint, so a model trained on the demo
footprint would be trained on the demo's own roads. Windows here never overlap that footprint
and get their own roads: curvy 3 m unpaved tracks (grass strips, overhanging crowns), 5-7 m
paved roads, and in the villages 4 m concrete streets (with houses placed along them), drawn
from a seeded generator so every window is reproducible.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from shapely.geometry import box

from geofire.synth import world as S

log = logging.getLogger(__name__)

#: The demo's UAV footprint (u0, v0, size) in local metres: never used for training.
DEMO_FOOTPRINT = S.UAV_FOOTPRINT


def _xy(p: np.ndarray) -> tuple[float, float]:
    return (float(p[0]), float(p[1]))


def _curvy(rng: np.random.Generator, centre: np.ndarray, half_len: float, a: float, b: float, wiggle: float
           ) -> list[tuple[float, float]]:
    p0 = centre + half_len * np.array([math.cos(a), math.sin(a)])
    p1 = centre + half_len * np.array([math.cos(b), math.sin(b)])
    pts = [p0 + (p1 - p0) * t + rng.normal(0, wiggle, 2) * (0 < t < 1) for t in np.linspace(0, 1, 6)]
    return S._catmull_rom([_xy(p) for p in pts])


def random_ways(rng: np.random.Generator, u0: float, v0: float, size: float) -> list[S.Way]:
    """Random curvy roads crossing the window: 3-4 unpaved 3 m tracks, 1-2 paved 5-7 m roads.
    (The draws are those the bundled v2 model was trained with; keep their order.)"""
    ways = []
    n_track, n_paved = int(rng.integers(3, 5)), int(rng.integers(1, 3))
    for k in range(n_track + n_paved):
        a = rng.uniform(0, 2 * math.pi)
        c = np.array([u0 + size / 2, v0 + size / 2]) + rng.uniform(-0.3, 0.3, 2) * size
        b = a + math.pi + rng.uniform(-0.6, 0.6)
        coords = _curvy(rng, c, 0.8 * size, a, b, 0.08 * size)
        if k < n_track:
            ways.append(S.Way(f"rand track {k}", "track", "unpaved", "poor", 3.0, coords))
        else:
            surf = "concrete" if rng.random() < 0.3 else "asphalt"
            ways.append(S.Way(f"rand road {k}", "unclassified", surf, "good", float(rng.uniform(5, 7)), coords))
    return ways


def village_streets(rng: np.random.Generator, centre: tuple[float, float], radius: float) -> list[S.Way]:
    """4 m concrete streets of a village: 1-3 gently curved through-streets, 1-3 streets from
    the centre outwards (as in the demo's Village A) and 0-2 short lanes."""
    ways = []
    c = np.asarray(centre, dtype=float)
    for k in range(int(rng.integers(1, 4))):
        a = rng.uniform(0, 2 * math.pi)
        b = a + math.pi + rng.uniform(-0.4, 0.4)
        off = c + rng.uniform(-0.35, 0.35, 2) * radius
        ways.append(S.Way(f"rand street {k}", "residential", "concrete", "good", 4.0,
                          _curvy(rng, off, 1.1 * radius, a, b, 0.05 * radius)))
    for k in range(int(rng.integers(1, 4))):
        a = rng.uniform(0, 2 * math.pi)
        end = c + rng.uniform(0.6, 1.1) * radius * np.array([math.cos(a), math.sin(a)])
        mid = (c + end) / 2 + rng.normal(0, 0.12 * radius, 2)
        ways.append(S.Way(f"rand radial street {k}", "residential", "concrete", "good", 4.0,
                          S._catmull_rom([_xy(c), _xy(mid), _xy(end)])))
    for k in range(int(rng.integers(0, 3))):
        a = rng.uniform(0, 2 * math.pi)
        p0 = c + rng.uniform(-0.4, 0.4, 2) * radius
        p1 = p0 + rng.uniform(0.3, 0.6) * radius * np.array([math.cos(a), math.sin(a)])
        ways.append(S.Way(f"rand lane {k}", "service", "concrete", "good", 4.0,
                          [_xy(p0), _xy(p1)]))
    return ways


def render_window(seed: int, u0: float, v0: float, size: float, *, streets: bool = True,
                  village: bool = False) -> Any:
    """The :class:`geofire.synth.uav.UAVResult` (4-band image, road mask, clipped centrelines in
    local coordinates) of a UAV ortho of world ``seed`` over the window at (u0, v0), with the
    world's roads plus random extra roads (and streets in any village the window covers, when
    ``streets``). ``village``: add a village of its own (radius 110-220 m) near the window
    centre. Refuses windows that touch the demo footprint."""
    from geofire.synth import uav as U

    if box(u0, v0, u0 + size, v0 + size).intersects(box(*_bounds(DEMO_FOOTPRINT))):
        raise ValueError(f"window ({u0}, {v0}, {size}) overlaps the demo UAV footprint")
    world = S.World(seed)
    if village:
        vrng = np.random.default_rng([seed, 79, int(u0), int(v0)])
        vc = np.array([u0 + size / 2, v0 + size / 2]) + vrng.uniform(-0.15, 0.15, 2) * size
        vt, vs = S.World.ts(vc[0], vc[1])
        world.villages["training village"] = (float(vt), float(vs), float(vrng.uniform(110, 220)))
    roads = list(world.roads) + random_ways(np.random.default_rng([seed, 77]), u0, v0, size)
    if streets:
        srng = np.random.default_rng([seed, 78, int(u0), int(v0)])
        win = box(u0, v0, u0 + size, v0 + size)
        for t, s, rad in world.villages.values():
            cu, cv = S.tsp(t, s)
            if win.intersects(S.point((cu, cv)).buffer(rad)):
                roads += village_streets(srng, (cu, cv), rad)
    world.roads = roads
    clon, clat = (S.AOI_LONLAT[0] + S.AOI_LONLAT[2]) / 2, (S.AOI_LONLAT[1] + S.AOI_LONLAT[3]) / 2
    az, el = S.sun_position(S.SENSING_TIME, clon, clat)
    return U.render(world, az, el, footprint=(u0, v0, size))


def uav_window(seed: int, u0: float, v0: float, size: float, *, bands: Sequence[int] = (0, 1, 2, 3),
               streets: bool = True, village: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(image uint8 (len(bands), H, W), road mask uint8 (H, W)) of :func:`render_window`."""
    r = render_window(seed, u0, v0, size, streets=streets, village=village)
    return r.image[list(bands)], r.road_mask


def window_truth(result: Any) -> tuple[Any, Any]:
    """(grid, truth road graph in the grid's CRS) of a rendered window, from its centrelines."""
    import geopandas as gpd
    from shapely import affinity

    from geofire.roads.vector import graph_from_lines
    from geofire.synth.uav import RES

    grid = S.uav_grid(RES, result.footprint)
    g = gpd.GeoDataFrame({"highway": ["road"] * len(result.lines)},
                         geometry=[affinity.translate(d["geometry"], S.SCENE_X0, S.SCENE_Y0) for d in result.lines],
                         crs=S.CRS_UTM)
    return grid, graph_from_lines(g, node_crossings=True)


def _bounds(fp: tuple[float, float, float]) -> tuple[float, float, float, float]:
    return (fp[0], fp[1], fp[0] + fp[2], fp[1] + fp[2])


def sample_windows(n: int, seeds: Sequence[int], size: float, *, seed: int = 0,
                   near: Sequence[tuple[float, float]] = ()) -> list[tuple[int, float, float]]:
    """``n`` windows (world seed, u0, v0) of ``size`` m inside the scene and clear of the demo
    footprint; every other window is centred (jittered) on one of the points ``near`` (villages,
    the burn scar) so they are not left to chance."""
    rng = np.random.default_rng([seed, 4242])
    demo = box(*_bounds(DEMO_FOOTPRINT))
    out: list[tuple[int, float, float]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 100 * n:
            raise RuntimeError("cannot place that many windows clear of the demo footprint")
        if near and len(out) % 2 == 1:
            cu, cv = near[int(rng.integers(len(near)))]
            u0, v0 = cu - size / 2 + rng.uniform(-0.3, 0.3) * size, cv - size / 2 + rng.uniform(-0.3, 0.3) * size
        else:
            u0, v0 = rng.uniform(0, S.SCENE_W - size), rng.uniform(0, S.SCENE_H - size)
        u0 = float(np.clip(u0, 0, S.SCENE_W - size))
        v0 = float(np.clip(v0, 0, S.SCENE_H - size))
        if box(u0, v0, u0 + size, v0 + size).intersects(demo):
            continue
        out.append((int(seeds[len(out) % len(seeds)]), round(u0, 1), round(v0, 1)))
    return out


def landmarks() -> list[tuple[float, float]]:
    """Local (u, v) of the villages, the school, and 8 points on the burn scar's edge where the
    fire front burns (for ``near``; those inside the demo footprint are useless there)."""
    pts = [S.tsp(t, s) for t, s, _ in S.VILLAGES.values()]
    ring = S.scar_polygon(8).exterior.coords[:-1]
    pts += [(float(u), float(v)) for u, v in ring]
    return [(float(u), float(v)) for u, v in pts]


class UAVWindows:
    """A road-training source (``items()``) of demo-generator UAV windows (see
    :func:`uav_window`)."""

    def __init__(self, windows: Sequence[tuple[int, float, float]], size: float, *,
                 bands: Sequence[int] = (0, 1, 2, 3), streets: bool = True, village_every: int = 0):
        """``village_every`` = k > 0: windows k, 2k, 3k, ... (counting from 1) get a village of
        their own."""
        self.windows, self.size, self.bands, self.streets = list(windows), size, tuple(bands), streets
        self.village_every = int(village_every)

    def items(self) -> list[Any]:
        from geofire.roads.train import _Item

        out = []
        for i, (seed, u0, v0) in enumerate(self.windows):
            t = time.time()
            vil = self.village_every > 0 and i % self.village_every == self.village_every - 1
            img, m = uav_window(seed, u0, v0, self.size, bands=self.bands, streets=self.streets, village=vil)
            log.info("UAV window seed %d (%.0f, %.0f): %.1f %% road, %.1f s", seed, u0, v0, 100 * m.mean(),
                     time.time() - t)
            out.append(_Item(img.astype(np.float32), m.astype(np.uint8)))
        return out

    def __repr__(self) -> str:
        return f"UAVWindows({len(self.windows)} windows of {self.size:.0f} m)"


__all__ = ["DEMO_FOOTPRINT", "random_ways", "village_streets", "render_window", "uav_window", "window_truth",
           "sample_windows", "landmarks", "UAVWindows"]
