"""Synthetic Sentinel-2 Level-2A reflectances of the demo world, band by band at native
resolution, plus the scene classification (SCL) and the truth layers.

Physics, kept simple and documented in ``docs/demo-scenario.md``:

1. Sub-pixel land-cover fractions at 10 m (from the 5 m world, roads from the vectors at 2 m)
   mix the typical spectra of :mod:`geofire.synth.spectra` linearly.
2. Residual terrain illumination after Sen2Cor's terrain correction: 20 % of the Lambertian
   factor ``cos(i) / cos(sun zenith)`` (Teillet et al. 1982).
3. Smoke: ``rho = (1 - a_b) rho_surface + a_b rho_smoke`` with the opacity a_b following the
   Angstrom law (a_B02 up to 0.9, a_B12 ~ 0.06 a_B02).
4. One small cumulus cloud and its shadow (from the sun position), so the masks have work.
5. Sensor noise (sigma 0.0015 reflectance), block means to 20 m and 60 m.
6. The flaming front at 20 m: B12 = 0.35 + 1.3 I, B11 += 0.95 I^1.5, B8A += 0.22 I for the
   intensity I in 0..1; I >= 0.5 saturates B12 (DN 65535), which Sen2Cor flags as SCL 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geofire.synth import world as S
from geofire.synth.spectra import BANDS, RESOLUTION_M, smoke_weight, spectrum

SATURATION_I = 0.5
FIRE_MIN_I = 0.05
BASELINE = "05.10"


@dataclass
class S2Result:
    reflectance: dict[str, np.ndarray]       # band -> float32 at native resolution
    dn: dict[str, np.ndarray]                # L2A bands (no B10) -> uint16 DN
    scl: np.ndarray                          # uint8 at 20 m
    cover10: np.ndarray                      # truth land cover (codes of spectra.COVER_CLASSES)
    burned10: np.ndarray                     # truth burned fraction 0..1
    fire20: np.ndarray                       # truth fire intensity 0..1 at 20 m
    smoke10: np.ndarray                      # truth smoke opacity at B02
    cloud10: np.ndarray                      # truth cloud opacity
    shadow10: np.ndarray                     # truth cloud-shadow strength
    dem10: np.ndarray


def block_mean(a: np.ndarray, k: int) -> np.ndarray:
    h, w = a.shape[-2:]
    return a.reshape(*a.shape[:-2], h // k, k, w // k, k).mean(axis=(-3, -1))


def _road_fractions(world: S.World) -> tuple[np.ndarray, np.ndarray]:
    """Paved and unpaved road area fraction per 10 m pixel (rasterised at 2 m)."""
    from rasterio.features import rasterize
    from shapely.geometry import LineString

    g2 = S.scene_grid(2.0)
    out = []
    for paved in (True, False):
        shapes = []
        for w in world.roads:
            if w.paved != paved:
                continue
            xs, ys = S.to_map(*np.asarray(w.coords).T)
            shapes.append((LineString(np.column_stack([xs, ys])).buffer(w.width_m / 2, cap_style="flat"), 1))
        m = rasterize(shapes, out_shape=g2.shape, transform=g2.transform, fill=0, dtype="uint8")
        out.append(block_mean(m.astype("float32"), 5))
    return out[0], out[1]


def terrain_factor(dem: np.ndarray, res: float, sun_az: float, sun_el: float, weight: float = 0.2) -> np.ndarray:
    """``1 + weight * (cos(i)/cos(z) - 1)``: the share of the Lambertian terrain effect left
    after terrain correction; ``i`` = incidence angle on the slope, ``z`` = sun zenith."""
    gy, gx = np.gradient(dem.astype("float64"), res)
    dzdx, dzdn = gx, -gy                         # rows run north -> south
    slope = np.arctan(np.hypot(dzdx, dzdn))
    aspect = np.arctan2(-dzdx, -dzdn)            # downhill direction, clockwise from north
    zen = math.radians(90.0 - sun_el)
    cos_i = np.cos(zen) * np.cos(slope) + np.sin(zen) * np.sin(slope) * np.cos(math.radians(sun_az) - aspect)
    return np.clip(1.0 + weight * (cos_i / math.cos(zen) - 1.0), 0.6, 1.3).astype("float32")


def synthesize(world: S.World, sun_az: float, sun_el: float, *, pre_fire: bool = False,
               cloud_offset_m: tuple[float, float] | None = (0.0, 0.0)) -> S2Result:
    """One synthetic Sentinel-2 pass over the demo scene.

    Parameters
    ----------
    world : World
        The scenario.
    sun_az, sun_el : float
        Sun azimuth and elevation (degrees) of the pass.
    pre_fire : bool, optional
        A pass before the fire: no scar, no flames, no smoke.
    cloud_offset_m : tuple of float or None, optional
        Where the scenario's cloud sits, shifted by (u, v) metres; None: a pass without clouds.

    Returns
    -------
    S2Result
        Reflectance, DNs, SCL and the truth layers of the pass.
    """
    g5, g10, g20 = S.scene_grid(5.0), S.scene_grid(10.0), S.scene_grid(20.0)
    x5, y5 = g5.cell_centres()
    u5, v5 = S.to_local(x5, y5)
    z5 = world.elevation(u5, v5)
    cov5 = world.cover(u5, v5, z5)
    burned5 = np.zeros(cov5.shape, dtype=bool) if pre_fire else world.burned(u5, v5, cov5)
    bright = block_mean(world.fields["bright"], 2)
    nir = block_mean(world.fields["nir"], 2)

    frac = {k: block_mean((cov5 == k).astype("float32"), 2) for k in range(1, 6)}
    cover10 = np.argmax(np.stack([frac[k] for k in range(1, 6)]), axis=0).astype("uint8") + 1
    burned = block_mean(burned5.astype("float32"), 2)
    veg = frac[1] + frac[2]
    share_f = np.divide(frac[1], veg, out=np.zeros_like(veg), where=veg > 0)
    frac[1] = np.clip(frac[1] - burned * share_f, 0, 1)
    frac[2] = np.clip(frac[2] - burned * (1 - share_f), 0, 1)
    paved, track = _road_fractions(world)
    rest = np.clip(1.0 - paved - track, 0.0, 1.0)

    red_edge = np.array([b in ("B06", "B07", "B08", "B8A", "B09") for b in BANDS])[:, None, None]
    is_red = np.array([b == "B04" for b in BANDS])[:, None, None]

    def sp(name: str) -> np.ndarray:
        return spectrum(name)[:, None, None]

    forest = sp("forest") * (1 + 0.08 * bright) * np.where(red_edge, 1 + 0.07 * nir, 1.0) \
        * np.where(is_red, 1 - 0.08 * nir, 1.0)
    grass = sp("grass") * (1 + 0.10 * bright) * np.where(red_edge, 1 + 0.08 * nir, 1.0)
    bare = sp("bare") * (1 + 0.12 * bright)
    water = sp("water") * (1 + 0.05 * bright)
    g = np.clip(0.3 + 0.12 * nir, 0.1, 0.5)
    village = ((1 - g) * sp("village") + g * sp("forest")) * (1 + 0.10 * bright)
    burn = sp("burned") * (1 + 0.10 * bright)
    surf = (frac[1] * forest + frac[2] * grass + frac[3] * bare + frac[4] * water + frac[5] * village
            + burned * burn)
    refl = rest * surf + paved * sp("asphalt") + track * sp("track")

    dem10 = block_mean(z5, 2)
    topo = terrain_factor(dem10, 10.0, sun_az, sun_el)
    refl = refl * np.where(frac[4] > 0.5, 1.0, topo)

    x10, y10 = g10.cell_centres()
    u10, v10 = S.to_local(x10, y10)
    smoke = np.zeros(u10.shape, "float32") if pre_fire else world.smoke_opacity(u10, v10)
    ws = np.array([smoke_weight(b) for b in BANDS], dtype="float32")[:, None, None]
    a_b = np.clip(smoke[None] * ws, 0.0, 0.95)
    refl = (1 - a_b) * refl + a_b * sp("smoke")

    if cloud_offset_m is None:
        cloud = shadow = np.zeros(u10.shape, "float32")
    else:
        cu, cv = cloud_offset_m
        cloud = world.cloud_opacity(u10 - cu, v10 - cv)
        off = world.cloud_shadow_offset(sun_az, sun_el)
        shadow = world.cloud_opacity(u10 - cu, v10 - cv, offset=off) * (1 - cloud)
    refl = refl * (1 - 0.55 * shadow)[None]
    refl = (1 - cloud[None]) * refl + cloud[None] * sp("cloud")

    refl = refl + world.rng_detail.normal(0.0, 0.0015, size=refl.shape)
    refl = np.clip(refl, 0.0005, None).astype("float32")

    native: dict[str, np.ndarray] = {}
    for i, b in enumerate(BANDS):
        k = RESOLUTION_M[b] // 10
        native[b] = refl[i] if k == 1 else block_mean(refl[i], k).astype("float32")

    x20, y20 = g20.cell_centres()
    u20, v20 = S.to_local(x20, y20)
    fire = np.zeros(u20.shape, "float32") if pre_fire else world.fire_intensity(u20, v20)
    fire = np.where(fire >= FIRE_MIN_I, fire, 0.0).astype("float32")
    on = fire > 0
    native["B12"] = np.where(on, np.maximum(native["B12"], 0.35 + 1.3 * fire), native["B12"]).astype("float32")
    native["B11"] = (native["B11"] + 0.95 * fire**1.5).astype("float32")
    native["B8A"] = (native["B8A"] + 0.22 * fire).astype("float32")
    saturated = fire >= SATURATION_I

    from geofire.synth.safe import reflectance_to_dn

    dn = {b: reflectance_to_dn(native[b], BASELINE) for b in BANDS if b != "B10"}
    dn["B12"][saturated] = 65535

    # scene classification (Sen2Cor-like rules on the 20 m values)
    b4, b8 = block_mean(refl[3], 2), block_mean(refl[7], 2)
    ndvi = (b8 - b4) / (b8 + b4)
    water20 = block_mean(frac[4], 2)
    cloud20, shadow20 = block_mean(cloud, 2), block_mean(shadow, 2)
    scl = np.where(ndvi >= 0.4, 4, 5).astype("uint8")
    scl[water20 > 0.5] = 6
    scl[(shadow20 > 0.4) & (cloud20 < 0.35)] = 3
    scl[cloud20 > 0.35] = 8
    scl[cloud20 > 0.65] = 9
    scl[saturated] = 1

    cover10[(paved + track) > 0.3] = 6
    return S2Result(native, dn, scl, cover10, burned.astype("float32"), fire, smoke, cloud,
                    shadow.astype("float32"), dem10.astype("float32"))


__all__ = ["S2Result", "synthesize", "block_mean", "terrain_factor", "BASELINE", "SATURATION_I"]
