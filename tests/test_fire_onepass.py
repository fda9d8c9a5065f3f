"""The ingest with the fire products computed from its strips (one pass) writes what the ingest
followed by the products from the written stack writes: the same raster bytes, summary and
vector layers; the strips handed to a consumer cover the grid once, with their halo."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.windows import Window

from geofire.fire.onepass import ingest_with_fire_products
from geofire.fire.products import FireParams, compute_fire_products
from geofire.sentinel2.ingest import ingest
from geofire.sentinel2.readers import SceneSource, open_source
from geofire.sentinel2.stack import grid_for_source
from geofire.synth.safe import reflectance_to_dn, write_safe
from geofire.testing.sentinel2 import scl_native, synthetic_scene, to_native

#: 266 rows: with 64-row strips the last strip (10 rows) is shorter than the fire tests' halo (16)
H, W, BLOCK = 266, 300, 64


@pytest.fixture(scope="module")
def safe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A .SAFE with fire fronts across strip boundaries (rows 64 and 128) and in the last strip,
    a burn scar, smoke and a cloud."""
    smoke = np.zeros((H, W), bool)
    smoke[20:60, 150:260] = True
    sc = synthetic_scene((H, W), fire=[(slice(60, 70), slice(100, 140)), (slice(125, 131), slice(60, 200)),
                                       (slice(H - 8, H - 2), slice(10, 40))],
                         burned=[(slice(30, 200), slice(20, 180))], smoke=smoke,
                         cloud=[(slice(200, 240), slice(200, 260))])
    dn = {k: reflectance_to_dn(v, "05.10") for k, v in to_native(sc.bands).items()}
    return write_safe(tmp_path_factory.mktemp("onepass"), level="L2A", baseline="05.10",
                      sensing_time=datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC), bands=dn, crs="EPSG:32648",
                      transform_10m=Affine(10, 0, 699960, 0, -10, 3400020), scl=scl_native(sc.scl))


def _same_outputs(a: Path, b: Path, ra, rb) -> None:  # type: ignore[no-untyped-def]
    for name in ("stack.tif", "masks.tif"):
        with rasterio.open(a / name) as x, rasterio.open(b / name) as y:
            assert np.array_equal(x.read(), y.read(), equal_nan=True), name
    assert list(ra.rasters) == list(rb.rasters)
    for k, path in ra.rasters.items():
        assert path.read_bytes() == rb.rasters[k].read_bytes(), k
    assert json.dumps(ra.summary, default=str) == json.dumps(rb.summary, default=str)
    assert list(ra.vectors) == list(rb.vectors)
    for k, gdf in ra.vectors.items():
        other = rb.vectors[k]
        assert len(gdf) == len(other), k
        if len(gdf):
            assert bool(gdf.geometry.geom_equals(other.geometry).all()), k
            assert gdf.drop(columns="geometry").equals(other.drop(columns="geometry")), k


@pytest.mark.parametrize("block", [BLOCK, 512])  # strips (the last shorter than the halo); one strip
def test_one_pass_writes_what_ingest_then_products_write(safe: Path, tmp_path: Path, block: int) -> None:
    src = open_source(safe)
    grid = grid_for_source(src, 10.0)
    params = FireParams(block=block, quicklooks=False)
    a, b = tmp_path / "a", tmp_path / "b"
    ingest(src, grid, a / "stack.tif", a / "masks.tif", block=block)
    ra = compute_fire_products(a / "stack.tif", a / "masks.tif", a / "rasters", params)
    _, rb = ingest_with_fire_products(src, grid, b / "stack.tif", b / "masks.tif", b / "rasters", params)
    _same_outputs(a, b, ra, rb)
    assert ra.summary["active_fire"]["n_pixels"] > 0 and ra.summary["burned_area"]["area_ha"] > 0
    assert set(ra.rasters) >= {"nbr2", "smoke", "active_fire", "active_fire_agreement", "burned_area"}


def test_one_pass_with_a_fixed_threshold_without_smoke_with_quicklooks(safe: Path, tmp_path: Path) -> None:
    src = open_source(safe)
    grid = grid_for_source(src, 10.0)
    params = FireParams(block=BLOCK, quicklooks=True, burned_method="nbr", smoke_enabled=False,
                        algorithms=["liu2021", "murphy2016"], min_votes=1)
    a, b = tmp_path / "a", tmp_path / "b"
    ingest(src, grid, a / "stack.tif", a / "masks.tif", block=BLOCK)
    ra = compute_fire_products(a / "stack.tif", a / "masks.tif", a / "rasters", params, quicklook_dir=a / "ql")
    _, rb = ingest_with_fire_products(src, grid, b / "stack.tif", b / "masks.tif", b / "rasters", params,
                                      quicklook_dir=b / "ql")
    _same_outputs(a, b, ra, rb)
    assert "smoke" not in rb.rasters
    assert list(rb.quicklooks) == list(ra.quicklooks) and "active_fire" in rb.quicklooks
    for k, path in ra.quicklooks.items():
        assert path.read_bytes() == rb.quicklooks[k].read_bytes(), k


class _Recorder:
    """A strip consumer that keeps what it was given."""

    def __init__(self, halo: int) -> None:
        self.halo = halo
        self.calls: list[tuple[Window, Window, dict[str, np.ndarray], np.ndarray]] = []

    def __call__(self, bands: dict[str, np.ndarray], masks: np.ndarray, padded: Window, core: Window) -> None:
        self.calls.append((padded, core, {k: v.copy() for k, v in bands.items()}, masks.copy()))


def test_strips_cover_the_grid_once_with_their_halo(safe: Path, tmp_path: Path) -> None:
    src: SceneSource = open_source(safe)
    grid = grid_for_source(src, 10.0)
    rec = _Recorder(halo=16)
    ingest(src, grid, tmp_path / "stack.tif", tmp_path / "masks.tif", block=BLOCK, consumer=rec)
    with rasterio.open(tmp_path / "stack.tif") as ds, rasterio.open(tmp_path / "masks.tif") as ms:
        stack, masks, names = ds.read(), ms.read(1), list(ds.descriptions)
    row = 0
    for padded, core, bands, m in rec.calls:
        c0, c1 = int(core.row_off), int(core.row_off + core.height)
        p0, p1 = int(padded.row_off), int(padded.row_off + padded.height)
        assert c0 == row and c1 > c0  # in order, no gap, no overlap
        assert (p0, p1) == (max(0, c0 - 16), min(H, c1 + 16))
        assert list(bands) == names
        for k, n in enumerate(names):
            assert np.array_equal(bands[n], stack[k, p0:p1], equal_nan=True)
        assert np.array_equal(m, masks[p0:p1])
        row = c1
    assert row == H and len(rec.calls) == -(-H // BLOCK)


def test_a_block_too_small_for_the_halo_is_refused(safe: Path, tmp_path: Path) -> None:
    src = open_source(safe)
    with pytest.raises(ValueError, match="too small for a halo"):
        ingest(src, grid_for_source(src, 10.0), tmp_path / "s.tif", tmp_path / "m.tif", block=16,
               consumer=_Recorder(halo=16))
