"""The offline web map: map.html and web/ (no browser here: structure, data and script syntax)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyogrio
import pytest
from PIL import Image

from geofire.export.run import ExportOptions, export_run
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run


@pytest.fixture(scope="module")
def web_run(tmp_path_factory):
    fx = make_fixture_run(tmp_path_factory.mktemp("web") / "run", size=100)
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(quicklooks=False, stac=False, qgis_project=False, place="Fixture Valley"))
    return fx, out


def _data(run: Path) -> dict:
    text = (run / "web/data.js").read_text(encoding="utf-8")
    assert text.startswith("window.GEOFIRE = ") and text.rstrip().endswith(";")
    return json.loads(text.removeprefix("window.GEOFIRE = ").rstrip().removesuffix(";"))


def test_page_loads_only_its_own_files(web_run):
    fx, out = web_run
    page = Path(out["web_map"])
    assert page == fx.run_dir / "map.html"
    html = page.read_text(encoding="utf-8")
    assert "<title>Fixture Valley: geofire web map</title>" in html
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert set(refs) == {"web/leaflet.css", "web/leaflet.js", "web/data.js", "web/geofire-map.js"}
    for r in refs:
        assert (fx.run_dir / r).is_file(), r
    css = (fx.run_dir / "web/leaflet.css").read_text()
    for u in re.findall(r"url\(([^)]+)\)", css):
        u = u.strip("'\"")
        assert not u.startswith(("http:", "https:", "//")), u
        if not u.startswith(("data:", "#")):  # "#default#VML": an old IE behaviour, no file
            assert (fx.run_dir / "web" / u).is_file(), u
    script = (fx.run_dir / "web/geofire-map.js").read_text()
    assert "http" not in script  # no tiles, no CDN: works offline
    assert (fx.run_dir / "web/leaflet-LICENSE.txt").read_text().startswith("BSD 2-Clause License")


def test_data_holds_every_layer_with_ids(web_run):
    fx, _out = web_run
    d = _data(fx.run_dir)
    assert d["title"] == "Fixture Valley" and d["synthetic"] is True
    assert d["reference_time"] == "2022-08-24T06:00:00Z"
    gpkg = fx.run_dir / "fixture.gpkg"
    for name in ("fire_isochrones", "routes", "shelters", "road_edges"):
        fc = d["layers"][name]
        assert len(fc["features"]) == pyogrio.read_info(gpkg, layer=name)["features"], name
        assert all(f["id"] for f in fc["features"])
    assert {"minutes", "valid_at"} <= set(d["layers"]["fire_isochrones"]["features"][0]["properties"])
    route = d["layers"]["routes"]["features"][0]["properties"]
    assert {"eta", "shelter_id", "eta_label"} <= set(route)
    statuses = {f["properties"].get("status") for f in d["layers"].get("trigger_points", {"features": []})["features"]}
    assert "not threatened" not in statuses


def test_true_colour_backdrop_is_web_mercator_and_covers_the_data(web_run):
    fx, _out = web_run
    d = _data(fx.run_dir)
    (s, w), (n, e) = d["overlay"]["bounds"]
    assert d["overlay"]["href"] == "web/true_colour.png"
    lon_lat = np.array([c for f in d["layers"]["routes"]["features"] for c in f["geometry"]["coordinates"]])
    assert (w <= lon_lat[:, 0]).all() and (lon_lat[:, 0] <= e).all()
    assert (s <= lon_lat[:, 1]).all() and (lon_lat[:, 1] <= n).all()
    with Image.open(fx.run_dir / "web/true_colour.png") as im:
        assert im.mode == "RGBA"
        a = np.asarray(im)
    assert a[..., 3].mean() > 200 and a[..., :3].std() > 5  # mostly opaque, not one flat colour


@pytest.mark.skipif(shutil.which("node") is None, reason="node not installed")
def test_scripts_parse(web_run):
    fx, _out = web_run
    for f in ("geofire-map.js", "data.js", "leaflet.js"):
        r = subprocess.run(["node", "--check", str(fx.run_dir / "web" / f)], capture_output=True, text=True)
        assert r.returncode == 0, (f, r.stderr)
