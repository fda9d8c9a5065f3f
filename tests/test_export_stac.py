"""STAC items: projection and raster extensions, STAC 1.1 bands, self-contained run folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pystac
import pytest
import rasterio

from geofire.export.stac import catalog_run_folder
from geofire.testing.run_folder import FIXTURE_CRS, REFERENCE_TIME, make_fixture_run


@pytest.fixture(scope="module")
def catalogued(tmp_path_factory):
    root = tmp_path_factory.mktemp("stac") / "outputs"
    fx = make_fixture_run(root / "20260101T000000Z", size=80)
    catalog_run_folder(fx.run_dir, "fixture", geometry=None, synthetic=True, reference_time=REFERENCE_TIME)
    return fx.run_dir


def _item(run_dir: Path) -> dict:
    return json.loads((run_dir / "item.json").read_text())


def test_raster_assets_carry_projection_and_bands(catalogued):
    item = _item(catalogued)
    assert "https://stac-extensions.github.io/projection/v2.0.0/schema.json" in item["stac_extensions"]
    assert "https://stac-extensions.github.io/raster/v1.1.0/schema.json" in item["stac_extensions"]
    assert item["properties"]["proj:code"] == FIXTURE_CRS
    rasters = {k: a for k, a in item["assets"].items() if a["href"].endswith(".tif")}
    assert len(rasters) >= 9
    for key, a in rasters.items():
        with rasterio.open(catalogued / a["href"]) as ds:
            assert a["proj:code"] == f"EPSG:{ds.crs.to_epsg()}", key
            assert a["proj:shape"] == [ds.height, ds.width]
            assert a["proj:transform"] == list(ds.transform)[:6]
            assert a["proj:bbox"] == list(ds.bounds)
            values = ds.read(1, masked=True).astype("float64").compressed()
            values = values[np.isfinite(values)]
            [band] = a["bands"]
            assert band["data_type"] == ds.dtypes[0]
            assert band["nodata"] == ("nan" if np.isnan(ds.nodata) else ds.nodata)
            assert band["statistics"]["minimum"] == pytest.approx(values.min())
            assert band["statistics"]["maximum"] == pytest.approx(values.max())
            [rband] = a["raster:bands"]
            assert rband["data_type"] == ds.dtypes[0] and rband["spatial_resolution"] == ds.res[0]
    assert "raster_fire_arrival" in rasters


def test_item_validates_against_stac_1_1_and_its_extensions(catalogued):
    pytest.importorskip("jsonschema")
    item = pystac.Item.from_file(str(catalogued / "item.json"))
    schemas = item.validate()
    assert any("v1.1.0/item-spec" in s for s in schemas)
    assert any("projection/v2.0.0" in s for s in schemas) and any("raster/v1.1.0" in s for s in schemas)
    pystac.Catalog.from_file(str(catalogued.parent / "catalog.json")).validate_all()


def _hrefs(path: Path) -> list[str]:
    d = json.loads(path.read_text())
    return [lk["href"] for lk in d["links"]] + [a["href"] for a in d.get("assets", {}).values()]


def test_a_run_folder_copied_on_its_own_is_a_complete_catalog(catalogued, tmp_path):
    copy = tmp_path / "archive" / "the_run"
    shutil.copytree(catalogued, copy)
    for f in ("catalog.json", "item.json"):
        for href in _hrefs(copy / f):
            assert not href.startswith(("/", "file:", "http")), href
            target = (copy / href).resolve()
            assert target.is_relative_to(copy.resolve()) and target.exists(), f"{f}: {href}"
    cat = pystac.Catalog.from_file(str(copy / "catalog.json"))
    [item] = cat.get_items(recursive=True)
    assert Path(item.assets["raster_fire_arrival"].get_absolute_href()).parent.parent == copy
    pytest.importorskip("jsonschema")
    cat.validate_all()


def test_aoi_catalog_lists_every_run(catalogued):
    cat = pystac.Catalog.from_file(str(catalogued.parent / "catalog.json"))
    assert [c.id for c in cat.get_children()] == [f"fixture-{catalogued.name}"]
    assert [i.id for i in cat.get_items(recursive=True)] == [catalogued.name]
