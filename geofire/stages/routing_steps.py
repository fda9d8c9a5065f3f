"""Step function of the ``routing`` stage: thin wiring to :mod:`geofire.routing`."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS, Transformer

from geofire import products as P
from geofire.errors import ConfigError, InputDataError
from geofire.jsonio import write_json
from geofire.roads.graph_io import read_graph
from geofire.roads.vector import graph_from_vectors
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import EvacuationResult, Place, RoutePlanner, TravelModel
from geofire.routing.fire_arrival import read_arrival_minutes
from geofire.routing.output import (
    plot_routes,
    routing_layers,
    write_routes_geojson,
    write_routing_gpkg,
)
from geofire.stages.contract import StepContext
from geofire.stages.routing import Config, PointSpec
from geofire.vectors import read_vectors

__all__ = ["run_routing", "read_points"]


def read_points(specs: list[PointSpec], file: Path | None, cfg: Config, crs: Any, what: str, ref: datetime,
                default_depart: float, xy_crs: Any = None) -> tuple[list[Place], list[float]]:
    """Start points or shelters of a ``routing`` section as places in the graph CRS.

    Parameters
    ----------
    specs
        The points written in the workflow (lon/lat in WGS 84, or x/y in ``xy_crs``).
    file
        A point file with more of them (any CRS; polygons count by a representative point).
    cfg
        The section (its ``id_field`` and ``name_field`` name the file's attributes).
    crs
        The road graph's CRS.
    what
        ``"start"`` or ``"shelter"``, for ids and messages.
    ref
        The workflow's reference time (departures are seconds since it).
    default_depart
        Departure of points without their own ``depart``, seconds since ``ref``.
    xy_crs
        The CRS of x/y points (the processing CRS; default ``crs``).

    Returns
    -------
    places : list of geofire.routing.evacuation.Place
    departs : list of float
        Departure per place, seconds since ``ref``.

    Raises
    ------
    geofire.errors.InputDataError
        An unreadable file or duplicate ids.
    """
    to_map = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    xy_to_map = Transformer.from_crs(xy_crs if xy_crs is not None else crs, crs, always_xy=True)
    places: list[Place] = []
    departs: list[float] = []
    for p in specs:
        if p.lon is not None:
            x, y = to_map.transform(p.lon, p.lat)
        else:
            x, y = xy_to_map.transform(float(p.x), float(p.y))  # type: ignore[arg-type]
        places.append(Place(p.id, float(x), float(y), p.name))
        departs.append((p.depart - ref).total_seconds() if p.depart is not None else default_depart)
    if file is not None:
        df = read_vectors(file, f"{what} file", crs=crs)
        for i, row in df.iterrows():
            g = row.geometry
            if g is None or g.is_empty:
                continue
            if g.geom_type != "Point":
                g = g.representative_point()
            pid = str(row[cfg.id_field]) if cfg.id_field in df.columns else f"{what}-{i}"
            name = str(row[cfg.name_field]) if cfg.name_field in df.columns and row[cfg.name_field] is not None else ""
            places.append(Place(pid, float(g.x), float(g.y), name))
            departs.append(default_depart)
    ids = [p.id for p in places]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputDataError(f"{what} ids are not unique: {', '.join(dup)}")
    return places, departs


def _road_graph(ctx: StepContext[Config]) -> Any:
    cfg = ctx.config
    if P.ROAD_GRAPH in ctx.inputs:
        ctx.progress("reading the road graph")
        return read_graph(ctx.inputs[P.ROAD_GRAPH])
    if cfg.road_vectors is not None:
        ctx.progress(f"building the road graph from {cfg.road_vectors.name}")
        return graph_from_vectors(cfg.road_vectors, crs=ctx.aoi.crs)
    raise ConfigError("routing: no road graph: add a road_graph step (roads section) or set routing.road_vectors")


def _check_snaps(planner: RoutePlanner, places: list[Place], max_m: float) -> None:
    for p in places:
        sn = planner.snap(p.x, p.y)
        if sn.distance_m > max_m:
            raise InputDataError(
                f"routing: point {p.id!r} ({p.name or 'unnamed'}) is {sn.distance_m:.0f} m from the nearest road "
                f"(max_snap_distance_m = {max_m:.0f}); check its coordinates (lon/lat order?)")


def _finite(v: float, digits: int = 1) -> float | None:
    return round(v, digits) if math.isfinite(v) else None


def _summary(ctx: StepContext[Config], csr: CSRGraph, planner: RoutePlanner,
             results: list[EvacuationResult]) -> dict[str, Any]:
    cfg = ctx.config
    return {
        "reference_time": ctx.reference_time.isoformat(),
        "mode": cfg.mode, "safety_margin_s": cfg.safety_margin_s, "arrival_raster": cfg.arrival_raster,
        "graph": {"nodes": csr.n_nodes, "edges": csr.n_slots,
                  "edges_reached_by_fire": int(np.isfinite(planner.closes).sum())},
        "evacuees": [{
            "start_id": r.start.id, "status": r.status, "message": r.message,
            "latest_safe_departure_s": r.latest_departure_s if math.isfinite(r.latest_departure_s) else None,
            "blocked": r.blocked, "shelter_in_place": r.shelter_in_place,
            "routes": [{"shelter_id": x.shelter_id, "rank": x.rank, "travel_time_s": round(x.travel_time_s, 1),
                        "length_m": round(x.length_m, 1), "min_slack_s": _finite(x.min_slack_s),
                        "min_fire_distance_m": _finite(x.min_fire_distance_m)}
                       for x in r.routes]} for r in results],
    }


def run_routing(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``routing``: escape routes for every start point ahead of the predicted fire."""
    cfg = ctx.config
    csr = CSRGraph.from_networkx(_road_graph(ctx))
    ctx.progress(f"road graph: {csr.n_nodes} nodes, {csr.n_slots} directed edges (CSR in {csr.build_seconds:.2f} s)")
    gcrs = CRS.from_user_input(csr.crs)
    arrival, agrid = read_arrival_minutes(ctx.inputs[cfg.arrival_raster], gcrs)

    ref = ctx.reference_time
    depart0 = (cfg.departure - ref).total_seconds() if cfg.departure is not None else 0.0
    starts, departs = read_points(cfg.starts, cfg.starts_file, cfg, gcrs, "start", ref, depart0, ctx.aoi.crs)
    shelters, _ = read_points(cfg.shelters, cfg.shelters_file, cfg, gcrs, "shelter", ref, depart0, ctx.aoi.crs)
    if not starts or not shelters:
        raise InputDataError("routing: the start/shelter files gave no points")

    travel = TravelModel.for_mode(cfg.mode, cfg.speeds_mps, use_edge_speed=cfg.use_edge_speed)
    ctx.progress("edge closing times from the fire arrival raster")
    planner = RoutePlanner(csr, travel, arrival_min=arrival, grid=agrid, safety_margin_s=cfg.safety_margin_s,
                           sample_spacing_m=cfg.sample_spacing_m)
    _check_snaps(planner, [*starts, *shelters], cfg.max_snap_distance_m)
    ctx.progress(f"routing {len(starts)} evacuee(s) to {len(shelters)} shelter(s)")
    latest = planner.latest_departures(shelters, starts)
    results = planner.route_many(starts, shelters, depart_s=departs, k=cfg.alternatives,
                                 max_overlap=cfg.max_overlap, penalty=cfg.penalty, latest=latest)
    lat, nxt, idx, _ = latest
    for r in results:
        ctx.progress(r.message)

    out: dict[str, Path] = {}
    out[P.ROUTES_GEOJSON] = write_routes_geojson(ctx.path("routes.geojson"), results, gcrs, ref)
    layers = routing_layers(planner, results, shelters, ref, trigger=(lat, nxt, idx))
    out[P.ROUTING_VECTORS] = write_routing_gpkg(ctx.path("work/routing.gpkg"), layers)
    out[P.ROUTING_SUMMARY] = write_json(ctx.path("work/routing_summary.json"), _summary(ctx, csr, planner, results))
    if cfg.quicklook:
        out[P.ROUTING_QUICKLOOK] = plot_routes(
            ctx.path("quicklooks/routes.png"), planner, results, shelters, arrival_min=arrival, grid=agrid,
            title=f"{ctx.name}: escape routes ({cfg.mode}, margin {cfg.safety_margin_s:.0f} s) over "
                  f"{cfg.arrival_raster}", synthetic=ctx.synthetic)
    return out
