"""The exported run folder opened in a real QGIS (Debian's python3-qgis, system /usr/bin/python3).

``tests/qgis/check_run.py`` runs in a subprocess with ``QT_QPA_PLATFORM=offscreen`` and reports
what QGIS sees; the assertions are here. Skipped (with the reason) where PyQGIS is missing:
install it with ``apt-get install -y --no-install-recommends python3-qgis qgis-providers``.

Run folders checked: a fixture built in code (always), and the demo's latest run
(``outputs/demo/latest``, or ``GEOFIRE_QGIS_RUN=DIR:NAME``) when it exists.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pyogrio
import pytest

from geofire.export.run import ExportOptions, export_run
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

pytestmark = [pytest.mark.qgis, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "tests" / "qgis" / "check_run.py"
QGIS_PYTHON = os.environ.get("GEOFIRE_QGIS_PYTHON", "/usr/bin/python3")


def _qgis_available() -> str | None:
    if not Path(QGIS_PYTHON).exists():
        return f"{QGIS_PYTHON} not found"
    try:
        r = subprocess.run([QGIS_PYTHON, "-c", "import qgis.core"], capture_output=True, timeout=60,
                           env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot run {QGIS_PYTHON}: {exc}"
    if r.returncode != 0:
        return "PyQGIS not installed (apt-get install -y --no-install-recommends python3-qgis qgis-providers)"
    return None


_SKIP = _qgis_available()
if _SKIP:
    if os.environ.get("GEOFIRE_REQUIRE_QGIS") == "1":  # CI (.ci/run): the QGIS checks must run
        raise RuntimeError(f"GEOFIRE_REQUIRE_QGIS=1 but {_SKIP}")
    pytest.skip(_SKIP, allow_module_level=True)


def run_qgis_check(run_dir: Path, name: str, tmp: Path) -> dict:
    out, png = tmp / f"{name}_qgis.json", tmp / f"{name}_render.png"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.update(QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=str(tmp), PATH="/usr/bin:/bin")
    r = subprocess.run([QGIS_PYTHON, str(SCRIPT), str(run_dir), name, "--out", str(out), "--png", str(png)],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    res["png_path"] = str(png)
    return res


@pytest.fixture(scope="module")
def fixture_check(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("qgis")
    fx = make_fixture_run(tmp / "fixture" / "20260101T000000Z")
    export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, inputs=fx.inputs,
               options=ExportOptions(quicklooks=False, stac=False, print_map=True, place="Fixture Valley"))
    return fx, run_qgis_check(fx.run_dir, "fixture", tmp)


EXPECTED_RENDERER = {"road_edges": "categorizedSymbol", "fire_isochrones": "graduatedSymbol",
                     "routes": "categorizedSymbol", "trigger_points": "singleSymbol"}


def test_every_layer_valid_counted_styled(fixture_check):
    fx, res = fixture_check
    vec = res["vectors"]
    assert set(fx.counts) <= set(vec), res.get("gpkg_sublayers")
    for name, n in fx.counts.items():
        v = vec[name]
        assert v["valid"], name
        assert v["features"] == n, name
        assert v["crs"] == "EPSG:32648", name
        assert v["default_style"]["loaded"], (name, v["default_style"])
        assert v["renderer"]["type"] == EXPECTED_RENDERER.get(name, "singleSymbol"), name


def _layer_colours(symbol_facts):
    out = []
    for sl in symbol_facts:
        out.append(sl["color"])
        out += _layer_colours(sl.get("sub", []))
    return out


def test_styles_are_ours_not_qgis_random_defaults(fixture_check):
    _fx, res = fixture_check
    vec = res["vectors"]
    assert vec["active_fire"]["renderer"]["symbol"][0]["color"] == "#e61414"  # red
    assert vec["shelters"]["renderer"]["symbol"][0]["color"] == "#ffd700"  # yellow
    cats = vec["road_edges"]["renderer"]["categories"]
    assert _layer_colours(cats["good"]["symbol"]) == ["#1aaa32"]  # green
    assert _layer_colours(cats["poor"]["symbol"])[-1] == "#ffffff"  # white
    route = vec["routes"]["renderer"]["categories"]["true"]["symbol"]
    colours = _layer_colours(route)
    assert "#003cdc" in colours and "#145aff" in colours  # blue line (not a fire red), blue start marker
    marker_line = next(sl for sl in route if sl["class"] == "MarkerLine")
    assert marker_line["placement"] in (3, 8)  # FirstVertex: enum value 3 in QGIS 3.22, flag 0x8 from 3.24
    ranges = vec["fire_isochrones"]["renderer"]["ranges"]
    assert [r["upper"] for r in ranges] == [30, 60, 90, 120, 150]
    assert len({r["symbol"][0]["color"] for r in ranges}) == 5
    assert vec["routes"]["labels"] == {"field": "eta_label", "is_expression": False}


def test_temporal_properties(fixture_check):
    _fx, res = fixture_check
    vec = res["vectors"]
    for name, fld in (("fire_isochrones", "valid_at"), ("active_fire", "observed_at")):
        t = vec[name]["temporal"]
        assert t["active"] and t["start_field"] == fld and t["mode"] == 1 and t["accumulate"], (name, t)
        assert vec[name]["field_types"][fld] == "DateTime"
    proj_layers = {v["name"]: v for v in res["project"]["layers"].values()}
    assert proj_layers["Fire isochrones"]["temporal"]["active"]
    assert proj_layers["Active fire"]["temporal"]["start_field"] == "observed_at"
    assert res["project"]["time_range"][0] == "2022-08-24T05:40:00"


def test_rasters_valid_and_styled(fixture_check):
    fx, res = fixture_check
    tifs = sorted(p.name for p in (fx.run_dir / "rasters").glob("*.tif"))
    assert sorted(res["rasters"]) == tifs
    for name, r in res["rasters"].items():
        assert r["valid"] and r["crs"] == "EPSG:32648" and r["width"] == 320, name
    assert res["rasters"]["fire_arrival.tif"]["renderer"] == "singlebandpseudocolor"
    assert res["rasters"]["active_fire.tif"]["renderer"] == "paletted"


def test_project_loads_and_renders(fixture_check):
    fx, res = fixture_check
    p = res["project"]
    assert p["read"] and p["crs"] == "EPSG:32648" and p["absolute_paths"] is False
    assert p["qgs_in_zip"] == ["fixture.qgs"]
    layers = list(p["layers"].values())
    n_rasters = len(list((fx.run_dir / "rasters").glob("*.tif"))) + 1  # + the Sentinel-2 backdrop
    assert len(layers) == len(fx.counts) + n_rasters
    for lyr in layers:
        assert lyr["valid"], lyr
        assert lyr["source"].startswith(str(fx.run_dir)), lyr["source"]  # relative paths resolved
    r = res["render"]
    assert r["errors"] == []
    assert r["non_background"] > 0.9 * r["total"]
    assert r["distinct_colours"] > 50
    assert r["red"] > 500 and r["green"] > 200 and r["yellow"] > 20  # fire/route, good roads, shelters
    assert Path(res["png_path"]).stat().st_size > 10_000


def _pdf_pages_mm(pdf: Path) -> list[tuple[float, float]]:
    """Page sizes (mm) from a PDF's ``/MediaBox`` entries (points, 1/72 in)."""
    import re

    boxes = re.findall(rb"/MediaBox\s*\[\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\]", pdf.read_bytes())
    return [(round((float(x1) - float(x0)) * 25.4 / 72, 1), round((float(y1) - float(y0)) * 25.4 / 72, 1))
            for x0, y0, x1, y1 in boxes]


def test_map_sheet_layout_and_print(fixture_check):
    fx, res = fixture_check
    sheet = res["project"]["layouts"]["Map"]
    assert sheet["page_mm"] == [420.0, 297.0]  # A3 landscape
    items = sheet["items"]
    kinds = {k: v["class"] for k, v in items.items()}
    assert kinds == {"main map": "QgsLayoutItemMap", "inset": "QgsLayoutItemMap", "legend": "QgsLayoutItemLegend",
                     "scale bar": "QgsLayoutItemScaleBar", "north arrow": "QgsLayoutItemPicture",
                     "title": "QgsLayoutItemLabel", "subtitle": "QgsLayoutItemLabel", "credits": "QgsLayoutItemLabel",
                     "inset title": "QgsLayoutItemLabel", "synthetic stamp": "QgsLayoutItemLabel"}
    assert items["title"]["text"] == "Fixture Valley"
    assert "valid 2022-08-24 06:00 to" in items["subtitle"]["text"] and "05:40 UTC" in items["subtitle"]["text"]
    assert "SYNTHETIC" in items["synthetic stamp"]["text"]
    assert "EPSG:32648" in items["credits"]["text"]
    assert items["legend"]["linked_map"] == "main map" and items["legend"]["filter_by_map"]
    assert items["scale bar"]["linked_map"] == "main map" and items["north arrow"]["linked_map"] == "main map"
    assert items["inset"]["overviews"] == ["main map"] and items["inset"]["scale"] > items["main map"]["scale"]
    assert "Fire isochrones" in items["inset"]["keep_layers"]
    rep = json.loads((fx.run_dir / "validation.json").read_text())["map_sheet"]
    assert rep["written"] and rep["pdf"] == 0 and rep["png"] == 0 and rep["qgis_version"].startswith("3.")
    assert rep["png_ink"] > 0.2  # a map, not a white page
    pdf = fx.run_dir / "map.pdf"
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 50_000
    assert {(round(w), round(h)) for w, h in _pdf_pages_mm(pdf)} == {(420, 297)}  # A3 landscape
    from PIL import Image

    with Image.open(fx.run_dir / "map.png") as im:
        assert abs(im.width / im.height - 420 / 297) < 0.01 and im.width >= 2400  # 150 dpi


def _demo_run() -> tuple[Path, str] | None:
    env = os.environ.get("GEOFIRE_QGIS_RUN")
    if env:
        d, name = env.rsplit(":", 1)
        return Path(d), name
    latest = REPO / "outputs" / "demo" / "latest"
    if latest.exists() and (latest.resolve() / "demo.gpkg").exists():
        return latest.resolve(), "demo"
    return None


def test_demo_run_folder_in_qgis(tmp_path):
    demo = _demo_run()
    if demo is None:
        msg = "no demo run folder (run `make demo` / `geofire run workflows/demo.yaml` first)"
        if os.environ.get("GEOFIRE_REQUIRE_QGIS") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    run_dir, name = demo
    work = tmp_path / name
    shutil.copytree(run_dir, work, symlinks=False)
    res = run_qgis_check(work, name, tmp_path)
    gpkg = work / f"{name}.gpkg"
    expected = {str(n): pyogrio.read_info(gpkg, layer=str(n))["features"]
                for n, _ in pyogrio.list_layers(gpkg) if str(n) != "layer_styles"}
    for layer, n in expected.items():
        v = res["vectors"][layer]
        assert v["valid"] and v["features"] == n and v["crs"], layer
        assert v["default_style"]["loaded"], layer
    for lyr in res["project"]["layers"].values():
        assert lyr["valid"], lyr
    assert res["render"]["errors"] == [] and res["render"]["non_background"] > 0.5 * res["render"]["total"]
