"""Guards: named exclusion masks from whatever bands exist."""

from __future__ import annotations

import numpy as np

from geofire.fire import guards


def px(**v: float) -> dict[str, np.ndarray]:
    return {k: np.array([[x]], dtype="float32") for k, x in v.items()}


VEG = dict(B02=0.03, B03=0.06, B04=0.04, B8A=0.35, B11=0.18, B12=0.08)
CHAR = dict(B02=0.04, B03=0.05, B04=0.06, B8A=0.12, B11=0.18, B12=0.20)
SNOW = dict(B02=0.90, B03=0.88, B04=0.85, B8A=0.70, B11=0.05, B12=0.08)
CLOUD = dict(B02=0.45, B03=0.45, B04=0.45, B8A=0.50, B11=0.40, B12=0.30)
WATER = dict(B02=0.06, B03=0.05, B04=0.03, B8A=0.02, B11=0.01, B12=0.01)
SOIL = dict(B02=0.10, B03=0.14, B04=0.20, B8A=0.30, B11=0.38, B12=0.33)


def hits(spec: dict[str, float], keep: tuple[str, ...] | None = None) -> set[str]:
    b = px(**{k: v for k, v in spec.items() if keep is None or k in keep})
    return {k for k, m in guards.exclusions(b).items() if m.any()}


def test_full_bands():
    assert hits(VEG) == set() and hits(CHAR) == set()
    assert hits(SNOW) == {"snow"}
    assert "cloud" in hits(CLOUD) and "snow" not in hits(CLOUD)
    assert hits(WATER) >= {"water"}
    assert hits(SOIL) == {"bare"}


def test_fallbacks_without_visible_bands():
    for keep in (("B8A", "B11", "B12"), ("B8A", "B12"), ("B11", "B12")):
        assert "snow" in hits(SNOW, keep), keep
        assert hits(CHAR, keep) == set() and hits(VEG, keep) == set(), keep
    assert "water" in hits(WATER, ("B8A", "B12"))
    assert "cloud" not in hits(CLOUD, ("B8A", "B12"))  # no blue: no cloud test ...
    assert "bare" in hits(CLOUD, ("B8A", "B12"))       # ... but bright pixels are not burnable


def test_nodata_and_split():
    b = px(B11=0.0, B12=0.0)
    ex = guards.exclusions(b)
    assert ex["nodata"].all()
    hidden, unburnable = guards.split(ex, (1, 1))
    assert hidden.all() and not unburnable.any()
    nan = px(B11=float("nan"), B12=0.2)
    assert guards.exclusions(nan)["nodata"].all()
