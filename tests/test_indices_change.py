"""Change and burn indices against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from geofire.fire import indices


def px(**v: float) -> dict[str, np.ndarray]:
    return {k: np.array([x], dtype="float32") for k, x in v.items()}


def test_rbr_and_dnbr2():
    pre, post = np.array([0.6], "float32"), np.array([-0.2], "float32")
    # Parks et al. (2014): dNBR / (NBR_pre + 1.001)
    assert indices.rbr(pre, post)[0] == pytest.approx(0.8 / 1.601, rel=1e-5)
    assert indices.dnbr2(np.array([0.3], "float32"), np.array([-0.1], "float32"))[0] == pytest.approx(0.4, rel=1e-5)


def test_mirbi_baim_ndsi_ndwi():
    b = px(B03=0.08, B08=0.30, B8A=0.12, B11=0.18, B12=0.20)
    assert indices.mirbi(b)[0] == pytest.approx(10 * 0.20 - 9.8 * 0.18 + 2, rel=1e-5)
    assert indices.baim(b)[0] == pytest.approx(1 / ((0.05 - 0.12) ** 2 + (0.2 - 0.20) ** 2), rel=1e-4)
    assert indices.ndsi(b)[0] == pytest.approx((0.08 - 0.18) / 0.26, rel=1e-5)
    assert indices.ndwi(b)[0] == pytest.approx((0.08 - 0.30) / 0.38, rel=1e-5)
    at_char_point = px(B8A=0.05, B12=0.2)
    assert np.isnan(indices.baim(at_char_point)[0])
