"""One cartography for every geofire map figure (matplotlib, Agg backend).

Every PNG and GIF quicklook - the export step's ``quicklooks/map_*`` and the images the stages
draw on the way (``routes.png``, ``road_graph.png``, ``fire_spread_*.png``, ``evacuation.png``) -
is drawn with these helpers, so they read alike:

* axes in the map CRS, ticks in km without offsets (:func:`map_axes`);
* a title naming the place and the valid time, date and time in UTC (:func:`map_title`);
* the same colours as the QGIS styles and the web map (:data:`COLOURS`): routes blue, shelters
  yellow, roads green (good) / white (poor); the fire by arrival time on one ramp, dark red
  (early) to pale yellow (late) (:data:`FIRE_RAMP`, ColorBrewer YlOrRd), read off a colour bar
  (:func:`add_fire_colorbar`), never off a legend patch;
* people without a safe route ringed in red, as on the web map (:func:`draw_evacuees`), and a
  legend that counts them instead of listing them;
* a scale bar (:func:`add_scale_bar`), a north arrow turned to true north by the meridian
  convergence at the map centre (:func:`add_north_arrow`);
* the "SYNTHETIC INPUTS" / "Real data" stamp (:func:`label_inputs`) in a band below everything
  else, placed when the figure is saved (:func:`save_figure`, :class:`FrameMaker`).

Typical use::

    from geofire import cartography as C

    fig, ax = C.map_axes(extent=grid.bounds, crs=grid.crs,
                         title=C.map_title("Jinyun", "fire at +60 min", when))
    im = C.draw_fire(ax, arrival_min, grid.bounds, until=60.0, norm=C.fire_norm(0.0, 360.0))
    C.add_fire_colorbar(ax, im, reference_time=ref)
    C.add_scale_bar(ax)
    C.add_north_arrow(ax, crs=grid.crs)
    C.label_inputs(fig, synthetic=True)
    C.save_figure(fig, run_dir / "quicklooks/fire.png")

Axes are in a projected CRS (metres); the scale bar assumes metres. This module is part of the
geo core: the stages' plotters and the export step both import it (``geofire.export.figures``
re-exports it under its older name).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from numpy.typing import ArrayLike

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from geofire.grid import atomic_output  # noqa: E402

__all__ = [
    "COLOURS",
    "FIRE_RAMP",
    "QUEUE_CLASSES",
    "ROAD_CLASSES",
    "STAMP_GID",
    "map_axes",
    "map_title",
    "utc",
    "imshow_extent",
    "add_lines",
    "road_segments",
    "draw_roads",
    "road_handles",
    "fire_cmap",
    "fire_norm",
    "draw_fire",
    "add_colorbar",
    "add_fire_colorbar",
    "evacuee_classes",
    "draw_evacuees",
    "draw_shelters",
    "add_scale_bar",
    "add_north_arrow",
    "add_legend",
    "label_inputs",
    "place_label",
    "legible",
    "patch_handle",
    "line_handle",
    "marker_handle",
    "nice_length",
    "true_north_angle",
    "save_figure",
    "FrameMaker",
]

#: Matplotlib colours matching the QGIS styles (``geofire.export.styles.PALETTE``) and the web map.
COLOURS = {
    "road_good": "#1aaa32",
    "road_poor": "#ffffff",
    "road_casing": "#6e6e6e",
    "road_other": "#969696",
    "fire": "#e61414",
    "fire_outline": "#8c0000",
    "burned": "#5a1e14",
    "smoke": "#9696a0",
    "route": "#003cdc",
    "route_static": "#6ea0ff",
    "start": "#145aff",
    "shelter": "#ffd700",
    "trigger": "#ff8c00",
    "trapped": "#c80000",
}

#: The fire ramp: arrival time from dark red (early) to pale yellow (late); ColorBrewer YlOrRd
#: without its palest class, the ramp of the QGIS arrival-raster and isochrone styles
#: (``geofire.export.styles.YLORRD``).
FIRE_RAMP = ("#800026", "#bd0026", "#e31a1c", "#fc4e2a", "#fd8d3c", "#feb24c", "#fed976")

#: Road load classes (mean halted vehicles per road and interval): lower bound, upper bound,
#: label, colour, line width in points; the classes of the ``road_load`` QGIS style.
QUEUE_CLASSES = ((-0.5, 0.5, "free flow (< 0.5 halted)", "#1a9641", 0.5),
                 (0.5, 2.0, "0.5 - 2 vehicles halted", "#fed976", 0.9),
                 (2.0, 5.0, "2 - 5 halted", "#fd8d3c", 1.3),
                 (5.0, 20.0, "5 - 20 halted", "#e31a1c", 1.8),
                 (20.0, 1e9, "jam: > 20 halted", "#800026", 2.4))

#: Road condition -> (legend label, colour), in legend order.
ROAD_CLASSES = {"good": ("good road", COLOURS["road_good"]), "poor": ("poor road", COLOURS["road_poor"]),
                "unknown": ("condition unknown", COLOURS["road_other"])}

#: ``gid`` of the synthetic/real stamp (:func:`label_inputs`).
STAMP_GID = "geofire-inputs-label"

#: Evacuee classes: key -> (legend wording after the count, marker face, edge, size pt, edge width pt).
_EVACUEE_STYLE = {
    "safe": ("with a safe route", COLOURS["start"], "white", 7.0, 1.2),
    "no_route": ("without a safe route (shelter in place)", COLOURS["start"], COLOURS["trapped"], 10.0, 2.6),
    "trapped": ("trapped (no route, no refuge)", "black", COLOURS["trapped"], 10.0, 2.6),
}


# ---- titles and axes ---------------------------------------------------------------------------


def utc(when: datetime) -> str:
    """``2022-08-24 06:00 UTC``: a time as the map titles write it.

    Parameters
    ----------
    when : datetime
        The time; a naive one is taken as UTC.

    Returns
    -------
    str
    """
    t = when if when.tzinfo else when.replace(tzinfo=UTC)
    return f"{t.astimezone(UTC):%Y-%m-%d %H:%M} UTC"


def map_title(name: str, what: str, when: datetime | None) -> str:
    """A map title: the place (or workflow) name, what the map shows, the valid time.

    Parameters
    ----------
    name : str
        The place or workflow name ("" for none).
    what : str
        What the map shows, e.g. ``"fire at +60 min"``.
    when : datetime or None
        The valid time (None: left out).

    Returns
    -------
    str
        E.g. ``"Jinyun: fire at +60 min, 2022-08-24 06:00 UTC"``.
    """
    head = f"{name}: {what}" if name else what[:1].upper() + what[1:]
    return f"{head}, {utc(when)}" if when is not None else head


def imshow_extent(bounds: Sequence[float]) -> tuple[float, float, float, float]:
    """``extent=`` for ``ax.imshow`` of a north-up raster.

    Parameters
    ----------
    bounds : sequence of float
        (minx, miny, maxx, maxy).

    Returns
    -------
    tuple of float
        (minx, maxx, miny, maxy).
    """
    minx, miny, maxx, maxy = bounds
    return (minx, maxx, miny, maxy)


def _km(v: float, _pos: Any = None) -> str:
    return f"{v / 1000:.1f}"


def map_axes(*, extent: Sequence[float], crs: Any = None, title: str = "", ax: Any = None,
             figsize: tuple[float, float] = (7.0, 7.0), facecolor: str = "white",
             fontsize: float = 7) -> tuple[Any, Any]:
    """A figure and axes for a map: equal aspect, ticks in km (no offset, no ``1e6``), title.

    Parameters
    ----------
    extent : sequence of float
        (minx, miny, maxx, maxy) in ``crs``.
    crs : Any, optional
        The map CRS (named in the x-axis label).
    title : str, optional
        The axes title.
    ax : matplotlib Axes, optional
        Set up this axes (subplots) instead of a new figure.
    figsize : tuple of float, optional
        Size of a new figure, inches.
    facecolor : str, optional
        Map background.
    fontsize : float, optional
        Tick and axis label size, points (the title is 3 points larger).

    Returns
    -------
    tuple
        (figure, axes).
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    else:
        fig = ax.figure
    minx, miny, maxx, maxy = extent
    if maxx <= minx:
        minx, maxx = minx - 50.0, maxx + 50.0
    if maxy <= miny:
        miny, maxy = miny - 50.0, maxy + 50.0
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    ax.set_aspect("equal")
    ax.set_facecolor(facecolor)
    ax.tick_params(labelsize=fontsize)
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_km))
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_km))
    unit = ""
    if crs is not None:
        from pyproj import CRS

        auth = CRS.from_user_input(crs).to_authority()
        unit = f" ({auth[0]}:{auth[1]})" if auth else ""
    ax.set_xlabel(f"easting, km{unit}", fontsize=fontsize)
    ax.set_ylabel("northing, km", fontsize=fontsize)
    if title:
        ax.set_title(title, fontsize=fontsize + 3)
    return fig, ax


# ---- lines, roads ------------------------------------------------------------------------------


def add_lines(ax: Any, segments: Sequence[np.ndarray], *, color: Any, lw: float, ls: str = "-", zorder: float = 4,
              alpha: float = 1.0, label: str = "_nolegend_") -> Any:
    """Draw many lines as one ``LineCollection`` (fast: one artist, not one per feature).

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    segments : sequence of ndarray
        One (n, 2) array of map coordinates per line.
    color : Any
        Line colour.
    lw : float
        Width, points.
    ls : str, optional
        Line style.
    zorder : float, optional
        Drawing order.
    alpha : float, optional
        Opacity.
    label : str, optional
        The artist's label (the legend entry it stands for).

    Returns
    -------
    LineCollection or None
        None when there is nothing to draw.
    """
    from matplotlib.collections import LineCollection

    if not len(segments):
        return None
    lc = LineCollection(list(segments), colors=color, linewidths=lw, linestyles=ls, zorder=zorder, alpha=alpha,
                        capstyle="round", joinstyle="round", label=label)
    ax.add_collection(lc)
    return lc


def road_segments(geoms: Any, conditions: Sequence[Any] | None = None) -> dict[str, list[np.ndarray]]:
    """Road lines grouped by condition class (``good``, ``poor``, ``unknown``).

    Parameters
    ----------
    geoms : iterable of shapely geometries
        The roads (LineString or MultiLineString).
    conditions : sequence, optional
        Condition per road (text containing ``good``, ``poor`` or ``bad``; anything else is
        ``unknown``); None: every road ``good``.

    Returns
    -------
    dict of str to list of ndarray
    """
    out: dict[str, list[np.ndarray]] = {}
    conds = conditions if conditions is not None else ["good"] * len(list(geoms))
    for g, c in zip(geoms, conds, strict=True):
        if g is None or g.is_empty:
            continue
        text = str(c).lower()
        key = "good" if "good" in text else "poor" if ("poor" in text or "bad" in text) else "unknown"
        for part in getattr(g, "geoms", [g]):
            out.setdefault(key, []).append(np.asarray(part.coords)[:, :2])
    return out


def _road_label(key: str, counts: Mapping[str, int] | None) -> str:
    label = ROAD_CLASSES[key][0]
    return f"{label} ({counts[key]})" if counts is not None and key in counts else label


def draw_roads(ax: Any, segments: Mapping[str, Sequence[np.ndarray]], *, lw: float = 1.6, zorder: float = 4,
               poor_casing: str = COLOURS["road_casing"], counts: Mapping[str, int] | None = None) -> None:
    """Roads by condition, as the paper's Figs. 1 and 7: green good, white poor (cased), grey unknown.

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    segments : mapping of str to sequence of ndarray
        :func:`road_segments`.
    lw : float, optional
        Line width, points.
    zorder : float, optional
        Drawing order.
    poor_casing : str, optional
        The casing of the white (poor) roads.
    counts : mapping of str to int, optional
        Roads per class, written in the artists' labels (as in :func:`road_handles`).
    """
    poor = segments.get("poor", [])
    add_lines(ax, poor, color=poor_casing, lw=lw + 1.2, zorder=zorder)
    add_lines(ax, poor, color=ROAD_CLASSES["poor"][1], lw=lw, zorder=zorder + 0.1, label=_road_label("poor", counts))
    add_lines(ax, segments.get("unknown", []), color=ROAD_CLASSES["unknown"][1], lw=lw, zorder=zorder,
              label=_road_label("unknown", counts))
    add_lines(ax, segments.get("good", []), color=ROAD_CLASSES["good"][1], lw=lw, zorder=zorder + 0.2,
              label=_road_label("good", counts))


def road_handles(classes: Sequence[str] = ("good", "poor"), *, counts: Mapping[str, int] | None = None,
                 poor_casing: str = COLOURS["road_casing"]) -> list[Any]:
    """Legend entries of :func:`draw_roads`.

    Parameters
    ----------
    classes : sequence of str, optional
        The classes to list (``good``, ``poor``, ``unknown``), in :data:`ROAD_CLASSES` order.
    counts : mapping of str to int, optional
        Roads per class, added to the labels.
    poor_casing : str, optional
        The casing of the white (poor) roads.

    Returns
    -------
    list
    """
    out = []
    for key in ROAD_CLASSES:
        if key in classes:
            out.append(line_handle(_road_label(key, counts), ROAD_CLASSES[key][1],
                                   casing=poor_casing if key == "poor" else None))
    return out


# ---- the fire ramp -----------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def fire_cmap() -> Any:
    """The fire arrival colour map (:data:`FIRE_RAMP`; masked cells transparent).

    Returns
    -------
    matplotlib.colors.LinearSegmentedColormap
    """
    from matplotlib.colors import LinearSegmentedColormap

    cmap = LinearSegmentedColormap.from_list("geofire_fire", list(FIRE_RAMP), N=256)
    return cmap.with_extremes(bad=(0.0, 0.0, 0.0, 0.0))


def fire_norm(lo: float, hi: float) -> Any:
    """The normalisation of the fire ramp: from ``min(lo, 0)`` to ``hi`` minutes.

    Parameters
    ----------
    lo : float
        Earliest arrival shown, minutes since the reference time (negative: before it).
    hi : float
        Latest arrival shown (the horizon), minutes.

    Returns
    -------
    matplotlib.colors.Normalize
    """
    from matplotlib.colors import Normalize

    lo = min(float(lo), 0.0) if math.isfinite(lo) else 0.0
    hi = float(hi) if math.isfinite(hi) else lo + 60.0
    return Normalize(vmin=lo, vmax=max(hi, lo + 1.0))


def draw_fire(ax: Any, arrival_min: np.ndarray, bounds: Sequence[float], *, norm: Any, until: float | None = None,
              alpha: float = 1.0, zorder: float = 3) -> Any:
    """The fire by arrival time on the fire ramp: where it has arrived by ``until`` minutes.

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    arrival_min : ndarray
        Fire arrival, minutes since the reference time (NaN: never), north-up.
    bounds : sequence of float
        The raster's (minx, miny, maxx, maxy).
    norm : matplotlib.colors.Normalize
        :func:`fire_norm` (the same for every map of a figure, so a colour is one time).
    until : float, optional
        Show arrivals up to this time only (None: all).
    alpha : float, optional
        Opacity (1: the colours of the colour bar exactly).
    zorder : float, optional
        Drawing order.

    Returns
    -------
    matplotlib.image.AxesImage
        The mappable for :func:`add_fire_colorbar`.
    """
    a = np.asarray(arrival_min, dtype="float32")
    shown = np.isfinite(a) if until is None else np.isfinite(a) & (a <= until)
    return ax.imshow(np.ma.masked_where(~shown, a), extent=imshow_extent(bounds), cmap=fire_cmap(), norm=norm,
                     interpolation="nearest", alpha=alpha, zorder=zorder, origin="upper")


def add_colorbar(ax: Any, mappable: Any, *, label: str, fontsize: float = 7,
                 rect: tuple[float, float, float, float] = (1.04, 0.0, 0.035, 0.42)) -> Any:
    """A colour bar outside the map, right of it below the legend (it hides nothing of the map).

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    mappable : matplotlib ScalarMappable
        What the map draws (the bar shows its colour map, norm and opacity).
    label : str
        The bar's label.
    fontsize : float, optional
        Label and tick size, points.
    rect : tuple of float, optional
        Position and size in axes fractions (x0, y0, width, height).

    Returns
    -------
    matplotlib.colorbar.Colorbar
    """
    cax = ax.inset_axes(list(rect))
    cb = ax.figure.colorbar(mappable, cax=cax)
    cb.set_label(label, fontsize=fontsize)
    cb.ax.tick_params(labelsize=fontsize)
    return cb


def add_fire_colorbar(ax: Any, mappable: Any, *, reference_time: datetime | None = None,
                      fontsize: float = 7, rect: tuple[float, float, float, float] = (1.04, 0.0, 0.035, 0.42)) -> Any:
    """The colour bar of the fire ramp, in minutes (hours beyond 10 h) after the reference time.

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    mappable : matplotlib ScalarMappable
        :func:`draw_fire` (or a collection on the fire ramp).
    reference_time : datetime, optional
        The clock origin of the arrival times (named in the label).
    fontsize : float, optional
        Label and tick size, points.
    rect : tuple of float, optional
        Position and size in axes fractions.

    Returns
    -------
    matplotlib.colorbar.Colorbar
    """
    norm = mappable.norm
    hours = (norm.vmax - norm.vmin) > 600.0
    since = utc(reference_time) if reference_time is not None else "the reference time"
    cb = add_colorbar(ax, mappable, label=f"fire arrival, {'h' if hours else 'min'} after\n{since}",
                      fontsize=fontsize, rect=rect)
    if hours:  # ticks on whole hours, 1 to 48 h apart
        span_h = (norm.vmax - norm.vmin) / 60.0
        step = next((h for h in (1, 2, 3, 6, 12, 24) if span_h / h <= 7), 48)
        cb.ax.yaxis.set_major_locator(matplotlib.ticker.MultipleLocator(step * 60.0))
        cb.ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 60:.0f}"))
    return cb


# ---- people and shelters -----------------------------------------------------------------------


def evacuee_classes(status: ArrayLike, refuge: ArrayLike | None = None) -> np.ndarray:
    """The map class of each evacuee: ``safe`` (a safe route), ``no_route`` (none, but a
    shelter-in-place point) or ``trapped`` (no route and no refuge).

    Parameters
    ----------
    status : sequence
        The routing status per evacuee (``ok`` = a safe route; anything else = none).
    refuge : sequence, optional
        The shelter-in-place point per evacuee ("" or None: none); None: not known, every
        evacuee without a route is ``no_route``.

    Returns
    -------
    ndarray of str
    """
    st = np.asarray([str(s) for s in np.asarray(status, dtype=object).ravel()], dtype=object)
    out = np.where(st == "ok", "safe", "no_route").astype(object)
    if refuge is not None:
        has = np.asarray([r is not None and str(r).strip() not in ("", "nan", "None", "<NA>")
                          for r in np.asarray(refuge, dtype=object).ravel()], dtype=bool)
        out[(out == "no_route") & ~has] = "trapped"
    return out


def _evacuee_label(key: str, n: int, noun: str) -> str:
    wording = _EVACUEE_STYLE[key][0]
    return f"{n} {noun} {wording}" if noun else f"{n} {wording}"


def draw_evacuees(ax: Any, x: ArrayLike, y: ArrayLike, classes: ArrayLike, *, zorder: float = 10,
                  noun: str = "") -> list[Any]:
    """People to evacuate, one scatter per class: blue dots, ringed in red without a safe route
    (the web map's symbols).

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    x, y : sequence of float
        Their positions.
    classes : sequence of str
        :func:`evacuee_classes`.
    zorder : float, optional
        Drawing order.
    noun : str, optional
        Word after the count in the legend (e.g. ``"travellers"``).

    Returns
    -------
    list
        The legend handles, one per class present, labelled with its count
        (``"12 with a safe route"``); the scatter of class ``k`` has the gid ``evacuees-k``.
    """
    xs, ys, cl = np.asarray(x, float), np.asarray(y, float), np.asarray(classes, dtype=object)
    handles = []
    for key, (_, face, edge, size, width) in _EVACUEE_STYLE.items():
        sel = cl == key
        n = int(sel.sum())
        if not n:
            continue
        label = _evacuee_label(key, n, noun)
        ax.scatter(xs[sel], ys[sel], s=size ** 2, c=face, edgecolors=edge, linewidths=width, zorder=zorder,
                   label=label, gid=f"evacuees-{key}")
        handles.append(marker_handle(label, face, size=size, edgecolor=edge, edgewidth=width))
    return handles


def draw_shelters(ax: Any, x: ArrayLike, y: ArrayLike, *, zorder: float = 9) -> list[Any]:
    """Shelters: yellow circles (the paper's destination symbol).

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    x, y : sequence of float
        Their positions.
    zorder : float, optional
        Drawing order.

    Returns
    -------
    list
        The legend handle (none without shelters).
    """
    if not np.size(x):
        return []
    label = "shelter"
    ax.scatter(x, y, s=9.0 ** 2, c=COLOURS["shelter"], edgecolors="black", linewidths=1.0, zorder=zorder,
               label=label)
    return [marker_handle(label, COLOURS["shelter"], size=9.0, edgecolor="black", edgewidth=1.0)]


# ---- map furniture -----------------------------------------------------------------------------


def nice_length(span: float, fraction: float = 0.2) -> float:
    """A round length (1, 2 or 5 x 10^k) close to ``fraction`` of ``span``.

    Parameters
    ----------
    span : float
        The map width.
    fraction : float, optional
        The share of it to aim for.

    Returns
    -------
    float
    """
    target = max(span * fraction, 1e-9)
    k = math.floor(math.log10(target))
    best = 10.0 ** k
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k <= target:
            best = m * 10.0 ** k
    return best


def add_scale_bar(ax: Any, *, length_m: float | None = None, location: tuple[float, float] = (0.05, 0.05),
                  segments: int = 2, color: str = "black", fontsize: float = 7) -> float:
    """An alternating black/white scale bar on a light box.

    Parameters
    ----------
    ax : matplotlib Axes
        The map (metres).
    length_m : float, optional
        Its length (default: a round ~1/5 of the axes width).
    location : tuple of float, optional
        Its left end, axes fraction.
    segments : int, optional
        Alternating segments.
    color : str, optional
        Bar and text colour.
    fontsize : float, optional
        Label size, points.

    Returns
    -------
    float
        The length used, metres.
    """
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    w, h = x1 - x0, y1 - y0
    length = float(length_m or nice_length(w))
    bx, by = x0 + location[0] * w, y0 + location[1] * h
    bh = 0.012 * h
    seg = length / segments
    ax.add_patch(Rectangle((bx - 0.01 * w, by - 0.012 * h), length + 0.02 * w, bh + 0.055 * h,
                           facecolor="white", edgecolor="none", alpha=0.75, zorder=20))
    for i in range(segments):
        ax.add_patch(Rectangle((bx + i * seg, by), seg, bh, facecolor=color if i % 2 == 0 else "white",
                               edgecolor=color, linewidth=0.8, zorder=21))
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.text(bx + length / 2, by + bh + 0.008 * h, label, ha="center", va="bottom", fontsize=fontsize, color=color,
            zorder=22)
    return length


def true_north_angle(crs: Any, x: float, y: float) -> float:
    """Meridian convergence at a map point: true north is this many degrees counter-clockwise
    of grid north (0 for a geographic CRS).

    Parameters
    ----------
    crs : Any
        The map CRS.
    x, y : float
        The point, map coordinates.

    Returns
    -------
    float
        Degrees.
    """
    from pyproj import CRS

    return _convergence(CRS.from_user_input(crs).to_wkt(), round(float(x), 0), round(float(y), 0))


@functools.lru_cache(maxsize=64)
def _convergence(wkt: str, x: float, y: float) -> float:
    from pyproj import CRS, Proj, Transformer

    c = CRS.from_wkt(wkt)
    if not c.is_projected:
        return 0.0
    lon, lat = Transformer.from_crs(c, "EPSG:4326", always_xy=True).transform(x, y)
    try:
        return float(Proj(c).get_factors(lon, lat).meridian_convergence)
    except Exception:  # pragma: no cover - exotic projections
        return 0.0


def add_north_arrow(ax: Any, *, crs: Any = None, location: tuple[float, float] = (0.93, 0.86),
                    size: float = 0.08, color: str = "black", fontsize: float = 9) -> float:
    """A north arrow on a light box, turned to true north when ``crs`` is given.

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    crs : Any, optional
        The map CRS (None: the arrow points up, grid north).
    location : tuple of float, optional
        Its centre, axes fraction.
    size : float, optional
        Its length, axes fraction.
    color : str, optional
        Arrow and letter colour.
    fontsize : float, optional
        Size of the "N", points.

    Returns
    -------
    float
        The angle used, degrees counter-clockwise from up.
    """
    from matplotlib.patches import FancyBboxPatch

    angle = 0.0
    if crs is not None:
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        angle = true_north_angle(crs, (x0 + x1) / 2, (y0 + y1) / 2)
    a = math.radians(angle)
    dx, dy = -math.sin(a) * size, math.cos(a) * size
    x, y = location
    ax.add_patch(FancyBboxPatch((x - 0.03, y - size / 2 - 0.01), 0.06, size * 1.3 + 0.02, transform=ax.transAxes,
                                boxstyle="round,pad=0.005", facecolor="white", edgecolor="none", alpha=0.75,
                                zorder=21))
    ax.annotate("", xy=(x + dx / 2, y + dy / 2), xytext=(x - dx / 2, y - dy / 2), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>,head_width=0.35,head_length=0.7", "color": color, "lw": 1.6},
                zorder=22)
    ax.text(x + dx * 0.68, y + dy * 0.68, "N", transform=ax.transAxes, ha="center", va="center",
            fontsize=fontsize, fontweight="bold", color=color, zorder=22)
    return angle


def patch_handle(label: str, color: Any, *, edgecolor: str = "none", alpha: float = 1.0) -> Patch:
    """A legend entry for an area.

    Parameters
    ----------
    label : str
        Its text.
    color : Any
        Fill colour (the one the map uses).
    edgecolor : str, optional
        Outline colour.
    alpha : float, optional
        Opacity (the one the map uses).

    Returns
    -------
    matplotlib.patches.Patch
    """
    return Patch(facecolor=color, edgecolor=edgecolor, alpha=alpha, label=label)


def line_handle(label: str, color: str, *, lw: float = 2.0, ls: str = "-", casing: str | None = None) -> Any:
    """A legend entry for a line, optionally cased.

    Parameters
    ----------
    label : str
        Its text.
    color : str
        Line colour.
    lw : float, optional
        Width, points.
    ls : str, optional
        Line style.
    casing : str, optional
        Colour of a casing drawn under the line.

    Returns
    -------
    matplotlib.lines.Line2D
    """
    h = Line2D([], [], color=color, lw=lw, ls=ls, label=label)
    if casing:
        from matplotlib import patheffects

        h.set_path_effects([patheffects.Stroke(linewidth=lw + 1.5, foreground=casing), patheffects.Normal()])
    return h


def marker_handle(label: str, color: str, *, marker: str = "o", size: float = 8, edgecolor: str = "black",
                  edgewidth: float = 1.0) -> Line2D:
    """A legend entry for a point symbol.

    Parameters
    ----------
    label : str
        Its text.
    color : str
        Fill colour.
    marker : str, optional
        Matplotlib marker.
    size : float, optional
        Marker size, points.
    edgecolor : str, optional
        Outline colour.
    edgewidth : float, optional
        Outline width, points.

    Returns
    -------
    matplotlib.lines.Line2D
    """
    return Line2D([], [], color="none", marker=marker, markersize=size, markerfacecolor=color,
                  markeredgecolor=edgecolor, markeredgewidth=edgewidth, label=label)


def add_legend(ax: Any, handles: Sequence[Any], *, loc: str = "upper left", fontsize: float = 7,
               title: str | None = None, outside: bool = False) -> Any:
    """A framed legend (opaque light grey frame: it reads on dark maps too).

    Parameters
    ----------
    ax : matplotlib Axes
        The map.
    handles : sequence
        :func:`patch_handle`, :func:`line_handle`, :func:`marker_handle`, ...
    loc : str, optional
        Where inside the axes.
    fontsize : float, optional
        Text size, points.
    title : str, optional
        Legend title.
    outside : bool, optional
        Right of the axes instead, so it hides nothing of the map.

    Returns
    -------
    matplotlib.legend.Legend
    """
    kw: dict[str, Any] = {"loc": loc}
    if outside:
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    leg = ax.legend(handles=list(handles), fontsize=fontsize, title=title, title_fontsize=fontsize,
                    framealpha=0.9, facecolor="#f2f2f2", edgecolor="#888888", **kw)
    leg.set_zorder(30)
    return leg


# ---- the synthetic / real stamp ----------------------------------------------------------------


def label_inputs(fig_or_ax: Any, *, synthetic: bool, source: str = "", fontsize: float = 7) -> Any:
    """Stamp the figure with whether its inputs are synthetic or real (and their source).

    The stamp goes in a band below everything else in the figure when it is saved
    (:func:`place_label`), so it covers no map, axis label or legend.

    Parameters
    ----------
    fig_or_ax : matplotlib Figure or Axes
        The figure (or one of its axes).
    synthetic : bool
        Synthetic inputs ("SYNTHETIC INPUTS - not an observation of a real fire") or real.
    source : str, optional
        Appended after a bar.
    fontsize : float, optional
        Text size, points.

    Returns
    -------
    matplotlib.text.Text
    """
    fig = getattr(fig_or_ax, "figure", None) or fig_or_ax
    if synthetic:
        text, fc, col = "SYNTHETIC INPUTS - not an observation of a real fire", "#fff0f0", "#b00000"
    else:
        text, fc, col = "Real data", "#f0fff0", "#006000"
    if source:
        text += f" | {source}"
    return fig.text(0.5, 0.0, text, ha="center", va="top", fontsize=fontsize, color=col, gid=STAMP_GID,
                    bbox={"boxstyle": "round,pad=0.25", "facecolor": fc, "edgecolor": col, "linewidth": 0.6})


def place_label(fig: Any, *, gap_in: float = 0.08) -> Any:
    """Move the stamp of :func:`label_inputs` just below the figure's content.

    Parameters
    ----------
    fig : matplotlib Figure
        The finished figure (called by :func:`save_figure` and :class:`FrameMaker`).
    gap_in : float, optional
        Space between the content and the stamp, inches.

    Returns
    -------
    matplotlib.transforms.Bbox
        What the figure shows, stamp included, in inches (the crop of the saved image).
    """
    from matplotlib.transforms import Bbox

    renderer = fig.canvas.get_renderer()
    stamps = [t for t in fig.texts if t.get_gid() == STAMP_GID]
    for s in stamps:
        s.set_visible(False)
    box = fig.get_tightbbox(renderer)  # inches
    y = box.y0 - gap_in
    to_inches = fig.dpi_scale_trans.inverted()
    for s in stamps:
        s.set_visible(True)
        s.set_position(((box.x0 + box.x1) / 2 / fig.get_figwidth(), y / fig.get_figheight()))
        ext = s.get_window_extent(renderer).transformed(to_inches)
        box = Bbox.union([box, ext])
        y = ext.y0 - gap_in
    return box


def legible(fig: Any, *, min_px: float, dpi: float) -> None:
    """Raise every text of the figure to at least ``min_px`` pixels at ``dpi`` (animation frames).

    Parameters
    ----------
    fig : matplotlib Figure
        The figure.
    min_px : float
        Smallest font size, pixels.
    dpi : float
        The resolution it is rendered at.
    """
    pt = min_px * 72.0 / dpi
    axes = list(fig.axes)
    axes += [c for ax in fig.axes for c in getattr(ax, "child_axes", [])]
    texts = list(fig.texts)
    for leg in [*fig.legends, *(ax.get_legend() for ax in axes)]:
        if leg is not None:
            texts += [*leg.get_texts(), leg.get_title()]
    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            # one tick is enough to read the size: every tick label of an axis has it (walking
            # the axes' children instead would make every tick)
            if axis.majorTicks and axis.majorTicks[0].label1.get_fontsize() < pt:
                axis.set_tick_params(labelsize=pt)
            texts.append(axis.label)
        texts += [*ax.texts, ax.title, ax._left_title, ax._right_title]
    for t in texts:
        if t.get_fontsize() < pt:
            t.set_fontsize(pt)


# ---- saving ------------------------------------------------------------------------------------


def save_figure(fig: Any, path: str | os.PathLike[str], *, dpi: int = 120, pad_in: float = 0.15) -> Path:
    """Save ``fig`` as PNG atomically (stamp placed, cropped to its content) and close it.

    Parameters
    ----------
    fig : matplotlib Figure
        The figure.
    path : path-like
        The PNG.
    dpi : int, optional
        Resolution.
    pad_in : float, optional
        Margin around the content, inches.

    Returns
    -------
    pathlib.Path
    """
    dst = Path(path)
    box = place_label(fig)  # the content's box: a crop like bbox_inches="tight", without its extra draw
    with atomic_output(dst) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches=box.padded(pad_in))
    plt.close(fig)
    return dst


def _fit(fig: Any, box: Any) -> None:
    """Resize ``fig`` to ``box`` (inches) and move its axes and texts with it: the figure is then
    exactly what ``savefig(bbox_inches=box)`` would crop, for drawing many frames on it."""
    w, h = fig.get_size_inches()
    nw, nh = box.width, box.height
    for ax in fig.axes:
        p = ax.get_position(original=True)
        ax.set_position([(p.x0 * w - box.x0) / nw, (p.y0 * h - box.y0) / nh, p.width * w / nw, p.height * h / nh])
    for t in fig.texts:
        x, y = t.get_position()
        t.set_position(((x * w - box.x0) / nw, (y * h - box.y0) / nh))
    fig.set_size_inches(nw, nh)


def _map_content(ax: Any) -> list[Any]:
    """What is drawn inside a map (and its title): the artists an animation redraws per frame."""
    from matplotlib.collections import Collection
    from matplotlib.image import AxesImage
    from matplotlib.spines import Spine
    from matplotlib.text import Text

    keep = (AxesImage, Collection, Line2D, Text, Patch)
    return [a for a in ax.get_children() if isinstance(a, keep) and not isinstance(a, Spine) and a is not ax.patch
            and a is not ax.get_legend()]


class FrameMaker:
    """Frames of an animation drawn on one figure: what stays (axes, ticks, legend, colour bar,
    stamp) is drawn once, the maps' content and titles again for every frame.

    Parameters
    ----------
    fig : matplotlib Figure
        The first frame, complete (stamp included).
    dpi : int
        Resolution of the frames.
    maps : sequence of matplotlib Axes
        The axes whose content changes between frames.
    pad_in : float, optional
        Margin around the content, inches.
    """

    def __init__(self, fig: Any, *, dpi: int, maps: Sequence[Any], pad_in: float = 0.15) -> None:
        self.fig = fig
        self.maps = list(maps)
        fig.set_dpi(dpi)
        _fit(fig, place_label(fig).padded(pad_in))
        for ax in self.maps:
            for a in _map_content(ax):
                a.set_animated(True)
        fig.canvas.draw()
        self._background = fig.canvas.copy_from_bbox(fig.bbox)

    def frame(self) -> Any:
        """Draw the maps as they are now over the fixed part.

        Returns
        -------
        PIL.Image.Image
            The frame, RGB.
        """
        from PIL import Image

        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for ax in self.maps:
            for a in sorted(_map_content(ax), key=lambda a: a.get_zorder()):
                a.set_animated(True)  # also those added since the first frame
                if a.get_visible():
                    ax.draw_artist(a)
        return Image.fromarray(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
