"""Scenes in the layouts users bring: NIR + SWIR2 only, extra non-Sentinel-2 layers, EPSG:4326,
float reflectance x 10000, STAC 1.1 ``bands``, guessed sensing times.

Built from the real Slovenia L1C scene (no fire): every product must run that the bands allow,
and the burned area of an unburned landscape is empty.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.warp import Resampling, calculate_default_transform, reproject

from geofire.cli.main import main
from geofire.sentinel2.readers import open_source

DATA = Path(__file__).parent / "data" / "sentinel2" / "slovenia-L1C-no-fire"
ORDER = ("B01", "B02", "B03", "B04", "B05", "B06", "B07", "B08", "B8A", "B09", "B10", "B11", "B12")


def _slovenia_4326(path: Path, *, scene: int = 0) -> Path:
    """The real scene as users got it from an export tool: 8-bit true colour + B8 + B12 as
    float reflectance x 10000, in EPSG:4326, described ``TCI_R, TCI_G, TCI_B, B8, B12``."""
    with rasterio.open(DATA / f"DERIVED_slovenia_L1C_scene{scene}.tif") as ds:
        refl = {n: ds.read(i + 1).astype("float32") / 10000.0 for i, n in enumerate(ORDER)}
        src_crs, src_tr, h, w = ds.crs, ds.transform, ds.height, ds.width
        bounds = ds.bounds
    tci = [np.clip(refl[b] / 0.3 * 255.0, 0, 255) for b in ("B04", "B03", "B02")]
    layers = [*tci, refl["B08"] * 10000.0, refl["B12"] * 10000.0]
    tr, tw, th = calculate_default_transform(src_crs, "EPSG:4326", w, h, *bounds, resolution=(2e-4, 2e-4))
    out = np.zeros((len(layers), th, tw), dtype="float32")
    for i, a in enumerate(layers):
        reproject(a, out[i], src_transform=src_tr, src_crs=src_crs, dst_transform=tr, dst_crs="EPSG:4326",
                  resampling=Resampling.bilinear, src_nodata=0, dst_nodata=0)
    with rasterio.open(path, "w", driver="GTiff", width=tw, height=th, count=len(layers), dtype="float32",
                       crs="EPSG:4326", transform=tr, nodata=0) as dst:
        dst.write(out)
        for i, d in enumerate(("TCI_R", "TCI_G", "TCI_B", "B8", "B12"), start=1):
            dst.set_band_description(i, d)
    return path


def _aoi(tmp_path: Path, scene: Path) -> Path:
    with rasterio.open(scene) as ds:
        b = ds.bounds
    pad = 2e-4 * 5
    ring = [[b.left + pad, b.bottom + pad], [b.right - pad, b.bottom + pad], [b.right - pad, b.top - pad],
            [b.left + pad, b.top - pad], [b.left + pad, b.bottom + pad]]
    p = tmp_path / "aoi.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    return p


def test_nir_swir2_geotiff_in_4326_with_true_colour_layers_runs_end_to_end(tmp_path, capsys):
    scene = _slovenia_4326(tmp_path / "S2_20190610_export.tif")
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: nir-swir2\naoi: {_aoi(tmp_path, scene)}\nreference_time: 2019-06-10T12:00:00Z\n"
                  f"resolution_m: 20\nmargin_m: 0\nsatellite:\n  scene: {scene}\n")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    # the products the bands do not allow are said on the terminal, with the bands that are missing
    assert "active fire not computed" in err and "B11" in err
    assert "smoke not computed" in err
    # the time came from the file name (no time of day): said so
    assert "taken from the file name" in err and "midnight" in err
    summary = json.loads((out / "latest/work/fire_summary.json").read_text())
    assert summary["bands"] == ["B08", "B12"]  # the true-colour layers are not read as bands
    assert summary["active_fire"]["computed"] is False
    assert summary["burned_area"] is not None
    with rasterio.open(out / "latest/rasters/burned_area.tif") as ds:
        codes = ds.read(1)
    observed = codes != 255
    assert observed.mean() > 0.8
    assert (codes == 1).sum() == 0  # a real unburned landscape: no burned pixel
    # float x 10000 was read as reflectance (NIR of vegetation ~0.2-0.5, not 2000-5000)
    with rasterio.open(out / "latest/work/s2_stack.tif") as ds:
        nir = ds.read(1)
    assert 0.05 < float(np.nanmedian(nir)) < 0.8
    assert not (out / "latest/rasters/active_fire.tif").exists()


def test_band_names_can_skip_layers_and_active_fire_can_be_switched_off(tmp_path, capsys):
    scene = _slovenia_4326(tmp_path / "export.tif", scene=1)
    with rasterio.open(scene, "r+") as ds:  # descriptions a reader cannot use: names come from band_names
        for i in range(1, 6):
            ds.set_band_description(i, f"layer {i}")
    wf = tmp_path / "w.yaml"
    wf.write_text(f"name: skip\naoi: {_aoi(tmp_path, scene)}\nreference_time: 2019-06-10T12:00:00Z\n"
                  f"resolution_m: 20\nmargin_m: 0\nsatellite:\n  scene: {scene}\n"
                  "  sensing_time: 2019-06-10T10:05:00Z\n"
                  "  band_names: [skip, null, '-', B08, B12]\n  active_fire: {enabled: false}\n"
                  "  smoke: {enabled: false}\n")
    out = tmp_path / "out"
    assert main(["-q", "run", str(wf), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "not computed" not in err  # switched off by the user: nothing to warn about
    assert "file name" not in err  # the time given in the workflow wins over a guess
    summary = json.loads((out / "latest/work/fire_summary.json").read_text())
    assert summary["bands"] == ["B08", "B12"] and summary["observed_at"].startswith("2019-06-10T10:05")
    assert summary["skipped_products"]["active_fire"].startswith("switched off")


def test_band_names_refuses_a_typo_and_an_all_skip_list(tmp_path, capsys):
    from geofire.stages.satellite import Config

    with pytest.raises(ValueError, match="not Sentinel-2 band names"):
        Config(scene=Path(__file__), band_names=["B08", "B1Z"])
    with pytest.raises(ValueError, match="skips every layer"):
        Config(scene=Path(__file__), band_names=["skip", None])
    with pytest.raises(ValueError, match="enabled: false"):
        Config(scene=Path(__file__), active_fire={"algorithms": []})


def _stac_item(tmp_path: Path, assets: dict, props: dict | None = None) -> Path:
    doc = {"type": "Feature", "stac_version": "1.1.0", "id": "S2B_33TVM_20190610_0_L2A",
           "geometry": {"type": "Polygon", "coordinates": [[[14, 45], [15, 45], [15, 46], [14, 46], [14, 45]]]},
           "bbox": [14, 45, 15, 46], "properties": {"datetime": "2019-06-10T10:05:00Z", **(props or {})},
           "links": [], "assets": assets}
    p = tmp_path / "item.json"
    p.write_text(json.dumps(doc))
    return p


def _tif(tmp_path: Path, name: str) -> str:
    p = tmp_path / name
    with rasterio.open(p, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint16", crs="EPSG:32633",
                       transform=rasterio.transform.from_origin(500000, 5000000, 10, 10)) as ds:
        ds.write(np.full((1, 4, 4), 2000, dtype="uint16"))
    return p.name


def test_stac_11_bands_scale_and_offset_are_honoured(tmp_path):
    assets = {"nir": {"href": _tif(tmp_path, "nir.tif"), "type": "image/tiff",
                      "bands": [{"name": "B08", "eo:common_name": "nir", "raster:scale": 0.0001,
                                 "raster:offset": -0.1, "nodata": 0}]},
              "swir22": {"href": _tif(tmp_path, "swir22.tif"), "type": "image/tiff",
                         "raster:scale": 0.0001, "raster:offset": -0.1}}
    src = open_source(_stac_item(tmp_path, assets))
    for b in ("B08", "B12"):
        ref = src.bands[b]
        # reflectance = (value + offset) / scale = value * 1e-4 - 0.1
        assert (2000 + ref.offset) / ref.scale == pytest.approx(0.1)
    assert not src.notes


def test_stac_without_scale_or_baseline_says_the_offset_was_assumed(tmp_path):
    assets = {"nir": {"href": _tif(tmp_path, "nir.tif"), "type": "image/tiff"}}
    src = open_source(_stac_item(tmp_path, assets))
    assert src.bands["B08"].offset == 0.0
    assert any("dn_offset: -1000" in n for n in src.notes)
    # the user's dn_offset is then used for a STAC scene too
    src = open_source(_stac_item(tmp_path, assets), dn_offset=-1000)
    assert src.bands["B08"].offset == -1000.0 and not src.notes
