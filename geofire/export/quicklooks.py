"""PNG quicklooks of the paper's figures, and an animated GIF of fire and route over time.

Liu & Szirányi (2023): Fig. 6 shows four Sentinel-2 views of the fire side by side (true colour
B04/B03/B02; active-fire detection; wildfire visualisation; fire boundary from B11/B12,
after the Sentinel Hub custom scripts the paper cites [18]); Figs. 1 and 7 the road condition map
(green good, white poor roads on black); Figs. 8-10 the route planned without and with the
dynamic fire (red area = fire over time, red line = route, blue circle = start, yellow circle =
destination). :func:`draw_all` draws whichever of these the run folder has the data for:

* ``quicklooks/map_s2_views.png`` (needs ``work/s2_stack.tif`` with B02, B03, B04, B11, B12; the
  views are :mod:`geofire.fire.views`', drawn as maps);
* ``quicklooks/map_road_condition.png`` (``road_edges``);
* ``quicklooks/map_fire_spread.png`` (``rasters/fire_arrival.tif`` or ``fire_isochrones``);
* ``quicklooks/map_routes.png`` (``routes``; two panels when it has ``fire_aware`` true and false);
* ``quicklooks/map_overview.png`` (everything: the thumbnail of the STAC item);
* ``quicklooks/map_fire_routes.gif`` (fire front and travellers moving along their routes).

(The ``map_`` prefix keeps them apart from the stages' own quicklooks.)

Every figure has a title, scale bar, north arrow, legend and the synthetic/real label.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from geofire import layers as L
from geofire.export import figures as F

__all__ = ["draw_all", "s2_views", "road_condition", "fire_spread", "routes_figure", "overview", "fire_route_gif",
           "FireTimes"]

log = logging.getLogger(__name__)
C = F.COLOURS


class FireTimes:
    """Fire arrival in minutes since the reference time, from the raster or the isochrones."""

    def __init__(self, arrival_path: Path | None, isochrones: Any) -> None:
        self.arr = None
        self.bounds = None
        self.iso = isochrones if isochrones is not None and len(isochrones) else None
        if arrival_path is not None and arrival_path.exists():
            from geofire.grid import open_raster

            with open_raster(arrival_path) as ds:
                self.arr = ds.read(1, masked=True).filled(np.nan).astype("float32")
                b = ds.bounds
                self.bounds = (b.left, b.bottom, b.right, b.top)

    @property
    def available(self) -> bool:
        return self.arr is not None or self.iso is not None

    def horizon(self) -> float:
        if self.arr is not None and np.isfinite(self.arr).any():
            return float(np.nanmax(self.arr))
        if self.iso is not None and "minutes" in self.iso:
            return float(self.iso["minutes"].max())
        return 180.0

    def draw(self, ax: Any, t: float, *, color: str = C["fire"], alpha: float = 0.65, zorder: int = 3) -> None:
        """Red area: where the fire has arrived by ``t`` minutes."""
        if self.arr is not None and self.bounds is not None:
            burnt = np.isfinite(self.arr) & (self.arr <= t)
            rgba = np.zeros((*burnt.shape, 4), dtype="float32")
            rgba[burnt] = matplotlib_rgba(color, alpha)
            ax.imshow(rgba, extent=F.imshow_extent(self.bounds), interpolation="nearest", zorder=zorder)
        elif self.iso is not None and "minutes" in self.iso:
            sel = self.iso[self.iso["minutes"] <= t + 1e-9]
            if len(sel):
                sel.plot(ax=ax, color=color, alpha=alpha, edgecolor="none", zorder=zorder)


def matplotlib_rgba(color: str, alpha: float) -> tuple[float, float, float, float]:
    from matplotlib.colors import to_rgba

    r, g, b, _ = to_rgba(color)
    return (r, g, b, alpha)


#: Rasters drawn in a figure are read decimated to at most this many pixels on their longer
#: side: a figure is 1000-2000 px wide, and a full 10980^2 Sentinel-2 tile read at full
#: resolution would take GBs.
DISPLAY_MAX_PX = 2048


def _display_factor(ds: Any) -> int:
    return max(1, math.ceil(max(ds.width, ds.height) / DISPLAY_MAX_PX))


def _read_display(ds: Any, indexes: list[int], *, resampling: str = "average") -> np.ndarray:
    """Bands ``indexes`` of an open raster as float32 (NaN = nodata), decimated for display."""
    from rasterio.enums import Resampling

    f = _display_factor(ds)
    shape = (len(indexes), math.ceil(ds.height / f), math.ceil(ds.width / f))
    a = ds.read(indexes, out_shape=shape, resampling=Resampling[resampling], masked=True)
    return a.astype("float32").filled(np.nan)


def _read_display_mask(ds: Any, value: int = 1) -> np.ndarray:
    """Pixels of band 1 equal to ``value``, decimated for display with a block maximum (any
    such pixel in a block marks it, so a single fire pixel stays visible)."""
    f = _display_factor(ds)
    m = ds.read(1) == value
    if f == 1:
        return m
    H, W = math.ceil(ds.height / f) * f, math.ceil(ds.width / f) * f
    pad = np.zeros((H, W), dtype=bool)
    pad[:ds.height, :ds.width] = m
    return np.asarray(pad.reshape(H // f, f, W // f, f).any(axis=(1, 3)))


def _stretch(a: np.ndarray, hi: float = 0.3, gamma: float = 1.0 / 1.4) -> np.ndarray:
    return np.clip(np.nan_to_num(a / hi, nan=0.0), 0.0, 1.0) ** gamma


def _segments(geoms: Any) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for g in geoms:
        if g is None or g.is_empty:
            continue
        for part in getattr(g, "geoms", [g]):
            out.append(np.asarray(part.coords)[:, :2])
    return out


def _lines(ax: Any, geoms: Any, *, color: Any, lw: float, ls: str = "-", zorder: float = 4, alpha: float = 1.0) -> None:
    """Draw lines fast (one LineCollection instead of one artist per feature)."""
    from matplotlib.collections import LineCollection

    segs = _segments(geoms)
    if segs:
        ax.add_collection(LineCollection(segs, colors=color, linewidths=lw, linestyles=ls, zorder=zorder,
                                         alpha=alpha, capstyle="round", joinstyle="round"))


def _draw_roads(ax: Any, edges: Any, *, poor_casing: str = C["road_casing"], lw: float = 1.6, zorder: int = 4) -> None:
    if edges is None or not len(edges):
        return
    if "condition" in edges:
        cond = edges["condition"].astype(str).str.lower()
        good = cond.str.contains("good").to_numpy()
        poor = (cond.str.contains("poor") | cond.str.contains("bad")).to_numpy()
    else:
        good = np.ones(len(edges), bool)
        poor = np.zeros(len(edges), bool)
    geoms = np.asarray(edges.geometry.values, dtype=object)
    _lines(ax, geoms[poor], color=poor_casing, lw=lw + 1.2, zorder=zorder)
    _lines(ax, geoms[poor], color=C["road_poor"], lw=lw, zorder=zorder + 0.1)
    _lines(ax, geoms[~good & ~poor], color="#969696", lw=lw, zorder=zorder)
    _lines(ax, geoms[good], color=C["road_good"], lw=lw, zorder=zorder + 0.2)


def _road_handles(edges: Any = None) -> list[Any]:
    h = [F.line_handle("good road", C["road_good"]),
         F.line_handle("poor road", C["road_poor"], casing=C["road_casing"])]
    if edges is not None and "condition" in edges:
        cond = edges["condition"].astype(str).str.lower()
        if (~(cond.str.contains("good") | cond.str.contains("poor") | cond.str.contains("bad"))).any():
            h.append(F.line_handle("condition unknown", "#969696"))
    return h


def _starts(routes: Any) -> list[tuple[float, float]]:
    import shapely

    pts = []
    for g in routes.geometry:
        if g is None or g.is_empty:
            continue
        line = shapely.line_merge(g) if g.geom_type == "MultiLineString" else g
        first = line.geoms[0] if hasattr(line, "geoms") else line
        pts.append(first.coords[0][:2])
    return pts


def _draw_routes(ax: Any, routes: Any, shelters: Any, *, color: str = C["route"], ls: str = "-",
                 zorder: int = 8) -> None:
    if routes is not None and len(routes):
        _lines(ax, routes.geometry, color="white", lw=3.6, alpha=0.8, zorder=zorder)
        _lines(ax, routes.geometry, color=color, lw=2.2, ls=ls, zorder=zorder + 0.1)
        for x, y in _starts(routes):
            ax.plot(x, y, "o", color=C["start"], markersize=8, markeredgecolor="white", zorder=zorder + 0.3)
    if shelters is not None and len(shelters):
        ax.plot(shelters.geometry.x, shelters.geometry.y, "o", color=C["shelter"], markersize=9,
                markeredgecolor="black", zorder=zorder + 0.4, linestyle="none")


def _route_handles(with_static: bool = False) -> list[Any]:
    h = [F.line_handle("escape route", C["route"]), F.marker_handle("start", C["start"], edgecolor="white"),
         F.marker_handle("shelter", C["shelter"])]
    if with_static:
        h.insert(1, F.line_handle("route ignoring fire", C["route_static"], ls="--"))
    return h


def _finish(fig: Any, ax: Any, handles: Sequence[Any], *, crs: Any, synthetic: bool, source: str,
            loc: str = "upper left") -> None:
    F.add_scale_bar(ax)
    F.add_north_arrow(ax, crs=crs)
    if handles:
        F.add_legend(ax, handles, loc=loc, outside=True)
    F.label_inputs(fig, synthetic=synthetic, source=source)


def _extent(layers: Mapping[str, Any], fire: FireTimes, s2_bounds: Any = None) -> tuple[float, float, float, float]:
    boxes = [tuple(g.total_bounds) for g in layers.values() if g is not None and len(g)]
    if fire.bounds is not None:
        boxes.append(fire.bounds)
    if s2_bounds is not None:
        boxes.append(s2_bounds)
    if not boxes:
        raise ValueError("nothing to draw")
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))


# ---- the figures ------------------------------------------------------------------------------


def s2_views(path: Path, s2_stack: Path, *, crs: Any, synthetic: bool, source: str = "",
             active_fire: Path | None = None, burned: Any = None, dpi: int = 120) -> Path | None:
    """Fig. 6 of the paper: four Sentinel-2 views side by side."""
    import matplotlib.pyplot as plt

    from geofire.fire import views as V
    from geofire.grid import open_raster

    with open_raster(s2_stack) as ds:
        names = [(d or "").upper() for d in ds.descriptions]
        need = ["B02", "B03", "B04", "B11", "B12"]
        if not all(n in names for n in need):
            log.info("s2_views skipped: %s lacks %s", s2_stack, sorted(set(need) - set(names)))
            return None
        keep = [n for n in [*need, "B08", "B8A"] if n in names]
        band = dict(zip(keep, _read_display(ds, [names.index(n) + 1 for n in keep]), strict=True))
        b = ds.bounds
        bounds = (b.left, b.bottom, b.right, b.top)
    fire_mask = None
    if active_fire is not None and active_fire.exists():
        with open_raster(active_fire) as ds:
            fire_mask = _read_display_mask(ds)
        if fire_mask.shape != band["B12"].shape:
            log.info("s2_views: %s is not on the band stack's grid; showing SWIR-bright pixels instead", active_fire)
            fire_mask = None
    if fire_mask is None:  # SWIR-bright pixels: a simple hot-spot test (B12 > 0.4 and B12 > B11)
        fire_mask = (band["B12"] > 0.4) & (band["B12"] > band["B11"])
    rgb = V.true_colour(band)
    active = V.active_fire_view(band, fire_mask)
    wildfire = V.wildfire_view(band)
    boundary = V.fire_boundary_view(band)
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.6))
    panels = [("True colour (B04, B03, B02)", rgb), ("Active fire detection", active),
              ("Wildfire visualisation", wildfire), ("Fire boundary (B12, B11, B11)", boundary)]
    for ax, (title, img) in zip(axes, panels, strict=True):
        F.map_axes(extent=bounds, crs=crs, title=title, ax=ax)
        ax.imshow(img, extent=F.imshow_extent(bounds), interpolation="nearest")
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
    if burned is not None and len(burned):
        _lines(axes[3], burned.boundary, color="yellow", lw=1.0, zorder=5)
    F.add_legend(axes[1], [F.patch_handle("active fire pixels", "#ff1a00")], loc="upper left")
    if burned is not None and len(burned):
        F.add_legend(axes[3], [F.line_handle("burned area boundary", "yellow", lw=1.2)], loc="upper left")
    fig.suptitle("Sentinel-2 views of the fire (after Liu & Sziranyi 2023, Fig. 6)", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    F.label_inputs(fig, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def road_condition(path: Path, edges: Any, *, crs: Any, synthetic: bool, source: str = "",
                   road_probability: Path | None = None, extent: Sequence[float] | None = None, dpi: int = 120) -> Path:
    """Figs. 1 and 7: the road network, green good and white poor, on black."""
    ext = extent or tuple(edges.total_bounds)
    fig, ax = F.map_axes(extent=ext, crs=crs, title="Road condition (green good, white poor)", facecolor="black",
                         figsize=(8.4, 7.0))
    if road_probability is not None and road_probability.exists():
        from geofire.grid import open_raster

        with open_raster(road_probability) as ds:
            a = _read_display(ds, [1])[0]
            b = ds.bounds
        ax.imshow(a, extent=F.imshow_extent((b.left, b.bottom, b.right, b.top)), cmap="gray", vmin=0, vmax=3,
                  interpolation="nearest", zorder=1)
    _draw_roads(ax, edges, poor_casing="#444444")
    _finish(fig, ax, _road_handles(edges), crs=crs, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def fire_spread(path: Path, fire: FireTimes, edges: Any, *, crs: Any, synthetic: bool, reference_time: datetime,
                extent: Sequence[float], source: str = "", panels: int = 4, dpi: int = 120) -> Path:
    """Fire spread frames (the paper's red area over time), on the road network."""
    import matplotlib.pyplot as plt
    import pandas as pd

    T = fire.horizon()
    times = [float(round(T * k / (panels - 1))) for k in range(panels)]
    fig, axes = plt.subplots(1, panels, figsize=(4.2 * panels, 4.6))
    for ax, t in zip(axes, times, strict=True):
        when = pd.Timestamp(reference_time) + pd.Timedelta(minutes=t)
        F.map_axes(extent=extent, crs=crs, title=f"+{t:.0f} min ({when:%H:%M} UTC)", ax=ax, facecolor="#202020")
        _draw_roads(ax, edges, lw=1.1)
        fire.draw(ax, t, zorder=6)
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
    F.add_legend(axes[-1], [*_road_handles(edges), F.patch_handle("fire", C["fire"], alpha=0.65)], outside=True)
    fig.suptitle("Fire spread over time", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    F.label_inputs(fig, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def static_routes(routes: Any, edges: Any) -> Any:
    """For comparison with the paper's Figs. 8-10: for each best route (lowest ``rank``), the
    shortest-travel-time path on the road graph between the road nodes nearest its first and last
    vertices, ignoring the fire (Dijkstra, networkx; weight ``walk_time_s`` for walking routes
    when the edges have it, else ``travel_time_s``, else ``length``). None without a graph."""
    import geopandas as gpd
    import networkx as nx
    import pandas as pd
    import shapely

    if edges is None or not len(edges) or not {"u", "v"} <= set(edges.columns) or routes is None or not len(routes):
        return None
    best = routes[routes["rank"] == routes["rank"].min()] if "rank" in routes else routes
    walk = "mode" in best and (best["mode"].astype(str) == "walk").all() and "walk_time_s" in edges
    wcol = "walk_time_s" if walk else ("travel_time_s" if "travel_time_s" in edges else "length")
    G = nx.DiGraph()
    ends: dict[Any, tuple[float, float]] = {}
    for u, v, w, g in zip(edges["u"], edges["v"], edges[wcol], edges.geometry, strict=True):
        if g is None or g.is_empty or not np.isfinite(w):
            continue
        if not G.has_edge(u, v) or G[u][v]["w"] > w:
            G.add_edge(u, v, w=float(w), geometry=g)
        c = list(g.coords)
        ends.setdefault(u, c[0][:2])
        ends.setdefault(v, c[-1][:2])
    if not ends:
        return None
    ids = list(ends)
    xy = np.array([ends[i] for i in ids])

    def nearest(pt: tuple[float, float]) -> Any:
        return ids[int(np.argmin(np.hypot(xy[:, 0] - pt[0], xy[:, 1] - pt[1])))]

    rows, geoms = [], []
    for _, r in best.iterrows():
        g = r.geometry
        if g is None or g.is_empty or g.geom_type != "LineString":
            continue
        coords = np.asarray(g.coords)[:, :2]
        # the route's first and last vertices that are graph nodes: the off-graph access legs
        # (start -> road, road -> shelter) are kept as routed, with their times if known
        d = np.hypot(coords[:, None, 0] - xy[None, :, 0], coords[:, None, 1] - xy[None, :, 1])
        on = np.where(d.min(axis=1) < 1.0)[0]
        if len(on) >= 2:
            i0, i1 = int(on[0]), int(on[-1])
            a, b = ids[int(d[i0].argmin())], ids[int(d[i1].argmin())]
        else:
            i0, i1 = 0, len(coords) - 1
            a, b = nearest(tuple(coords[0])), nearest(tuple(coords[-1]))
        try:
            t, path = nx.single_source_dijkstra(G, a, b, weight="w")
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            continue
        vt = _vertex_minutes(r.get("vertex_times_s"))
        if vt is not None and len(vt) == len(coords):
            t += (vt[i0] - vt[0] + vt[-1] - vt[i1]) * 60.0
        segs = [np.asarray(G[x][y]["geometry"].coords)[:, :2] for x, y in zip(path[:-1], path[1:], strict=True)]
        pieces = [coords[: i0 + 1]] + segs + [coords[i1:]]
        pieces = [pc for pc in pieces if len(pc) >= 2]
        geoms.append(shapely.line_merge(shapely.MultiLineString(pieces)) if pieces else shapely.Point(coords[0]))
        rows.append({"travel_time_s": t, "eta_label": f"no fire: {t / 60.0:.1f} min", "fire_aware": False})
    if not rows:
        return None
    return gpd.GeoDataFrame(pd.DataFrame(rows), geometry=geoms, crs=routes.crs)


def routes_figure(path: Path, routes: Any, shelters: Any, edges: Any, fire: FireTimes, *, crs: Any, synthetic: bool,
                  extent: Sequence[float], source: str = "", dpi: int = 120) -> Path:
    """Figs. 8-10: the route without and with the dynamic fire. Without a ``fire_aware`` column
    the left panel shows :func:`static_routes` (shortest paths ignoring the fire)."""
    import matplotlib.pyplot as plt

    split = "fire_aware" in routes and routes["fire_aware"].dropna().nunique() > 1
    if split:
        groups = [("Route without fire model", routes[routes["fire_aware"] == False], False),  # noqa: E712
                  ("Route with dynamic fire", routes[routes["fire_aware"] == True], True)]  # noqa: E712
    else:
        static = static_routes(routes, edges)
        best = routes[routes["rank"] == routes["rank"].min()] if "rank" in routes else routes
        groups = [("Escape routes with dynamic fire", best, True)]
        if static is not None:
            groups.insert(0, ("Shortest paths ignoring the fire", static, False))
    fig, axes = plt.subplots(1, len(groups), figsize=(7.6 * len(groups), 6.6), squeeze=False)
    for ax, (title, sel, with_fire) in zip(axes[0], groups, strict=True):
        F.map_axes(extent=extent, crs=crs, title=title, ax=ax, facecolor="black")
        _draw_roads(ax, edges, poor_casing="#444444")
        if with_fire and fire.available:
            t_eta = _eta_minutes(sel)
            fire.draw(ax, t_eta if math.isfinite(t_eta) else fire.horizon(), zorder=6, alpha=0.6)
        _draw_routes(ax, sel, shelters)
        labels = sel["eta_label"] if "eta_label" in sel else [None] * len(sel)
        for g, lab in zip(sel.geometry, labels, strict=True):
            if lab and g is not None and not g.is_empty:
                p = g.interpolate(0.5, normalized=True)
                ax.annotate(str(lab), (p.x, p.y), fontsize=7, color="#b00000", zorder=12, ha="center",
                            bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "alpha": 0.85,
                                  "edgecolor": "none"})
        handles = [*_road_handles(edges), *_route_handles()]
        if with_fire and fire.available:
            handles.insert(2, F.patch_handle("fire by ETA", C["fire"], alpha=0.6))
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
        F.add_legend(ax, handles, outside=True)
    fig.suptitle("Escape routes (after Liu & Sziranyi 2023, Figs. 8-10)", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    F.label_inputs(fig, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def _eta_minutes(routes: Any, reference_time: datetime | None = None) -> float:
    import pandas as pd

    if routes is None or not len(routes):
        return float("nan")
    if "travel_time_s" in routes:
        dep = 0.0
        if "depart_at" in routes and reference_time is not None:
            dep = float((routes["depart_at"] - pd.Timestamp(reference_time)).dt.total_seconds().max() / 60.0)
        return dep + float(routes["travel_time_s"].max()) / 60.0
    return float("nan")


def overview(path: Path, layers: Mapping[str, Any], fire: FireTimes, *, crs: Any, synthetic: bool,
             extent: Sequence[float], name: str, source: str = "", s2_stack: Path | None = None,
             dpi: int = 120) -> Path:
    """Everything on one map: Sentinel-2 backdrop, fire isochrones, roads, routes, shelters."""
    fig, ax = F.map_axes(extent=extent, crs=crs, title=f"{name}: fire, roads and escape routes", facecolor="#303030",
                         figsize=(8.6, 7.0))
    handles: list[Any] = []
    if s2_stack is not None:
        from geofire.grid import open_raster

        with open_raster(s2_stack) as ds:
            names = [(d or "").upper() for d in ds.descriptions]
            if all(n in names for n in ("B02", "B03", "B04")):
                idx = [names.index(n) + 1 for n in ("B04", "B03", "B02")]
                rgb = np.dstack([_stretch(a) for a in _read_display(ds, idx)])
                b = ds.bounds
                ax.imshow(rgb, extent=F.imshow_extent((b.left, b.bottom, b.right, b.top)), zorder=0)
    iso = layers.get(L.FIRE_ISOCHRONES)
    if iso is not None and len(iso) and "minutes" in iso:
        import matplotlib

        cmap = matplotlib.colormaps["YlOrRd_r"]
        iso_sorted = iso.sort_values("minutes", ascending=False)
        mmax = float(iso["minutes"].max()) or 1.0
        for _, row in iso_sorted.iterrows():
            ax.add_patch(_poly_patch(row.geometry, cmap(float(row["minutes"]) / mmax * 0.85), 0.45))
        handles.append(F.patch_handle(f"fire isochrones (0-{mmax:.0f} min)", cmap(0.3), alpha=0.6))
    elif fire.available:
        fire.draw(ax, fire.horizon(), alpha=0.4)
        handles.append(F.patch_handle("fire (all arrivals)", C["fire"], alpha=0.4))
    for lname, col, lab in (("smoke", C["smoke"], "smoke"), ("burned_area", C["burned"], "burned area"),
                            ("active_fire", C["fire"], "active fire")):
        g = layers.get(lname)
        if g is not None and len(g):
            g.plot(ax=ax, color=col, alpha=0.55 if lname != "active_fire" else 0.9, edgecolor="none", zorder=3)
            handles.append(F.patch_handle(lab, col, alpha=0.7))
    _draw_roads(ax, layers.get(L.ROAD_EDGES))
    if layers.get(L.ROAD_EDGES) is not None:
        handles += _road_handles(layers.get(L.ROAD_EDGES))
    src = layers.get("fire_source")
    if src is not None and len(src):
        ax.plot(src.geometry.x, src.geometry.y, "*", color=C["fire"], markersize=14, markeredgecolor="yellow", zorder=9)
        handles.append(F.marker_handle("fire source", C["fire"], marker="*", size=11, edgecolor="yellow"))
    routes = layers.get(L.ROUTES)
    if routes is not None and len(routes):
        sel = routes[routes["fire_aware"] != False] if "fire_aware" in routes else routes  # noqa: E712
        _draw_routes(ax, sel, layers.get(L.SHELTERS))
        handles += _route_handles()
    elif layers.get(L.SHELTERS) is not None:
        _draw_routes(ax, None, layers.get(L.SHELTERS))
        handles.append(F.marker_handle("shelter", C["shelter"]))
    _finish(fig, ax, handles, crs=crs, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def _poly_patch(geom: Any, color: Any, alpha: float) -> Any:
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath

    verts: list[Any] = []
    codes: list[Any] = []
    for poly in getattr(geom, "geoms", [geom]):
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:, :2]
            verts += list(xy)
            codes += [MPath.MOVETO] + [MPath.LINETO] * (len(xy) - 2) + [MPath.CLOSEPOLY]
    return PathPatch(MPath(verts, codes), facecolor=color, edgecolor=(0.4, 0, 0, 0.8), linewidth=0.5, alpha=alpha,
                     zorder=2)


def fire_route_gif(path: Path, fire: FireTimes, layers: Mapping[str, Any], *, crs: Any, synthetic: bool,
                   reference_time: datetime, extent: Sequence[float], source: str = "", frames: int = 12,
                   frame_ms: int = 500, dpi: int = 80) -> Path:
    """Animated GIF: the fire front and each traveller (blue dot) moving along its best route
    (by its vertex times, else at constant speed from departure to ETA), from the reference time
    to 1.5 x the last ETA (at least 30 min); without routes, over the whole fire horizon."""
    import matplotlib.pyplot as plt
    import pandas as pd
    from PIL import Image

    from geofire.grid import atomic_output

    routes = layers.get(L.ROUTES)
    if routes is not None and "fire_aware" in routes:
        routes = routes[routes["fire_aware"] != False]  # noqa: E712
    dep_eta: list[tuple[float, float]] = []
    vtimes: list[list[float] | None] = []
    ref = pd.Timestamp(reference_time)
    if routes is not None and "rank" in routes:
        routes = routes[routes["rank"] == routes["rank"].min()]
    if routes is not None:
        for _, r in routes.iterrows():
            vtimes.append(_vertex_minutes(r.get("vertex_times_s")))
            dcol = "depart_at" if "depart_at" in r else "depart"
            dep = (r[dcol] - ref).total_seconds() / 60.0 if dcol in r and pd.notna(r[dcol]) else 0.0
            if "eta" in r and pd.notna(r["eta"]):
                eta = (r["eta"] - ref).total_seconds() / 60.0
            elif "travel_time_s" in r and pd.notna(r["travel_time_s"]):
                eta = dep + float(r["travel_time_s"]) / 60.0
            else:
                eta = dep
            dep_eta.append((dep, eta))
    if dep_eta:  # the evacuation window: until every traveller is in, plus half as long again
        t_end = max(30.0, 1.5 * max(e for _, e in dep_eta))
        if fire.available:
            t_end = min(t_end, max(fire.horizon(), max(e for _, e in dep_eta)))
    else:
        t_end = max(fire.horizon() if fire.available else 0.0, 1.0)
    times = [float(round(t_end * k / max(frames - 1, 1))) for k in range(frames)]
    images = []
    for t in times:
        fig, ax = F.map_axes(extent=extent, crs=crs, title=f"Fire and escape routes at +{t:.0f} min "
                             f"({ref + pd.Timedelta(minutes=t):%H:%M} UTC)", facecolor="black", figsize=(7.4, 6.0))
        _draw_roads(ax, layers.get(L.ROAD_EDGES), poor_casing="#444444", lw=1.2)
        if fire.available:
            fire.draw(ax, t, zorder=6, alpha=0.6)
        if routes is not None and len(routes):
            _lines(ax, routes.geometry, color=C["route"], lw=1.4, ls="--", alpha=0.7, zorder=8)
            for (dep, eta), vt, g in zip(dep_eta, vtimes, routes.geometry, strict=True):
                if g is None or g.is_empty:
                    continue
                p = _position(g, t, dep, eta, vt)
                ax.plot(p.x, p.y, "o", color=C["start"], markersize=8, markeredgecolor="white", zorder=10)
        shel = layers.get(L.SHELTERS)
        if shel is not None and len(shel):
            ax.plot(shel.geometry.x, shel.geometry.y, "o", color=C["shelter"], markersize=9, markeredgecolor="black",
                    zorder=9, linestyle="none")
        _finish(fig, ax, [*_road_handles(layers.get(L.ROAD_EDGES)), F.patch_handle("fire", C["fire"], alpha=0.6),
                          F.line_handle("route", C["route"], ls="--"),
                          F.marker_handle("traveller", C["start"], edgecolor="white"),
                          F.marker_handle("shelter", C["shelter"])], crs=crs, synthetic=synthetic, source=source)
        fig.subplots_adjust(left=0.1, right=0.70, bottom=0.1, top=0.93)
        fig.set_dpi(dpi)
        fig.canvas.draw()
        buf = np.asarray(fig.canvas.buffer_rgba())
        images.append(Image.fromarray(buf[:, :, :3].copy()).convert("P", palette=Image.Palette.ADAPTIVE, colors=256))
        plt.close(fig)
    dst = Path(path)
    with atomic_output(dst) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=frame_ms, loop=0,
                       optimize=False)
    return dst


def _vertex_minutes(v: Any) -> list[float] | None:
    """Per-vertex times (the routing step's ``vertex_times_s``: JSON text or list, seconds
    since the reference time) in minutes, or None."""
    import json

    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    try:
        vals = json.loads(v) if isinstance(v, str) else list(v)
        return [float(x) / 60.0 for x in vals]
    except (TypeError, ValueError):
        return None


def _position(line: Any, t: float, dep: float, eta: float, vt: list[float] | None) -> Any:
    """Where a traveller is at ``t`` minutes: by the route's vertex times when they match its
    vertices, else at constant speed between departure and ETA."""
    import shapely

    coords = np.asarray(line.coords) if line.geom_type == "LineString" else None
    if vt is not None and coords is not None and len(vt) == len(coords) and len(vt) >= 2:
        times = np.asarray(vt)
        d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(coords[:, :2], axis=0).T))])
        along = float(np.interp(t, times, d))
        return shapely.line_interpolate_point(line, along)
    f = 1.0 if eta <= dep else min(max((t - dep) / (eta - dep), 0.0), 1.0)
    return line.interpolate(f, normalized=True)


def draw_all(run_dir: Path, layers: Mapping[str, Any], *, rasters: Sequence[Path], s2_stack: Path | None, name: str,
             synthetic: bool, reference_time: datetime, observed_at: datetime | None = None, dpi: int = 120,
             animation: bool = True, frames: int = 12, frame_ms: int = 500, source: str = "") -> dict[str, Path]:
    """Draw every quicklook the data allows into ``run_dir/quicklooks``; ``{logical name: path}``."""
    qdir = Path(run_dir) / "quicklooks"
    by_stem = {p.stem: p for p in rasters}
    crs = next((g.crs for g in layers.values() if g is not None and g.crs is not None), None)
    if crs is None and rasters:
        from geofire.grid import GeoGrid

        crs = GeoGrid.from_file(rasters[0]).crs
    fire = FireTimes(by_stem.get("fire_arrival"), layers.get(L.FIRE_ISOCHRONES))
    s2_bounds = None
    if s2_stack is not None:
        from geofire.grid import GeoGrid

        s2g = GeoGrid.from_file(s2_stack)
        s2_bounds = s2g.bounds
        crs = crs or s2g.crs
    out: dict[str, Path] = {}
    try:
        extent = _extent(layers, fire, s2_bounds)
    except ValueError:
        log.info("no quicklooks: nothing to draw")
        return out
    src = source or ("synthetic scene" if synthetic else "")
    edges = layers.get(L.ROAD_EDGES)
    jobs: list[tuple[str, Any]] = []
    if s2_stack is not None:
        jobs.append(("quicklook_s2_views", lambda: s2_views(qdir / "map_s2_views.png", s2_stack, crs=crs,
                                                            synthetic=synthetic, source=src,
                                                            active_fire=by_stem.get("active_fire"),
                                                            burned=layers.get("burned_area"), dpi=dpi)))
    if edges is not None and len(edges):
        jobs.append(("quicklook_road_condition", lambda: road_condition(
            qdir / "map_road_condition.png", edges, crs=crs, synthetic=synthetic, source=src,
            road_probability=by_stem.get("road_probability"), extent=extent, dpi=dpi)))
    if fire.available:
        jobs.append(("quicklook_fire_spread", lambda: fire_spread(
            qdir / "map_fire_spread.png", fire, edges, crs=crs, synthetic=synthetic, reference_time=reference_time,
            extent=extent, source=src, dpi=dpi)))
    routes = layers.get(L.ROUTES)
    if routes is not None and len(routes):
        jobs.append(("quicklook_routes", lambda: routes_figure(
            qdir / "map_routes.png", routes, layers.get(L.SHELTERS), edges, fire, crs=crs, synthetic=synthetic,
            extent=extent, source=src, dpi=dpi)))
    jobs.append(("quicklook_overview", lambda: overview(qdir / "map_overview.png", layers, fire, crs=crs,
                                                        synthetic=synthetic, extent=extent, name=name, source=src,
                                                        s2_stack=s2_stack, dpi=dpi)))
    if animation and (fire.available or (routes is not None and len(routes))):
        jobs.append(("animation_fire_routes", lambda: fire_route_gif(
            qdir / "map_fire_routes.gif", fire, layers, crs=crs, synthetic=synthetic, reference_time=reference_time,
            extent=extent, source=src, frames=frames, frame_ms=frame_ms)))
    for key, job in jobs:
        p = job()
        if p is not None:
            out[key] = p
    return out
