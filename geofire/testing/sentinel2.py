"""Small synthetic Sentinel-2 reflectance scenes with known fire, smoke, burn scar and cloud
pixels, at every band's native resolution, ready for :func:`geofire.synth.safe.write_safe`.

Spectra are the ``generic_*`` rows of the one spectra table, :mod:`geofire.synth.spectra`
(ESA Sentinel-2 User Handbook; Hu et al. 2021 Fig. 3 for flaming fronts): vegetation, a
charred burn scar, a flaming front that saturates B12, bluish smoke that is transparent in the
SWIR, and a bright cloud.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from geofire.sentinel2.bands import BANDS, BY_NAME, L2A_BANDS
from geofire.synth.spectra import reflectance

__all__ = ["SCL_OF", "SPECTRA", "SURFACES", "SyntheticScene", "scl_native", "synthetic_scene", "to_native"]

#: Surface types of the synthetic scene, in the order they are painted under one another.
SURFACES: tuple[str, ...] = ("vegetation", "burned", "fire", "smoke", "cloud")

#: Reflectance per band for the surface types of the synthetic scene: the ``generic_*`` rows
#: of :mod:`geofire.synth.spectra` (B12 of ``fire`` is saturated, DN 65535).
SPECTRA: dict[str, dict[str, float]] = {k: reflectance(f"generic_{k}") for k in SURFACES}

#: SCL class per surface type (L2A scene classification legend).
SCL_OF = {"vegetation": 4, "burned": 5, "fire": 1, "smoke": 7, "cloud": 9}


@dataclass
class SyntheticScene:
    """10 m reflectance per band (``bands``), the surface-type map (``kind``, names as in
    :data:`SPECTRA`) and the SCL at 10 m."""

    bands: dict[str, np.ndarray]
    kind: np.ndarray
    scl: np.ndarray


def synthetic_scene(shape: tuple[int, int] = (120, 120), *, fire: Iterable[tuple[slice, slice]] = (),
                    burned: Iterable[tuple[slice, slice]] = (), smoke: np.ndarray | None = None,
                    cloud: Iterable[tuple[slice, slice]] = (), seed: int = 0, noise: float = 0.002,
                    level: str = "L2A") -> SyntheticScene:
    """A scene of ``shape`` 10 m pixels: vegetation, with the given rectangles of burn scar,
    fire and cloud and the ``smoke`` boolean mask. Small Gaussian noise (seeded).

    Parameters
    ----------
    shape : tuple of int
        ``(rows, cols)`` of the 10 m grid.
    fire, burned, cloud : iterable of (slice, slice)
        Rectangles (row slice, column slice) of flaming front, burn scar and cloud.
    smoke : numpy.ndarray of bool, optional
        Smoke mask of ``shape``.
    seed : int
        Seed of the noise.
    noise : float
        Standard deviation of the Gaussian noise, in reflectance (saturated pixels get none).
    level : str
        ``"L2A"`` (the L2A bands, no B10) or anything else for all 13 bands (L1C).

    Returns
    -------
    SyntheticScene
        The 10 m reflectance per band (float32, at least 0.0001), the surface-type map and the
        SCL. Painting order: burn scar, smoke, fire, cloud (a later one covers an earlier one).
    """
    H, W = shape
    kind = np.full(shape, "vegetation", dtype=object)
    for sl in burned:
        kind[sl] = "burned"
    if smoke is not None:
        kind[np.asarray(smoke, dtype=bool)] = "smoke"
    for sl in fire:
        kind[sl] = "fire"
    for sl in cloud:
        kind[sl] = "cloud"
    rng = np.random.default_rng(seed)
    names = L2A_BANDS if level == "L2A" else tuple(b.name for b in BANDS)
    bands: dict[str, np.ndarray] = {}
    for b in names:
        arr = np.zeros(shape, dtype="float64")
        for k, spec in SPECTRA.items():
            arr[kind == k] = spec[b]
        sat = arr >= 6.0
        arr = arr + rng.normal(0.0, noise, shape)
        arr[sat] = SPECTRA["fire"]["B12"]
        bands[b] = np.clip(arr, 0.0001, None).astype("float32")
    scl = np.zeros(shape, dtype="uint8")
    for k, v in SCL_OF.items():
        scl[kind == k] = v
    return SyntheticScene(bands, kind.astype(str), scl)


def to_native(bands: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """10 m arrays -> each band at its native resolution (block mean for reflectance; the
    maximum for saturated-looking values so saturation survives aggregation).

    Parameters
    ----------
    bands : dict of str to numpy.ndarray
        10 m reflectance per band name (as :attr:`SyntheticScene.bands`).

    Returns
    -------
    dict of str to numpy.ndarray
        Each band at 10, 20 or 60 m (blocks of 1, 2 or 6 pixels; a ragged edge is padded with
        the edge value). A block with a value ``>= 6.0`` keeps its maximum.
    """
    out: dict[str, np.ndarray] = {}
    for name, a in bands.items():
        f = BY_NAME[name].resolution_m // 10
        out[name] = _aggregate(a, f)
    return out


def _aggregate(a: np.ndarray, f: int, *, mode: str = "mean") -> np.ndarray:
    if f == 1:
        return a.copy()
    H, W = a.shape
    h, w = -(-H // f), -(-W // f)
    pad = np.pad(a, ((0, h * f - H), (0, w * f - W)), mode="edge")
    blocks = pad.reshape(h, f, w, f)
    if mode == "mode":
        return blocks[:, f // 2, :, f // 2]
    mean = blocks.mean(axis=(1, 3))
    mx = blocks.max(axis=(1, 3))
    return np.where(mx >= 6.0, mx, mean).astype(a.dtype)


def scl_native(scl10: np.ndarray) -> np.ndarray:
    """10 m SCL -> 20 m (centre-ish sample, as a classification must not be averaged).

    Parameters
    ----------
    scl10 : numpy.ndarray
        The scene classification at 10 m (uint8 SCL codes).

    Returns
    -------
    numpy.ndarray
        The SCL at 20 m: the pixel at offset (1, 1) of each 2 x 2 block.
    """
    return _aggregate(scl10, 2, mode="mode")
