"""Routing outputs: the routes as a frame (``routes.geojson`` is it, written by the RFC 7946
writer :func:`geofire.export.geojson.write_geojson` in the routing step), the
``routes``/``shelters``/``trigger_points`` GeoPackage layers and a PNG quicklook of the routes
over the fire arrival raster (drawn with :mod:`geofire.cartography`, as the export's maps)."""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from geofire import layers as L
from geofire.grid import GeoGrid, atomic_output
from geofire.routing.evacuation import EvacuationResult, Place, RoutePlanner

__all__ = ["route_id", "routes_frame", "routing_layers", "write_routing_gpkg", "plot_routes", "MAX_NAMED_STARTS"]

log = logging.getLogger(__name__)


def _iso(ref: datetime, seconds: float) -> str | None:
    if not math.isfinite(seconds):
        return None
    return (ref + timedelta(seconds=float(seconds))).strftime("%Y-%m-%dT%H:%M:%SZ")


def _num(v: float, nd: int = 1) -> float | None:
    return round(float(v), nd) if math.isfinite(v) else None


#: Properties of every route (GeoJSON feature / GeoPackage row), in this order.
ROUTE_FIELDS = ("start_id", "shelter_id", "rank", "mode", "depart", "eta", "travel_time_s", "length_m",
                "min_slack_s", "min_fire_distance_m")


def _route_props(r: Any, ref: datetime) -> dict[str, Any]:
    return {
        "start_id": r.start_id,
        "shelter_id": r.shelter_id,
        "rank": r.rank,
        "mode": r.mode,
        "depart": _iso(ref, r.depart_s),
        "eta": _iso(ref, r.eta_s),
        "travel_time_s": _num(r.travel_time_s),
        "length_m": _num(r.length_m),
        "min_slack_s": _num(r.min_slack_s),  # null: the fire never reaches the route
        "min_fire_distance_m": _num(r.min_fire_distance_m),
    }


def route_id(r: Any) -> str:
    """The stable identifier of a route: ``<start id>/<mode>/<rank>`` (the same start, mode and
    rank name the same feature in every run and file)."""
    return f"{r.start_id}/{r.mode}/{r.rank}"


def routes_frame(results: Sequence[EvacuationResult], crs: Any, reference_time: datetime) -> Any:
    """One row per route in the graph CRS: ``route_id``, :data:`ROUTE_FIELDS` and
    ``vertex_times_s`` (for each vertex, seconds since ``reference_time``, the clock of the fire
    arrival raster). An empty frame keeps the full schema.

    Parameters
    ----------
    results : sequence of EvacuationResult
        The planner's results.
    crs : Any
        The graph CRS (of the route geometries).
    reference_time : datetime
        The workflow's reference time (UTC).

    Returns
    -------
    geopandas.GeoDataFrame
        The routes; ``routes.geojson`` is this frame written by the RFC 7946 writer.
    """
    import geopandas as gpd

    rows = []
    geoms = []
    for res in results:
        for r in res.routes:
            rows.append({"route_id": route_id(r), **_route_props(r, reference_time),
                         "vertex_times_s": [round(t, 2) for t in r.vertex_times_s]})
            geoms.append(r.geometry)
    if rows:
        return gpd.GeoDataFrame(rows, geometry=geoms, crs=crs)
    return gpd.GeoDataFrame({k: [] for k in ("route_id", *ROUTE_FIELDS, "vertex_times_s")}, geometry=[], crs=crs)


def routing_layers(planner: RoutePlanner, results: Sequence[EvacuationResult], shelters: Sequence[Place],
                   reference_time: datetime, *,
                   trigger: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """GeoDataFrames ``routes``, ``shelters``, ``trigger_points`` (and ``evacuees``) in the graph CRS."""
    import geopandas as gpd
    import shapely

    crs = planner.csr.crs
    # an empty layer keeps the full schema, so QGIS styles and joins see the same fields
    routes = routes_frame(results, crs, reference_time)
    routes["vertex_times_s"] = [json.dumps(v) for v in routes["vertex_times_s"]]

    best: dict[str, list[str]] = {s.id: [] for s in shelters}
    for res in results:
        if res.routes:
            best.setdefault(res.routes[0].shelter_id, []).append(res.start.id)
    sh_rows = []
    for s in shelters:
        blocked = [f"{res.start.id}: {res.blocked[s.id]}" for res in results if s.id in res.blocked]
        sh_rows.append({"shelter_id": s.id, "name": s.name, "best_for": ", ".join(best.get(s.id, [])),
                        "blocked": " | ".join(blocked)})
    shelters_df = gpd.GeoDataFrame(sh_rows, geometry=[shapely.Point(s.x, s.y) for s in shelters], crs=crs)

    ev_rows = []
    for res in results:
        sip = res.shelter_in_place or {}
        ev_rows.append({
            "start_id": res.start.id, "name": res.start.name, "status": res.status,
            "depart": _iso(reference_time, res.depart_s),
            "latest_safe_departure": _iso(reference_time, res.latest_departure_s),
            "latest_safe_departure_s": _num(res.latest_departure_s),
            "n_routes": len(res.routes), "snap_distance_m": round(res.snap.distance_m, 1),
            "shelter_in_place_node": str(sip.get("node", "")) if sip else "",
            "message": res.message,
            **({"advice": planner.clock.leave_by(res.latest_departure_s)} if planner.clock is not None else {}),
        })
    evac = gpd.GeoDataFrame(ev_rows, geometry=[shapely.Point(r.start.x, r.start.y) for r in results], crs=crs)

    layers = {"routes": routes, L.SHELTERS: shelters_df, L.EVACUEES: evac}
    if trigger is not None:
        lat, _, shelter_idx = trigger
        n = planner.csr.n_nodes
        lat = lat[:n]
        # -inf: no safe departure; say whether the fire or the road network is the reason
        connected = planner.connected_to(shelters)
        status = np.where(np.isposinf(lat), "not threatened",
                          np.where(~np.isneginf(lat), "leave before",
                                   np.where(connected, "cut off by fire", "not connected to a shelter")))
        tp = gpd.GeoDataFrame({
            "node": [str(v) for v in planner.csr.node_ids],
            "status": status,
            "latest_departure_s": [_num(v) for v in lat],
            "latest_departure": [_iso(reference_time, v) for v in lat],
            "shelter_id": [shelters[i].id if i >= 0 else "" for i in shelter_idx[:n]],
            "fire_arrival_s": [_num(v) for v in planner.node_fire_s],
        }, geometry=shapely.points(planner.csr.x, planner.csr.y), crs=crs)
        if planner.clock is not None:  # the latest departure in words, with date and local time
            words = {"cut off by fire": "cut off by fire: no safe departure at any time",
                     "not connected to a shelter": "no road leads from here to a shelter"}
            tp["advice"] = [words.get(st, planner.clock.leave_by(v)) for st, v in zip(status, lat, strict=True)]
        layers[L.TRIGGER_POINTS] = tp
    return layers


def write_routing_gpkg(path: str | os.PathLike[str], layers: dict[str, Any]) -> Path:
    """All layers into one GeoPackage, atomically (one writer)."""
    import pyogrio

    with atomic_output(path, suffix=".gpkg") as tmp:
        for name, df in layers.items():
            pyogrio.write_dataframe(df, tmp, layer=name, driver="GPKG")
    return Path(path)


#: Starts and shelters are named on ``routes.png`` only up to this many starts (beyond it the
#: names would hide the map; the legend counts the people instead).
MAX_NAMED_STARTS = 12


def _route_extent(planner: RoutePlanner, results: Sequence[EvacuationResult], shelters: Sequence[Place],
                  grid: GeoGrid | None) -> tuple[float, float, float, float]:
    csr = planner.csr
    xs = [float(np.min(csr.x)), float(np.max(csr.x))] if csr.n_nodes else []
    ys = [float(np.min(csr.y)), float(np.max(csr.y))] if csr.n_nodes else []
    xs += [r.start.x for r in results] + [s.x for s in shelters]
    ys += [r.start.y for r in results] + [s.y for s in shelters]
    if grid is not None:
        b = grid.bounds
        xs += [b[0], b[2]]
        ys += [b[1], b[3]]
    if not xs:
        return (0.0, 0.0, 1000.0, 1000.0)
    return (min(xs), min(ys), max(xs), max(ys))


def _name_places(ax: Any, results: Sequence[EvacuationResult], shelters: Sequence[Place]) -> None:
    """Names of the starts (with their best ETA, or NO SAFE ROUTE) and shelters, when few."""
    if len(results) > MAX_NAMED_STARTS:
        return
    seen: dict[tuple[int, int], int] = {}
    box = {"boxstyle": "round,pad=0.2", "facecolor": "white", "alpha": 0.85, "edgecolor": "none"}
    for res in results:
        key = (round(res.start.x), round(res.start.y))
        k = seen.get(key, 0)  # evacuees at the same place: stack their labels
        seen[key] = k + 1
        what = f"{res.routes[0].travel_time_s / 60:.0f} min" if res.routes else "NO SAFE ROUTE"
        ax.annotate(f"{res.start.name or res.start.id}: {what}", (res.start.x, res.start.y), fontsize=7,
                    xytext=(6, 4 + 11 * k), textcoords="offset points", zorder=12, annotation_clip=True,
                    color="#b00000" if not res.routes else "black", bbox=box)
    for s in shelters:
        ax.annotate(s.name or s.id, (s.x, s.y), fontsize=7, xytext=(6, -12), textcoords="offset points", zorder=12,
                    annotation_clip=True, bbox=box)


def plot_routes(path: str | os.PathLike[str], planner: RoutePlanner, results: Sequence[EvacuationResult],
                shelters: Sequence[Place], *, arrival_min: np.ndarray | None, grid: GeoGrid | None,
                title: str = "", synthetic: bool = False, reference_time: datetime | None = None,
                dpi: int = 110) -> Path:
    """PNG: the routes over the fire arrival, in the cartography of the export's maps.

    The fire by arrival time on the fire ramp (colour bar), the road network, the best route of
    every start (blue) and its alternatives (light blue, dashed), the people (ringed in red
    without a safe route) and the shelters (yellow); the legend counts the people per status,
    so the figure keeps its size whatever their number.

    Parameters
    ----------
    path : path-like
        The PNG.
    planner : RoutePlanner
        The planner (its road graph is drawn; its clock gives the reference time).
    results : sequence of EvacuationResult
        One per start.
    shelters : sequence of Place
        The shelters.
    arrival_min : ndarray or None
        Fire arrival, minutes since the reference time, on ``grid``.
    grid : GeoGrid or None
        The arrival raster's grid.
    title : str, optional
        The title (the departure time, UTC, is added).
    synthetic : bool, optional
        Synthetic inputs (stamp).
    reference_time : datetime, optional
        The clock origin (default: the planner's clock).
    dpi : int, optional
        Resolution.

    Returns
    -------
    pathlib.Path
    """
    from geofire import cartography as C

    col = C.COLOURS
    ref = reference_time or (planner.clock.reference_time if planner.clock is not None else None)
    dep = min((r.depart_s for r in results if math.isfinite(r.depart_s)), default=0.0)
    head = title or "escape routes"
    full = f"{head}, departing {C.utc(ref + timedelta(seconds=dep))}" if ref is not None else head
    fig, ax = C.map_axes(extent=_route_extent(planner, results, shelters, grid), crs=planner.csr.crs, title=full,
                         facecolor="black", figsize=(9.0, 7.0))
    fire = None
    if arrival_min is not None and grid is not None and np.isfinite(arrival_min).any():
        a = np.asarray(arrival_min, dtype="float32")
        fire = C.draw_fire(ax, a, grid.bounds, norm=C.fire_norm(float(np.nanmin(a)), float(np.nanmax(a))), zorder=2)
    C.add_lines(ax, [np.asarray(g.coords)[:, :2] for g in planner.csr.slot_geometries()], color=col["road_other"],
                lw=0.8, zorder=4, label="road")
    handles = [C.line_handle("road", col["road_other"], lw=0.8)]
    alt = [np.asarray(rt.geometry.coords)[:, :2] for r in results for rt in r.routes[1:]]
    best = [np.asarray(r.routes[0].geometry.coords)[:, :2] for r in results if r.routes]
    if best:
        C.add_lines(ax, best, color="white", lw=3.8, alpha=0.8, zorder=7.9)
        C.add_lines(ax, best, color=col["route"], lw=2.4, zorder=8, label="best route")
        handles.append(C.line_handle("best route", col["route"], lw=2.4))
    if alt:
        C.add_lines(ax, alt, color=col["route_static"], lw=1.4, ls="--", zorder=7.5, label="alternative route")
        handles.append(C.line_handle("alternative route", col["route_static"], lw=1.4, ls="--"))
    refuge = [str((r.shelter_in_place or {}).get("node", "")) for r in results]
    handles += C.draw_evacuees(ax, [r.start.x for r in results], [r.start.y for r in results],
                               C.evacuee_classes([r.status for r in results], refuge))
    handles += C.draw_shelters(ax, [s.x for s in shelters], [s.y for s in shelters])
    _name_places(ax, results, shelters)
    C.add_scale_bar(ax)
    C.add_north_arrow(ax, crs=planner.csr.crs)
    C.add_legend(ax, handles, outside=True)
    if fire is not None:
        C.add_fire_colorbar(ax, fire, reference_time=ref)
    C.label_inputs(fig, synthetic=synthetic)
    return C.save_figure(fig, path, dpi=dpi)
