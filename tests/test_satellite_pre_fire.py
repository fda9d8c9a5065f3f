"""The pre-fire view: candidates, alignment check and the per-pixel latest-clear composite,
on the real Slovenia L1C scenes (five passes over one place, no fire)."""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine

from geofire.cli.main import main
from geofire.errors import InputDataError
from geofire.grid import GeoGrid
from geofire.sentinel2.ingest import BlockWriter
from geofire.sentinel2.prefire import composite_pre_fire, estimate_shift, find_pre_fire
from geofire.sentinel2.stack import MASK_CLEAR, MASK_CLOUD

DATA = Path(__file__).parent / "data" / "sentinel2" / "slovenia-L1C-no-fire"


def _band(scene: int, name: str = "B08") -> np.ndarray:
    with rasterio.open(DATA / f"DERIVED_slovenia_L1C_scene{scene}.tif") as ds:
        return ds.read(list(ds.descriptions).index(name) + 1).astype("float32") / 10000.0


def test_phase_correlation_finds_a_shift_of_real_scenes_and_none_between_real_dates():
    a = _band(0)
    dy, dx, match = estimate_shift(a[10:90, 10:90], a[13:93, 8:88])  # content moved 3 rows up, 2 columns right
    assert (round(dy), round(dx)) == (3, -2) and match > 0.5
    # real clear passes over the same place are co-registered to under a pixel (scenes 0 and 1
    # are cloudy and hazy: they share little structure with the others, and say so)
    for i, k in ((2, 3), (3, 4)):
        dy, dx, match = estimate_shift(_band(i), _band(k))
        assert np.hypot(dy, dx) < 1.0 and match > 0.5, (i, k, dy, dx, match)
    assert estimate_shift(_band(0), _band(3))[2] < 0.2


def _stack(tmp: Path, name: str, grid: GeoGrid, nir: float, mask: np.ndarray) -> tuple[Path, Path]:
    st, ms = tmp / f"{name}_stack.tif", tmp / f"{name}_masks.tif"
    with BlockWriter(st, grid, count=2, descriptions=["B08", "B12"], cog=False) as w:
        w.write(np.full(grid.shape, nir, "float32"), rasterio.windows.Window(0, 0, grid.width, grid.height), band=1)
        w.write(np.full(grid.shape, 0.1, "float32"), rasterio.windows.Window(0, 0, grid.width, grid.height), band=2)
    with BlockWriter(ms, grid, dtype="uint8", cog=False) as w:
        w.write(mask.astype("uint8"), rasterio.windows.Window(0, 0, grid.width, grid.height), band=1)
    return st, ms


def test_composite_takes_the_latest_clear_pixel_and_records_its_date(tmp_path):
    grid = GeoGrid(30, 20, Affine(10, 0, 500000, 0, -10, 5000000), "EPSG:32633")
    cloudy_left = np.full(grid.shape, MASK_CLEAR, "uint8")
    cloudy_left[:, :10] = MASK_CLOUD
    cloudy_top = np.full(grid.shape, MASK_CLEAR, "uint8")
    cloudy_top[:5] = MASK_CLOUD
    newest = _stack(tmp_path, "new", grid, 0.30, cloudy_left)
    older = _stack(tmp_path, "old", grid, 0.40, cloudy_top)
    t_new, t_old = datetime(2020, 8, 1, tzinfo=UTC), datetime(2020, 7, 20, tzinfo=UTC)
    out = [tmp_path / n for n in ("pre.tif", "pre_masks.tif", "pre_date.tif")]
    comp = composite_pre_fire([(*newest, t_new), (*older, t_old)], grid, *out, block=16)
    with rasterio.open(out[0]) as ds:
        nir = ds.read(1)
    with rasterio.open(out[2]) as ds:
        when = ds.read(1)
    assert np.allclose(nir[:, 10:], 0.30) and np.allclose(nir[5:, :10], 0.40)
    assert np.isnan(nir[:5, :10]).all()  # cloudy in both: nobody saw it
    assert (when[:, 10:] == 20200801).all() and (when[5:, :10] == 20200720).all() and (when[:5, :10] == 0).all()
    assert comp.dates == {"2020-08-01": round(20 * 20 / 600, 4), "2020-07-20": round(15 * 10 / 600, 4)}
    assert comp.unfilled == pytest.approx(50 / 600, abs=1e-4)


#: scene -> the date its file is given (assumed: the files carry none); scene 3 is the post-fire one
DATES = {0: "20150711", 1: "20150715", 4: "20150719", 2: "20150723", 3: "20150727"}


def _dated_folder(tmp: Path, shift_px: int = 0) -> Path:
    """The five real scenes as dated files of one folder."""
    folder = tmp / "passes"
    folder.mkdir()
    for k, date in DATES.items():
        dst = folder / f"S2_{date}_slovenia.tif"
        shutil.copy(DATA / f"DERIVED_slovenia_L1C_scene{k}.tif", dst)
        if shift_px and k == 2:  # a hand-made export that lost its georeferencing by a few pixels
            with rasterio.open(dst, "r+") as ds:
                t = ds.transform
                ds.transform = Affine(t.a, t.b, t.c + shift_px * t.a, t.d, t.e, t.f)
    return folder


def test_find_pre_fire_auto_lists_earlier_scenes_newest_first_and_refuses_a_late_one(tmp_path):
    folder = _dated_folder(tmp_path)
    post = folder / "S2_20150723_slovenia.tif"
    t_post = datetime(2015, 7, 23, tzinfo=UTC)
    cands = find_pre_fire(post, "auto", post_time=t_post, max_age_days=30)
    assert [c.path.name for c in cands] == ["S2_20150719_slovenia.tif", "S2_20150715_slovenia.tif",
                                            "S2_20150711_slovenia.tif"]
    assert [c.path.name for c in find_pre_fire(post, "auto", post_time=t_post, max_age_days=9)] == [
        "S2_20150719_slovenia.tif", "S2_20150715_slovenia.tif"]
    with pytest.raises(InputDataError, match="sensed at or after the post-fire scene"):
        find_pre_fire(post, folder / "S2_20150727_slovenia.tif", post_time=t_post, max_age_days=30)
    with pytest.raises(InputDataError, match="found no scene"):
        find_pre_fire(folder / "S2_20150711_slovenia.tif", "auto", post_time=datetime(2015, 7, 11, tzinfo=UTC),
                      max_age_days=30)


def _aoi(tmp: Path) -> Path:
    with rasterio.open(DATA / "DERIVED_slovenia_L1C_scene0.tif") as ds:
        b = ds.bounds
        crs = ds.crs.to_string()
    ring = [[b.left + 60, b.bottom + 60], [b.right - 60, b.bottom + 60], [b.right - 60, b.top - 60],
            [b.left + 60, b.top - 60], [b.left + 60, b.bottom + 60]]
    p = tmp / "aoi.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection",
                             "crs": {"type": "name", "properties": {"name": crs}},
                             "features": [{"type": "Feature", "properties": {},
                                           "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    return p


def test_pre_fire_auto_end_to_end_leaves_a_misaligned_pass_out_and_says_so(tmp_path, capsys):
    folder = _dated_folder(tmp_path, shift_px=3)
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: prepost\naoi: {_aoi(tmp_path)}\ncrs: EPSG:32633\nreference_time: 2015-07-27T12:00:00Z\n"
                  f"resolution_m: 10\nmargin_m: 0\nsatellite:\n  scene: {folder / 'S2_20150727_slovenia.tif'}\n"
                  "  pre_fire: auto\n  pre_fire_max_scenes: 3\n  active_fire: {enabled: false}\n")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "S2_20150723_slovenia.tif is offset from the post-fire scene by" in err and "-2.5 columns" in err
    assert "left out of the change detection" in err
    summary = json.loads((out / "latest/work/fire_summary.json").read_text())
    assert summary["burned_area"]["method"] == "dnbr"
    with rasterio.open(out / "latest/rasters/pre_fire_date.tif") as ds:
        dates = set(np.unique(ds.read(1)).tolist())
    assert 20150723 not in dates and 20150719 in dates
    assert dates <= {0, 20150719, 20150715, 20150711}
    assert (out / "latest/rasters/dnbr.tif").exists()
    # two clear summer passes of an unburned landscape: no change to call burned
    with rasterio.open(out / "latest/rasters/burned_area.tif") as ds:
        assert (ds.read(1) == 1).sum() == 0


def test_pixels_no_pre_fire_pass_saw_use_the_single_image_rule(tmp_path):
    """A post-fire char patch under the pre-fire pass's no-data is still mapped burned (by the
    single-image rule), and the summary says how much was decided that way."""
    from geofire.fire.products import FireParams, compute_fire_products

    grid = GeoGrid(60, 60, Affine(20, 0, 500000, 0, -20, 5000000), "EPSG:32633")
    win = rasterio.windows.Window(0, 0, 60, 60)
    veg = {"B08": 0.30, "B11": 0.20, "B12": 0.09}
    char = {"B08": 0.12, "B11": 0.16, "B12": 0.19}

    def stack(name: str, scar: tuple[slice, slice] | None, hole: tuple[slice, slice] | None) -> Path:
        p = tmp_path / f"{name}.tif"
        rng = np.random.default_rng(len(name))
        with BlockWriter(p, grid, count=3, descriptions=list(veg), cog=False) as w:
            for i, b in enumerate(veg, start=1):
                a = np.full(grid.shape, veg[b], "float32") + rng.normal(0, 0.005, grid.shape).astype("float32")
                if scar is not None:
                    a[scar] = char[b]
                if hole is not None:
                    a[hole] = np.nan
                w.write(a, win, band=i)
        return p

    scar = (slice(10, 50), slice(10, 50))
    hole = (slice(0, 60), slice(30, 60))  # the pre-fire pass saw only the left half
    post = stack("post", scar, None)
    pre = stack("pre", None, hole)
    res = compute_fire_products(post, None, tmp_path / "r", FireParams(active_fire_enabled=False, quicklooks=False,
                                                                       smoke_enabled=False),
                                pre_stack_path=pre)
    with rasterio.open(res.rasters["burned_area"]) as ds:
        codes = ds.read(1)
    assert (codes[12:48, 12:28] == 1).all()  # seen before and after: the change rule
    assert (codes[12:48, 32:48] == 1).all()  # no pre-fire view: the single-image rule
    assert (codes[:8] == 0).all()
    ba = res.summary["burned_area"]
    assert ba["method"] == "dnbr"
    assert ba["single_image_where_no_pre_fire_view"]["ha"] == pytest.approx(60 * 30 * 400 / 1e4, rel=0.01)


def test_a_pre_fire_scene_in_another_crs_is_read_onto_the_grid_and_lines_up(tmp_path, capsys):
    """Pre-fire pass exported in EPSG:4326 as true colour + B8 + B12, post-fire pass the L1C
    GeoTIFF in UTM: both land on the AOI grid, the pair lines up, nothing is called burned."""
    from test_satellite_band_layouts import _slovenia_4326

    pre = _slovenia_4326(tmp_path / "pre_export.tif", scene=4)
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: crs\naoi: {_aoi(tmp_path)}\ncrs: EPSG:32633\nreference_time: 2015-07-27T12:00:00Z\n"
                  f"resolution_m: 10\nmargin_m: 0\nsatellite:\n  scene: {DATA / 'DERIVED_slovenia_L1C_scene3.tif'}\n"
                  f"  sensing_time: 2015-07-27T10:00:00Z\n  pre_fire: {pre}\n  active_fire: {{enabled: false}}\n")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "offset from the post-fire scene" not in err
    summary = json.loads((out / "latest/work/fire_summary.json").read_text())
    assert summary["burned_area"]["method"] == "dnbr"
    with rasterio.open(out / "latest/rasters/burned_area.tif") as ds:
        assert (ds.read(1) == 1).sum() == 0


def test_bundled_slovenia_pre_post_workflow_finds_no_burn(tmp_path):
    """The bundled real negative control: undated real passes as the pre-fire view."""
    from geofire.aoi import load_aoi
    from geofire.stages.satellite_steps import run_fire_products, run_satellite
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    wf = load_workflow(Path(__file__).resolve().parents[1] / "workflows" / "slovenia-prepost-no-fire.yaml")
    ctx = make_context(wf, "satellite", run_dir=tmp_path, aoi=load_aoi(wf.aoi, crs=wf.crs), inputs={})
    ctx.inputs.update(run_satellite(ctx))
    out = run_fire_products(ctx)
    summary = json.loads(out["fire_summary"].read_text())
    assert summary["burned_area"]["method"] == "dnbr" and summary["burned_area"]["area_ha"] == 0.0
    assert summary["active_fire"]["n_pixels"] == 0
    assert [c["date"] for c in summary["pre_fire"]["composite"]] == ["1", "1"]
    msgs = [n.message for n in ctx.notices]
    assert not any("offset from the post-fire scene" in m for m in msgs)
    assert sum("carries no sensing time: nothing checks" in m for m in msgs) == 2
