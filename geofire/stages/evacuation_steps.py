"""Step function of the ``evacuation`` stage: thin wiring to :mod:`geofire.evacuation`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS, Transformer

from geofire import products as P
from geofire.aoi import to_crs
from geofire.errors import ConfigError, InputDataError
from geofire.evacuation.demand import (
    Source,
    Zone,
    assign_zones,
    sources_from_buildings,
    sources_from_points,
    sources_from_population_raster,
    vehicle_occupancy,
    whole_vehicles,
)
from geofire.evacuation.network import RoadNetwork, build_network, nearest_links
from geofire.evacuation.output import (
    arrival_curve,
    evacuation_layers,
    plan_summary,
    plot_evacuation,
    shelter_rows,
    write_layers,
    zone_rows,
)
from geofire.evacuation.simulate import SimResult, SinkSpec, TrafficParams, Trip, simulate
from geofire.evacuation.staging import Vehicle, free_flow_times, run_plans
from geofire.jsonio import write_json
from geofire.roads.graph_io import read_graph
from geofire.roads.vector import graph_from_vectors
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import TravelModel
from geofire.routing.fire_arrival import read_arrival_minutes
from geofire.stages.contract import StepContext
from geofire.stages.evacuation import Config
from geofire.vectors import read_vectors

__all__ = ["run_evacuation"]

_ATTRS = ("condition", "speed_mps", "name", "highway", "lanes", "oneway")


def _graph(ctx: StepContext[Config]) -> Any:
    if P.ROAD_GRAPH in ctx.inputs:
        return read_graph(ctx.inputs[P.ROAD_GRAPH])
    if ctx.config.road_vectors is not None:
        return graph_from_vectors(ctx.config.road_vectors, crs=ctx.aoi.crs)
    raise ConfigError("evacuation: no road graph: add a road_graph step (roads section) or set "
                      "evacuation.road_vectors")


def _number(v: Any, default: float) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return default
    return f if math.isfinite(f) and f >= 0 else default


def _sources(ctx: StepContext[Config], crs: Any) -> list[Source]:
    cfg = ctx.config
    out: list[Source] = []
    for file, what in ((cfg.evacuees_file, "evacuee"), (cfg.buildings_file, "building")):
        if file is None:
            continue
        df = read_vectors(file, f"{what} file", crs=crs)
        df = df[df.geometry.notna() & ~df.geometry.is_empty]
        pts = [g if g.geom_type == "Point" else g.representative_point() for g in df.geometry]
        ids = [f"{what}-{row[cfg.id_field]}" if cfg.id_field in df.columns else f"{what}-{i}"
               for i, (_, row) in enumerate(df.iterrows())]
        x, y = [p.x for p in pts], [p.y for p in pts]
        if what == "evacuee":
            persons = [_number(row.get(cfg.count_field), cfg.persons_per_household) for _, row in df.iterrows()]
            out += sources_from_points(ids, x, y, persons, persons_per_vehicle=cfg.persons_per_vehicle)
        else:
            hh = [_number(row.get(cfg.households_field), 1.0) for _, row in df.iterrows()]
            out += sources_from_buildings(ids, x, y, hh, vehicles_per_household=cfg.vehicles_per_household,
                                          persons_per_household=cfg.persons_per_household)
    if cfg.population_raster is not None:
        pop = sources_from_population_raster(cfg.population_raster, crs=crs, band=cfg.population_band,
                                             aoi_geometry=to_crs(ctx.aoi.geometry, ctx.aoi.crs, crs),
                                             persons_per_vehicle=cfg.persons_per_vehicle)
        ctx.progress(f"population raster: {len(pop.sources)} cells with people in the AOI, {pop.persons:.0f} people")
        if pop.negative_cells:
            ctx.warn(f"{cfg.population_raster}: {pop.negative_cells} cell(s) of the population raster in the AOI "
                     "hold a negative count (nodata not declared?); they are left out", kind="input")
        out += pop.sources
    if not out:
        raise InputDataError("evacuation: the evacuee / building files hold no points")
    return out


def _zones(cfg: Config, crs: Any) -> list[Zone] | None:
    if cfg.zones_file is None:
        return None
    df = read_vectors(cfg.zones_file, "zone file", crs=crs)
    return [Zone(str(row[cfg.id_field]) if cfg.id_field in df.columns else f"zone-{i}", row.geometry,
                 str(row.get("name", "") or "")) for i, (_, row) in enumerate(df.iterrows())]


def _sinks(ctx: StepContext[Config], net: RoadNetwork, crs: Any) -> tuple[list[SinkSpec], dict[str, float]]:
    cfg = ctx.config
    to_map = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    xy_map = Transformer.from_crs(ctx.aoi.crs, crs, always_xy=True)
    pts: list[tuple[str, float, float, float | None]] = []
    for p in cfg.shelters:
        x, y = to_map.transform(p.lon, p.lat) if p.lon is not None else xy_map.transform(p.x, p.y)
        pts.append((p.id, float(x), float(y), cfg.shelter_capacity.get(p.id)))
    if cfg.shelters_file is not None:
        df = read_vectors(cfg.shelters_file, "shelter file", crs=crs)
        for i, (_, row) in enumerate(df.iterrows()):
            g = row.geometry if row.geometry.geom_type == "Point" else row.geometry.representative_point()
            sid = str(row[cfg.id_field]) if cfg.id_field in df.columns else f"shelter-{i}"
            fc = cfg.shelter_capacity.get(sid, _number(row.get(cfg.capacity_field), math.nan))
            pts.append((sid, g.x, g.y, fc if math.isfinite(fc) else None))
    ids = list(net.sim.nodes)
    xy = np.array([net.sim.nodes[n] for n in ids])
    sinks, caps = [], {}
    for sid, x, y, cap in pts:
        k = int(np.argmin(np.hypot(xy[:, 0] - x, xy[:, 1] - y)))
        veh = None if cap is None else max(1, int(math.floor(cap / cfg.persons_per_vehicle)))
        sinks.append(SinkSpec(sid, ids[k], veh))
        if cap is not None:
            caps[sid] = float(cap)
    return sinks, caps


def _trigger(cfg: Config, zones: list[Zone], arrival: np.ndarray | None, grid: Any) -> dict[str, float] | None:
    """Zone -> when the forecast fire first comes within the trigger buffer (inf: never)."""
    buf = cfg.departure.trigger_buffer_m
    if buf is None or arrival is None:
        return None
    import shapely

    X, Y = grid.cell_centres()
    out = {}
    fin = np.isfinite(arrival)
    for z in zones:
        area = z.geometry.buffer(buf)
        inside = shapely.contains_xy(area, X, Y) & fin
        out[z.id] = float(arrival[inside].min() * 60.0) if inside.any() else math.inf
    return out


def _vehicles(ctx: StepContext[Config], net: RoadNetwork, sources: list[Source], to_shelter: dict[str, float]) \
        -> tuple[list[Vehicle], dict[str, int]]:
    cfg = ctx.config
    slots, dist = nearest_links(net, [s.x for s in sources], [s.y for s in sources])
    n_veh = whole_vehicles(sources)
    occupancy = vehicle_occupancy(sources, n_veh)
    far = [(s, d) for s, d, n in zip(sources, dist, n_veh, strict=True) if d > cfg.snap_warning_m and n > 0]
    if far:
        ctx.warn(f"{len(far)} evacuee place(s) are more than {cfg.snap_warning_m:.0f} m from the nearest road "
                 f"(farthest: {far[0][0].id}, {max(d for _, d in far):.0f} m); they are put on that road",
                 kind="snap")
    vehicles: list[Vehicle] = []
    stranded: dict[str, int] = {}
    for s, slot, n, per in zip(sources, slots, n_veh, occupancy, strict=True):
        if n == 0:  # no people, or a raster cell whose people ride in its zone's other vehicles
            continue
        link = net.link_id(int(slot))
        if not math.isfinite(to_shelter.get(link, math.inf)):
            stranded[s.zone] = stranded.get(s.zone, 0) + int(n)
            continue
        vehicles += [Vehicle(f"{s.id}#{k}", s.zone, link, float(per)) for k in range(int(n))]
    for z, n in sorted(stranded.items()):
        ctx.warn(f"zone {z}: {n} vehicle(s) start on roads with no way to any shelter (zone not connected); "
                 "they are left out of the simulation", kind="not_connected")
    if not vehicles:
        raise InputDataError("evacuation: no evacuee can reach a shelter on the road network")
    return vehicles, stranded


def _warn_outcome(ctx: StepContext[Config], plan: Any, shelters: list[dict[str, Any]]) -> None:
    caught = plan.persons("caught")
    if caught > 0:
        ctx.warn(f"evacuation ({plan.name} plan, the best simulated): {caught:.0f} people in "
                 f"{plan.result.counts['caught']} vehicle(s) are caught by the fire on the road or before leaving",
                 kind="trapped")
    left = plan.result.counts["travelling"]
    if left:
        ctx.warn(f"evacuation ({plan.name} plan): {left} vehicle(s) are still on the road or waiting to leave at "
                 "the end of the simulated window (traffic.horizon_h)", kind="trapped")
    if plan.result.held:
        ctx.warn(f"evacuation ({plan.name} plan): {plan.result.held} vehicle(s) were due to leave when the fire had "
                 "already closed every road from their home to a shelter; they stay there (caught when the fire "
                 "reaches their road)", kind="trapped")
    for s in shelters:
        if s["over_capacity_persons"] > 0:
            ctx.warn(f"shelter {s['shelter_id']} is over capacity: {s['persons']:.0f} people for "
                     f"{s['capacity_persons']:.0f}", kind="shelter")


def run_evacuation(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``evacuation``: the community leaves with traffic; plans compared against the fire."""
    cfg = ctx.config
    G = _graph(ctx)
    csr = CSRGraph.from_networkx(G, mode="drive", attrs=_ATTRS)
    gcrs = CRS.from_user_input(csr.crs)
    arrival = grid = None
    if cfg.fire != "none" and cfg.arrival_raster in ctx.inputs:
        arrival, grid = read_arrival_minutes(ctx.inputs[cfg.arrival_raster], gcrs)
    else:
        ctx.warn("evacuation without fire: no forecast closes the roads (no fire_spread section or "
                 "evacuation.fire: none); nobody can be caught", kind="no_fire")
    net = build_network(csr, TravelModel.for_mode("drive", cfg.speeds_mps or None), arrival_min=arrival, grid=grid,
                        safety_margin_s=cfg.safety_margin_s)
    ctx.progress(f"simulator network: {len(net.sim.nodes)} nodes, {len(net.sim.links)} directed roads")
    sources, zones = assign_zones(_sources(ctx, gcrs), _zones(cfg, gcrs), zone_size_m=cfg.zone_size_m)
    sinks, caps = _sinks(ctx, net, gcrs)
    to_shelter = free_flow_times(net.sim, sinks)
    vehicles, stranded = _vehicles(ctx, net, sources, to_shelter)
    ref = ctx.reference_time
    t0 = (cfg.departure.warning_time - ref).total_seconds() if cfg.departure.warning_time is not None else 0.0
    tr = cfg.traffic
    params = TrafficParams(headway_s=tr.headway_s, reroute_period_s=tr.reroute_period_s, end_s=t0 + tr.horizon_h * 3600,
                           load_interval_s=tr.load_interval_min * 60, seed=tr.seed, step_s=tr.step_s)

    def sim(trips: list[Trip]) -> SimResult:
        return simulate(net.sim, trips, sinks, params)

    close = {ln.id: ln.close_s for ln in net.sim.links}
    trigger = _trigger(cfg, zones, arrival, grid)
    if trigger is not None:
        trigger = {z: (t0 + params.end_s if not math.isfinite(t) else max(t, t0)) for z, t in trigger.items()}
    plans, best_name, failed = run_plans(vehicles, sim, t0=t0, curve=cfg.departure.curve,
                                         mean_delay_s=cfg.departure.mean_delay_min * 60, close_s=close,
                                         to_shelter_s=to_shelter, trigger_s=trigger, progress=ctx.progress)
    for name, why in failed.items():
        ctx.warn(f"evacuation: the {name} plan could not be simulated and is left out ({why})",
                 kind="simulation_failed")
    best = next(p for p in plans if p.name == best_name)
    used_zones = [z for z in zones if any(v.zone == z.id for v in vehicles)]
    zinfo = zone_rows(best, used_zones, stranded)
    shelters = shelter_rows(best, sinks, caps)
    _warn_outcome(ctx, best, shelters)
    geoms = {ln.id: net.csr.geometry[int(s)] for ln, s in zip(net.sim.links, net.slots, strict=True)} \
        if net.csr.geometry is not None else {}
    step = params.load_interval_s
    totals = {"persons": round(sum(v.persons for v in vehicles), 2), "vehicles": len(vehicles),
              "zones": len(used_zones), "not_connected_vehicles": int(sum(stranded.values()))}
    summary = {
        "reference_time": ref.isoformat(), "synthetic": ctx.synthetic, "simulator": "Eclipse SUMO 1.28.0 (libsumo)",
        "recommended_plan": best_name, "safety_margin_s": cfg.safety_margin_s,
        "arrival_raster": cfg.arrival_raster if arrival is not None else None,
        "network": {"nodes": len(net.sim.nodes), "roads": len(net.sim.links),
                    "roads_reached_by_fire": int(sum(math.isfinite(ln.burn_s) for ln in net.sim.links))},
        "departure": cfg.departure.model_dump(mode="json"), "traffic": cfg.traffic.model_dump(mode="json"),
        "totals": totals,
        "zones": zinfo, "shelters": shelters,
        "plans": [{**plan_summary(p), "arrivals": arrival_curve(p, step, params.end_s, t0)} for p in plans],
        "failed_plans": [{"name": n, "error": why} for n, why in failed.items()],
    }
    out: dict[str, Path] = {P.EVACUATION_SUMMARY: write_json(ctx.path("evacuation.json"), summary)}
    layers = evacuation_layers(best, used_zones, zinfo, geoms, ref, gcrs)
    out[P.EVACUATION_VECTORS] = write_layers(ctx.path("work/evacuation.gpkg"), layers)
    if cfg.quicklook:
        out[P.EVACUATION_QUICKLOOK] = plot_evacuation(
            ctx.path("quicklooks/evacuation.png"), plans, best_name, geoms,
            total_persons=totals["persons"],
            title=f"{ctx.name}: {len(vehicles)} vehicles, {totals['persons']:.0f} people; "
                  f"recommended: {best_name}", synthetic=ctx.synthetic, reference_time=ref, crs=gcrs)
    return out
