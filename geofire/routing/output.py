"""Routing outputs: the routes as a frame (``routes.geojson`` is it, written by the RFC 7946
writer :func:`geofire.export.geojson.write_geojson` in the routing step), the
``routes``/``shelters``/``trigger_points`` GeoPackage layers and a PNG quicklook of the routes
over the fire arrival raster."""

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

__all__ = ["route_id", "routes_frame", "routing_layers", "write_routing_gpkg", "plot_routes"]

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


def plot_routes(path: str | os.PathLike[str], planner: RoutePlanner, results: Sequence[EvacuationResult],
                shelters: Sequence[Place], *, arrival_min: np.ndarray | None, grid: GeoGrid | None,
                title: str = "", synthetic: bool = False) -> Path:
    """PNG: fire arrival raster, road network, routes (by rank), starts and shelters."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(12, 8), dpi=110)
    csr = planner.csr
    if arrival_min is not None and grid is not None:
        b = grid.bounds
        im = ax.imshow(np.ma.masked_invalid(arrival_min / 60.0), extent=(b[0], b[2], b[1], b[3]),
                       cmap="inferno_r", alpha=0.75, origin="upper")
        fig.colorbar(im, ax=ax, shrink=0.7, label="fire arrival (hours after reference time)")
    segs = [np.asarray(g.coords) for g in csr.slot_geometries()]
    ax.add_collection(LineCollection(segs, colors="0.45", linewidths=0.5))
    colors = ["#00c000", "#0070ff", "#c000c0", "#00c0c0", "#808000"]
    seen: dict[tuple[int, int], int] = {}
    for res in results:
        for r in res.routes:
            c = np.asarray(r.geometry.coords)
            ax.plot(c[:, 0], c[:, 1], color=colors[(r.rank - 1) % len(colors)], lw=2.6 if r.rank == 1 else 1.4,
                    label=f"{r.start_id}->{r.shelter_id} #{r.rank}: {r.travel_time_s / 60:.0f} min, slack "
                    + ("inf" if not math.isfinite(r.min_slack_s) else f"{r.min_slack_s / 60:.0f} min"))
        ax.plot(res.start.x, res.start.y, "o", ms=8, mfc="#1f77ff", mec="k")
        key = (round(res.start.x), round(res.start.y))
        k = seen.get(key, 0)  # evacuees at the same place: stack their labels
        seen[key] = k + 1
        ax.annotate(res.start.id + ("" if res.routes else " (NO SAFE ROUTE)"), (res.start.x, res.start.y),
                    fontsize=8, xytext=(4, 4 + 10 * k), textcoords="offset points")
    for s in shelters:
        ax.plot(s.x, s.y, "s", ms=9, mfc="yellow", mec="k")
        ax.annotate(s.id, (s.x, s.y), fontsize=8, xytext=(4, -10), textcoords="offset points")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("easting (m)")
    ax.set_ylabel("northing (m)")
    ax.set_title((("SYNTHETIC INPUTS - " if synthetic else "") + (title or "escape routes")), fontsize=10)
    if results and any(r.routes for r in results):
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.3, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    return Path(path)
