"""Burned area (threshold, MMU cleaning, unobserved), smoke vs cloud, plume direction -> wind,
fire-source clusters, polygons, and the two steps end to end on a synthetic L2A .SAFE."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio
from affine import Affine

from geofire.fire import burned, smoke
from geofire.fire.clusters import fire_clusters
from geofire.fire.polygons import mask_to_polygons
from geofire.grid import GeoGrid
from geofire.synth.safe import reflectance_to_dn, write_safe
from geofire.testing.sentinel2 import SPECTRA, scl_native, synthetic_scene, to_native

CRS = "EPSG:32648"
GRID = GeoGrid(50, 40, Affine(10, 0, 700000, 0, -10, 3400000), CRS)


# ---- burned area ----------------------------------------------------------------------------

def test_clean_mask_removes_small_patches_and_fills_small_holes():
    m = np.zeros((30, 30), bool)
    m[5:20, 5:20] = True       # 225 px patch ...
    m[10:12, 10:12] = False    # ... with a 4 px hole
    m[25, 25] = True           # 1 px speck
    m[0:3, 26:30] = True       # 12 px patch touching the edge
    out = burned.clean_mask(m, 10)
    assert out[10:12, 10:12].all()          # hole < 10 px filled
    assert not out[25, 25]                  # speck < 10 px removed
    assert out[0:3, 26:30].all()            # 12 px kept
    assert out.sum() == 225 + 12


def test_clean_mask_keeps_holes_next_to_unobserved_pixels():
    m = np.zeros((20, 20), bool)
    m[2:18, 2:18] = True
    m[8:10, 8:10] = False
    valid = np.ones_like(m)
    valid[9, 10] = False  # a cloud pixel next to the hole: we did not see it all
    out = burned.clean_mask(m, 10, valid=valid)
    assert not out[8:10, 8:10].any()


def _bands(kind: np.ndarray) -> dict[str, np.ndarray]:
    return {b: np.vectorize(lambda k, b=b: SPECTRA[k][b])(kind).astype("float32") for b in SPECTRA["vegetation"]}


def test_burned_area_nbr2_and_unobserved():
    kind = np.full((20, 20), "vegetation", dtype=object)
    kind[2:12, 2:12] = "burned"
    kind[14:18, 14:18] = "cloud"
    b = _bands(kind)
    unobs = kind == "cloud"
    ba = burned.burned_area(b, unobserved=unobs, pixel_area_m2=100, mmu_m2=1000, method="nbr2")
    assert ba.method == "nbr2" and ba.threshold == 0.0
    # auto: the scene-adaptive rule finds the same scar
    assert burned.burned_area(b, unobserved=unobs, pixel_area_m2=100, mmu_m2=1000).method == "adaptive"
    assert (ba.codes[2:12, 2:12] == 1).all()
    assert (ba.codes[unobs] == 255).all()       # unobserved, never unburned
    assert ((ba.codes == 0) == (kind == "vegetation")).all()
    # NBR2 exactly 0 (B11 == B12) is not burned: the threshold is strict
    eq = {"B11": np.full((1, 1), 0.2, "float32"), "B12": np.full((1, 1), 0.2, "float32")}
    assert burned.burned_area(eq, mmu_m2=0).codes[0, 0] == 0


def test_burned_area_dnbr_with_pre_fire_scene():
    pre = {"B8A": np.full((10, 10), 0.34, "float32"), "B12": np.full((10, 10), 0.09, "float32"),
           "B11": np.full((10, 10), 0.18, "float32")}
    post = {k: v.copy() for k, v in pre.items()}
    post["B12"][:5] = 0.20   # char: NBR (0.14 - 0.20)/0.34 = -0.18, dNBR 0.76: changed and looks burned
    post["B8A"][:5] = 0.14
    post["B8A"][5:7] = 0.20  # NBR 0.379, dNBR 0.20: a change, but the post-fire scene does not look burned
    post["B8A"][7:8] = 0.33  # NBR 0.571: dNBR 0.010 -> unburned
    ba = burned.burned_area(post, pre=pre, mmu_m2=0)
    assert ba.method == "dnbr"
    assert (ba.codes[:5] == 1).all() and (ba.codes[5:] == 0).all()


# ---- smoke and plume ------------------------------------------------------------------------

def test_smoke_mask_distinct_from_cloud_snow_and_fire():
    kinds = np.array([["smoke", "cloud", "vegetation", "burned", "fire"]], dtype=object)
    b = _bands(kinds)
    snow = dict(B02=0.8, B03=0.8, B04=0.78, B11=0.1, B12=0.08)
    for k, v in snow.items():
        b[k] = np.concatenate([b[k], np.full((1, 1), v, "float32")], axis=1)
    fire = np.zeros((1, 6), bool)
    fire[0, 4] = True
    m = smoke.smoke_mask(b, fire=fire)
    np.testing.assert_array_equal(m[0], [True, False, False, False, False, False])


def _plume_mask(shape, source_rc, azimuth_deg, length_px, width_px):
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    az = math.radians(azimuth_deg)
    ux, uy = math.sin(az), math.cos(az)  # map x east, y north
    dx, dy = cols - source_rc[1], -(rows - source_rc[0])
    along = dx * ux + dy * uy
    across = np.abs(-dx * uy + dy * ux)
    return (along > 2) & (along < length_px) & (across < width_px * (0.3 + along / length_px))


@pytest.mark.parametrize("azimuth", [45.0, 200.0, 300.0])
def test_plume_direction_gives_wind_from_the_opposite_side(azimuth):
    g = GeoGrid(200, 200, Affine(10, 0, 700000, 0, -10, 3400000), CRS)
    src_rc = (100, 100)
    m = _plume_mask(g.shape, src_rc, azimuth, 80, 12)
    sx, sy = g.pixel_to_map(*src_rc)
    p = smoke.plume_direction(m, g, (float(sx), float(sy)))
    assert p is not None
    diff = (p.azimuth_deg - azimuth + 180) % 360 - 180
    assert abs(diff) < 3
    assert p.wind_from_deg == pytest.approx((p.azimuth_deg + 180) % 360)
    assert p.confidence > 0.6
    assert 500 < p.length_m < 850


def test_plume_confidence_low_for_a_round_cloud_around_the_source_and_none_without_smoke():
    g = GeoGrid(100, 100, Affine(10, 0, 700000, 0, -10, 3400000), CRS)
    rows, cols = np.mgrid[0:100, 0:100]
    blob = (rows - 50) ** 2 + (cols - 50) ** 2 < 20 ** 2
    sx, sy = g.pixel_to_map(50, 50)
    p = smoke.plume_direction(blob, g, (float(sx), float(sy)))
    assert p is not None and p.confidence < 0.15
    assert smoke.plume_direction(np.zeros((100, 100), bool), g, (float(sx), float(sy))) is None
    far = np.zeros((100, 100), bool)
    far[0:5, 0:30] = True  # smoke, but > 1 km from the source: not its plume
    sx2, sy2 = g.pixel_to_map(99, 99)
    assert smoke.plume_direction(far, g, (float(sx2), float(sy2))) is None


# ---- clusters -------------------------------------------------------------------------------

def test_clusters_gap_tolerance_centroid_and_strongest():
    fire = np.zeros(GRID.shape, bool)
    fire[10:13, 10:13] = True     # A: 9 px
    fire[10:13, 14:16] = True     # B: 6 px, one empty column (13) away from A
    fire[30, 40] = True           # C: 1 px, very hot
    b12 = np.full(GRID.shape, 0.1, "float32")
    b12[fire] = 0.6
    b12[30, 40] = 6.45
    cl0, lab0 = fire_clusters(fire, GRID, b12, gap_px=0)
    assert len(cl0) == 3
    cl1, lab1 = fire_clusters(fire, GRID, b12, gap_px=1)
    assert len(cl1) == 2
    # intensity = sum(B12 - median background 0.1) * 100 m2: A+B = 15 * 0.5 * 100 = 750; C = 635
    big = next(c for c in cl1 if c.n_pixels == 15)
    assert big.intensity == pytest.approx(750, rel=1e-5) and big.id == 1
    assert cl1[1].n_pixels == 1 and cl1[1].intensity == pytest.approx(635, rel=1e-5)
    assert cl1[1].peak_b12 == pytest.approx(6.45)
    a, _ = fire_clusters(fire & (np.arange(GRID.width) < 13)[None, :], GRID, b12, gap_px=1)
    x, y = GRID.pixel_to_map(11, 11)
    assert (a[0].x, a[0].y) == pytest.approx((float(x), float(y)))
    assert a[0].area_m2 == 900
    assert set(np.unique(lab1)) == {0, 1, 2}
    assert fire_clusters(np.zeros(GRID.shape, bool), GRID, b12)[0] == []


# ---- polygons -------------------------------------------------------------------------------

def test_polygons_keep_holes_and_attributes():
    m = np.zeros(GRID.shape, bool)
    m[5:25, 5:25] = True
    m[12:16, 12:16] = False          # hole
    m[30, 30] = m[31, 31] = True     # diagonal pair: one 8-connected feature
    m[35, 45] = True                 # a single pixel
    when = datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC)
    conf = np.where(m, 0.5, 0).astype("float32")
    df = mask_to_polygons(m, GRID, observed_at=when, algorithm="vote", confidence=conf)
    assert len(df) == 3 and df.crs.to_epsg() == 32648
    assert list(df.columns[:5]) == ["observed_at", "algorithm", "area_ha", "n_pixels", "confidence"]
    big = df.loc[df.n_pixels.idxmax()]
    assert big.n_pixels == 400 - 16 and big.area_ha == pytest.approx(3.84)
    assert len(big.geometry.interiors if big.geometry.geom_type == "Polygon" else big.geometry.geoms[0].interiors) == 1
    assert big.geometry.area == pytest.approx(384 * 100, rel=0.02)
    assert (df.observed_at == "2022-08-24T03:35:41Z").all() and (df.confidence == 0.5).all()
    assert sorted(df.n_pixels) == [1, 2, 384]
    only_big = mask_to_polygons(m, GRID, observed_at=when, algorithm="vote", min_area_m2=1000)
    assert len(only_big) == 1


# ---- the two steps end to end on a synthetic L2A .SAFE --------------------------------------

def _scene_safe(tmp: Path) -> tuple[Path, dict]:
    H = W = 180
    fire = (slice(60, 64), slice(110, 114))
    plume = _plume_mask((H, W), (61.5, 111.5), 45.0, 60, 8)
    sc = synthetic_scene((H, W), fire=[fire], burned=[(slice(40, 100), slice(40, 110))], smoke=plume,
                         cloud=[(slice(140, 170), slice(20, 60))], seed=1)
    native = to_native(sc.bands)
    dn = {b: reflectance_to_dn(a, "05.10") for b, a in native.items()}
    t10 = Affine(10, 0, 700000, 0, -10, 3400000)
    safe = write_safe(tmp, level="L2A", baseline="05.10", sensing_time=datetime(2022, 8, 24, 3, 35, 41, tzinfo=UTC),
                      bands=dn, crs=CRS, transform_10m=t10, scl=scl_native(sc.scl))
    aoi = tmp / "aoi.geojson"
    aoi.write_text(json.dumps({"type": "FeatureCollection", "crs": {"type": "name", "properties": {
        "name": "urn:ogc:def:crs:EPSG::32648"}}, "features": [{"type": "Feature", "properties": {}, "geometry": {
            "type": "Polygon", "coordinates": [[[700000, 3398200], [701800, 3398200], [701800, 3400000],
                                                [700000, 3400000], [700000, 3398200]]]}}]}))
    return safe, {"aoi": aoi, "t10": t10, "fire": fire, "kind": sc.kind}


def _context(tmp: Path, satellite: dict, aoi: Path, name: str = "synthetic-s2"):
    from geofire.aoi import load_aoi
    from geofire.workflow.runner import make_context
    from geofire.workflow.schema import Workflow

    wf = Workflow.model_validate({"name": name, "aoi": str(aoi), "synthetic": True, "crs": CRS,
                                  "reference_time": "2022-08-24T06:00:00Z", "resolution_m": 10,
                                  "satellite": satellite}, context={"base_dir": tmp})
    run = tmp / "run"
    run.mkdir(exist_ok=True)
    return make_context(wf, "satellite", run_dir=run, aoi=load_aoi(wf.aoi, crs=wf.crs), inputs={})


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory):
    from geofire.stages.satellite_steps import run_fire_products, run_satellite

    tmp = tmp_path_factory.mktemp("s2run")
    safe, meta = _scene_safe(tmp)
    ctx = _context(tmp, {"scene": str(safe), "block_size": 64,
                         "active_fire": {"biome": "temperate_conifer_forest"}}, meta["aoi"])
    out1 = run_satellite(ctx)
    ctx.inputs.update(out1)
    out2 = run_fire_products(ctx)
    return ctx, out1, out2, meta


def test_satellite_step_outputs(synthetic_run):
    ctx, out1, _, _ = synthetic_run
    assert out1["s2_stack"] == ctx.run_dir / "work" / "s2_stack.tif"
    with rasterio.open(out1["s2_stack"]) as ds:
        assert ds.count == 12 and ds.descriptions[0] == "B01" and ds.descriptions[-1] == "B12"
        assert ds.dtypes[0] == "float32" and np.isnan(ds.nodata) and ds.res == (10.0, 10.0)
        tags = ds.tags()
        assert tags["SENSING_TIME"] == "2022-08-24T03:35:41Z" and tags["PLATFORM"] == "Sentinel-2A"
        assert tags["TILE"] == "T48RYU" and tags["PROCESSING_BASELINE"] == "05.10"
        assert tags["PRODUCT_ID"].startswith("S2A_MSIL2A_20220824T033541_N0510")
        b02 = ds.read(2)
    veg = SPECTRA["vegetation"]["B02"]
    assert abs(float(np.median(b02)) - veg) < 0.005  # offset applied: 0.035, not 0.135
    with rasterio.open(out1["s2_masks"]) as ds:
        m = ds.read(1)
    assert (m[145:165, 25:55] == 1).all()  # cloud from SCL 9
    assert set(np.unique(m)) <= {0, 1}


def test_fire_products_outputs(synthetic_run):
    ctx, _, out, meta = synthetic_run
    for name in ("fire_vectors", "fire_summary", "active_fire", "burned_area", "smoke", "ndvi", "nbr", "nbr2",
                 "bais2", "active_fire_sentinel_hub", "active_fire_hu2021", "active_fire_liu2021",
                 "active_fire_murphy2016"):
        assert out[name].exists(), name
    assert out["fire_vectors"] == ctx.run_dir / "work" / "fire.gpkg"
    assert out["ndvi"] == ctx.run_dir / "rasters" / "ndvi.tif"
    for q in ("true_colour", "active_fire", "wildfire", "fire_boundary"):
        assert (ctx.run_dir / "quicklooks" / f"{q}.png").stat().st_size > 1000
    s = json.loads(out["fire_summary"].read_text())
    assert s["observed_at"] == "2022-08-24T03:35:41Z" and s["crs"] == "EPSG:32648"
    # the fire source is the fire block (rows 60-63, cols 110-113), within a pixel
    r, c = GeoGrid.from_file(out["active_fire"]).map_to_pixel(s["fire_source"]["x"], s["fire_source"]["y"])
    assert 59 <= r <= 64 and 109 <= c <= 114
    # the plume extends to the north-east: wind from the south-west
    assert abs(((s["wind_from_deg"] - 225) + 180) % 360 - 180) < 10
    assert s["wind_confidence"] > 0.5
    with rasterio.open(out["burned_area"]) as ds:
        ba = ds.read(1)
    kind = meta["kind"]
    inner = np.zeros(kind.shape, bool)
    inner[45:95, 45:105] = True
    burned_inner = inner & (kind == "burned")
    assert (ba[burned_inner & (ba != 255)] == 1).mean() > 0.99
    assert (ba[kind == "cloud"] == 255).all()                   # unobserved under cloud
    smoke_px = (kind == "smoke")
    assert (ba[smoke_px] != 0).mean() > 0.95                    # smoke is unobserved, not unburned
    with rasterio.open(out["smoke"]) as ds:
        sm = ds.read(1)
    assert (sm[kind == "smoke"] == 1).mean() > 0.95 and (sm[kind == "vegetation"] == 0).all()
    assert (sm[kind == "cloud"] == 0).all()  # opaque cloud is not smoke
    with rasterio.open(out["ndvi"]) as ds:
        nd = ds.read(1)
    assert np.isnan(nd[150:160, 30:50]).all()                   # cloud-masked
    veg = (kind == "vegetation")
    assert np.nanmedian(nd[veg]) == pytest.approx((0.33 - 0.04) / 0.37, abs=0.02)


def test_fire_vectors_layers(synthetic_run):
    import pyogrio

    _, _, out, _ = synthetic_run
    layers = dict(pyogrio.list_layers(out["fire_vectors"]))
    assert {"active_fire", "burned_area", "smoke", "fire_source", "plume"} <= set(layers)
    assert layers["active_fire"] == "MultiPolygon" and layers["fire_source"] == "Point"
    assert layers["plume"] == "LineString"
    import geopandas as gpd

    af = gpd.read_file(out["fire_vectors"], layer="active_fire")
    assert len(af) >= 1 and set(["observed_at", "algorithm", "area_ha", "n_pixels", "confidence"]) <= set(af.columns)
    assert (af.observed_at == "2022-08-24T03:35:41Z").all() and (af.algorithm == "vote").all()
    src = gpd.read_file(out["fire_vectors"], layer="fire_source")
    assert len(src) == 1
    ba = gpd.read_file(out["fire_vectors"], layer="burned_area")
    assert ba.area.sum() / 1e4 == pytest.approx(ba.area_ha.sum(), rel=0.05)
    assert 30 < ba.area_ha.sum() < 45  # 60 x 70 px scar = 42 ha, minus the smoke-covered part


def test_block_size_does_not_change_results(synthetic_run, tmp_path):
    from geofire.fire.products import FireParams, compute_fire_products

    ctx, out1, out, _ = synthetic_run
    res = compute_fire_products(out1["s2_stack"], out1["s2_masks"], tmp_path, FireParams(block=4096,
                                biome="temperate_conifer_forest", quicklooks=False))
    for name in ("active_fire", "burned_area", "smoke", "nbr2", "active_fire_liu2021"):
        with rasterio.open(res.rasters[name]) as a, rasterio.open(out[name]) as b:
            np.testing.assert_array_equal(a.read(), b.read(), err_msg=name)


def test_fire_products_on_a_stack_without_visible_bands(tmp_path):
    """Only SWIR bands: quicklooks and algorithms that need visible bands are skipped, not failed."""
    from geofire.fire.products import FireParams, compute_fire_products
    from geofire.grid import write_raster

    b = np.stack([np.full(GRID.shape, 0.3, "float32"), np.full(GRID.shape, 0.2, "float32"),
                  np.full(GRID.shape, 0.1, "float32")])
    b[2, 10:12, 10:12] = 1.5
    stack = write_raster(tmp_path / "s.tif", b, GRID, descriptions=["B8A", "B11", "B12"])
    res = compute_fire_products(stack, None, tmp_path / "r", FireParams(), quicklook_dir=tmp_path / "q")
    assert res.summary["active_fire"]["algorithms_run"] == ["liu2021", "murphy2016"]
    assert set(res.quicklooks) == {"active_fire", "fire_boundary"}
    assert res.summary["wind_from_deg"] is None and res.summary["fire_source"] is not None


def test_pre_fire_scene_gives_dnbr_products(tmp_path):
    """A pre-fire and a post-fire .SAFE: dNBR, RdNBR, USGS classes and a dNBR burned area."""
    from geofire.stages.satellite_steps import run_fire_products, run_satellite

    H = W = 120
    t10 = Affine(10, 0, 700000, 0, -10, 3400000)
    scar = (slice(30, 90), slice(30, 90))
    pre = synthetic_scene((H, W), seed=2)
    post = synthetic_scene((H, W), burned=[scar], seed=3)
    paths = []
    for i, sc in enumerate((pre, post)):
        dn = {b: reflectance_to_dn(a, "05.10") for b, a in to_native(sc.bands).items()}
        when = datetime(2022, 8, 4 + 20 * i, 3, 35, 41, tzinfo=UTC)
        paths.append(write_safe(tmp_path / f"s{i}", level="L2A", baseline="05.10", sensing_time=when, bands=dn,
                                crs=CRS, transform_10m=t10, scl=scl_native(sc.scl)))
    aoi = tmp_path / "aoi.geojson"
    aoi.write_text(json.dumps({"type": "FeatureCollection", "crs": {"type": "name", "properties": {
        "name": "urn:ogc:def:crs:EPSG::32648"}}, "features": [{"type": "Feature", "properties": {}, "geometry": {
            "type": "Polygon", "coordinates": [[[700000, 3398800], [701200, 3398800], [701200, 3400000],
                                                [700000, 3400000], [700000, 3398800]]]}}]}))
    ctx = _context(tmp_path, {"scene": str(paths[1]), "pre_fire_scene": str(paths[0]), "quicklooks": False}, aoi)
    ctx.inputs.update(run_satellite(ctx))
    assert ctx.inputs["s2_stack_pre"].exists()
    out = run_fire_products(ctx)
    s = json.loads(out["fire_summary"].read_text())
    assert s["burned_area"]["method"] == "dnbr" and s["burned_area"]["threshold"] == 0.1
    with rasterio.open(out["dnbr"]) as a, rasterio.open(out["burn_severity"]) as c, \
            rasterio.open(out["burned_area"]) as b:
        d, cls, ba = a.read(1), c.read(1), b.read(1)
    nbr = {k: (v["B8A"] - v["B12"]) / (v["B8A"] + v["B12"]) for k, v in SPECTRA.items()}
    expected = nbr["vegetation"] - nbr["burned"]  # 0.581 - (-0.297) = 0.878: high severity
    assert np.nanmedian(d[35:85, 35:85]) == pytest.approx(expected, abs=0.02)
    assert (cls[35:85, 35:85] == 6).mean() > 0.99 and (cls[0:20, 0:20] == 2).mean() > 0.99
    assert (ba[32:88, 32:88] == 1).all() and (ba[0:25, 0:25] == 0).all()
    assert out["rdnbr"].exists() and out["rbr"].exists() and out["dnbr2"].exists()
    # the severity layer: one feature per class of the burned area, its classes named
    sev = gpd.read_file(out["fire_vectors"], layer="burn_severity")
    assert set(sev["severity"]) <= {"low severity", "moderate-low severity", "moderate-high severity",
                                    "high severity"}
    high = sev[sev["severity_class"] == 6]
    assert high.area.sum() > 0.9 * 60 * 60 * 100
    assert s["burn_severity_ha"]["high severity"] == pytest.approx(high.area.sum() / 1e4, rel=0.01)
