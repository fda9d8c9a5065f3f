"""Synthetic Sentinel-2 reflectances of the demo world: plausible per cover, fire and smoke
where the truth says, in the published ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geofire.synth import s2 as S2
from geofire.synth import world as S
from geofire.synth.spectra import BANDS


@pytest.fixture(scope="module")
def r() -> S2.S2Result:
    world = S.World(20220824)
    az, el = S.sun_position(S.SENSING_TIME, 106.40, 29.84)
    return S2.synthesize(world, az, el)


def _up(a: np.ndarray, k: int) -> np.ndarray:
    return np.kron(a, np.ones((k, k), dtype=a.dtype))


def _clean(r: S2.S2Result) -> np.ndarray:
    return (r.smoke10 < 0.02) & (r.cloud10 < 0.01) & (r.shadow10 < 0.01) & (r.burned10 < 0.01)


def test_shapes_native_resolution(r):
    H, W = r.cover10.shape
    for b in BANDS:
        k = {10: 1, 20: 2, 60: 6}[{"B01": 60, "B09": 60, "B10": 60}.get(
            b, 10 if b in ("B02", "B03", "B04", "B08") else 20)]
        assert r.reflectance[b].shape == (H // k, W // k), b
    assert set(r.dn) == set(BANDS) - {"B10"}           # L2A has no cirrus band
    assert r.scl.shape == (H // 2, W // 2) and r.scl.dtype == np.uint8


def test_dn_encoding_offset(r):
    for b in ("B02", "B8A", "B11"):
        dn = r.dn[b].astype(float)
        ok = dn < 65535
        np.testing.assert_allclose((dn[ok] - 1000) / 10000, r.reflectance[b][ok], atol=5.1e-5)


def test_ndvi_per_cover(r):
    R = r.reflectance
    ndvi = (R["B08"] - R["B04"]) / (R["B08"] + R["B04"])
    clean = _clean(r)
    forest = clean & (r.cover10 == 1)
    water = clean & (r.cover10 == 4)
    bare = clean & (r.cover10 == 3)
    assert forest.sum() > 10000 and water.sum() > 500 and bare.sum() > 1000
    assert np.percentile(ndvi[forest], 5) > 0.6
    assert np.percentile(ndvi[water], 95) < 0
    assert np.median(ndvi[bare]) < 0.3
    # water: low NIR and SWIR
    w20 = _clean(r)[::2, ::2] & (r.cover10[::2, ::2] == 4)
    assert np.median(R["B11"][w20]) < 0.03 and np.median(R["B12"][w20]) < 0.03


def test_burn_scar_low_nir_high_swir(r):
    R = r.reflectance
    burned20 = (S2.block_mean(r.burned10, 2) > 0.99) & (r.fire20 == 0) & (S2.block_mean(r.smoke10, 2) < 0.3)
    forest20 = ((S2.block_mean(_clean(r).astype(float), 2) == 1)
                & (S2.block_mean((r.cover10 == 1).astype(float), 2) == 1))
    nbr = (R["B8A"] - R["B12"]) / (R["B8A"] + R["B12"])
    assert burned20.sum() > 200
    assert np.median(nbr[burned20]) < 0 < np.median(nbr[forest20])
    # dNBR-like separation well above the 0.27 "moderate severity" threshold (Key & Benson 2006)
    assert np.median(nbr[forest20]) - np.median(nbr[burned20]) > 0.4


def test_active_fire_pixels(r):
    fire = r.fire20 > 0
    sat = r.dn["B12"] == 65535
    assert fire.sum() >= 60 and sat.sum() >= 15
    assert np.array_equal(sat, r.fire20 >= S2.SATURATION_I)   # saturation only on the hot core
    R = r.reflectance
    b12 = np.where(sat, 6.5, R["B12"])
    # Hu et al. 2021 / Murphy et al. 2016 style tests hold on every fire pixel ...
    assert np.all(b12[fire] / R["B11"][fire] >= 1.4)
    assert np.all(b12[fire] / R["B8A"][fire] >= 1.4)
    assert np.all(b12[fire] >= 0.15)
    # ... and on (almost) no other pixel
    other = ~fire & (R["B12"] / R["B11"] >= 1.4) & (R["B12"] / R["B8A"] >= 1.4) & (R["B12"] >= 0.15)
    assert other.sum() == 0
    # elevated B11 and B8A on the hot core versus the burn scar around it
    scar = (S2.block_mean(r.burned10, 2) > 0.99) & ~fire
    assert np.median(R["B11"][sat]) > 2 * np.median(R["B11"][scar])
    assert np.median(R["B8A"][sat]) > np.median(R["B8A"][scar]) + 0.08
    # Sen2Cor flags saturated pixels as SCL 1
    assert np.all(r.scl[sat] == 1) and np.all(r.scl[~sat] != 1)


def test_smoke_raises_visible_not_swir(r):
    R = r.reflectance
    forest = (r.cover10 == 1) & (r.burned10 == 0) & (r.cloud10 < 0.01)
    thick, clear = forest & (r.smoke10 > 0.5), forest & (r.smoke10 < 0.02)
    assert thick.sum() > 300
    b2_thick, b2_clear = np.median(R["B02"][thick]), np.median(R["B02"][clear])
    assert b2_thick > b2_clear + 0.1
    assert np.median(R["B03"][thick]) > np.median(R["B03"][clear]) + 0.08
    t20, c20 = thick[::2, ::2], clear[::2, ::2]
    b12_t, b12_c = np.median(R["B12"][t20]), np.median(R["B12"][c20])
    assert abs(b12_t - b12_c) < 0.2 * b12_c      # SWIR sees through the smoke


def test_plume_drifts_downwind(r):
    # smoke-weighted centroid lies downwind (towards 45 deg) of the fire
    g10 = S.scene_grid(10)
    X, Y = g10.cell_centres()
    w = r.smoke10
    cx, cy = (X * w).sum() / w.sum(), (Y * w).sum() / w.sum()
    g20 = S.scene_grid(20)
    rows, cols = np.nonzero(r.fire20 > 0)
    fx, fy = g20.pixel_to_map(rows, cols)
    bearing = math.degrees(math.atan2(cx - fx.mean(), cy - fy.mean())) % 360
    assert bearing == pytest.approx((S.WIND_FROM_DEG + 180) % 360, abs=10)


def test_scl_classes(r):
    water20 = S2.block_mean((r.cover10 == 4).astype(float), 2) > 0.99
    assert np.mean(r.scl[water20] == 6) > 0.95
    cloud20 = S2.block_mean(r.cloud10, 2) > 0.8
    assert cloud20.sum() > 10 and np.all(np.isin(r.scl[cloud20], (8, 9)))
    forest20 = S2.block_mean((_clean(r) & (r.cover10 == 1)).astype(float), 2) == 1
    assert np.mean(r.scl[forest20] == 4) > 0.99
    assert np.any(r.scl == 3)   # cloud shadow
