"""Step function of the ``routing`` stage: thin wiring to :mod:`geofire.routing`."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Any, get_args

import numpy as np
from pyproj import CRS, Transformer

from geofire import products as P
from geofire.errors import ConfigError, InputDataError
from geofire.export.geojson import write_geojson
from geofire.jsonio import write_json
from geofire.roads.graph_io import read_graph
from geofire.roads.vector import graph_from_vectors
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import EvacuationResult, Place, RoutePlanner, TravelModel
from geofire.routing.fire_arrival import point_arrival_s, read_arrival_minutes
from geofire.routing.output import (
    plot_routes,
    routes_frame,
    routing_layers,
    write_routing_gpkg,
)
from geofire.routing.wording import Clock, clock_for
from geofire.stages.contract import StepContext
from geofire.stages.routing import Config, Mode, PointSpec
from geofire.vectors import read_vectors

__all__ = ["run_routing", "read_points", "read_points_modes"]


def read_points(specs: list[PointSpec], file: Path | None, cfg: Config, crs: Any, what: str, ref: datetime,
                default_depart: float, xy_crs: Any = None) -> tuple[list[Place], list[float]]:
    """Start points or shelters of a ``routing`` section as places in the graph CRS.

    As :func:`read_points_modes` without the travel modes.
    """
    places, departs, _ = read_points_modes(specs, file, cfg, crs, what, ref, default_depart, xy_crs)
    return places, departs


def read_points_modes(specs: list[PointSpec], file: Path | None, cfg: Config, crs: Any, what: str, ref: datetime,
                      default_depart: float, xy_crs: Any = None) -> tuple[list[Place], list[float], list[str]]:
    """Start points or shelters of a ``routing`` section as places in the graph CRS, with modes.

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
    modes : list of str
        Travel mode per place: its own (``mode`` of the spec, the ``mode_field`` attribute of
        the file), else the section's ``mode``.

    Raises
    ------
    geofire.errors.InputDataError
        An unreadable file, duplicate ids, or an unknown travel mode in the file.
    """
    to_map = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    xy_to_map = Transformer.from_crs(xy_crs if xy_crs is not None else crs, crs, always_xy=True)
    places: list[Place] = []
    departs: list[float] = []
    modes: list[str] = []
    for p in specs:
        if p.lon is not None:
            x, y = to_map.transform(p.lon, p.lat)
        else:
            x, y = xy_to_map.transform(float(p.x), float(p.y))  # type: ignore[arg-type]
        places.append(Place(p.id, float(x), float(y), p.name))
        departs.append((p.depart - ref).total_seconds() if p.depart is not None else default_depart)
        modes.append(p.mode or cfg.mode)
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
            modes.append(_file_mode(row.get(cfg.mode_field), cfg.mode, pid, file))
    ids = [p.id for p in places]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputDataError(f"{what} ids are not unique: {', '.join(dup)}")
    return places, departs, modes


def _file_mode(value: Any, default: str, pid: str, file: Path) -> str:
    """A point file's travel mode attribute (missing or empty: ``default``)."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or str(value).strip() == "":
        return default
    mode = str(value).strip().lower()
    if mode not in get_args(Mode):
        raise InputDataError(f"{file.name}: point {pid!r} has travel mode {value!r}; use one of "
                             f"{', '.join(get_args(Mode))}")
    return mode


def _road_graph(ctx: StepContext[Config]) -> Any:
    cfg = ctx.config
    if P.ROAD_GRAPH in ctx.inputs:
        ctx.progress("reading the road graph")
        return read_graph(ctx.inputs[P.ROAD_GRAPH])
    if cfg.road_vectors is not None:
        ctx.progress(f"building the road graph from {cfg.road_vectors.name}")
        return graph_from_vectors(cfg.road_vectors, crs=ctx.aoi.crs)
    raise ConfigError("routing: no road graph: add a road_graph step (roads section) or set routing.road_vectors")


def _shelters_in_fire(ctx: StepContext[Config], shelters: list[Place], arrival: np.ndarray, grid: Any,
                      clock: Clock, first_departure_s: float) -> None:
    """Say which shelters the fire reaches, and when; refuse when every one burns before anyone
    could leave for it. The planner never routes a group into a shelter the fire reaches before
    the group is there (+ the safety margin) unless ``shelters_may_burn`` (fire-rated refuges)."""
    cfg = ctx.config
    burn = point_arrival_s(arrival, grid, np.array([s.x for s in shelters]), np.array([s.y for s in shelters]))
    kept: list[Place] = []
    for sh, t in zip(shelters, burn, strict=True):
        who = f"shelter {sh.name or sh.id} ({sh.id}, at {clock.where(sh.x, sh.y)})"
        if not np.isfinite(t) or cfg.shelters_may_burn:
            kept.append(sh)
        elif t <= first_departure_s + cfg.safety_margin_s:
            ctx.warn(f"{who} is in the forecast fire from {clock.when(float(t))}, before anyone can leave for it "
                     "(+ the safety margin): not used as a destination (a fire-rated refuge: "
                     "routing.shelters_may_burn: true)", kind="shelter")
        else:
            kept.append(sh)
            ctx.warn(f"{who} is reached by the forecast fire at {clock.when(float(t))}: it is a destination only "
                     "for groups that can be there before then (+ the safety margin), and they must move on",
                     kind="shelter")
    if not kept:
        raise InputDataError(
            f"routing: every shelter ({', '.join(s.id for s in shelters)}) is in the forecast fire before anyone can "
            "leave for it, so no group has a safe destination. Add shelters outside the fire, or set "
            "routing.shelters_may_burn: true for fire-rated refuges")


def _starts_in_fire(ctx: StepContext[Config], starts: list[Place], departs: list[float], arrival: np.ndarray,
                    grid: Any, clock: Clock) -> None:
    """Say which groups stand where the fire already is when they leave (within the safety margin)."""
    margin = ctx.config.safety_margin_s
    burn = point_arrival_s(arrival, grid, np.array([s.x for s in starts]), np.array([s.y for s in starts]))
    for st, t, dep in zip(starts, burn, departs, strict=True):
        if np.isfinite(t) and t <= dep + margin:
            ctx.warn(f"{st.name or st.id} ({st.id}, at {clock.where(st.x, st.y)}) is already in the fire: the "
                     f"forecast fire is there from {clock.when(float(t))}, and they leave at {clock.when(dep)} "
                     f"(safety margin {margin / 60:.0f} min)", kind="trapped")


def _arrival(ctx: StepContext[Config], crs: Any) -> tuple[np.ndarray | None, Any]:
    """The arrival raster that closes the roads, or (None, None): a plan without fire."""
    cfg = ctx.config
    name = cfg.arrival_raster
    if cfg.fire != "none" and name in ctx.inputs:
        return read_arrival_minutes(ctx.inputs[name], crs)
    why = ("routing.fire is 'none'" if cfg.fire == "none"
           else "the workflow has no fire forecast (no fire_spread section)")
    ctx.warn(f"routing without fire: {why}; the routes are a static evacuation plan that nothing closes, "
             "with no safety margin against a fire", kind="no_fire")
    return None, None


def _check_snaps(ctx: StepContext[Config], planner: RoutePlanner, places: list[Place], max_m: float) -> None:
    """Check how the points snap onto the road graph (as the routing snaps them).

    Parameters
    ----------
    ctx
        The step context (warnings of kind ``"snap"``).
    planner
        The planner of the points' travel mode (its view, its clock).
    places
        Starts and shelters.
    max_m
        Largest distance (m) from a point to its nearest road.

    Raises
    ------
    geofire.errors.InputDataError
        If a point is more than ``max_m`` metres from every road.
    """
    warn_m = ctx.config.snap_warning_m
    assert planner.clock is not None
    for p in places:
        sn = planner.snap_reachable(p.x, p.y)
        where = planner.clock.where(p.x, p.y)
        who = f"point {p.id!r} ({p.name or 'unnamed'}, at {where})"
        if sn.nearest_m > max_m:
            raise InputDataError(
                f"routing: {who} is {sn.nearest_m:.0f} m from the "
                f"nearest road (max_snap_distance_m = {max_m:.0f}); check its coordinates (lon/lat order?)")
        if sn.distance_m > warn_m:
            ctx.warn(f"{who} is {sn.distance_m:.0f} m from the road "
                     f"it is routed from (snap_warning_m = {warn_m:.0f}); the first or last "
                     f"{sn.distance_m:.0f} m are off the road network", kind="snap")
        if sn.moved:
            ctx.warn(f"{who} is snapped onto a road {sn.distance_m:.0f} m away, not onto the nearest road "
                     f"{sn.nearest_m:.0f} m away: that one is cut off from the road network along the "
                     f"{planner.travel.mode} directions (a small island or a one-way dead end)", kind="snap")
        elif sn.small_component:
            far = (f"the nearest road joined to the main network is {sn.reachable_m:.0f} m away, too far to use"
                   if math.isfinite(sn.reachable_m) else "no road is joined to the main network")
            ctx.warn(f"{who} snaps {sn.distance_m:.0f} m onto a road of a small piece of the road network "
                     f"({sn.component_nodes} node(s) connected along the {planner.travel.mode} directions); "
                     f"{far}: routes from or to it may not exist", kind="snap")


def _finite(v: float, digits: int = 1) -> float | None:
    return round(v, digits) if math.isfinite(v) else None


def _summary(ctx: StepContext[Config], csr: CSRGraph, planner: RoutePlanner,
             results: list[EvacuationResult], modes: list[str]) -> dict[str, Any]:
    cfg = ctx.config
    return {
        "reference_time": ctx.reference_time.isoformat(),
        "mode": cfg.mode, "safety_margin_s": cfg.safety_margin_s,
        "arrival_raster": cfg.arrival_raster if planner.arrival_min is not None else None,
        "graph": {"nodes": csr.n_nodes, "edges": csr.n_slots,
                  "edges_reached_by_fire": int(np.isfinite(planner.closes).sum())},
        "evacuees": [{
            "start_id": r.start.id, "mode": mode, "status": r.status, "message": r.message,
            "latest_safe_departure_s": r.latest_departure_s if math.isfinite(r.latest_departure_s) else None,
            "blocked": r.blocked, "shelter_in_place": r.shelter_in_place,
            "routes": [{"shelter_id": x.shelter_id, "rank": x.rank, "travel_time_s": round(x.travel_time_s, 1),
                        "length_m": round(x.length_m, 1), "min_slack_s": _finite(x.min_slack_s),
                        "min_fire_distance_m": _finite(x.min_fire_distance_m)}
                       for x in r.routes]} for r, mode in zip(results, modes, strict=True)],
    }


def _route_by_mode(ctx: StepContext[Config], G: Any, csr: CSRGraph, starts: list[Place], departs: list[float],
                   modes: list[str], shelters: list[Place], arrival: np.ndarray | None, agrid: Any,
                   clock: Any) -> tuple[RoutePlanner, Any, list[EvacuationResult]]:
    """Route the evacuees grouped by travel mode, one planner (and graph view) per mode.

    Returns the planner of the section's mode (view ``csr``), its latest departures (the
    trigger points) and the results in the order of ``starts``.
    """
    cfg = ctx.config
    groups: dict[str, list[int]] = {cfg.mode: []}
    for i, m in enumerate(modes):
        groups.setdefault(m, []).append(i)
    results: list[Any] = [None] * len(starts)
    main: tuple[RoutePlanner, Any] | None = None
    for mode, idx in groups.items():
        view = csr if mode == cfg.mode else CSRGraph.from_networkx(G, mode=mode)
        travel = TravelModel.for_mode(mode, cfg.speeds_mps if mode == cfg.mode else None,
                                      use_edge_speed=cfg.use_edge_speed)
        ctx.progress(f"{mode}: {view.n_slots} directed edges of the road graph open to it; "
                     "edge closing times from the fire arrival raster")
        planner = RoutePlanner(view, travel, arrival_min=arrival, grid=agrid, safety_margin_s=cfg.safety_margin_s,
                               sample_spacing_m=cfg.sample_spacing_m, shelters_may_burn=cfg.shelters_may_burn)
        planner.clock = clock
        group = [starts[i] for i in idx]
        _check_snaps(ctx, planner, [*group, *shelters], cfg.max_snap_distance_m)
        latest = planner.latest_departures(shelters, group)
        if mode == cfg.mode:
            main = planner, latest
        if group:
            ctx.progress(f"routing {len(group)} evacuee(s) ({mode}) to {len(shelters)} shelter(s)")
            routed = planner.route_many(group, shelters, depart_s=[departs[i] for i in idx], k=cfg.alternatives,
                                        max_overlap=cfg.max_overlap, penalty=cfg.penalty, latest=latest)
            for i, r in zip(idx, routed, strict=True):
                results[i] = r
    assert main is not None
    return main[0], main[1], results


def run_routing(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``routing``: escape routes for every start point ahead of the predicted fire."""
    cfg = ctx.config
    G = _road_graph(ctx)
    csr = CSRGraph.from_networkx(G, mode=cfg.mode)
    ctx.progress(f"road graph: {csr.n_nodes} nodes, {csr.n_slots} directed edges (CSR in {csr.build_seconds:.2f} s)")
    gcrs = CRS.from_user_input(csr.crs)
    arrival, agrid = _arrival(ctx, gcrs)

    ref = ctx.reference_time
    depart0 = (cfg.departure - ref).total_seconds() if cfg.departure is not None else 0.0
    starts, departs, modes = read_points_modes(cfg.starts, cfg.starts_file, cfg, gcrs, "start", ref, depart0,
                                               ctx.aoi.crs)
    shelters, _ = read_points(cfg.shelters, cfg.shelters_file, cfg, gcrs, "shelter", ref, depart0, ctx.aoi.crs)
    if not starts or not shelters:
        raise InputDataError("routing: the start/shelter files gave no points")

    centre = ctx.aoi.geometry.centroid
    clock = clock_for(ref, ctx.aoi.crs, centre.x, centre.y)
    if arrival is not None:
        _shelters_in_fire(ctx, shelters, arrival, agrid, clock, min(departs))
        _starts_in_fire(ctx, starts, departs, arrival, agrid, clock)
    planner, latest, results = _route_by_mode(ctx, G, csr, starts, departs, modes, shelters, arrival, agrid, clock)
    lat, nxt, idx, _ = latest
    for r in results:
        ctx.progress(r.message)
        if r.status != "ok":
            text = r.message.removeprefix(f"{r.start.id}: ")
            who = f"{r.start.name} ({r.start.id})" if r.start.name else r.start.id
            ctx.warn(f"{who}: {text}", kind="trapped")

    out: dict[str, Path] = {}
    out[P.ROUTES_GEOJSON] = write_geojson(routes_frame(results, gcrs, ref), ctx.path("routes.geojson"),
                                          id_field="route_id")
    layers = routing_layers(planner, results, shelters, ref, trigger=(lat, nxt, idx))
    out[P.ROUTING_VECTORS] = write_routing_gpkg(ctx.path("work/routing.gpkg"), layers)
    out[P.ROUTING_SUMMARY] = write_json(ctx.path("work/routing_summary.json"),
                                        _summary(ctx, csr, planner, results, modes))
    if cfg.quicklook:
        out[P.ROUTING_QUICKLOOK] = plot_routes(
            ctx.path("quicklooks/routes.png"), planner, results, shelters, arrival_min=arrival, grid=agrid,
            title=f"{ctx.name}: escape routes ({cfg.mode}, margin {cfg.safety_margin_s:.0f} s) over "
                  f"{cfg.arrival_raster if arrival is not None else 'no fire forecast'}", synthetic=ctx.synthetic)
    return out
