"""What an evacuation run writes: the summary (``evacuation.json``), the GeoPackage layers
``evacuation_zones`` and ``road_load``, and the quicklook of the arrival curves and the worst
queues (drawn with :mod:`geofire.cartography`, as the export's maps)."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from geofire import layers as L
from geofire.evacuation.demand import Zone
from geofire.evacuation.simulate import SinkSpec
from geofire.evacuation.staging import PlanOutcome
from geofire.grid import atomic_output

__all__ = ["plan_summary", "zone_rows", "shelter_rows", "arrival_curve", "evacuation_layers", "write_layers",
           "plot_evacuation"]


def _r(v: float, d: int = 1) -> float | None:
    return round(float(v), d) if math.isfinite(v) else None


def arrival_curve(plan: PlanOutcome, step_s: float, end_s: float, t0: float) -> list[dict[str, float]]:
    """People safe over time.

    Parameters
    ----------
    plan
        A simulated plan.
    step_s
        Time step, s.
    end_s
        Last time, s.
    t0
        First time, s.

    Returns
    -------
    list of dict
        ``{"t_s", "safe_persons", "caught_persons"}`` per step.
    """
    persons = {t.id: t.persons for t in plan.trips}
    safe = np.array(sorted(plan.result.safe_s.items(), key=lambda kv: kv[1]), dtype=object)
    ts = np.array([v for _, v in plan.result.safe_s.items()], float)
    ps = np.array([persons[k] for k in plan.result.safe_s], float)
    ct = np.array([v[0] for v in plan.result.caught.values()], float)
    cp = np.array([persons[k] for k in plan.result.caught], float)
    del safe
    out = []
    for t in np.arange(t0, end_s + step_s / 2, step_s):
        out.append({"t_s": float(t), "safe_persons": round(float(ps[ts <= t].sum()), 2),
                    "caught_persons": round(float(cp[ct <= t].sum()), 2)})
    return out


def zone_rows(plan: PlanOutcome, zones: Sequence[Zone], not_connected: Mapping[str, int]) -> list[dict[str, Any]]:
    """Per zone: people, vehicles, warning, departure window, clearance, caught.

    Parameters
    ----------
    plan
        A simulated plan.
    zones
        The zones.
    not_connected
        Zone id -> vehicles with no road to any shelter (left out of the simulation).

    Returns
    -------
    list of dict
    """
    rows = []
    st = plan.result.status
    for z in zones:
        trips = [t for t in plan.trips if t.zone == z.id]
        safe_t = [plan.result.safe_s[t.id] for t in trips if st.get(t.id) == "safe"]
        dep = [t.depart_s for t in trips]
        travelling = sum(1 for t in trips if st.get(t.id) == "travelling")
        rows.append({
            "zone_id": z.id, "name": z.name,
            "persons": round(sum(t.persons for t in trips), 2), "vehicles": len(trips),
            "warning_s": _r(plan.warn_s.get(z.id, math.nan)),
            "departure_first_s": _r(min(dep)) if dep else None, "departure_last_s": _r(max(dep)) if dep else None,
            "clearance_s": _r(max(safe_t)) if safe_t and not travelling else None,
            "safe_vehicles": len(safe_t),
            "caught_vehicles": sum(1 for t in trips if st.get(t.id) == "caught"),
            "caught_persons": round(sum(t.persons for t in trips if st.get(t.id) == "caught"), 2),
            "travelling_vehicles": travelling,
            "not_connected_vehicles": int(not_connected.get(z.id, 0)),
        })
    return rows


def shelter_rows(plan: PlanOutcome, sinks: Sequence[SinkSpec], capacity_persons: Mapping[str, float]) \
        -> list[dict[str, Any]]:
    """Per shelter: arrivals, people, capacity, over capacity, when it filled up.

    Parameters
    ----------
    plan
        A simulated plan.
    sinks
        The shelters.
    capacity_persons
        Shelter id -> people it takes (absent: no limit).

    Returns
    -------
    list of dict
    """
    persons = {t.id: t.persons for t in plan.trips}
    rows = []
    for s in sinks:
        got = [v for v, sid in plan.result.shelter.items() if sid == s.id]
        p = sum(persons[v] for v in got)
        cap = capacity_persons.get(s.id)
        last = max((plan.result.safe_s[v] for v in got), default=math.nan)
        rows.append({"shelter_id": s.id, "vehicles": len(got), "persons": round(p, 2),
                     "capacity_persons": cap, "over_capacity_persons": round(max(p - cap, 0.0), 2) if cap else 0.0,
                     "full_at_s": _r(plan.result.shelter_full_s.get(s.id, math.nan)), "last_arrival_s": _r(last)})
    return rows


def plan_summary(plan: PlanOutcome) -> dict[str, Any]:
    """Totals of one plan (people and vehicles safe, caught, travelling; clearance).

    Parameters
    ----------
    plan
        A simulated plan.

    Returns
    -------
    dict
    """
    c = plan.result.counts
    return {"name": plan.name, "vehicles": len(plan.trips), **{f"{k}_vehicles": v for k, v in c.items()},
            **{f"{k}_persons": round(plan.persons(k), 2) for k in ("safe", "caught", "travelling")},
            "clearance_s": _r(plan.clearance_s), "warning_s": {z: _r(t) for z, t in sorted(plan.warn_s.items())},
            "held_vehicles": plan.result.held, "simulation_wall_s": round(plan.result.wall_s, 2)}


def evacuation_layers(plan: PlanOutcome, zones: Sequence[Zone], zone_info: Sequence[Mapping[str, Any]],
                      link_geoms: Mapping[str, Any], ref: datetime, crs: Any) -> dict[str, Any]:
    """The GeoPackage layers of the recommended plan.

    Parameters
    ----------
    plan
        The recommended plan.
    zones
        The zones (polygons).
    zone_info
        :func:`zone_rows` of the plan, in the order of ``zones``.
    link_geoms
        Link id -> LineString (graph CRS).
    ref
        The reference time (UTC).
    crs
        The graph CRS.

    Returns
    -------
    dict
        ``evacuation_zones`` (polygons with the recommended warning time ``warn_at`` and their
        outcome) and ``road_load`` (a line per road and interval, ``t_start`` / ``t_end``:
        time-enabled in QGIS).
    """
    import geopandas as gpd

    def at(s: float | None) -> Any:
        return (ref + timedelta(seconds=float(s))) if s is not None else None

    order = sorted(range(len(zones)), key=lambda i: (plan.warn_s.get(zones[i].id, math.inf), zones[i].id))
    rank = {zones[i].id: k + 1 for k, i in enumerate(order)}
    zrows = []
    for z, info in zip(zones, zone_info, strict=True):
        zrows.append({**{k: v for k, v in info.items()}, "order": rank[z.id], "warn_at": at(info["warning_s"]),
                      "plan": plan.name, "geometry": z.geometry})
    zdf = gpd.GeoDataFrame(zrows, geometry="geometry", crs=crs)
    lrows = [{"road_id": r.link, "t_start": at(r.t0_s), "t_end": at(r.t1_s), "vehicles": round(r.vehicles, 3),
              "speed_kph": round(r.speed_mps * 3.6, 2), "queue": round(r.queue, 3), "entered": r.entered,
              "geometry": link_geoms[r.link]} for r in plan.result.road_load if r.link in link_geoms]
    ldf = gpd.GeoDataFrame(lrows, geometry="geometry", crs=crs) if lrows else gpd.GeoDataFrame(
        {"road_id": [], "t_start": [], "t_end": [], "vehicles": [], "speed_kph": [], "queue": [], "entered": []},
        geometry=gpd.GeoSeries([], crs=crs))
    return {L.EVACUATION_ZONES: zdf, L.ROAD_LOAD: ldf}


def write_layers(path: str | os.PathLike[str], layers: Mapping[str, Any]) -> Path:
    """All layers into one GeoPackage, atomically.

    Parameters
    ----------
    path
        The ``.gpkg`` to write.
    layers
        Layer name -> GeoDataFrame.

    Returns
    -------
    pathlib.Path
    """
    import pyogrio

    with atomic_output(path, suffix=".gpkg") as tmp:
        for name, df in layers.items():
            pyogrio.write_dataframe(df, tmp, layer=name, driver="GPKG")
    return Path(path)


def _arrival_curves(ax: Any, plans: Sequence[PlanOutcome], recommended: str, total_persons: float,
                    reference_time: datetime | None) -> None:
    from geofire import cartography as C

    colours = {"simultaneous": "#d62728", "trigger": "#9467bd", "staged": "#2ca02c", "free_flow": "#7f7f7f"}
    for p in plans:
        t = np.sort(np.array([p.result.safe_s[v.id] for v in p.trips if v.id in p.result.safe_s], float))
        persons = {v.id: v.persons for v in p.trips}
        w = np.array([persons[v] for v in sorted(p.result.safe_s, key=lambda k: p.result.safe_s[k])], float)
        style = "--" if p.name == "free_flow" else "-"
        label = f"{p.name}{' (recommended)' if p.name == recommended else ''}: caught {p.persons('caught'):.0f}"
        ax.step(t / 60.0, np.cumsum(w), where="post", ls=style, color=colours.get(p.name, "k"), label=label)
    ax.axhline(total_persons, color="0.6", lw=0.8)
    since = C.utc(reference_time) if reference_time is not None else "the reference time"
    ax.set_xlabel(f"minutes after {since}")
    ax.set_ylabel("people safe at a shelter")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)


def _queue_map(mx: Any, best: PlanOutcome, link_geoms: Mapping[str, Any], crs: Any) -> None:
    """The worst queues of a plan on the roads, in the road-load classes of the GeoPackage style."""
    from geofire import cartography as C

    geoms = [g for g in link_geoms.values() if g is not None and not g.is_empty]
    if geoms:
        import shapely

        x0, y0, x1, y1 = (float(b) for b in shapely.total_bounds(np.array(geoms, dtype=object)))
    else:
        x0, y0, x1, y1 = 0.0, 0.0, 1000.0, 1000.0
    pad = 0.03 * max(x1 - x0, y1 - y0, 1.0)
    C.map_axes(extent=(x0 - pad, y0 - pad, x1 + pad, y1 + pad), crs=crs, ax=mx,
               title=f"worst queues ({best.name} plan)")
    C.add_lines(mx, [np.asarray(g.coords)[:, :2] for g in geoms], color="#bfbfbf", lw=0.5, zorder=2, label="road")
    handles = [C.line_handle("road", "#bfbfbf", lw=0.5)]
    peak: dict[str, float] = {}
    for r in best.result.road_load:
        peak[r.link] = max(peak.get(r.link, 0.0), r.queue)
    worst = sorted((k for k, q in peak.items() if q > 0.5 and k in link_geoms), key=lambda k: -peak[k])[:200]
    for lo, hi, label, colour, width in C.QUEUE_CLASSES[1:]:
        sel = [k for k in worst if lo <= peak[k] < hi]
        if sel:
            lw = 0.8 + 1.4 * width
            text = f"{label} ({len(sel)} roads)"
            C.add_lines(mx, [np.asarray(link_geoms[k].coords)[:, :2] for k in sel], color=colour, lw=lw,
                        zorder=3 + lo / 100.0, label=text)
            handles.append(C.line_handle(text, colour, lw=lw))
    C.add_scale_bar(mx)
    C.add_north_arrow(mx, crs=crs)
    C.add_legend(mx, handles, outside=True, title="peak mean queue")


def plot_evacuation(path: str | os.PathLike[str], plans: Sequence[PlanOutcome], recommended: str,
                    link_geoms: Mapping[str, Any], *, total_persons: float, title: str = "",
                    synthetic: bool = False, reference_time: datetime | None = None, crs: Any = None) -> Path:
    """PNG: people safe over time per plan (left) and the worst queues of the recommended plan (right).

    The map follows :mod:`geofire.cartography` (ticks in km, scale bar, north arrow, the
    synthetic/real stamp below everything); the queues are in the classes of the ``road_load``
    style of the GeoPackage.

    Parameters
    ----------
    path
        The PNG to write.
    plans
        The plans.
    recommended
        Name of the recommended plan.
    link_geoms
        Link id -> LineString.
    total_persons
        Everyone simulated (the curves' ceiling).
    title
        Figure title (the reference time, UTC, is added when given).
    synthetic
        Say "SYNTHETIC" on the figure.
    reference_time
        The clock origin of the simulation (UTC).
    crs
        The CRS of ``link_geoms`` (turns the north arrow to true north).

    Returns
    -------
    pathlib.Path
    """
    import matplotlib.pyplot as plt

    from geofire import cartography as C

    fig, (ax, mx) = plt.subplots(1, 2, figsize=(14, 6))
    _arrival_curves(ax, plans, recommended, total_persons, reference_time)
    _queue_map(mx, next(p for p in plans if p.name == recommended), link_geoms, crs)
    head = title or "evacuation"
    fig.suptitle(f"{head}, from {C.utc(reference_time)}" if reference_time is not None else head, fontsize=11)
    fig.tight_layout()
    C.label_inputs(fig, synthetic=synthetic)
    return C.save_figure(fig, path, dpi=100)
