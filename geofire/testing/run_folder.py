"""A realistic run folder built in code, for testing the export step (and anything that reads
a run folder) without running the real stages.

:func:`make_fixture_run` writes, with the same writers the stages use (``write_raster``,
``geofire.roads.graph_io.write_graph``, :func:`geofire.export.geojson.write_geojson`), the files
of a complete run: ``work/fire.gpkg``, ``work/fire_summary.json``, ``work/road_graph.gpkg``,
``work/fire_spread.gpkg``, ``work/routing.gpkg``, ``routes.geojson``, ``work/s2_stack.tif``
and ``rasters/*.tif``, on a 10 m UTM 48N grid at the paper's case-study site (Jinyun Mountain,
Chongqing). The fire is an analytic wind-driven spread from one source (rate of spread
interpolated between a backing and a heading rate with the angle to the wind), the roads a
jittered lattice whose condition follows NDVI, the routes shortest travel-time paths that
avoid edges the fire closes. It is synthetic: every consumer must label it so.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from geofire import layers as L

__all__ = ["FIXTURE_CRS", "REFERENCE_TIME", "FixtureRun", "make_fixture_run"]

#: CRS of every layer of the fixture run (UTM zone 48N, metres).
FIXTURE_CRS = "EPSG:32648"
#: The run's reference time (UTC): the fire arrival, isochrones and routes count from it.
REFERENCE_TIME = datetime(2022, 8, 24, 6, 0, tzinfo=UTC)


@dataclass
class FixtureRun:
    """What :func:`make_fixture_run` wrote (paths) and what the layers should contain.

    Attributes
    ----------
    run_dir : Path
        The run folder.
    name : str
        Workflow name written to ``manifest.json``.
    reference_time : datetime
        The run's reference time (UTC), :data:`REFERENCE_TIME`.
    crs : str
        CRS of every layer, :data:`FIXTURE_CRS`.
    inputs : dict of str to Path
        Each file written, by the key the stages give it (``"s2_stack"``, ``"fire_vectors"``,
        ``"road_graph"``, one per raster stem, ...).
    counts : dict of str to int
        Feature count per vector layer, plus ``road_nodes`` and ``road_edges``.
    isochrone_minutes : list of float
        Minutes after the reference time of the fire isochrones, in layer order.
    """

    run_dir: Path
    name: str
    reference_time: datetime
    crs: str
    inputs: dict[str, Path] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    isochrone_minutes: list[float] = field(default_factory=list)


def _arrival_minutes(X: np.ndarray, Y: np.ndarray, src: tuple[float, float], wind_towards_deg: float,
                     head: float = 9.0, back: float = 1.0, burnt_min: float = 25.0,
                     horizon: float = 180.0) -> np.ndarray:
    """Minutes from the reference time until fire arrives (0 inside the fire already burning,
    NaN beyond ``horizon``): distance / ROS(theta), ROS between ``back`` and ``head`` m/min."""
    dx, dy = X - src[0], Y - src[1]
    r = np.hypot(dx, dy)
    az = np.degrees(np.arctan2(dx, dy))  # clockwise from north
    theta = np.radians(az - wind_towards_deg)
    ros = back + (head - back) * (1.0 + np.cos(theta)) / 2.0
    t = r / ros - burnt_min
    t = np.where(t < 0, 0.0, t).astype("float32")
    t[t > horizon] = np.nan
    return t


def _mask_polygons(mask: np.ndarray, grid: Any) -> Any:
    import rasterio.features
    import shapely
    from shapely.geometry import shape

    polys = [shape(g) for g, v in rasterio.features.shapes(mask.astype("uint8"), mask=mask, transform=grid.transform)
             if v == 1]
    if not polys:
        return None
    return shapely.union_all(polys).simplify(grid.cell_size / 2)


def make_fixture_run(run_dir: str | Path, *, name: str = "fixture", size: int = 320,
                     resolution: float = 10.0, seed: int = 7) -> FixtureRun:
    """Write a complete run folder (every stage's files) into ``run_dir``; see the module doc.

    Parameters
    ----------
    run_dir : str or Path
        Folder to write; created (with ``work/`` and ``rasters/``) if missing.
    name : str
        Workflow name recorded in ``manifest.json``.
    size : int
        Width and height of the raster grid in pixels.
    resolution : float
        Pixel size in metres.
    seed : int
        Seed of the random jitter (NDVI, road lattice, band noise); the same seed writes the
        same layers.

    Returns
    -------
    FixtureRun
        The paths written and the feature counts the layers should have.
    """
    import geopandas as gpd
    import networkx as nx
    import pandas as pd
    import shapely
    from shapely.geometry import LineString, Point

    from geofire.export.geojson import write_geojson
    from geofire.grid import GeoGrid, sample_along_line, write_raster
    from geofire.roads.graph_io import write_graph

    rng = np.random.default_rng(seed)
    run = Path(run_dir)
    (run / "work").mkdir(parents=True, exist_ok=True)
    (run / "rasters").mkdir(parents=True, exist_ok=True)
    x0, ytop = 634000.0, 3303200.0
    grid = GeoGrid.from_bounds((x0, ytop - size * resolution, x0 + size * resolution, ytop), resolution, FIXTURE_CRS)
    X, Y = grid.cell_centres()
    minx, miny, maxx, maxy = grid.bounds
    W = maxx - minx
    src = (minx + 0.40 * W, miny + 0.36 * W)
    wind_from = 225.0
    wind_towards = (wind_from + 180.0) % 360.0
    ref = REFERENCE_TIME
    fx = FixtureRun(run, name, ref, FIXTURE_CRS)

    # ---- rasters ------------------------------------------------------------------------
    arrival = _arrival_minutes(X, Y, src, wind_towards)
    burnt = arrival == 0
    active = burnt & ~_erode(burnt, 3)
    along = (X - src[0]) * math.sin(math.radians(wind_towards)) + (Y - src[1]) * math.cos(math.radians(wind_towards))
    across = -(X - src[0]) * math.cos(math.radians(wind_towards)) + (Y - src[1]) * math.sin(math.radians(wind_towards))
    smoke = (along > 0) & (np.abs(across) < 80 + 0.35 * along) & (along < 0.55 * W)
    ndvi = (0.55 + 0.15 * np.sin(X / 300.0) * np.cos(Y / 370.0) + rng.normal(0, 0.02, X.shape)).astype("float32")
    ndvi[burnt] = 0.08
    nbr = (ndvi * 0.9 - 0.05).astype("float32")
    nbr[burnt] = -0.35
    p2h = np.clip(1.0 - np.nan_to_num(arrival, nan=1e9) / 120.0, 0.0, 1.0).astype("float32")
    rasters = {
        "active_fire": (active.astype("uint8"), 255),
        "burned_area": (burnt.astype("uint8"), 255),
        "smoke": (smoke.astype("uint8"), 255),
        "ndvi": (ndvi, None),
        "nbr": (nbr, None),
        "fire_arrival": (arrival, None),
        "burn_probability_2h": (p2h, None),
    }

    # S2 stack: vegetation, burnt soil, flames (SWIR), smoke (visible haze)
    bands = ["B01", "B02", "B03", "B04", "B08", "B8A", "B11", "B12"]
    veg = np.array([0.03, 0.04, 0.07, 0.05, 0.32, 0.34, 0.17, 0.08], dtype="float32")
    scar = np.array([0.05, 0.06, 0.07, 0.09, 0.12, 0.13, 0.24, 0.22], dtype="float32")
    fire = np.array([0.06, 0.07, 0.08, 0.12, 0.25, 0.40, 0.70, 0.95], dtype="float32")
    stack = np.empty((len(bands), *grid.shape), dtype="float32")
    shade = (1.0 + 0.25 * (ndvi - 0.55)).astype("float32")
    for b in range(len(bands)):
        s = np.where(burnt, scar[b], veg[b] * shade)
        s = np.where(active, fire[b], s)
        haze = np.where(smoke, np.exp(-np.maximum(along, 0) / (0.4 * W)), 0.0)
        s = s + haze * np.array([0.25, 0.22, 0.18, 0.14, 0.05, 0.04, 0.0, 0.0])[b]
        stack[b] = s + rng.normal(0, 0.003, grid.shape)
    sensing = ref - timedelta(minutes=20)
    fx.inputs["s2_stack"] = write_raster(run / "work/s2_stack.tif", stack, grid, descriptions=bands,
                                         tags={"SENSING_TIME": sensing.strftime("%Y-%m-%dT%H:%M:%SZ"),
                                               "PLATFORM": "SYNTHETIC", "TILE": "48RUT",
                                               "PROCESSING_BASELINE": "04.00", "PRODUCT_ID": "SYNTHETIC"})

    # roads: a jittered lattice (5 x 5 nodes), two-way edges
    G = nx.MultiDiGraph(crs=FIXTURE_CRS)
    n = 5
    pos: dict[int, tuple[float, float]] = {}
    for i in range(n):
        for j in range(n):
            nid = i * n + j
            x = minx + (0.1 + 0.8 * j / (n - 1)) * W + rng.normal(0, 40)
            y = miny + (0.1 + 0.8 * i / (n - 1)) * W + rng.normal(0, 40)
            pos[nid] = (x, y)
            G.add_node(nid, x=x, y=y)
    pairs = [(i * n + j, i * n + j + 1) for i in range(n) for j in range(n - 1)]
    pairs += [(i * n + j, (i + 1) * n + j) for i in range(n - 1) for j in range(n)]
    road = np.zeros(grid.shape, dtype="float32")
    margin_s = 600.0
    for a, b in pairs:
        pa, pb = pos[a], pos[b]
        mid = ((pa[0] + pb[0]) / 2 + rng.normal(0, 30), (pa[1] + pb[1]) / 2 + rng.normal(0, 30))
        line = LineString([pa, mid, pb])
        e_ndvi = float(sample_along_line(ndvi, grid, line, reducer="median"))
        cond = "good" if (a + b) % 3 else "poor"
        speed = 8.0 if cond == "good" else 2.0
        t_arr = sample_along_line(arrival, grid, line, reducer="min")
        arr_s = float(t_arr) * 60.0 if math.isfinite(t_arr) else float("nan")
        for u, v, g in ((a, b, line), (b, a, line.reverse())):
            G.add_edge(u, v, geometry=g, length=float(g.length), ndvi=e_ndvi, condition=cond, speed_mps=speed,
                       travel_time_s=float(g.length) / speed, fire_arrival_s=arr_s,
                       closes_at_s=arr_s - margin_s if math.isfinite(arr_s) else float("nan"))
        rr, cc = grid.index(*shapely.get_coordinates(shapely.segmentize(line, 5.0)).T)
        ok = grid.contains_pixel(rr, cc)
        road[rr[ok], cc[ok]] = 1.0
    road_prob = np.clip(_blur(road) * 1.6, 0, 1).astype("float32")
    rasters["road_probability"] = (road_prob, None)
    rasters["road_mask"] = ((road_prob > 0.5).astype("uint8"), 255)
    for stem, (arr, nodata) in rasters.items():
        fx.inputs[stem] = write_raster(run / "rasters" / f"{stem}.tif", arr, grid, nodata=nodata)
    fx.inputs["road_graph"] = write_graph(G, run / "work/road_graph.gpkg")
    fx.counts[L.ROAD_NODES] = G.number_of_nodes()
    fx.counts[L.ROAD_EDGES] = G.number_of_edges()

    # ---- fire vectors ---------------------------------------------------------------------
    def gdf(rows: list[dict[str, Any]], geoms: list[Any]) -> gpd.GeoDataFrame:
        return gpd.GeoDataFrame(pd.DataFrame(rows), geometry=geoms, crs=FIXTURE_CRS)

    obs = pd.Timestamp(sensing)
    burnt_poly = _mask_polygons(burnt, grid)
    active_poly = _mask_polygons(active, grid)
    smoke_poly = _mask_polygons(smoke, grid)
    active_parts = list(getattr(active_poly, "geoms", [active_poly]))
    layers = {
        "active_fire": gdf([{"observed_at": obs, "area_m2": p.area, "confidence": 0.9} for p in active_parts],
                           active_parts),
        "burned_area": gdf([{"observed_at": obs, "area_m2": burnt_poly.area}], [burnt_poly]),
        "smoke": gdf([{"observed_at": obs, "area_m2": smoke_poly.area}], [smoke_poly]),
        "fire_source": gdf([{"observed_at": obs, "confidence": 0.95}], [Point(src)]),
        "plume": gdf([{"wind_from_deg": wind_from, "wind_confidence": 0.8}],
                     [LineString([src, (src[0] + 1200 * math.sin(math.radians(wind_towards)),
                                        src[1] + 1200 * math.cos(math.radians(wind_towards)))])]),
    }
    fx.inputs["fire_vectors"] = _write_gpkg(run / "work/fire.gpkg", layers)
    summary = {"observed_at": obs.strftime("%Y-%m-%dT%H:%M:%SZ"), "crs": FIXTURE_CRS,
               "fire_source": {"x": src[0], "y": src[1]}, "wind_from_deg": wind_from, "wind_confidence": 0.8}
    (run / "work/fire_summary.json").write_text(json.dumps(summary, indent=1))
    fx.inputs["fire_summary"] = run / "work/fire_summary.json"

    minutes = [30.0, 60.0, 90.0, 120.0, 150.0]
    iso_rows, iso_geoms = [], []
    for m in minutes:
        poly = _mask_polygons(np.nan_to_num(arrival, nan=1e9) <= m, grid)
        iso_rows.append({"minutes": m, "valid_at": pd.Timestamp(ref + timedelta(minutes=m))})
        iso_geoms.append(poly)
    fx.inputs["fire_spread_vectors"] = _write_gpkg(run / "work/fire_spread.gpkg",
                                                   {L.FIRE_ISOCHRONES: gdf(iso_rows, iso_geoms)})
    fx.isochrone_minutes = minutes

    # ---- routing --------------------------------------------------------------------------
    shelters = {20: "North-west camp", 4: "South-east school"}
    starts = [11, 1, 7]
    H = nx.DiGraph()
    for u, v, d in G.edges(data=True):
        H.add_edge(u, v, w=d["travel_time_s"], closes=d["closes_at_s"], geometry=d["geometry"])
    route_rows, route_geoms, trig_rows, trig_geoms = _fixture_routes(H, starts, shelters, pos, ref)
    routes = gdf(route_rows, route_geoms)
    shelter_gdf = gdf([{"shelter_id": k, "name": v, "capacity": 200} for k, v in shelters.items()],
                      [Point(pos[k]) for k in shelters])
    fx.inputs["routing_vectors"] = _write_gpkg(run / "work/routing.gpkg", {
        L.ROUTES: routes, L.SHELTERS: shelter_gdf, L.TRIGGER_POINTS: gdf(trig_rows, trig_geoms)})
    fx.inputs["routes_geojson"] = write_geojson(routes, run / "routes.geojson")

    for lname, g in {**layers, L.FIRE_ISOCHRONES: gdf(iso_rows, iso_geoms), L.ROUTES: routes,
                     L.SHELTERS: shelter_gdf, L.TRIGGER_POINTS: gdf(trig_rows, trig_geoms)}.items():
        fx.counts[lname] = len(g)
    (run / "manifest.json").write_text(json.dumps({
        "workflow": name, "versions": {"geofire": "fixture"},
        "config": {"name": name, "synthetic": True, "reference_time": ref.strftime("%Y-%m-%dT%H:%M:%SZ")},
        "steps": []}, indent=1))
    return fx


def _fixture_routes(H: Any, starts: list[int], shelters: dict[int, str], pos: dict[int, tuple[float, float]],
                    ref: datetime) -> tuple[list[dict[str, Any]], list[Any], list[dict[str, Any]], list[Any]]:
    """Routes from each start to its earliest shelter (fire-aware; the first start also without
    fire) and the trigger points of the fire-aware ones: (route rows, route lines, trigger rows,
    trigger points)."""
    import pandas as pd
    import shapely
    from shapely.geometry import Point

    route_rows, route_geoms, trig_rows, trig_geoms = [], [], [], []
    for k, s in enumerate(starts):
        for fire_aware in (True, False):
            if not fire_aware and k != 0:
                continue
            found = _earliest_arrival(H, s, set(shelters), fire_aware)
            if found is None:
                continue
            t, path, sh = found
            line = shapely.line_merge(shapely.MultiLineString([H[u][v]["geometry"]
                                                               for u, v in zip(path[:-1], path[1:], strict=True)]))
            t_exit = np.cumsum([H[u][v]["w"] for u, v in zip(path[:-1], path[1:], strict=True)])
            closes = np.array([H[u][v]["closes"] for u, v in zip(path[:-1], path[1:], strict=True)])
            margins = closes - t_exit
            slack = float(np.nanmin(margins)) if np.isfinite(margins).any() else float("nan")
            route_rows.append({"route_id": f"r{k}{'' if fire_aware else '-nofire'}", "start_id": s, "shelter_id": sh,
                               "shelter_name": shelters[sh], "fire_aware": fire_aware,
                               "depart_at": pd.Timestamp(ref), "eta": pd.Timestamp(ref + timedelta(seconds=t)),
                               "travel_time_s": t, "length_m": float(line.length), "slack_s": slack})
            route_geoms.append(line)
            if fire_aware:
                leave_by = ref + timedelta(seconds=slack if math.isfinite(slack) else 7200.0)
                trig_rows.append({"start_id": s, "leave_by": pd.Timestamp(leave_by),
                                  "reason": "latest departure that keeps the safety margin"})
                trig_geoms.append(Point(pos[s]))
    return route_rows, route_geoms, trig_rows, trig_geoms


def _earliest_arrival(H: Any, source: int, targets: set[int], fire_aware: bool) -> tuple[float, list[int], int] | None:
    """Earliest-arrival Dijkstra leaving at t=0; with ``fire_aware`` an edge may be entered only
    if the traveller leaves it before it closes (``closes`` seconds; NaN = never)."""
    import heapq

    best = {source: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, source)]
    while heap:
        t, u = heapq.heappop(heap)
        if t > best.get(u, math.inf):
            continue
        if u in targets:
            path = [u]
            while path[-1] != source:
                path.append(prev[path[-1]])
            return t, path[::-1], u
        for v, d in H[u].items():
            tv = t + d["w"]
            if fire_aware and math.isfinite(d["closes"]) and tv > d["closes"]:
                continue
            if tv < best.get(v, math.inf):
                best[v] = tv
                prev[v] = u
                heapq.heappush(heap, (tv, v))
    return None


def _write_gpkg(path: Path, layers: dict[str, Any]) -> Path:
    from geofire.grid import atomic_output

    with atomic_output(path) as tmp:
        for lname, g in layers.items():
            g.to_file(tmp, layer=lname, driver="GPKG")
    return path


def _erode(mask: np.ndarray, n: int) -> np.ndarray:
    from scipy import ndimage

    return ndimage.binary_erosion(mask, iterations=n)


def _blur(a: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return ndimage.gaussian_filter(a, 1.2)
