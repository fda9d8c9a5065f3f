"""Fast tests of the synthetic demo world: spectra, noise, layout, roads topology, sun."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import networkx as nx
import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from geofire.aoi import to_crs
from geofire.synth import world as S
from geofire.synth.noise import fractal_noise, sample_bilinear, smooth_noise
from geofire.synth.spectra import BANDS, WAVELENGTH_NM, ndvi, smoke_weight, spectrum


def _aoi_utm():
    w, s, e, n = S.AOI_LONLAT
    return to_crs(box(w, s, e, n), "EPSG:4326", S.CRS_UTM)


# ---- spectra ---------------------------------------------------------------------------------

def test_spectra_have_13_bands_in_range():
    for name in ("forest", "grass", "bare", "water", "village", "asphalt", "track", "burned", "cloud", "smoke"):
        s = spectrum(name)
        assert s.shape == (13,)
        assert np.all((s > 0) & (s < 1))


def test_spectra_indices_match_literature_ranges():
    assert ndvi(spectrum("forest")) > 0.75           # dense summer forest
    assert 0.4 < ndvi(spectrum("grass")) < 0.65      # dry grass / crops in the 2022 drought
    assert ndvi(spectrum("bare")) < 0.25
    assert ndvi(spectrum("water")) < 0
    assert ndvi(spectrum("asphalt")) < 0.2
    b = spectrum("burned")
    nbr = (b[8] - b[12]) / (b[8] + b[12])
    f = spectrum("forest")
    assert nbr < 0 < (f[8] - f[12]) / (f[8] + f[12])  # burn scar: NBR negative, forest positive
    # red edge: reflectance rises steeply from B04 through B05..B07 for vegetation
    assert f[3] < f[4] < f[5] < f[6] < f[7]
    w = spectrum("water")
    assert w[11] < 0.01 and w[12] < 0.01


def test_smoke_weight_follows_angstrom_law():
    assert smoke_weight("B02") == pytest.approx(1.0)
    assert smoke_weight("B12") == pytest.approx((2202.4 / 492.4) ** -1.8)
    ws = [smoke_weight(b) for b in BANDS]
    order = np.argsort([WAVELENGTH_NM[b] for b in BANDS])
    assert np.all(np.diff(np.asarray(ws)[order]) < 0)   # monotone decreasing with wavelength
    assert smoke_weight("B12") < 0.1


# ---- noise -----------------------------------------------------------------------------------

def test_noise_is_deterministic_and_normalised():
    a = smooth_noise(np.random.default_rng(1), (64, 80), 4.0)
    b = smooth_noise(np.random.default_rng(1), (64, 80), 4.0)
    c = smooth_noise(np.random.default_rng(2), (64, 80), 4.0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert abs(a.mean()) < 1e-5 and a.std() == pytest.approx(1.0, abs=1e-4)
    # smoother than white noise: neighbour correlation near exp(-1/(4 sigma^2))
    r = np.corrcoef(a[:, :-1].ravel(), a[:, 1:].ravel())[0, 1]
    assert r == pytest.approx(math.exp(-1 / (4 * 4.0**2)), abs=0.03)
    f = fractal_noise(np.random.default_rng(1), (64, 64), 8.0)
    assert f.std() == pytest.approx(1.0, abs=1e-4)


def test_sample_bilinear_pixel_centres_and_midpoints():
    field = np.arange(12, dtype="float32").reshape(3, 4)
    assert sample_bilinear(field, np.array([1.0]), np.array([2.0]))[0] == pytest.approx(6.0)
    assert sample_bilinear(field, np.array([0.5]), np.array([0.5]))[0] == pytest.approx((0 + 1 + 4 + 5) / 4)


# ---- layout ----------------------------------------------------------------------------------

def test_grids_nest_and_scene_covers_aoi():
    g10, g20, g60 = S.scene_grid(10), S.scene_grid(20), S.scene_grid(60)
    assert g10.shape[0] % 6 == 0 and g10.shape[1] % 6 == 0
    assert g20.shape == (g10.shape[0] // 2, g10.shape[1] // 2)
    assert g60.shape == (g10.shape[0] // 6, g10.shape[1] // 6)
    assert box(*g10.bounds).contains(_aoi_utm())
    assert _aoi_utm().contains(box(*S.uav_grid().bounds))
    assert S.uav_grid().shape == (2000, 2000)


def test_places_inside_aoi_and_fire_geometry():
    aoi = _aoi_utm()
    world = S.World(7)
    roads = world.roads
    for item in S.shelters(roads) + S.evacuees(roads):
        assert aoi.contains(Point(*S.to_map(*item["uv"]))), item["name"]
    # fire head is downwind (towards 45 deg) of the ignition and inside the UAV footprint
    ix, iy = S.ignition_uv()
    hx, hy = world.head_point()
    bearing = math.degrees(math.atan2(hx - ix, hy - iy)) % 360
    assert bearing == pytest.approx((S.WIND_FROM_DEG + 180) % 360, abs=0.5)
    assert box(S.UAV_U0, S.UAV_V0, S.UAV_U0 + S.UAV_SIZE, S.UAV_V0 + S.UAV_SIZE).contains(Point(hx, hy))
    # Village A is downwind of the fire, the shelters are not
    va = S.tsp(*S.VILLAGES["Village A"][:2])
    assert (va[0] - hx) * math.sin(math.radians(45)) + (va[1] - hy) * math.cos(math.radians(45)) > 300
    for sh in S.shelters(roads):
        u, v = sh["uv"]
        along = (u - hx) * math.sin(math.radians(45)) + (v - hy) * math.cos(math.radians(45))
        cross = abs((u - hx) * math.cos(math.radians(45)) - (v - hy) * math.sin(math.radians(45)))
        assert along < 0 or cross > 1000, sh["name"]


def test_evacuees_and_shelters_lie_on_roads():
    world = S.World(7)
    lines = [LineString(w.coords) for w in world.roads]
    for item in S.shelters(world.roads) + S.evacuees(world.roads):
        assert min(ln.distance(Point(item["uv"])) for ln in lines) < 1e-6, item["name"]


def test_road_network_is_connected_and_noded():
    pieces = S.split_at_junctions(S.build_roads())
    G = nx.Graph()
    for w in pieces:
        G.add_edge(w.coords[0], w.coords[-1])
    assert nx.is_connected(G)
    # pieces meet only at their end points (no unnoded crossings)
    lines = [LineString(w.coords) for w in pieces]
    for i, a in enumerate(lines):
        for b in lines[i + 1:]:
            inter = a.intersection(b)
            if inter.is_empty:
                continue
            ends = {a.coords[0], a.coords[-1]} & {b.coords[0], b.coords[-1]}
            pts = [inter] if inter.geom_type == "Point" else list(getattr(inter, "geoms", []))
            assert pts and all(p.geom_type == "Point" and (p.x, p.y) in ends for p in pts), (a, b, inter)
    kinds = {w.highway for w in pieces}
    assert {"secondary", "tertiary", "unclassified", "track", "residential", "service"} <= kinds
    assert {w.condition for w in pieces if w.highway == "track"} == {"poor"}


def test_world_is_deterministic_per_seed():
    a, b, c = S.World(11), S.World(11), S.World(12)
    u, v = np.meshgrid(np.linspace(0, S.SCENE_W, 50), np.linspace(0, S.SCENE_H, 60))
    assert np.array_equal(a.elevation(u, v), b.elevation(u, v))
    assert not np.array_equal(a.elevation(u, v), c.elevation(u, v))
    z = a.elevation(u, v)
    assert 200 < z.min() < 320 and 800 < z.max() < 1050   # Jinyun Mountain: valleys ~250 m, top 952 m
    cov = a.cover(u, v)
    assert set(np.unique(cov)) <= {1, 2, 3, 4, 5}


# ---- sun -------------------------------------------------------------------------------------

def test_sun_position_known_answers():
    lat, lon = 29.84, 106.40
    # elevation peaks at solar noon at 90 - lat + declination (declination on 24 Aug ~ +11.0 deg)
    day = datetime(2022, 8, 24, tzinfo=UTC)
    best = max((S.sun_position(day + timedelta(minutes=m), lon, lat)[1], m) for m in range(0, 720, 2))
    assert best[0] == pytest.approx(90 - lat + 11.0, abs=0.6)
    # local solar noon: 12:00 - lon/15 h - equation of time (~ -2 min) -> ~04:56 UTC
    assert best[1] == pytest.approx(4 * 60 + 56, abs=6)
    az_morning = S.sun_position(S.SENSING_TIME, lon, lat)[0]
    assert 90 < az_morning < 180                            # mid-morning: sun in the south-east
