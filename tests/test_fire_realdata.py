"""Real data: the two BC workflows end to end (through their YAML files) and the Slovenia
13-band L1C negative control."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio

from geofire.fire import active
from geofire.fire.burned import burned_area
from geofire.fire.validation import binary_scores
from geofire.grid import GeoGrid
from geofire.sentinel2.readers import open_source
from geofire.sentinel2.stack import read_scene

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data" / "sentinel2"
SLOVENIA = sorted((DATA / "slovenia-L1C-no-fire").glob("DERIVED_slovenia_L1C_scene*.tif"))


def _run_workflow(yaml_path: Path, tmp: Path) -> dict:
    """Both satellite steps through the workflow file, with a hand-built StepContext."""
    from geofire.aoi import load_aoi
    from geofire.stages.satellite_steps import run_fire_products, run_satellite
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    wf = load_workflow(yaml_path)
    ctx = make_context(wf, "satellite", run_dir=tmp, aoi=load_aoi(wf.aoi, crs=wf.crs), inputs={})
    ctx.inputs.update(run_satellite(ctx))
    out = run_fire_products(ctx)
    return {"ctx": ctx, "out": out, "summary": json.loads(out["fire_summary"].read_text())}


def test_bc_burn_scar_workflow_scores_against_bcws_perimeter(tmp_path):
    r = _run_workflow(REPO / "workflows" / "bc-burn-scar-C50929.yaml", tmp_path)
    v = r["summary"]["validation"]
    ba = r["summary"]["burned_area"]
    # the scene-adaptive rule fitted its own split (not a constant tuned to this fire)
    assert ba["method"] == "adaptive" and ba["threshold_source"] == "scene", ba
    assert v["f1"] >= 0.90, v
    assert v["precision"] > 0.88 and v["recall"] > 0.88, v


def test_bc_burn_scar_native_grid():
    """The same literature threshold on the file's own grid (no resampling)."""
    src = open_source(DATA / "bc-C50929-burn-scar" / "C50929_mrap_prepost.bin")
    grid = GeoGrid.from_file(src.path)
    scene = read_scene(src, grid)
    ba = burned_area(scene.bands, pixel_area_m2=grid.res[0] * grid.res[1], mmu_m2=10000)
    with rasterio.open(DATA / "bc-C50929-burn-scar" / "DERIVED_C50929_bcws_perimeter.tif") as ds:
        ref = ds.read(1) == 1
    s = binary_scores(ba.codes == 1, ref)
    assert s["f1"] >= 0.85 and s["iou"] >= 0.75, s


def test_bc_active_fire_workflow(tmp_path):
    r = _run_workflow(REPO / "workflows" / "bc-active-fire-2023.yaml", tmp_path)
    s = r["summary"]
    af = s["active_fire"]
    assert af["algorithms_run"] == ["liu2021", "murphy2016"]
    assert set(af["skipped"]) == {"sentinel_hub", "hu2021"} and "B02, B03" in af["skipped"]["sentinel_hub"]
    assert 20 <= af["n_pixels"] <= 80
    # the fire source is the saturated flaming front (rows 64-72, cols 280-287 of the file)
    grid = GeoGrid.from_file(r["out"]["active_fire"])
    row, col = grid.map_to_pixel(s["fire_source"]["x"], s["fire_source"]["y"])
    assert 63 <= row <= 73 and 279 <= col <= 288
    assert s["fire_clusters"][0]["peak_b12"] == pytest.approx(1.6112)
    assert s["wind_from_deg"] is None  # no visible bands, no smoke mask
    assert (r["ctx"].run_dir / "quicklooks" / "active_fire.png").exists()


@pytest.fixture(scope="module")
def slovenia_counts() -> dict[str, list[int]]:
    counts: dict[str, list[int]] = {}
    for f in SLOVENIA:
        scene = read_scene(open_source(f), GeoGrid.from_file(f))
        assert scene.band_names == ["B01", "B02", "B03", "B04", "B05", "B06", "B07", "B08", "B8A", "B09", "B10",
                                    "B11", "B12"]
        for name in ("sentinel_hub", "liu2021", "murphy2016"):
            counts.setdefault(name, []).append(int(active.ALGORITHMS[name](scene.bands).sum()))
        for biome in active.HU2021_BIOMES:
            counts.setdefault(f"hu2021[{biome}]", []).append(int(active.hu2021(scene.bands, biome=biome).sum()))
        res = active.run_algorithms(scene.bands, list(active.ALGORITHMS), min_votes=2)
        counts.setdefault("vote", []).append(int(res.primary.sum()))
    return counts


def test_slovenia_negative_control_has_no_fire(slovenia_counts):
    assert len(SLOVENIA) == 5
    for name, per_scene in slovenia_counts.items():
        assert per_scene == [0] * 5, f"{name}: false fire pixels per scene {per_scene}"


def test_slovenia_reflectance_matches_the_source_array():
    """The DN GeoTIFFs carry exactly the eo-learn reflectances (integer DN / 10000)."""
    src = Path(__file__).resolve().parents[2] / "shared" / "data" / "sentinel2" / "slovenia-L1C-no-fire" / \
        "REFERENCE_SCENES.npy"
    if not src.exists():
        pytest.skip("shared data not present")
    arr = np.load(src)
    scene = read_scene(open_source(SLOVENIA[2]), GeoGrid.from_file(SLOVENIA[2]))
    np.testing.assert_allclose(scene["B12"], arr[2, :, :, 12], atol=1e-6)
    np.testing.assert_allclose(scene["B01"], arr[2, :, :, 0], atol=1e-6)
