"""The evacuation step end to end on the real EMSR408 AOI05 road network (Copernicus EMS,
Nymboida, NSW) with household points along its roads and a circular fire; every plan,
trigger-based warnings included (zones warned late, when the fire has already closed the way
out of some homes: SUMO once crashed there)."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from geofire.workflow.runner import make_context

DATA = Path(__file__).parent / "data" / "cems"
REF = datetime(2019, 9, 12, 0, 0, tzinfo=UTC)
ROADS = DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz"


def _buildings(path: Path, n: int, lonlat=(152.60, -29.95), radius_m=6000.0, seed=1) -> Path:
    """``n`` household points on the roads within ``radius_m`` of ``lonlat`` (a village)."""
    import geopandas as gpd
    import shapely
    from pyproj import Transformer

    from geofire.aoi import load_aoi
    from geofire.roads.vector import graph_from_vectors

    aoi = load_aoi(DATA / "EMSR408_AOI05_DEL_PRODUCT_areaOfInterestA.json")
    G = graph_from_vectors(ROADS, crs=aoi.crs)
    x0, y0 = Transformer.from_crs(4326, aoi.crs, always_xy=True).transform(*lonlat)
    lines = [d["geometry"] for _, _, d in G.edges(data=True) if "geometry" in d
             and d["geometry"].distance(shapely.Point(x0, y0)) < radius_m]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(lines), n)
    pts = [lines[i].interpolate(rng.uniform(0, 1), normalized=True) for i in pick]
    pts = [shapely.Point(p.x + rng.normal(0, 30), p.y + rng.normal(0, 30)) for p in pts]
    gdf = gpd.GeoDataFrame({"id": [f"b{i}" for i in range(n)], "households": rng.integers(1, 3, n)},
                           geometry=pts, crs=aoi.crs)
    gdf.to_file(path, driver="GeoJSON")
    return path


def _workflow(tmp_path, **section):
    from geofire.workflow.schema import Workflow

    sec = {
        "road_vectors": str(ROADS),
        "buildings_file": str(_buildings(tmp_path / "buildings.geojson", 60)),
        "shelters": [{"id": "nymboida", "name": "Nymboida", "lon": 152.735, "lat": -29.930},
                     {"id": "coutts", "name": "Coutts Crossing", "lon": 152.89, "lat": -29.83}],
        "zone_size_m": 4000,
        "departure": {"curve": "rayleigh", "mean_delay_min": 20, "trigger_buffer_m": 3000},
        "traffic": {"horizon_h": 1.5, "step_s": 1.0},
    }
    sec.update(section)
    return Workflow.model_validate(
        {"name": "t", "aoi": str(DATA / "EMSR408_AOI05_DEL_PRODUCT_areaOfInterestA.json"),
         "reference_time": REF.isoformat(), "resolution_m": 200, "evacuation": sec},
        context={"base_dir": str(tmp_path), "check_files": True})


def _fire(tmp_path, wf, lonlat=(152.56, -29.97), speed_m_per_min=40.0):
    from pyproj import Transformer

    from geofire.aoi import load_aoi
    from geofire.grid import write_raster

    aoi = load_aoi(wf.aoi)
    grid = aoi.grid(200.0)
    x0, y0 = Transformer.from_crs(4326, aoi.crs, always_xy=True).transform(*lonlat)
    X, Y = grid.cell_centres()
    arr = (np.hypot(X - x0, Y - y0) / speed_m_per_min).astype("float32")
    arr[arr > 12 * 60] = np.nan
    return aoi, write_raster(tmp_path / "fire_arrival.tif", arr, grid)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from geofire.stages.evacuation_steps import run_evacuation

    tmp = tmp_path_factory.mktemp("evac")
    wf = _workflow(tmp)
    aoi, fire = _fire(tmp, wf)
    ctx = make_context(wf, "evacuation", aoi=aoi, run_dir=tmp / "run", inputs={"fire_arrival": fire})
    out = run_evacuation(ctx)
    return ctx, out, json.loads(out["evacuation_summary"].read_text())


def test_every_vehicle_is_accounted_for_in_every_plan(run):
    _, _, s = run
    names = [p["name"] for p in s["plans"]]
    assert names == ["simultaneous", "trigger", "staged", "free_flow"]
    assert s["failed_plans"] == []
    for p in s["plans"]:
        assert p["safe_vehicles"] + p["caught_vehicles"] + p["travelling_vehicles"] == p["vehicles"]
        assert p["vehicles"] == s["totals"]["vehicles"]
    assert s["recommended_plan"] in names[:3]
    trigger = next(p for p in s["plans"] if p["name"] == "trigger")
    assert trigger["held_vehicles"] > 0  # due when every road from home to a shelter had closed
    assert max(trigger["warning_s"].values()) > min(trigger["warning_s"].values())
    ff = next(p for p in s["plans"] if p["name"] == "free_flow")
    sim = next(p for p in s["plans"] if p["name"] == "simultaneous")
    if sim["clearance_s"] is not None:
        assert ff["clearance_s"] <= sim["clearance_s"] + 1.0  # queues only add time


def test_zones_and_shelters_in_the_summary(run):
    _, _, s = run
    assert s["totals"]["persons"] > 0
    assert sum(z["vehicles"] for z in s["zones"]) == s["totals"]["vehicles"]
    for z in s["zones"]:
        assert {"warning_s", "clearance_s", "caught_persons", "departure_first_s"} <= set(z)
    assert {sh["shelter_id"] for sh in s["shelters"]} == {"nymboida", "coutts"}


def test_layers_and_quicklook(run):
    import pyogrio

    ctx, out, _ = run
    layers = {n for n, _ in pyogrio.list_layers(out["evacuation_vectors"])}
    assert layers == {"evacuation_zones", "road_load"}
    rl = pyogrio.read_dataframe(out["evacuation_vectors"], layer="road_load")
    assert len(rl) > 0 and {"t_start", "t_end", "vehicles", "speed_kph", "queue"} <= set(rl.columns)
    assert out["evacuation_quicklook"].stat().st_size > 10_000


def test_caught_people_are_said_on_the_terminal(run):
    ctx, _, s = run
    best = next(p for p in s["plans"] if p["name"] == s["recommended_plan"])
    kinds = {n.kind for n in ctx.notices}
    if best["caught_vehicles"]:
        assert "trapped" in kinds


def test_export_collects_and_styles_both_layers(run):
    """The export step's GeoPackage takes both layers, styled: zones graded by warning order,
    road load graded by queue and time-enabled from t_start to t_end."""
    from geofire.export.gpkg import collect_vectors, prepare_layers
    from geofire.export.styles import vector_style

    _, out, _ = run
    layers = prepare_layers(collect_vectors(out["evacuation_vectors"].parent.parent), reference_time=REF)
    assert {"evacuation_zones", "road_load"} <= set(layers)
    zones, load = vector_style("evacuation_zones", layers["evacuation_zones"]), vector_style("road_load",
                                                                                              layers["road_load"])
    assert zones.renderer == load.renderer == "graduatedSymbol" and zones.label_field == "order"
    assert load.temporal_field == "t_start"
    assert 'startField="t_start"' in load.qml and 'endField="t_end"' in load.qml and 'mode="2"' in load.qml
    assert 'accumulate="0"' in load.qml


def test_qgis_project_lists_both_layers_and_the_traffic_time(run):
    """The exported QGIS project holds the zones and the road load in its Evacuation group, and
    its time range reaches the end of the last traffic interval (the Temporal Controller plays
    the whole evacuation)."""
    import xml.etree.ElementTree as ET
    import zipfile

    import pandas as pd

    from geofire.export.run import ExportOptions, export_run

    _, out, _ = run
    run_dir = out["evacuation_vectors"].parent.parent
    res = export_run(run_dir, "t", reference_time=REF, synthetic=False,
                     options=ExportOptions(quicklooks=False, stac=False, geojson=False, print_map=False,
                                           web_map=False))
    with zipfile.ZipFile(res["qgis_project"]) as zf:
        root = ET.fromstring(zf.read("t.qgs").decode().split("\n", 1)[1])
    group = next(g for g in root.iter("layer-tree-group") if g.get("name") == "Evacuation")
    names = [e.get("name") for e in group.iter("layer-tree-layer")]
    assert names[-2:] == ["Traffic (queue per road)", "Evacuation zones (when to leave)"]
    sources = {m.find("datasource").text for m in root.findall("projectlayers/maplayer")}
    assert {"./t.gpkg|layername=road_load", "./t.gpkg|layername=evacuation_zones"} <= sources
    import geopandas as gpd

    last = pd.Timestamp(gpd.read_file(run_dir / "work/evacuation.gpkg", layer="road_load")["t_end"].max())
    end = pd.Timestamp(root.find("ProjectTimeSettings/TemporalRange/end").text)
    last = last.tz_localize("UTC") if last.tzinfo is None else last.tz_convert("UTC")
    assert end == max(pd.Timestamp(REF) + pd.Timedelta(hours=3), last)  # at least 3 h, as without traffic
    # a traffic layer that outlasts the three hours stretches the range to its last interval
    from geofire.export.run import _time_range

    late = gpd.GeoDataFrame({"t_end": [pd.Timestamp(REF) + pd.Timedelta(hours=5, minutes=10)]},
                            geometry=gpd.points_from_xy([0.0], [0.0]))
    assert _time_range(REF, {"road_load": late}, None)[1] == REF + pd.Timedelta(hours=5, minutes=10)


def test_web_map_shows_the_zones_with_their_warning_time(run):
    """The offline web map carries the evacuation zones with their order and warning time (the
    popup's fields) and its script draws them."""
    import json as _json

    from geofire.export.run import ExportOptions, export_run

    _, out, _ = run
    run_dir = out["evacuation_vectors"].parent.parent
    export_run(run_dir, "t", reference_time=REF, synthetic=False,
               options=ExportOptions(quicklooks=False, stac=False, geojson=False, print_map=False, sld=False,
                                     qgis_project=False))
    text = (run_dir / "web/data.js").read_text(encoding="utf-8")
    data = _json.loads(text.removeprefix("window.GEOFIRE = ").rstrip().removesuffix(";"))
    zones = data["layers"]["evacuation_zones"]["features"]
    assert zones and all({"order", "warn_at", "persons"} <= set(z["properties"]) for z in zones)
    assert sorted(z["properties"]["order"] for z in zones) == list(range(1, len(zones) + 1))
    assert "lyr.evacuation_zones" in (run_dir / "web/geofire-map.js").read_text(encoding="utf-8")
