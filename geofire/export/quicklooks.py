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

Every figure follows :mod:`geofire.cartography`: a title with the place and the valid time
(UTC), ticks in km, scale bar, north arrow, a legend whose symbols are those of the map (the
fire by arrival time on one red-to-yellow ramp, read off a colour bar), people counted per
status in the legend (those without a safe route ringed in red), and the synthetic/real stamp
below everything else. Figures keep their size whatever the number of evacuees.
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
           "FireTimes", "MAX_ROUTE_LABELS"]

log = logging.getLogger(__name__)
C = F.COLOURS

#: Routes are labelled with their ETA on the map only up to this many in a panel (beyond it
#: the labels would hide the map; the legend counts the people instead).
MAX_ROUTE_LABELS = 10
#: Smallest text in the animation, pixels at its resolution.
GIF_MIN_TEXT_PX = 11.0


class FireTimes:
    """Fire arrival in minutes since the reference time, from the raster or the isochrones.

    Parameters
    ----------
    arrival_path : Path or None
        ``rasters/fire_arrival.tif`` (preferred when it exists).
    isochrones : GeoDataFrame or None
        ``fire_isochrones`` with a ``minutes`` column.
    """

    def __init__(self, arrival_path: Path | None, isochrones: Any) -> None:
        self.arr = None
        self.bounds = None
        ok = isochrones is not None and len(isochrones) and "minutes" in isochrones
        self.iso = isochrones if ok else None
        if arrival_path is not None and arrival_path.exists():
            from geofire.grid import open_raster

            with open_raster(arrival_path) as ds:
                self.arr = ds.read(1, masked=True).filled(np.nan).astype("float32")
                b = ds.bounds
                self.bounds = (b.left, b.bottom, b.right, b.top)

    @property
    def available(self) -> bool:
        """Whether there is a fire to draw."""
        return self.arr is not None or self.iso is not None

    def horizon(self) -> float:
        """The latest arrival, minutes (180 without data)."""
        if self.arr is not None and np.isfinite(self.arr).any():
            return float(np.nanmax(self.arr))
        if self.iso is not None:
            return float(self.iso["minutes"].max())
        return 180.0

    def earliest(self) -> float:
        """The earliest arrival, minutes (negative: before the reference time; 0 without data)."""
        if self.arr is not None and np.isfinite(self.arr).any():
            return float(np.nanmin(self.arr))
        if self.iso is not None:
            return float(self.iso["minutes"].min())
        return 0.0

    def norm(self) -> Any:
        """The fire ramp over the whole forecast: one colour is one arrival time in every figure."""
        return F.fire_norm(self.earliest(), self.horizon())

    def draw(self, ax: Any, t: float | None, *, norm: Any = None, alpha: float = 1.0, zorder: float = 3) -> Any:
        """The fire where it has arrived by ``t`` minutes (None: all), by arrival time on the
        fire ramp; returns the mappable for the colour bar."""
        norm = norm if norm is not None else self.norm()
        if self.arr is not None and self.bounds is not None:
            out = F.draw_fire(ax, self.arr, self.bounds, norm=norm, until=t, alpha=alpha, zorder=zorder)
        else:
            out = _isochrone_collection(ax, self.iso, t, norm=norm, alpha=alpha, zorder=zorder)
        out.set_gid("fire")
        return out


def _isochrone_collection(ax: Any, iso: Any, t: float | None, *, norm: Any, alpha: float, zorder: float,
                          edgecolor: Any = "none") -> Any:
    """Isochrone polygons up to ``t`` on the fire ramp, the latest underneath (one collection)."""
    from matplotlib.collections import PatchCollection

    sel = iso if (iso is None or t is None) else iso[iso["minutes"] <= t + 1e-9]
    patches, values = [], []
    if sel is not None:
        for g, m in zip(sel.geometry, sel["minutes"], strict=True):
            if g is not None and not g.is_empty:
                patches.append(_poly_patch(g))
                values.append(float(m))
    order = np.argsort(values)[::-1]
    pc = PatchCollection([patches[i] for i in order], cmap=F.fire_cmap(), norm=norm, alpha=alpha,
                         edgecolor=edgecolor, linewidth=0.5, zorder=zorder)
    pc.set_array(np.asarray([values[i] for i in order], dtype=float))
    ax.add_collection(pc)
    return pc


def _poly_patch(geom: Any) -> Any:
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath

    verts: list[Any] = []
    codes: list[Any] = []
    for poly in getattr(geom, "geoms", [geom]):
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:, :2]
            verts += list(xy)
            codes += [MPath.MOVETO] + [MPath.LINETO] * (len(xy) - 2) + [MPath.CLOSEPOLY]
    return PathPatch(MPath(verts, codes))


def _areas(ax: Any, gdf: Any, *, color: str, alpha: float, label: str, zorder: float = 3) -> Any:
    """Polygons in one colour as one collection labelled like their legend entry."""
    from matplotlib.collections import PatchCollection

    patches = [_poly_patch(g) for g in gdf.geometry if g is not None and not g.is_empty and g.geom_type in
               ("Polygon", "MultiPolygon")]
    pc = PatchCollection(patches, facecolor=color, edgecolor="none", alpha=alpha, zorder=zorder, label=label)
    ax.add_collection(pc)
    return F.patch_handle(label, color, alpha=alpha)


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




#: While :func:`draw_all` draws (one dict per call under way): id of a road layer -> (the layer,
#: its segments). Its figures draw the same roads up to 15 times; the geometries are converted once.
_SEGMENT_CACHE: list[dict[int, tuple[Any, dict[str, list[np.ndarray]]]]] = []


def _edge_segments(edges: Any) -> dict[str, list[np.ndarray]]:
    if edges is None or not len(edges):
        return {}
    cache = _SEGMENT_CACHE[-1] if _SEGMENT_CACHE else None
    if cache is not None and id(edges) in cache:
        return cache[id(edges)][1]
    cond = edges["condition"].to_numpy() if "condition" in edges else None
    segs = F.road_segments(edges.geometry.values, cond)
    if cache is not None:
        cache[id(edges)] = (edges, segs)  # the layer held: its id stays its own while cached
    return segs


def _draw_roads(ax: Any, edges: Any, *, poor_casing: str = C["road_casing"], lw: float = 1.6,
                zorder: float = 4) -> None:
    F.draw_roads(ax, _edge_segments(edges), lw=lw, zorder=zorder, poor_casing=poor_casing)


def _road_handles(edges: Any = None, *, poor_casing: str = C["road_casing"]) -> list[Any]:
    """Legend entries of the road classes the map shows (none it does not)."""
    return F.road_handles(tuple(_edge_segments(edges)), poor_casing=poor_casing)


def _first_point(g: Any) -> tuple[float, float] | None:
    import shapely

    if g is None or g.is_empty:
        return None
    line = shapely.line_merge(g) if g.geom_type == "MultiLineString" else g
    first = line.geoms[0] if hasattr(line, "geoms") else line
    return first.coords[0][:2]


def _best_routes(routes: Any) -> Any:
    """The routes the people take: fire-aware ones, the best rank of each start."""
    if routes is None or not len(routes):
        return routes
    if "fire_aware" in routes:
        routes = routes[routes["fire_aware"] != False]  # noqa: E712
    if "rank" in routes and len(routes):
        routes = routes[routes["rank"] == routes["rank"].min()]
    return routes


def _people(routes: Any, evacuees: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the people start and their class (:func:`geofire.cartography.evacuee_classes`):
    from the ``evacuees`` layer when there is one, else one per start of the routes (each has one)."""
    if evacuees is not None and len(evacuees) and "status" in evacuees:
        pts = evacuees.geometry
        refuge = evacuees["shelter_in_place_node"].tolist() if "shelter_in_place_node" in evacuees else None
        return (np.asarray(pts.x, float), np.asarray(pts.y, float),
                F.evacuee_classes(evacuees["status"].tolist(), refuge))
    best = _best_routes(routes)
    if best is None or not len(best):
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=object)
    if "start_id" in best:
        best = best.drop_duplicates("start_id")
    xy = [p for p in (_first_point(g) for g in best.geometry) if p is not None]
    arr = np.asarray(xy, float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1], np.full(len(arr), "safe", dtype=object)


def _draw_routes(ax: Any, routes: Any, *, color: str = C["route"], ls: str = "-", zorder: float = 8,
                 label: str = "escape route", lw: float = 2.2) -> list[Any]:
    """Route lines on a white casing; returns the legend handle."""
    if routes is None or not len(routes):
        return []
    segs = _segments(routes.geometry)
    F.add_lines(ax, segs, color="white", lw=lw + 1.4, alpha=0.8, zorder=zorder)
    F.add_lines(ax, segs, color=color, lw=lw, ls=ls, zorder=zorder + 0.1, label=label)
    return [F.line_handle(label, color, ls=ls)]


def _draw_people_and_shelters(ax: Any, routes: Any, evacuees: Any, shelters: Any) -> list[Any]:
    x, y, cls = _people(routes, evacuees)
    handles = F.draw_evacuees(ax, x, y, cls, zorder=10)
    if shelters is not None and len(shelters):
        handles += F.draw_shelters(ax, shelters.geometry.x.to_numpy(), shelters.geometry.y.to_numpy(), zorder=9.5)
    return handles


def _label_etas(ax: Any, routes: Any) -> None:
    """ETA labels at the routes' midpoints, when there are few enough to read."""
    if routes is None or not len(routes) or "eta_label" not in routes or len(routes) > MAX_ROUTE_LABELS:
        return
    for g, lab in zip(routes.geometry, routes["eta_label"], strict=True):
        if lab and g is not None and not g.is_empty:
            p = g.interpolate(0.5, normalized=True)
            ax.annotate(str(lab), (p.x, p.y), fontsize=7, color="#b00000", zorder=12, ha="center",
                        annotation_clip=True,
                        bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "alpha": 0.85, "edgecolor": "none"})


def _finish(fig: Any, ax: Any, handles: Sequence[Any], *, crs: Any, synthetic: bool, source: str,
            loc: str = "upper left", fontsize: float = 7) -> None:
    F.add_scale_bar(ax, fontsize=fontsize)
    F.add_north_arrow(ax, crs=crs, fontsize=fontsize + 2)
    if handles:
        F.add_legend(ax, handles, loc=loc, outside=True, fontsize=fontsize)
    F.label_inputs(fig, synthetic=synthetic, source=source, fontsize=fontsize)


def _extent(layers: Mapping[str, Any], fire: FireTimes, s2_bounds: Any = None) -> tuple[float, float, float, float]:
    boxes = [tuple(g.total_bounds) for g in layers.values() if g is not None and len(g)]
    if fire.bounds is not None:
        boxes.append(fire.bounds)
    if s2_bounds is not None:
        boxes.append(s2_bounds)
    if not boxes:
        raise ValueError("nothing to draw")
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))


def _head(name: str) -> str:
    return f"{name}: " if name else ""


def _clock(reference_time: datetime | None, minutes: float) -> str:
    """``", 04:28 UTC"``: the time of day ``minutes`` after the reference time ("" without one)."""
    from datetime import timedelta

    if reference_time is None:
        return ""
    return f", {F.utc(reference_time + timedelta(minutes=minutes))[11:]}"


# ---- the figures ------------------------------------------------------------------------------


def s2_views(path: Path, s2_stack: Path, *, crs: Any, synthetic: bool, source: str = "",
             active_fire: Path | None = None, burned: Any = None, dpi: int = 120, name: str = "",
             observed_at: datetime | None = None) -> Path | None:
    """Fig. 6 of the paper: four Sentinel-2 views side by side (None: the stack lacks bands).

    Parameters
    ----------
    path : Path
        The PNG.
    s2_stack : Path
        ``work/s2_stack.tif`` (band descriptions B02, B03, B04, B11, B12 at least).
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    source : str, optional
        Source named in the stamp.
    active_fire : Path, optional
        The active-fire mask on the stack's grid (else SWIR-bright pixels are shown).
    burned : GeoDataFrame, optional
        Burned area, outlined on the fire-boundary view.
    dpi : int, optional
        Resolution.
    name : str, optional
        Place or workflow name (title).
    observed_at : datetime, optional
        The satellite observation (title).

    Returns
    -------
    Path or None
    """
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
    panels = [("True colour (B04, B03, B02)", V.true_colour(band)),
              ("Active fire detection", V.active_fire_view(band, fire_mask)),
              ("Wildfire visualisation", V.wildfire_view(band)),
              ("Fire boundary (B12, B11, B11)", V.fire_boundary_view(band))]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.6))
    for ax, (title, img) in zip(axes, panels, strict=True):
        F.map_axes(extent=bounds, crs=crs, title=title, ax=ax)
        ax.imshow(img, extent=F.imshow_extent(bounds), interpolation="nearest")
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
    # the colours geofire.fire.views paints the pixels in
    fire_handles = [F.patch_handle("active fire pixels", (1.0, 0.0, 0.0))]
    with np.errstate(invalid="ignore"):
        if (np.asarray(fire_mask, bool) & (np.asarray(band["B12"]) > 1.0)).any():
            fire_handles.append(F.patch_handle("very hot pixels (B12 > 1)", (1.0, 1.0, 0.0)))
    F.add_legend(axes[1], fire_handles, loc="upper left")
    if burned is not None and len(burned):
        F.add_lines(axes[3], _segments(burned.boundary), color="yellow", lw=1.0, zorder=5,
                    label="burned area boundary")
        F.add_legend(axes[3], [F.line_handle("burned area boundary", "yellow", lw=1.0)], loc="upper left")
    fig.suptitle(F.map_title(name, "Sentinel-2 views of the fire (after Liu & Sziranyi 2023, Fig. 6)", observed_at),
                 fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    F.label_inputs(fig, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def road_condition(path: Path, edges: Any, *, crs: Any, synthetic: bool, source: str = "",
                   road_probability: Path | None = None, extent: Sequence[float] | None = None, dpi: int = 120,
                   name: str = "", valid_time: datetime | None = None) -> Path:
    """Figs. 1 and 7: the road network, green good and white poor, on black.

    Parameters
    ----------
    path : Path
        The PNG.
    edges : GeoDataFrame
        ``road_edges`` (``condition``).
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    source : str, optional
        Source named in the stamp.
    road_probability : Path, optional
        The segmentation's road probability, drawn grey underneath.
    extent : sequence of float, optional
        Map extent (default: the roads').
    dpi : int, optional
        Resolution.
    name : str, optional
        Place or workflow name (title).
    valid_time : datetime, optional
        When the condition was observed (title).

    Returns
    -------
    Path
    """
    ext = extent or tuple(edges.total_bounds)
    fig, ax = F.map_axes(extent=ext, crs=crs, title=F.map_title(name, "road condition (green good, white poor)",
                                                                valid_time),
                         facecolor="black", figsize=(8.4, 7.0))
    if road_probability is not None and road_probability.exists():
        from geofire.grid import open_raster

        with open_raster(road_probability) as ds:
            a = _read_display(ds, [1])[0]
            b = ds.bounds
        ax.imshow(a, extent=F.imshow_extent((b.left, b.bottom, b.right, b.top)), cmap="gray", vmin=0, vmax=3,
                  interpolation="nearest", zorder=1)
    _draw_roads(ax, edges, poor_casing="#444444")
    _finish(fig, ax, _road_handles(edges, poor_casing="#444444"), crs=crs, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def fire_spread(path: Path, fire: FireTimes, edges: Any, *, crs: Any, synthetic: bool, reference_time: datetime,
                extent: Sequence[float], source: str = "", panels: int = 4, dpi: int = 120, name: str = "") -> Path:
    """Fire spread frames (the paper's red area over time) on the road network, the fire by
    arrival time on the fire ramp.

    Parameters
    ----------
    path : Path
        The PNG.
    fire : FireTimes
        The fire.
    edges : GeoDataFrame or None
        ``road_edges``.
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    reference_time : datetime
        The clock origin of the arrival times.
    extent : sequence of float
        Map extent.
    source : str, optional
        Source named in the stamp.
    panels : int, optional
        Frames from the reference time to the horizon.
    dpi : int, optional
        Resolution.
    name : str, optional
        Place or workflow name (title).

    Returns
    -------
    Path
    """
    import matplotlib.pyplot as plt
    import pandas as pd

    T = fire.horizon()
    norm = fire.norm()
    ref = pd.Timestamp(reference_time)
    times = [float(round(T * k / (panels - 1))) for k in range(panels)]
    fig, axes = plt.subplots(1, panels, figsize=(4.2 * panels, 4.6))
    mappable = None
    for ax, t in zip(axes, times, strict=True):
        F.map_axes(extent=extent, crs=crs, title=f"fire at +{t:.0f} min, {F.utc(ref + pd.Timedelta(minutes=t))}",
                   ax=ax, facecolor="#202020")
        mappable = fire.draw(ax, t, norm=norm, zorder=5)  # over the roads: the fire by then is what the map shows
        _draw_roads(ax, edges, lw=1.1, zorder=4)
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
    F.add_legend(axes[-1], _road_handles(edges), outside=True)
    F.add_fire_colorbar(axes[-1], mappable, reference_time=reference_time)
    fig.suptitle(f"{_head(name)}fire spread, {F.utc(ref)} to {F.utc(ref + pd.Timedelta(minutes=times[-1]))}",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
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
        c = g.coords  # only its ends: no list of every vertex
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
                  extent: Sequence[float], source: str = "", dpi: int = 120, name: str = "",
                  reference_time: datetime | None = None, evacuees: Any = None) -> Path:
    """Figs. 8-10: the route without and with the dynamic fire.

    Without a ``fire_aware`` column the left panel shows :func:`static_routes` (shortest paths
    ignoring the fire). The people are counted per status in the legend, whatever their number;
    routes are labelled with their ETA only when there are few (:data:`MAX_ROUTE_LABELS`).

    Parameters
    ----------
    path : Path
        The PNG.
    routes : GeoDataFrame
        ``routes``.
    shelters : GeoDataFrame or None
        ``shelters``.
    edges : GeoDataFrame or None
        ``road_edges``.
    fire : FireTimes
        The fire (drawn as far as it is at the last arrival).
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    extent : sequence of float
        Map extent.
    source : str, optional
        Source named in the stamp.
    dpi : int, optional
        Resolution.
    name : str, optional
        Place or workflow name (title).
    reference_time : datetime, optional
        The clock origin (the title's departure time when the routes do not say).
    evacuees : GeoDataFrame, optional
        ``evacuees`` (``status``, ``shelter_in_place_node``): everyone, with or without a route.

    Returns
    -------
    Path
    """
    import matplotlib.pyplot as plt

    split = "fire_aware" in routes and routes["fire_aware"].dropna().nunique() > 1
    if split:
        groups = [("Route without fire model", routes[routes["fire_aware"] == False], False),  # noqa: E712
                  ("Route with dynamic fire", _best_routes(routes), True)]
    else:
        static = static_routes(routes, edges)
        groups = [("Escape routes with dynamic fire", _best_routes(routes), True)]
        if static is not None:
            groups.insert(0, ("Shortest paths ignoring the fire", static, False))
    norm = fire.norm() if fire.available else None
    fig, axes = plt.subplots(1, len(groups), figsize=(7.6 * len(groups), 6.6), squeeze=False)
    for ax, (title, sel, with_fire) in zip(axes[0], groups, strict=True):
        t_fire = None
        if with_fire and fire.available:
            t_eta = _eta_minutes(sel, reference_time)
            t_fire = t_eta if math.isfinite(t_eta) else fire.horizon()
            title += f", fire at the last arrival (+{t_fire:.0f} min{_clock(reference_time, t_fire)})"
        F.map_axes(extent=extent, crs=crs, title=title, ax=ax, facecolor="black")
        mappable = fire.draw(ax, t_fire, norm=norm, zorder=5) if t_fire is not None else None
        _draw_roads(ax, edges, poor_casing="#444444")
        handles = _road_handles(edges, poor_casing="#444444")
        handles += (_draw_routes(ax, sel) if with_fire else
                    _draw_routes(ax, sel, color=C["route_static"], ls="--", label="route ignoring the fire"))
        handles += _draw_people_and_shelters(ax, routes, evacuees, shelters)
        _label_etas(ax, sel)
        F.add_scale_bar(ax)
        F.add_north_arrow(ax, crs=crs, color="black")
        F.add_legend(ax, handles, outside=True)
        if mappable is not None:
            F.add_fire_colorbar(ax, mappable, reference_time=reference_time)
    when = _first_departure(routes, reference_time)
    leaving = f" departing {F.utc(when)}" if when is not None else ""
    fig.suptitle(f"{_head(name)}escape routes{leaving} (after Liu & Sziranyi 2023, Figs. 8-10)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    F.label_inputs(fig, synthetic=synthetic, source=source)
    return F.save_figure(fig, path, dpi=dpi)


def _first_departure(routes: Any, reference_time: datetime | None) -> datetime | None:
    import pandas as pd

    for col in ("depart_at", "depart"):
        if routes is not None and col in routes and pd.api.types.is_datetime64_any_dtype(routes[col]):
            first = routes[col].dropna().min()
            if pd.notna(first):
                return pd.Timestamp(first).to_pydatetime()
    return reference_time


def _eta_minutes(routes: Any, reference_time: datetime | None = None) -> float:
    """The last arrival of ``routes``, minutes since the reference time (NaN: unknown)."""
    import pandas as pd

    if routes is None or not len(routes):
        return float("nan")
    if reference_time is not None and "eta" in routes and pd.api.types.is_datetime64_any_dtype(routes["eta"]):
        eta = routes["eta"].dropna()
        if len(eta):
            return float((eta.max() - pd.Timestamp(reference_time)).total_seconds() / 60.0)
    if "travel_time_s" in routes:
        dep = 0.0
        if "depart_at" in routes and reference_time is not None:
            dep = float((routes["depart_at"] - pd.Timestamp(reference_time)).dt.total_seconds().max() / 60.0)
        return dep + float(routes["travel_time_s"].max()) / 60.0
    return float("nan")


def overview(path: Path, layers: Mapping[str, Any], fire: FireTimes, *, crs: Any, synthetic: bool,
             extent: Sequence[float], name: str, source: str = "", s2_stack: Path | None = None,
             dpi: int = 120, reference_time: datetime | None = None) -> Path:
    """Everything on one map: Sentinel-2 backdrop, fire isochrones, roads, routes, people, shelters.

    Parameters
    ----------
    path : Path
        The PNG.
    layers : mapping of str to GeoDataFrame
        The run's layers.
    fire : FireTimes
        The fire (drawn when there are no isochrones).
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    extent : sequence of float
        Map extent.
    name : str
        Place or workflow name (title).
    source : str, optional
        Source named in the stamp.
    s2_stack : Path, optional
        The Sentinel-2 stack (true-colour backdrop).
    dpi : int, optional
        Resolution.
    reference_time : datetime, optional
        The forecast's reference time (title, colour bar).

    Returns
    -------
    Path
    """
    what = "roads and escape routes"
    if fire.available:
        what = f"fire to +{fire.horizon():.0f} min, {what}"
    fig, ax = F.map_axes(extent=extent, crs=crs, title=F.map_title(name, what, reference_time), facecolor="#303030",
                         figsize=(8.6, 7.0))
    handles: list[Any] = []
    if s2_stack is not None:
        _s2_backdrop(ax, s2_stack)
    iso = layers.get(L.FIRE_ISOCHRONES)
    mappable = None
    if iso is not None and len(iso) and "minutes" in iso:
        mappable = _isochrone_collection(ax, iso, None, norm=fire.norm(), alpha=0.6, zorder=2,
                                         edgecolor=(0.4, 0.0, 0.0, 0.8))
    elif fire.available:
        mappable = fire.draw(ax, None, alpha=0.6, zorder=2)
    for lname, col, lab, alpha in (("smoke", C["smoke"], "smoke", 0.55), ("burned_area", C["burned"], "burned area",
                                                                          0.55),
                                   ("active_fire", C["fire"], "active fire", 0.9)):
        g = layers.get(lname)
        if g is not None and len(g):
            handles.append(_areas(ax, g, color=col, alpha=alpha, label=lab))
    edges = layers.get(L.ROAD_EDGES)
    if edges is not None:
        _draw_roads(ax, edges)
        handles += _road_handles(edges)
    src = layers.get("fire_source")
    if src is not None and len(src):
        ax.scatter(src.geometry.x, src.geometry.y, marker="*", s=14.0 ** 2, c=C["fire"], edgecolors="yellow",
                   linewidths=1.0, zorder=9, label="fire source")
        handles.append(F.marker_handle("fire source", C["fire"], marker="*", size=14.0, edgecolor="yellow"))
    routes = layers.get(L.ROUTES)
    handles += _draw_routes(ax, _best_routes(routes))
    handles += _draw_people_and_shelters(ax, routes, layers.get(L.EVACUEES), layers.get(L.SHELTERS))
    _finish(fig, ax, handles, crs=crs, synthetic=synthetic, source=source)
    if mappable is not None:
        F.add_fire_colorbar(ax, mappable, reference_time=reference_time)
    return F.save_figure(fig, path, dpi=dpi)


def _s2_backdrop(ax: Any, s2_stack: Path) -> None:
    from geofire.grid import open_raster

    with open_raster(s2_stack) as ds:
        names = [(d or "").upper() for d in ds.descriptions]
        if all(n in names for n in ("B02", "B03", "B04")):
            idx = [names.index(n) + 1 for n in ("B04", "B03", "B02")]
            rgb = np.dstack([_stretch(a) for a in _read_display(ds, idx)])
            b = ds.bounds
            ax.imshow(rgb, extent=F.imshow_extent((b.left, b.bottom, b.right, b.top)), zorder=0)


class _Travel:
    """Who moves in the animation and how: each best route's departure, ETA and vertex times
    (minutes since the reference time), and the people who stay (no safe route)."""

    def __init__(self, layers: Mapping[str, Any], reference_time: datetime) -> None:
        import pandas as pd

        self.routes = _best_routes(layers.get(L.ROUTES))
        self.dep_eta: list[tuple[float, float]] = []
        self.vtimes: list[list[float] | None] = []
        ref = pd.Timestamp(reference_time)
        if self.routes is not None:
            for _, r in self.routes.iterrows():
                self.vtimes.append(_vertex_minutes(r.get("vertex_times_s")))
                dcol = "depart_at" if "depart_at" in r else "depart"
                dep = (r[dcol] - ref).total_seconds() / 60.0 if dcol in r and pd.notna(r[dcol]) else 0.0
                if "eta" in r and pd.notna(r["eta"]):
                    eta = (r["eta"] - ref).total_seconds() / 60.0
                elif "travel_time_s" in r and pd.notna(r["travel_time_s"]):
                    eta = dep + float(r["travel_time_s"]) / 60.0
                else:
                    eta = dep
                self.dep_eta.append((dep, eta))
        x, y, cls = _people(self.routes, layers.get(L.EVACUEES))
        stay = cls != "safe"
        self.stay_x, self.stay_y, self.stay_cls = x[stay], y[stay], cls[stay]

    def window(self, fire: FireTimes) -> float:
        """The animation's end: every traveller in, plus half as long again (at least 30 min);
        without routes, the fire horizon."""
        if self.dep_eta:
            last = max(e for _, e in self.dep_eta)
            t_end = max(30.0, 1.5 * last)
            return min(t_end, max(fire.horizon(), last)) if fire.available else t_end
        return max(fire.horizon() if fire.available else 0.0, 1.0)

    def positions(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the travellers are at ``t`` minutes."""
        xs, ys = [], []
        if self.routes is not None:
            for (dep, eta), vt, g in zip(self.dep_eta, self.vtimes, self.routes.geometry, strict=True):
                if g is None or g.is_empty:
                    continue
                p = _position(g, t, dep, eta, vt)
                xs.append(p.x)
                ys.append(p.y)
        return np.asarray(xs, float), np.asarray(ys, float)


def _gif_figure(t: float, fire: FireTimes, layers: Mapping[str, Any], travel: _Travel, *, crs: Any,
                synthetic: bool, reference_time: datetime, extent: Sequence[float], source: str, name: str,
                dpi: int) -> tuple[Any, Any]:
    """The first frame of :func:`fire_route_gif` (figure, map axes); :func:`_gif_update` moves it on."""
    pt = math.ceil(GIF_MIN_TEXT_PX * 72.0 / dpi * 10) / 10
    fig, ax = F.map_axes(extent=extent, crs=crs, title=_gif_title(name, reference_time, t), facecolor="black",
                         figsize=(9.0, 6.8), fontsize=pt)
    edges = layers.get(L.ROAD_EDGES)
    mappable = fire.draw(ax, t, zorder=5) if fire.available else None
    _draw_roads(ax, edges, poor_casing="#444444", lw=1.2)
    handles = _road_handles(edges, poor_casing="#444444")
    if travel.routes is not None and len(travel.routes):
        F.add_lines(ax, _segments(travel.routes.geometry), color=C["route"], lw=1.4, ls="--", zorder=8, label="route")
        handles.append(F.line_handle("route", C["route"], lw=1.4, ls="--"))
    px, py = travel.positions(t)
    handles += F.draw_evacuees(ax, px, py, np.full(len(px), "safe", dtype=object), zorder=10)
    # those without a safe route over the travellers: a red ring must show in every frame
    handles += F.draw_evacuees(ax, travel.stay_x, travel.stay_y, travel.stay_cls, zorder=10.5)
    shel = layers.get(L.SHELTERS)
    if shel is not None and len(shel):
        handles += F.draw_shelters(ax, shel.geometry.x.to_numpy(), shel.geometry.y.to_numpy())
    _finish(fig, ax, handles, crs=crs, synthetic=synthetic, source=source, fontsize=pt)
    if mappable is not None:
        F.add_fire_colorbar(ax, mappable, reference_time=reference_time, fontsize=pt)
    F.legible(fig, min_px=GIF_MIN_TEXT_PX, dpi=dpi)
    return fig, ax


def _gif_title(name: str, reference_time: datetime, t: float) -> str:
    from datetime import timedelta

    return F.map_title(name, f"fire and escape routes at +{t:.0f} min", reference_time + timedelta(minutes=t))


def _gif_update(ax: Any, t: float, fire: FireTimes, travel: _Travel, *, name: str, reference_time: datetime) -> None:
    """Move the animation's map on to ``t`` minutes: fire, travellers, title."""
    ax.title.set_text(_gif_title(name, reference_time, t))
    old = next((a for a in [*ax.images, *ax.collections] if a.get_gid() == "fire"), None)
    if old is not None and fire.arr is not None:
        old.set_data(np.ma.masked_where(~(np.isfinite(fire.arr) & (fire.arr <= t)), fire.arr))
    elif old is not None:
        fire.draw(ax, t, norm=old.norm, zorder=old.get_zorder())
        old.remove()
    movers = next((c for c in ax.collections if c.get_gid() == "evacuees-safe"), None)  # the others stay
    if movers is not None:
        px, py = travel.positions(t)
        movers.set_offsets(np.column_stack([px, py]))


def fire_route_gif(path: Path, fire: FireTimes, layers: Mapping[str, Any], *, crs: Any, synthetic: bool,
                   reference_time: datetime, extent: Sequence[float], source: str = "", frames: int = 12,
                   frame_ms: int = 500, dpi: int = 80, name: str = "") -> Path:
    """Animated GIF: the fire front and each traveller (blue dot) moving along its best route.

    Travellers move by their route's vertex times, else at constant speed from departure to
    ETA, from the reference time to 1.5 x the last ETA (at least 30 min; without routes, over
    the whole fire horizon). People without a safe route stay at their start, ringed in red, in
    every frame. Every text is at least :data:`GIF_MIN_TEXT_PX` pixels high. The frames are
    drawn on one figure (:class:`geofire.cartography.FrameMaker`).

    Parameters
    ----------
    path : Path
        The GIF.
    fire : FireTimes
        The fire.
    layers : mapping of str to GeoDataFrame
        The run's layers (``routes``, ``evacuees``, ``shelters``, ``road_edges``).
    crs : Any
        The map CRS.
    synthetic : bool
        Synthetic inputs (stamp).
    reference_time : datetime
        The clock origin.
    extent : sequence of float
        Map extent.
    source : str, optional
        Source named in the stamp.
    frames : int, optional
        Number of frames.
    frame_ms : int, optional
        Display time of a frame.
    dpi : int, optional
        Resolution.
    name : str, optional
        Place or workflow name (titles).

    Returns
    -------
    Path
    """
    import matplotlib.pyplot as plt
    from PIL import Image

    from geofire.grid import atomic_output

    travel = _Travel(layers, reference_time)
    t_end = travel.window(fire)
    times = [float(round(t_end * k / max(frames - 1, 1))) for k in range(frames)]
    fig, ax = _gif_figure(times[0], fire, layers, travel, crs=crs, synthetic=synthetic,
                          reference_time=reference_time, extent=extent, source=source, name=name, dpi=dpi)
    maker = F.FrameMaker(fig, dpi=dpi, maps=[ax])
    images = []
    for t in times:
        _gif_update(ax, t, fire, travel, name=name, reference_time=reference_time)
        images.append(maker.frame().convert("P", palette=Image.Palette.ADAPTIVE, colors=256))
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
    """Draw every quicklook the data allows into ``run_dir/quicklooks``.

    Parameters
    ----------
    run_dir : Path
        The run folder.
    layers : mapping of str to GeoDataFrame
        The run's layers (:func:`geofire.export.gpkg.prepare_layers`).
    rasters : sequence of Path
        The run's rasters (``fire_arrival``, ``active_fire``, ``road_probability`` are used).
    s2_stack : Path or None
        The Sentinel-2 stack.
    name : str
        Place or workflow name (titles).
    synthetic : bool
        Synthetic inputs (stamp).
    reference_time : datetime
        The clock origin of fire and routes.
    observed_at : datetime, optional
        The satellite observation (valid time of the Sentinel-2 views and the road condition).
    dpi : int, optional
        PNG resolution.
    animation : bool, optional
        Draw the GIF.
    frames : int, optional
        GIF frames.
    frame_ms : int, optional
        Display time of a GIF frame.
    source : str, optional
        Source named in the stamp.

    Returns
    -------
    dict of str to Path
        Logical name -> file written.
    """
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
    seen = observed_at or reference_time
    edges = layers.get(L.ROAD_EDGES)
    jobs: list[tuple[str, Any]] = []
    if s2_stack is not None:
        jobs.append(("quicklook_s2_views", lambda: s2_views(qdir / "map_s2_views.png", s2_stack, crs=crs,
                                                            synthetic=synthetic, source=src,
                                                            active_fire=by_stem.get("active_fire"),
                                                            burned=layers.get("burned_area"), dpi=dpi, name=name,
                                                            observed_at=seen)))
    if edges is not None and len(edges):
        jobs.append(("quicklook_road_condition", lambda: road_condition(
            qdir / "map_road_condition.png", edges, crs=crs, synthetic=synthetic, source=src,
            road_probability=by_stem.get("road_probability"), extent=extent, dpi=dpi, name=name, valid_time=seen)))
    if fire.available:
        jobs.append(("quicklook_fire_spread", lambda: fire_spread(
            qdir / "map_fire_spread.png", fire, edges, crs=crs, synthetic=synthetic, reference_time=reference_time,
            extent=extent, source=src, dpi=dpi, name=name)))
    routes = layers.get(L.ROUTES)
    if routes is not None and len(routes):
        jobs.append(("quicklook_routes", lambda: routes_figure(
            qdir / "map_routes.png", routes, layers.get(L.SHELTERS), edges, fire, crs=crs, synthetic=synthetic,
            extent=extent, source=src, dpi=dpi, name=name, reference_time=reference_time,
            evacuees=layers.get(L.EVACUEES))))
    jobs.append(("quicklook_overview", lambda: overview(qdir / "map_overview.png", layers, fire, crs=crs,
                                                        synthetic=synthetic, extent=extent, name=name, source=src,
                                                        s2_stack=s2_stack, dpi=dpi, reference_time=reference_time)))
    if animation and (fire.available or (routes is not None and len(routes))):
        jobs.append(("animation_fire_routes", lambda: fire_route_gif(
            qdir / "map_fire_routes.gif", fire, layers, crs=crs, synthetic=synthetic, reference_time=reference_time,
            extent=extent, source=src, frames=frames, frame_ms=frame_ms, name=name)))
    _SEGMENT_CACHE.append({})
    try:
        for key, job in jobs:
            p = job()
            if p is not None:
                out[key] = p
    finally:
        _SEGMENT_CACHE.pop()
    return out
