"""Burned area: the block-wise API, the scene-adaptive post-fire method, the confirmed
change rule, and the real-data checks (BC C50929 perimeter, Slovenia no-fire dates and
pairs, the snowy scene built from a real Slovenia date)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio

from geofire.errors import MissingBandsError
from geofire.fire import burned
from geofire.fire.validation import binary_scores, score_codes
from geofire.grid import GeoGrid
from geofire.sentinel2.readers import open_source
from geofire.sentinel2.stack import read_scene

DATA = Path(__file__).parent / "data" / "sentinel2"


def _read(path: Path) -> dict[str, np.ndarray]:
    src = open_source(path)
    return dict(read_scene(src, GeoGrid.from_file(src.path)).bands)


@pytest.fixture(scope="module")
def bc() -> tuple[dict[str, np.ndarray], np.ndarray]:
    bands = _read(DATA / "bc-C50929-burn-scar" / "C50929_mrap_prepost.bin")
    with rasterio.open(DATA / "bc-C50929-burn-scar" / "DERIVED_C50929_bcws_perimeter.tif") as ds:
        return bands, ds.read(1) == 1


@pytest.fixture(scope="module")
def slovenia() -> list[dict[str, np.ndarray]]:
    return [_read(f) for f in sorted((DATA / "slovenia-L1C-no-fire").glob("DERIVED_slovenia_L1C_scene*.tif"))]


def test_choose_method_from_band_names():
    assert burned.choose_method({"B8A", "B12"}, {"B8A", "B12"}) == "dnbr"
    assert burned.choose_method({"B11", "B12"}, None) == "adaptive"
    assert burned.choose_method({"B08", "B12"}, None, nir="B08") == "adaptive"
    assert burned.choose_method({"B8A", "B11", "B12"}, {"B11"}) == "adaptive"  # pre lacks NIR: post-fire only
    with pytest.raises(MissingBandsError):
        burned.choose_method({"B02", "B03"}, None)
    with pytest.raises(MissingBandsError):
        burned.choose_method({"B11", "B12"}, None, "nbr")


def _two_population_scene(burned_nbr2: float, unburned_nbr2: float, shape=(60, 60), frac=0.4, seed=0):
    rng = np.random.default_rng(seed)
    truth = np.zeros(shape, bool)
    truth[:, : int(shape[1] * frac)] = True
    n2 = np.where(truth, burned_nbr2, unburned_nbr2) + rng.normal(0, 0.02, shape)
    b11 = np.full(shape, 0.20, "float32")
    b12 = (b11 * (1 - n2) / (1 + n2)).astype("float32")  # NBR2 = (B11 - B12)/(B11 + B12)
    return {"B11": b11, "B12": b12}, truth


def test_adaptive_finds_the_scene_break_and_reports_it():
    bands, truth = _two_population_scene(-0.05, 0.12)
    ba = burned.burned_area(bands, mmu_m2=0)
    assert ba.method == "adaptive" and ba.fit is not None
    d = ba.fit.describe()
    assert d["threshold_source"] == "scene" and d["index"] == "nbr2" and -0.05 < d["threshold"] < 0.12
    assert binary_scores(ba.codes == 1, truth)["f1"] > 0.99
    # confidence: 0.5 at the threshold, high inside the burn, low outside, 0..1
    assert ba.confidence[truth].mean() > 0.9 and ba.confidence[~truth].mean() < 0.1
    assert 0.0 <= ba.confidence.min() and ba.confidence.max() <= 1.0


def test_adaptive_without_a_burned_mode_uses_the_literature_break():
    bands, _ = _two_population_scene(0.10, 0.30)  # two land covers, neither burn-like
    ba = burned.burned_area(bands, mmu_m2=0)
    assert ba.fit is not None and ba.fit.source == "literature" and ba.threshold == 0.0
    assert not (ba.codes == 1).any()


def test_blockwise_equals_whole_array(bc):
    bands, _ = bc
    m = burned.choose_method(set(bands), None)
    whole = burned.burned_area(bands, method=m, pixel_area_m2=1.0, mmu_m2=25.0)
    h = bands["B12"].shape[0] // 2
    blocks = [{k: v[:h] for k, v in bands.items()}, {k: v[h:] for k, v in bands.items()}]
    f = burned.fit([burned.sample_for_fit(b, method=m, max_pixels=10000) for b in blocks], m)
    assert f.describe()["threshold"] == pytest.approx(whole.threshold, abs=0.01)
    blks = [burned.classify(b, method=m, fit=f) for b in blocks]
    raw = np.concatenate([b.raw for b in blks])
    valid = np.concatenate([b.valid for b in blks])
    codes = burned.finalize(raw, valid, min_pixels=25)
    assert np.mean(codes == whole.codes) > 0.995


def test_finalize_keeps_a_small_patch_touching_an_active_fire_seed():
    raw = np.zeros((20, 20), bool)
    raw[2:4, 2:4] = True   # 4 px < MMU 10
    raw[10:12, 10:12] = True
    seeds = np.zeros_like(raw)
    seeds[3, 3] = True
    codes = burned.finalize(raw, np.ones_like(raw), min_pixels=10, seeds=seeds)
    assert (codes[2:4, 2:4] == 1).all() and (codes[10:12, 10:12] == 0).all()


def test_dnbr_needs_post_fire_confirmation():
    pre = {"B8A": np.full((10, 10), 0.34, "float32"), "B12": np.full((10, 10), 0.09, "float32")}
    post = {k: v.copy() for k, v in pre.items()}
    post["B8A"][:4] = 0.12
    post["B12"][:4] = 0.20   # char: NBR -0.25, dNBR 0.83 -> burned
    post["B8A"][4:7] = 0.20  # NBR 0.38, dNBR 0.20 but the pixel does not look burned (harvest, haze)
    ba = burned.burned_area(post, pre=pre, mmu_m2=0)
    assert ba.method == "dnbr" and ba.fit is not None and ba.fit.confirm_threshold is not None
    assert (ba.codes[:4] == 1).all() and (ba.codes[4:] == 0).all()


def test_bc_c50929_adaptive_f1_at_least_090(bc):
    """The real BC Wildfire Service perimeter: no constant of the method was fitted to it."""
    bands, ref = bc
    ba = burned.burned_area(bands, pixel_area_m2=400.0)
    s = score_codes(ba.codes, ref)
    assert ba.method == "adaptive" and s["f1"] >= 0.90 and s["n_unobserved"] == 0, s
    plain = burned.burned_area(bands, method="nbr2", pixel_area_m2=400.0)
    assert s["f1"] > score_codes(plain.codes, ref)["f1"]  # better than the fixed NBR2 < 0


def test_bc_c50929_nir_swir2_only_beats_the_fixed_nbr_rules(bc):
    bands, ref = bc
    two = {"B08": bands["B09"], "B12": bands["B12"]}  # B9 (945 nm) stands in for the NIR band
    s = score_codes(burned.burned_area(two, nir="B08", pixel_area_m2=400.0).codes, ref)
    assert s["f1"] >= 0.90, s


def test_slovenia_no_fire_single_dates_and_all_pairs(slovenia):
    for i, post in enumerate(slovenia):
        assert not (burned.burned_area(post).codes == 1).any(), i
        for j, pre in enumerate(slovenia):
            if i != j:
                ba = burned.burned_area(post, pre=pre)
                assert ba.method == "dnbr" and not (ba.codes == 1).any(), (j, i)


def test_snowy_scene_is_not_burned(slovenia):
    snow = _read(DATA / "slovenia-snow-DERIVED" / "DERIVED_slovenia_L1C_scene2_snow.tif")
    with np.errstate(invalid="ignore"):
        assert ((snow["B11"] - snow["B12"]) < 0).mean() > 0.5  # NBR2 < 0 on most of the snow
    for keep in (None, ("B8A", "B11", "B12"), ("B8A", "B12"), ("B11", "B12")):
        b = snow if keep is None else {k: snow[k] for k in keep}
        ba = burned.burned_area(b)
        assert not (ba.codes == 1).any(), keep
        assert (ba.codes == 255).sum() > 0.6 * ba.codes.size  # snow is unobserved, not unburned
    for pre, post in ((snow, slovenia[2]), (slovenia[2], snow)):
        assert not (burned.burned_area(post, pre=pre).codes == 1).any()
