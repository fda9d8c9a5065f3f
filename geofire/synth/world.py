"""The synthetic world of the demo scenario: layout, terrain, land cover, roads, fire, smoke.

Everything is a function of map coordinates (EPSG:32648, metres) plus a few seeded noise
fields held on a 5 m base grid, so the Sentinel-2 scene (10/20/60 m), the DEM (30 m) and the
UAV orthomosaic (0.5 m) are views of one consistent world.

Layout (see ``docs/demo-scenario.md``): a ridge like Jinyun Mountain runs SSW-NNE (bearing
35 deg) through the scene centre (~106.40 E, 29.84 N). A fire ignited on its south-east flank
has burned an elliptical scar downwind (wind from 225 deg, SW) and its head is an active
flaming front; the smoke plume drifts NE. Village A (threatened) lies downwind on the valley
road, Village B and a school in the north-west valley, a reservoir with a dam in the
south-east valley.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from geofire.grid import GeoGrid
from geofire.synth.noise import fractal_noise, sample_bilinear, smooth_noise

CRS_UTM = "EPSG:32648"
#: Scene (Sentinel-2 subset) extent, snapped to 60 m so 10/20/60 m grids nest exactly.
SCENE_X0, SCENE_Y0 = 633_000.0, 3_299_280.0
SCENE_W, SCENE_H = 4500.0, 5160.0
#: AOI in lon/lat (the paper's case study site, Jinyun Mountain, Beibei, Chongqing).
AOI_LONLAT = (106.38, 29.82, 106.42, 29.86)
#: UAV orthomosaic footprint (local u, v of the SW corner; 1 km x 1 km).
UAV_U0, UAV_V0, UAV_SIZE = 2520.0, 1960.0, 1000.0
#: the demo's UAV footprint (u0, v0, size) in local metres
UAV_FOOTPRINT = (UAV_U0, UAV_V0, UAV_SIZE)
BASE_RES = 5.0

SENSING_TIME = datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC)
WIND_FROM_DEG = 225.0
WIND_SPEED_MPS = 4.5

# ridge frame: centre, along-ridge bearing
_C = np.array([2250.0, 2580.0])
_RIDGE_BEARING = 35.0
_D = np.array([math.sin(math.radians(_RIDGE_BEARING)), math.cos(math.radians(_RIDGE_BEARING))])
_N = np.array([_D[1], -_D[0]])  # across-ridge, pointing ESE
_W = np.array([math.sin(math.radians(WIND_FROM_DEG + 180)), math.cos(math.radians(WIND_FROM_DEG + 180))])

# fire: ignition point (local u, v) and the elliptical burn scar (rear 100 m upwind of the
# ignition, head 1100 m downwind; length-to-breadth 2.2, Anderson 1983 for ~4-5 m/s wind)
_IGNITION = np.array([1906.0, 1478.0])
_SCAR_A, _SCAR_B = 600.0, 270.0
_SCAR_CENTRE = _IGNITION + 500.0 * _W
FRONT_DEPTH_M = 70.0
FRONT_HALF_ANGLE_DEG = 80.0


def tsp(t: float, s: float) -> tuple[float, float]:
    """Local (u, v) of the point ``t`` m along the ridge axis and ``s`` m across it (ESE +)."""
    p = _C + t * _D + s * _N
    return (float(p[0]), float(p[1]))


def to_map(u: Any, v: Any) -> tuple[Any, Any]:
    return (np.asarray(u) + SCENE_X0, np.asarray(v) + SCENE_Y0)


def to_local(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(x, dtype="float64") - SCENE_X0, np.asarray(y, dtype="float64") - SCENE_Y0)


def scene_grid(res: float) -> GeoGrid:
    return GeoGrid.from_bounds((SCENE_X0, SCENE_Y0, SCENE_X0 + SCENE_W, SCENE_Y0 + SCENE_H), res, CRS_UTM,
                               snap=False)


def uav_grid(res: float = 0.5, footprint: tuple[float, float, float] | None = None) -> GeoGrid:
    """Grid of a UAV ortho over ``footprint`` = (u0, v0, size) in local metres (default: the
    demo's 1 km footprint)."""
    u0, v0, size = footprint or UAV_FOOTPRINT
    x0, y0 = SCENE_X0 + u0, SCENE_Y0 + v0
    return GeoGrid.from_bounds((x0, y0, x0 + size, y0 + size), res, CRS_UTM, snap=False)


# ---- places ---------------------------------------------------------------------------------

VILLAGES: dict[str, tuple[float, float, float]] = {
    # name: (t, s, radius m)
    "Village A": (600.0, 850.0, 170.0),
    "Village B": (-300.0, -1500.0, 230.0),
    "School": (1300.0, -1380.0, 60.0),
}
RESERVOIR = {"t": -1000.0, "s": 1600.0, "a": 450.0, "b": 150.0, "dam_t": -1250.0}


def _catmull_rom(points: list[tuple[float, float]], step: float = 10.0) -> list[tuple[float, float]]:
    """Smooth polyline through ``points`` (centripetal-free uniform Catmull-Rom), vertices
    about ``step`` m apart; passes exactly through every waypoint."""
    pts = np.asarray(points, dtype="float64")
    if len(pts) < 3:
        seg = LineString(pts)
        n = max(2, int(math.ceil(seg.length / step)) + 1)
        ends = [seg.interpolate(d) for d in np.linspace(0, seg.length, n)]
        return [(round(float(q.x), 2), round(float(q.y), 2)) for q in ends]
    ext = np.vstack([2 * pts[0] - pts[1], pts, 2 * pts[-1] - pts[-2]])
    out: list[tuple[float, float]] = []
    for i in range(1, len(ext) - 2):
        p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
        n = max(2, int(math.ceil(np.hypot(*(p2 - p1)) / step)))
        for k in range(n):
            tt = k / n
            t2, t3 = tt * tt, tt * tt * tt
            q = 0.5 * ((2 * p1) + (-p0 + p2) * tt + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2
                       + (-p0 + 3 * p1 - 3 * p2 + p3) * t3)
            out.append((round(float(q[0]), 2), round(float(q[1]), 2)))
    out.append((round(float(pts[-1][0]), 2), round(float(pts[-1][1]), 2)))
    return out


@dataclass
class Way:
    """A road as a polyline in local (u, v) metres with OSM-like tags."""

    name: str
    highway: str
    surface: str
    condition: str
    width_m: float
    coords: list[tuple[float, float]]
    tags: dict[str, Any] = field(default_factory=dict)

    @property
    def paved(self) -> bool:
        return self.surface in ("asphalt", "concrete", "paved")


def _nearest_vertex(way: Way, u: float, v: float) -> tuple[float, float]:
    arr = np.asarray(way.coords)
    i = int(np.argmin(np.hypot(arr[:, 0] - u, arr[:, 1] - v)))
    return way.coords[i]


def _branch(name: str, highway: str, surface: str, condition: str, width: float, start_on: Way,
            ts_points: list[tuple[float, float]], end_on: Way | None = None) -> Way:
    """A way that starts on a vertex of ``start_on`` (the one nearest its first waypoint) and,
    with ``end_on``, ends on a vertex of that way, so junctions share exact coordinates."""
    pts = [tsp(t, s) for t, s in ts_points]
    pts[0] = _nearest_vertex(start_on, *pts[0])
    if end_on is not None:
        pts[-1] = _nearest_vertex(end_on, *pts[-1])
    coords = _catmull_rom(pts)
    coords[0], coords[-1] = pts[0], pts[-1]
    return Way(name, highway, surface, condition, width, coords)


def build_roads() -> list[Way]:
    """The road network (before splitting at junctions), local coordinates."""
    r1 = Way("North-west valley road", "secondary", "asphalt", "good", 7.0, _catmull_rom(
        [tsp(*p) for p in [(-3200, -1450), (-2000, -1550), (-1100, -1450), (-300, -1500), (500, -1550),
                           (1300, -1500), (2200, -1420), (3200, -1500)]]))
    r2 = Way("South-east valley road", "tertiary", "asphalt", "good", 6.0, _catmull_rom(
        [tsp(*p) for p in [(-2900, 1500), (-2000, 1420), (-1250, 1300), (-600, 1230), (0, 1050),
                           (600, 850), (1300, 950), (2000, 1150), (2900, 1250)]]))
    r3 = _branch("Jinyun ridge road", "unclassified", "asphalt", "good", 5.0, r1,
                 [(-300, -1500), (-150, -1250), (-300, -1000), (0, -800), (-150, -550), (150, -350),
                  (50, -150), (300, 0), (400, 250), (300, 450), (550, 600), (600, 850)], end_on=r2)
    t1 = _branch("Orchard track", "track", "unpaved", "poor", 3.0, r2,
                 [(600, 850), (480, 760), (350, 700), (230, 640), (120, 600)])
    t3 = _branch("Gully track", "track", "unpaved", "poor", 3.0, t1,
                 [(120, 600), (100, 750), (60, 900), (30, 1040)], end_on=r2)
    t2 = _branch("Saddle track", "track", "unpaved", "poor", 3.0, r3,
                 [(300, 450), (330, 560), (350, 700)], end_on=t1)
    t4 = _branch("Forest track", "track", "unpaved", "poor", 3.0, t1,
                 [(230, 640), (150, 480), (60, 380)])
    va1 = _branch("Village A street 1", "residential", "concrete", "good", 4.0, r2,
                  [(600, 850), (680, 940), (780, 930), (850, 860)], end_on=r2)
    va2 = _branch("Village A street 2", "residential", "concrete", "good", 4.0, r2,
                  [(600, 850), (560, 960), (620, 1010)])
    vb1 = _branch("Village B street 1", "residential", "concrete", "good", 4.0, r1,
                  [(-300, -1500), (-200, -1650), (-50, -1640)])
    vb2 = _branch("Village B street 2", "residential", "concrete", "good", 4.0, r1,
                  [(-450, -1480), (-480, -1330), (-380, -1260)])
    school = _branch("School lane", "service", "concrete", "good", 4.0, r1,
                     [(1300, -1500), (1300, -1380)])
    dam = _branch("Dam road", "service", "concrete", "good", 4.0, r2,
                  [(RESERVOIR["dam_t"], 1300), (RESERVOIR["dam_t"], 1450),
                   (RESERVOIR["dam_t"], RESERVOIR["s"])])
    return [r1, r2, r3, t1, t2, t3, t4, va1, va2, vb1, vb2, school, dam]


def split_at_junctions(ways: list[Way]) -> list[Way]:
    """Split ways at vertices shared with other ways and clip them to the scene box, so each
    piece runs junction-to-junction (or to a dead end / the scene edge)."""
    from collections import Counter

    use: Counter[tuple[float, float]] = Counter()
    for w in ways:
        for c in set(w.coords):
            use[c] += 1
    scene = box(0, 0, SCENE_W, SCENE_H)
    out: list[Way] = []
    for w in ways:
        pieces: list[list[tuple[float, float]]] = [[]]
        for i, c in enumerate(w.coords):
            pieces[-1].append(c)
            if 0 < i < len(w.coords) - 1 and use[c] > 1:
                pieces.append([c])
        for k, pc in enumerate(pieces):
            if len(pc) < 2:
                continue
            line = LineString(pc).intersection(scene)
            parts = [line] if isinstance(line, LineString) else list(getattr(line, "geoms", []))
            for part in parts:
                if part.is_empty or part.length < 1.0:
                    continue
                coords = [(round(x, 2), round(y, 2)) for x, y in part.coords]
                out.append(Way(w.name, w.highway, w.surface, w.condition, w.width_m, coords,
                               {"segment": k}))
    return out


# ---- places used by routing -----------------------------------------------------------------

def shelters(roads: list[Way]) -> list[dict[str, Any]]:
    by = {w.name: w for w in roads}
    vb = by["North-west valley road"].coords
    t, s, _ = VILLAGES["Village B"]
    return [
        {"name": "Village B square", "kind": "village square",
         "uv": _nearest_vertex(by["North-west valley road"], *tsp(t, s)), "capacity": 400},
        {"name": "Reservoir dam", "kind": "dam crest", "uv": by["Dam road"].coords[-1], "capacity": 150},
        {"name": "Jinyun school", "kind": "school", "uv": by["School lane"].coords[-1], "capacity": 600},
    ] if vb else []


def evacuees(roads: list[Way]) -> list[dict[str, Any]]:
    by = {w.name: w for w in roads}
    return [
        {"name": "Orchard workers", "people": 6, "mode": "walk", "uv": by["Orchard track"].coords[-1]},
        {"name": "Hikers", "people": 3, "mode": "walk", "uv": by["Forest track"].coords[-1]},
        {"name": "Village A residents", "people": 120, "mode": "walk",
         "uv": _nearest_vertex(by["South-east valley road"], *tsp(600, 850))},
        {"name": "Car on valley road", "people": 2, "mode": "drive",
         "uv": _nearest_vertex(by["South-east valley road"], *tsp(-300, 1150))},
    ]


# ---- the world ------------------------------------------------------------------------------

class World:
    """Seeded noise fields on the 5 m base grid plus the analytic layout; ``evaluate`` gives
    terrain, cover and fire fields at any set of local coordinates."""

    def __init__(self, seed: int):
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        children = ss.spawn(12)
        self.base = scene_grid(BASE_RES)
        shape = self.base.shape
        rng = [np.random.default_rng(c) for c in children]
        self.fields: dict[str, np.ndarray] = {
            "dem": fractal_noise(rng[0], shape, 60.0, octaves=5),     # 300 m hills -> 10 m detail
            "forest": fractal_noise(rng[1], shape, 50.0, octaves=3),
            "bare": fractal_noise(rng[2], shape, 25.0, octaves=3),
            "clear": fractal_noise(rng[3], shape, 16.0, octaves=3),
            "edge": smooth_noise(rng[4], shape, 5.0),
            "bright": fractal_noise(rng[5], shape, 8.0, octaves=3),
            "nir": fractal_noise(rng[6], shape, 12.0, octaves=3),
            "smoke": fractal_noise(rng[7], shape, 20.0, octaves=4),
            "fire": smooth_noise(rng[8], shape, 6.0),
            "scar": smooth_noise(rng[9], shape, 12.0),
            "cloud": fractal_noise(rng[10], shape, 8.0, octaves=3),
        }
        self.rng_detail = np.random.default_rng(children[11])
        self.roads = build_roads()
        #: villages (t, s, radius m); training windows may add their own
        self.villages: dict[str, tuple[float, float, float]] = dict(VILLAGES)

    # -- coordinates helpers
    def _rc(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ((SCENE_H - v) / BASE_RES - 0.5, u / BASE_RES - 0.5)

    def sample(self, name: str, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        r, c = self._rc(u, v)
        return sample_bilinear(self.fields[name], r, c)

    @staticmethod
    def ts(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        du, dv = u - _C[0], v - _C[1]
        return (du * _D[0] + dv * _D[1], du * _N[0] + dv * _N[1])

    # -- terrain
    def elevation(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Metres a.s.l.: valley floors ~230-290 m, a crest of 850-930 m with a saddle
        (~720 m) where the ridge road crosses (Jinyun Mountain tops out at 952 m)."""
        t, s = self.ts(u, v)
        amp = 600.0 + 60.0 * np.cos(2 * np.pi * t / 1400.0) - 170.0 * np.exp(-(((t - 300.0) / 350.0) ** 2))
        sig = np.where(s < 0, 720.0, 950.0)
        ridge = amp * np.exp(-((s / sig) ** 2))
        rough = self.sample("dem", u, v) * (12.0 + 30.0 * ridge / 640.0)
        z = 230.0 + 0.01 * t + ridge + rough
        lake = self.lake(u, v)
        level = self.lake_level
        z = np.where(lake, level, np.maximum(z, level + 3.0))
        return z.astype("float32")

    lake_level = 292.0

    def lake(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        t, s = self.ts(u, v)
        r = RESERVOIR
        q = ((t - r["t"]) / r["a"]) ** 2 + ((s - r["s"]) / r["b"]) ** 2
        return (q < 1.0 + 0.12 * self.sample("edge", u, v)) & (t > r["dam_t"] + 6.0)

    def dam(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        t, s = self.ts(u, v)
        r = RESERVOIR
        return (np.abs(t - r["dam_t"]) <= 6.0) & (np.abs(s - r["s"]) <= 170.0)

    def village(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        t, s = self.ts(u, v)
        out = np.zeros(np.shape(u), dtype=bool)
        e = self.sample("edge", u, v)
        for vt, vs, rad in self.villages.values():
            out |= np.hypot(t - vt, s - vs) < rad * (1.0 + 0.15 * e)
        return out

    def cover(self, u: np.ndarray, v: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        """Pre-fire base cover codes (1 forest, 2 grass/shrub, 3 bare, 4 water, 5 village);
        roads are drawn separately from the vectors."""
        if z is None:
            z = self.elevation(u, v)
        nf, nb, nc = self.sample("forest", u, v), self.sample("bare", u, v), self.sample("clear", u, v)
        forest = (z > 360.0 + 70.0 * nf) | (nf > 1.1)
        cov = np.where(forest, 1, 2).astype("uint8")
        cov[forest & (nc > 1.6)] = 2                      # clearings in the forest
        cov[~forest & (nb > 0.7)] = 3                     # fallow / dry fields
        cov[self.village(u, v)] = 5
        cov[self.dam(u, v)] = 3
        cov[self.lake(u, v)] = 4
        return cov

    # -- fire
    def scar_coords(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        du, dv = u - _SCAR_CENTRE[0], v - _SCAR_CENTRE[1]
        along = du * _W[0] + dv * _W[1]
        cross = du * _W[1] - dv * _W[0]
        return along, cross

    def scar_depth(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Approximate distance (m) inside the burn-scar ellipse boundary (negative outside),
        the boundary roughened by noise (+-30 m)."""
        along, cross = self.scar_coords(u, v)
        rho = np.sqrt((along / _SCAR_A) ** 2 + (cross / _SCAR_B) ** 2)
        # radial scale of the ellipse along this direction
        theta = np.arctan2(cross / _SCAR_B, along / _SCAR_A)
        scale = np.hypot(_SCAR_A * np.cos(theta), _SCAR_B * np.sin(theta))
        return ((1.0 - rho) * scale + 30.0 * self.sample("scar", u, v)).astype("float32")

    def burned(self, u: np.ndarray, v: np.ndarray, cover: np.ndarray) -> np.ndarray:
        return (self.scar_depth(u, v) > 0) & ((cover == 1) | (cover == 2))

    def fire_intensity(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Flaming intensity 0..1 on the head and flanks of the scar: a band ``FRONT_DEPTH_M``
        deep inside the boundary, strongest at the head, fading to the flanks (no backing
        fire on the upwind rear)."""
        d = self.scar_depth(u, v)
        along, cross = self.scar_coords(u, v)
        ang = np.degrees(np.arctan2(np.abs(cross) * (_SCAR_A / _SCAR_B), along))
        w_ang = np.clip(1.0 - ang / FRONT_HALF_ANGLE_DEG, 0.0, 1.0) ** 0.5
        w_depth = np.where((d > 0) & (d < FRONT_DEPTH_M), np.exp(-(((d - 25.0) / 22.0) ** 2)), 0.0)
        noise = 0.95 + 0.3 * self.sample("fire", u, v)
        return np.clip(w_ang * w_depth * noise, 0.0, 1.0).astype("float32")

    # -- smoke & cloud
    def head_point(self) -> tuple[float, float]:
        """Local (u, v) of the head of the fire (most downwind point of the scar ellipse)."""
        p = _SCAR_CENTRE + _SCAR_A * _W
        return (float(p[0]), float(p[1]))

    def smoke_opacity(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Smoke opacity at B02 (0..0.9): a plume from the fire front drifting towards
        ``WIND_FROM_DEG + 180``, widening linearly (Gaussian plume, sigma = 90 m + 0.22 x
        distance) and thinning over 3 km, with turbulent texture."""
        hx, hy = self.head_point()
        src = np.array([hx, hy]) - 150.0 * _W           # smoke rises from the whole head zone
        du, dv = u - src[0], v - src[1]
        a = du * _W[0] + dv * _W[1]
        c = du * _W[1] - dv * _W[0]
        sig = 90.0 + 0.22 * np.maximum(a, 0.0)
        start = 1.0 / (1.0 + np.exp(-a / 60.0))
        alpha = 0.9 * np.exp(-np.maximum(a, 0.0) / 3000.0) * np.exp(-0.5 * (c / sig) ** 2) * start
        tex = 1.0 + 0.25 * self.sample("smoke", u, v)
        return np.clip(alpha * tex, 0.0, 0.9).astype("float32")

    cloud_uv = (1500.0, 4200.0)
    cloud_radius = 200.0
    cloud_height_m = 1500.0

    def cloud_opacity(self, u: np.ndarray, v: np.ndarray, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        cu, cv = self.cloud_uv[0] + offset[0], self.cloud_uv[1] + offset[1]
        r = np.hypot(u - cu, v - cv) / self.cloud_radius
        uu, vv = u - offset[0], v - offset[1]
        n = self.sample("cloud", uu, vv)
        return np.clip(1.6 * (1.0 - r) + 0.35 * n, 0.0, 1.0).astype("float32")

    def cloud_shadow_offset(self, sun_az: float, sun_el: float) -> tuple[float, float]:
        d = self.cloud_height_m / math.tan(math.radians(sun_el))
        az = math.radians(sun_az + 180.0)
        return (d * math.sin(az), d * math.cos(az))


# ---- misc -----------------------------------------------------------------------------------

def sun_position(when: datetime, lon: float, lat: float) -> tuple[float, float]:
    """(azimuth deg clockwise from north, elevation deg) of the sun, NOAA general solar
    position equations (accuracy ~0.5 deg, enough for shading and shadows)."""
    doy = when.timetuple().tm_yday
    hour = when.hour + when.minute / 60 + when.second / 3600
    g = 2 * math.pi / 365 * (doy - 1 + (hour - 12) / 24)
    eqt = 229.18 * (0.000075 + 0.001868 * math.cos(g) - 0.032077 * math.sin(g)
                    - 0.014615 * math.cos(2 * g) - 0.040849 * math.sin(2 * g))
    decl = (0.006918 - 0.399912 * math.cos(g) + 0.070257 * math.sin(g) - 0.006758 * math.cos(2 * g)
            + 0.000907 * math.sin(2 * g) - 0.002697 * math.cos(3 * g) + 0.00148 * math.sin(3 * g))
    tst = hour * 60 + eqt + 4 * lon
    ha = math.radians(tst / 4 - 180)
    phi = math.radians(lat)
    cosz = math.sin(phi) * math.sin(decl) + math.cos(phi) * math.cos(decl) * math.cos(ha)
    zen = math.acos(max(-1.0, min(1.0, cosz)))
    az = math.degrees(math.atan2(math.sin(ha), math.cos(ha) * math.sin(phi) - math.tan(decl) * math.cos(phi))) + 180.0
    return (az % 360.0, 90.0 - math.degrees(zen))


def ignition_uv() -> tuple[float, float]:
    return (float(_IGNITION[0]), float(_IGNITION[1]))


def scar_polygon(n: int = 180) -> Polygon:
    """The noise-free burn-scar ellipse (local coords), for documentation/truth."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    a, c = _SCAR_A * np.cos(th), _SCAR_B * np.sin(th)
    u = _SCAR_CENTRE[0] + a * _W[0] + c * _W[1]
    v = _SCAR_CENTRE[1] + a * _W[1] - c * _W[0]
    return Polygon(np.column_stack([u, v]))


def lines_of(ways: list[Way]) -> list[LineString]:
    return [LineString(w.coords) for w in ways]


def point(uv: tuple[float, float]) -> Point:
    return Point(uv)


__all__ = ["World", "Way", "build_roads", "split_at_junctions", "shelters", "evacuees", "sun_position",
           "scene_grid", "uav_grid", "tsp", "to_map", "to_local", "scar_polygon", "ignition_uv", "shapely"]
