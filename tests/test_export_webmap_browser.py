"""The offline web map in a real headless Chromium: it draws, its layers are there, and no
script error is raised (CI installs Chromium; elsewhere the test is skipped without one)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from geofire.export.run import ExportOptions, export_run
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

BROWSERS = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")
#: placed before the page's own scripts: every error and console.error ends up in the DOM
ERROR_PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push("error: " + e.message); });
window.addEventListener("unhandledrejection", function (e) { window.__errors.push("rejection: " + e.reason); });
var __ce = console.error; console.error = function () { window.__errors.push("console.error: " +
  Array.prototype.join.call(arguments, " ")); __ce.apply(console, arguments); };
window.addEventListener("load", function () { setTimeout(function () {
  var p = document.createElement("pre"); p.id = "probe-errors"; p.textContent = JSON.stringify(window.__errors);
  document.body.appendChild(p); }, 500); });
</script>"""


def _browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("GEOFIRE_REQUIRE_BROWSER"):
        pytest.fail(f"no headless browser ({', '.join(BROWSERS)}) although GEOFIRE_REQUIRE_BROWSER is set")
    pytest.skip("no Chromium here (CI installs chromium-headless-shell)")


def _run(browser: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--virtual-time-budget=8000", "--window-size=1200,800", *args],
                          capture_output=True, text=True, timeout=120)


def _zones(fx) -> None:
    """Two evacuation zones over the fixture's roads, as the evacuation step writes them."""
    from datetime import timedelta

    import geopandas as gpd
    import shapely

    x0, y0, x1, y1 = gpd.read_file(fx.inputs["road_graph"], layer="road_edges").total_bounds
    xm = (x0 + x1) / 2
    gpd.GeoDataFrame({"zone_id": ["west", "east"], "name": ["West", "East"], "order": [1, 2],
                      "warn_at": [REFERENCE_TIME, REFERENCE_TIME + timedelta(minutes=20)], "plan": ["staged"] * 2,
                      "persons": [25.0, 10.0], "vehicles": [10, 4], "caught_persons": [0.0, 2.5],
                      "clearance_s": [1800.0, None]},
                     geometry=[shapely.box(x0, y0, xm, y1), shapely.box(xm, y0, x1, y1)], crs=fx.crs,
                     ).to_file(fx.run_dir / "work/evacuation.gpkg", layer="evacuation_zones", driver="GPKG")


@pytest.fixture(scope="module")
def web_page(tmp_path_factory) -> Path:
    fx = make_fixture_run(tmp_path_factory.mktemp("browser") / "run", size=100)
    _zones(fx)
    out = export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
                     options=ExportOptions(quicklooks=False, stac=False, qgis_project=False, place="Fixture Valley"))
    return Path(out["web_map"])


def test_web_map_draws_its_layers_in_headless_chromium(web_page, tmp_path):
    browser = _browser()
    shot = tmp_path / "shot.png"
    r = _run(browser, f"--screenshot={shot}", web_page.as_uri())
    assert shot.exists(), r.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB")).astype("int32")
    assert img.std() > 20  # not a blank page
    # the escape routes are drawn in blue, apart from the fire's red-to-yellow ramp
    blue = (img[..., 2] > 180) & (img[..., 0] < 60) & (img[..., 1] < 110)
    assert blue.sum() > 200, int(blue.sum())


def test_web_map_raises_no_script_error_and_builds_every_layer(web_page):
    browser = _browser()
    html = web_page.read_text(encoding="utf-8")
    probe = web_page.with_name("map_probe.html")  # beside map.html: the same relative web/ paths
    probe.write_text(html.replace("<head>", "<head>" + ERROR_PROBE, 1), encoding="utf-8")
    try:
        r = _run(browser, "--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    dom = r.stdout
    m = re.search(r'<pre id="probe-errors">(.*?)</pre>', dom, re.S)
    assert m is not None, "the page never finished loading: " + r.stderr[-2000:]
    assert m.group(1) == "[]", m.group(1)
    # Leaflet made the map, the layer switcher lists the layers, the vectors have their canvas
    assert "leaflet-container" in dom and "<canvas" in dom
    for label in ("Fire isochrones", "Escape routes", "Shelters", "Evacuation zones", "SYNTHETIC"):
        assert label in dom, label
