"""The routing step end to end on the real EMSR408 AOI05 road network (Copernicus EMS) with a
fire arrival raster spreading from a real FIRMS hotspot."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from geofire.workflow.runner import make_context

DATA = Path(__file__).parent / "data" / "cems"
REF = datetime(2019, 9, 12, 0, 0, tzinfo=UTC)


def _workflow(tmp_path, **routing):
    from geofire.workflow.schema import Workflow

    section = {
        "mode": "drive",
        "safety_margin_s": 600,
        "road_vectors": str(DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz"),
        "starts": [{"id": "dalmorton", "name": "Dalmorton", "lon": 152.47, "lat": -29.89},
                   {"id": "tyringham", "name": "Tyringham", "lon": 152.55, "lat": -30.22}],
        "shelters": [{"id": "nymboida", "name": "Nymboida", "lon": 152.735, "lat": -29.930},
                     {"id": "coutts", "name": "Coutts Crossing", "lon": 152.89, "lat": -29.83}],
        "alternatives": 2,
    }
    section.update(routing)
    return Workflow.model_validate(
        {"name": "t", "aoi": str(DATA / "EMSR408_AOI05_DEL_PRODUCT_areaOfInterestA.json"),
         "reference_time": REF.isoformat(), "resolution_m": 200, "routing": section},
        context={"base_dir": str(tmp_path), "check_files": True})


def _fire(tmp_path, wf, lonlat=(152.60, -29.95), speed_m_per_min=20.0):
    """A circular fire from (lon, lat) growing at ``speed`` (m/min) from the reference time."""
    from pyproj import Transformer

    from geofire.aoi import load_aoi
    from geofire.grid import write_raster

    aoi = load_aoi(wf.aoi)
    grid = aoi.grid(200.0)
    x0, y0 = Transformer.from_crs(4326, aoi.crs, always_xy=True).transform(*lonlat)
    X, Y = grid.cell_centres()
    arr = (np.hypot(X - x0, Y - y0) / speed_m_per_min).astype("float32")
    arr[arr > 48 * 60] = np.nan  # burns for two days
    p = write_raster(tmp_path / "fire_arrival.tif", arr, grid)
    return aoi, p


def test_routing_step_on_real_roads(tmp_path):
    from geofire.stages.routing_steps import run_routing

    wf = _workflow(tmp_path)
    aoi, fire = _fire(tmp_path, wf)
    ctx = make_context(wf, "routing", aoi=aoi, run_dir=tmp_path / "run", inputs={"fire_arrival": fire})
    out = run_routing(ctx)
    assert set(out) >= {"routes_geojson", "routing_vectors"}
    fc = json.loads(out["routes_geojson"].read_text())
    assert fc["features"], "expected routes"
    for f in fc["features"]:
        p = f["properties"]
        assert p["min_slack_s"] is None or p["min_slack_s"] >= 600 - 1e-6
        assert len(p["vertex_times_s"]) == len(f["geometry"]["coordinates"])
    summary = json.loads((tmp_path / "run" / "work" / "routing_summary.json").read_text())
    assert {e["start_id"] for e in summary["evacuees"]} == {"dalmorton", "tyringham"}
    import pyogrio

    layers = {n for n, _ in pyogrio.list_layers(out["routing_vectors"])}
    assert {"routes", "shelters", "trigger_points"} <= layers
    assert (tmp_path / "run" / "quicklooks" / "routes.png").stat().st_size > 10_000


def test_route_avoids_the_fire_compared_with_no_fire(tmp_path):
    """The fire sits on the direct road: the fire-aware route is slower or blocked, and every
    route it gives is off each edge at least the margin before the fire."""
    from geofire.roads.vector import graph_from_vectors
    from geofire.routing.csr import CSRGraph
    from geofire.routing.evacuation import RoutePlanner, TravelModel

    wf = _workflow(tmp_path)
    aoi, fire = _fire(tmp_path, wf, lonlat=(152.60, -29.93), speed_m_per_min=15.0)
    from geofire.grid import GeoGrid, open_raster

    with open_raster(fire) as ds:
        arr, grid = ds.read(1), GeoGrid.from_dataset(ds)
    G = graph_from_vectors(DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz", crs=aoi.crs)
    csr = CSRGraph.from_networkx(G)
    tm = TravelModel.for_mode("drive")
    from geofire.stages.routing_steps import read_points

    starts, _ = read_points(wf.routing.starts, None, wf.routing, csr.crs, "start", REF, 0.0)
    shelters, _ = read_points(wf.routing.shelters, None, wf.routing, csr.crs, "shelter", REF, 0.0)
    calm = RoutePlanner(csr, tm).route(starts[0], shelters)
    hot = RoutePlanner(csr, tm, arrival_min=arr, grid=grid, safety_margin_s=600).route(starts[0], shelters)
    assert calm.status == "ok"
    if hot.status == "ok":
        assert hot.routes[0].eta_s >= calm.routes[0].eta_s - 1e-6
        for sg in hot.routes[0].segments:
            assert sg.t_exit + 600 <= sg.closes_at
    else:
        assert hot.blocked and hot.shelter_in_place is not None


def test_config_errors(tmp_path):
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="exactly one pair"):
        _workflow(tmp_path, starts=[{"id": "a", "lon": 152.5}])
    with pytest.raises(ValidationError, match="needs shelters"):
        _workflow(tmp_path, shelters=[])
    from geofire.stages.routing_steps import run_routing
    from geofire.workflow.wiring import check_wiring

    # an ensemble quantile no step makes: refused before anything runs, naming step and product
    wf = _workflow(tmp_path, arrival_raster="fire_arrival_p90")
    aoi, fire = _fire(tmp_path, wf)
    problems = check_wiring(wf)
    assert [(p.step, p.product) for p in problems] == [("routing", "fire_arrival_p90")]
    assert "ensemble.members > 0" in problems[0].message
    wf = _workflow(tmp_path, starts=[{"id": "sea", "lon": 153.5, "lat": -30.0}])
    ctx = make_context(wf, "routing", aoi=aoi, run_dir=tmp_path / "run2", inputs={"fire_arrival": fire})
    from geofire.errors import InputDataError

    with pytest.raises(InputDataError, match="from the nearest road"):
        run_routing(ctx)


@pytest.mark.slow
def test_nymboida_workflow_end_to_end(tmp_path):
    """workflows/nymboida-2019.yaml: EMS roads + FIRMS-driven fire forecast + routing."""
    from geofire.workflow.runner import run_workflow

    wf = Path(__file__).parents[1] / "workflows" / "nymboida-2019.yaml"
    res = run_workflow(wf, out_root=tmp_path)
    assert res.status == "succeeded"
    run = res.run_dir
    summary = json.loads((run / "work" / "routing_summary.json").read_text())
    ev = {e["start_id"]: e for e in summary["evacuees"]}
    margin = summary["safety_margin_s"]
    assert ev["dalmorton"]["status"] == "ok"
    # routes that the fire reaches keep at least the margin, and the latest safe departure is
    # consistent with it: latest = departure + slack - margin
    early = ev["tyringham-11sep"]
    assert early["status"] == "ok"
    best = early["routes"][0]
    assert best["min_slack_s"] is not None and best["min_slack_s"] >= margin
    assert early["latest_safe_departure_s"] == pytest.approx(-86400 + best["min_slack_s"] - margin, abs=1.0)
    # leaving at the reference time is too late there: the result says why and where to wait
    late = ev["tyringham"]
    assert late["status"] == "no_safe_route" and late["blocked"] and late["shelter_in_place"]
    fc = json.loads((run / "routes.geojson").read_text())
    assert {f["properties"]["start_id"] for f in fc["features"]} >= {"dalmorton", "tyringham-11sep"}


def test_points_from_files_and_map_coordinates(tmp_path):
    """starts_file / shelters_file (any OGR format and CRS) and x/y in the processing CRS."""
    import geopandas as gpd
    import shapely

    from geofire.stages.routing_steps import run_routing

    sh = gpd.GeoDataFrame({"id": ["nymboida"], "name": ["Nymboida"]},
                          geometry=[shapely.Point(152.735, -29.930)], crs="EPSG:4326")
    sh.to_file(tmp_path / "shelters.gpkg")
    st = gpd.GeoDataFrame({"id": ["tyr"], "name": ["Tyringham"]},
                          geometry=[shapely.Point(152.55, -30.22)], crs="EPSG:4326").to_crs(3857)
    st.to_file(tmp_path / "starts.geojson")
    from pyproj import Transformer

    x, y = Transformer.from_crs(4326, 32756, always_xy=True).transform(152.47, -29.89)
    wf = _workflow(tmp_path, starts=[{"id": "dal", "x": x, "y": y}], shelters=[],
                   starts_file=str(tmp_path / "starts.geojson"), shelters_file=str(tmp_path / "shelters.gpkg"))
    aoi, fire = _fire(tmp_path, wf)
    ctx = make_context(wf, "routing", aoi=aoi, run_dir=tmp_path / "run", inputs={"fire_arrival": fire})
    run_routing(ctx)
    summary = json.loads((tmp_path / "run" / "work" / "routing_summary.json").read_text())
    ev = {e["start_id"]: e for e in summary["evacuees"]}
    assert set(ev) == {"dal", "tyr"}
    assert all(r["shelter_id"] == "nymboida" for e in ev.values() for r in e["routes"])


def test_fire_raster_in_another_crs_than_the_graph(tmp_path):
    """A road graph in another CRS than the AOI and the fire raster (e.g. a graph built
    elsewhere): the raster is warped onto the graph's CRS over its own extent, so the evacuees
    get the same verdicts and nearly the same slack as with everything in one CRS."""
    from geofire.roads.graph_io import write_graph
    from geofire.roads.vector import graph_from_vectors
    from geofire.stages.routing_steps import run_routing

    wf = _workflow(tmp_path)
    aoi, fire = _fire(tmp_path, wf)
    roads = DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz"
    results = {}
    for crs in (aoi.crs, "EPSG:3577"):  # the AOI's UTM 56S, and GDA94 / Australian Albers
        tag = str(crs).replace(":", "")
        gpath = write_graph(graph_from_vectors(roads, crs=crs), tmp_path / f"graph_{tag}.gpkg")
        ctx = make_context(wf.model_copy(update={"routing": wf.routing.model_copy(update={"road_vectors": None})}),
                           "routing", aoi=aoi, run_dir=tmp_path / f"run_{tag}",
                           inputs={"fire_arrival": fire, "road_graph": gpath})
        run_routing(ctx)
        summary = json.loads((tmp_path / f"run_{tag}" / "work" / "routing_summary.json").read_text())
        results[tag] = {e["start_id"]: e for e in summary["evacuees"]}
        assert summary["graph"]["edges_reached_by_fire"] > 0, f"{crs}: the fire must reach the roads"
    same, other = results.values()
    for sid, e in same.items():
        assert other[sid]["status"] == e["status"], sid
        s1 = [r["min_slack_s"] for r in e["routes"]]
        s2 = [r["min_slack_s"] for r in other[sid]["routes"]]
        if s1 and s1[0] is not None:
            assert s2[0] == pytest.approx(s1[0], rel=0.05, abs=600), sid


def test_a_shelter_in_the_fire_is_never_a_destination(tmp_path):
    """The fire starts at one shelter: it is dropped (said on the terminal); a group standing in
    the fire at departure is reported as trapped; with only that shelter the run refuses."""
    from geofire.errors import InputDataError
    from geofire.stages.routing_steps import run_routing

    wf = _workflow(tmp_path, starts=[{"id": "dalmorton", "name": "Dalmorton", "lon": 152.47, "lat": -29.89},
                                     {"id": "camp", "name": "Camp at the fire", "lon": 152.735, "lat": -29.930,
                                      "depart": "2019-09-12T01:00:00Z"}])
    aoi, fire = _fire(tmp_path, wf, lonlat=(152.735, -29.930))  # the fire starts at the Nymboida shelter
    ctx = make_context(wf, "routing", aoi=aoi, run_dir=tmp_path / "run", inputs={"fire_arrival": fire})
    run_routing(ctx)
    kinds = [(n.kind, n.message) for n in ctx.notices]
    assert any(k == "shelter" and "Nymboida (nymboida" in m and "not used as a destination" in m for k, m in kinds)
    assert any(k == "trapped" and m.startswith("Camp at the fire (camp") and "is already in the fire" in m
               for k, m in kinds)
    summary = json.loads((tmp_path / "run" / "work" / "routing_summary.json").read_text())
    used = {r["shelter_id"] for e in summary["evacuees"] for r in e["routes"]}
    assert "nymboida" not in used
    only = _workflow(tmp_path, shelters=[{"id": "nymboida", "name": "Nymboida", "lon": 152.735, "lat": -29.930}])
    ctx = make_context(only, "routing", aoi=aoi, run_dir=tmp_path / "run2", inputs={"fire_arrival": fire})
    with pytest.raises(InputDataError, match="every shelter .* is in the forecast fire"):
        run_routing(ctx)
