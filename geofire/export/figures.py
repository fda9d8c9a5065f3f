"""Map-figure helpers for quicklooks (matplotlib, Agg backend): any stage may use them.

A geofire map figure has a title, a scale bar, a north arrow, a legend and a label saying
whether its inputs were synthetic or real (docs/architecture.md: synthetic inputs are labelled
as such on every output). Typical use::

    from geofire.export import figures as F

    fig, ax = F.map_axes(extent=grid.bounds, crs=grid.crs, title="Road condition")
    ax.imshow(arr, extent=F.imshow_extent(grid.bounds))
    F.add_scale_bar(ax)
    F.add_north_arrow(ax, crs=grid.crs)
    F.add_legend(ax, [F.line_handle("good road", "#1aaa32"), F.line_handle("poor road", "white")])
    F.label_inputs(fig, synthetic=True)
    F.save_figure(fig, run_dir / "quicklooks/roads.png")

Axes are in the map CRS (projected, metres); the scale bar assumes metres. The north arrow
points to true north: it is turned from grid north by the meridian convergence at the map
centre (pyproj ``Proj.get_factors``; about 0.7 degrees at the paper's site in UTM 48N).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from geofire.grid import atomic_output  # noqa: E402

__all__ = [
    "map_axes",
    "imshow_extent",
    "add_scale_bar",
    "add_north_arrow",
    "add_legend",
    "label_inputs",
    "patch_handle",
    "line_handle",
    "marker_handle",
    "nice_length",
    "true_north_angle",
    "save_figure",
    "COLOURS",
]

#: Matplotlib colours matching the QGIS styles (geofire.export.styles.PALETTE).
COLOURS = {
    "road_good": "#1aaa32",
    "road_poor": "#ffffff",
    "road_casing": "#6e6e6e",
    "fire": "#e61414",
    "burned": "#5a1e14",
    "smoke": "#9696a0",
    "route": "#003cdc",
    "route_static": "#6ea0ff",
    "start": "#145aff",
    "shelter": "#ffd700",
    "trigger": "#ff8c00",
}


def imshow_extent(bounds: Sequence[float]) -> tuple[float, float, float, float]:
    """``extent=`` for ``ax.imshow`` of a north-up raster with ``bounds`` (minx, miny, maxx, maxy)."""
    minx, miny, maxx, maxy = bounds
    return (minx, maxx, miny, maxy)


def map_axes(*, extent: Sequence[float], crs: Any = None, title: str = "", ax: Any = None,
             figsize: tuple[float, float] = (7.0, 7.0), facecolor: str = "white") -> tuple[Any, Any]:
    """A figure and axes for a map over ``extent`` (minx, miny, maxx, maxy) in ``crs``:
    equal aspect, ticks in km, title. Pass ``ax`` to set up an existing axes (subplots)."""
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    else:
        fig = ax.figure
    minx, miny, maxx, maxy = extent
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    ax.set_aspect("equal")
    ax.set_facecolor(facecolor)
    ax.tick_params(labelsize=7)
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:.1f}"))
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:.1f}"))
    unit = ""
    if crs is not None:
        from pyproj import CRS

        c = CRS.from_user_input(crs)
        auth = c.to_authority()
        unit = f" ({auth[0]}:{auth[1]})" if auth else ""
    ax.set_xlabel(f"easting, km{unit}", fontsize=7)
    ax.set_ylabel("northing, km", fontsize=7)
    if title:
        ax.set_title(title, fontsize=10)
    return fig, ax


def nice_length(span: float, fraction: float = 0.2) -> float:
    """A round length (1, 2 or 5 x 10^k) close to ``fraction`` of ``span``."""
    target = max(span * fraction, 1e-9)
    k = math.floor(math.log10(target))
    best = 10.0 ** k
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k <= target:
            best = m * 10.0 ** k
    return best


def add_scale_bar(ax: Any, *, length_m: float | None = None, location: tuple[float, float] = (0.05, 0.05),
                  segments: int = 2, color: str = "black") -> float:
    """Draw an alternating black/white scale bar of ``length_m`` (default: a round ~1/5 of the
    axes width) at ``location`` (axes fraction of its left end). Returns the length used."""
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
    ax.text(bx + length / 2, by + bh + 0.008 * h, label, ha="center", va="bottom", fontsize=7, color=color, zorder=22)
    return length


def true_north_angle(crs: Any, x: float, y: float) -> float:
    """Meridian convergence in degrees at map point (x, y): true north is this many degrees
    counter-clockwise of grid north (0 for a geographic CRS)."""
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
                    size: float = 0.08, color: str = "black") -> float:
    """Draw a north arrow at ``location`` (axes fraction), turned to true north when ``crs``
    is given. Returns the angle used (degrees counter-clockwise from up)."""
    angle = 0.0
    if crs is not None:
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        angle = true_north_angle(crs, (x0 + x1) / 2, (y0 + y1) / 2)
    a = math.radians(angle)
    dx, dy = -math.sin(a) * size, math.cos(a) * size
    x, y = location
    from matplotlib.patches import FancyBboxPatch

    ax.add_patch(FancyBboxPatch((x - 0.03, y - size / 2 - 0.01), 0.06, size * 1.3 + 0.02, transform=ax.transAxes,
                                boxstyle="round,pad=0.005", facecolor="white", edgecolor="none", alpha=0.75,
                                zorder=21))
    ax.annotate("", xy=(x + dx / 2, y + dy / 2), xytext=(x - dx / 2, y - dy / 2), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>,head_width=0.35,head_length=0.7", "color": color, "lw": 1.6},
                zorder=22)
    ax.text(x + dx * 0.68, y + dy * 0.68, "N", transform=ax.transAxes, ha="center", va="center",
            fontsize=9, fontweight="bold", color=color, zorder=22,
            )
    return angle


def patch_handle(label: str, color: Any, *, edgecolor: str = "none", alpha: float = 1.0) -> Patch:
    return Patch(facecolor=color, edgecolor=edgecolor, alpha=alpha, label=label)


def line_handle(label: str, color: str, *, lw: float = 2.0, ls: str = "-", casing: str | None = None) -> Any:
    if casing:
        from matplotlib import patheffects

        h = Line2D([], [], color=color, lw=lw, ls=ls, label=label)
        h.set_path_effects([patheffects.Stroke(linewidth=lw + 1.5, foreground=casing), patheffects.Normal()])
        return h
    return Line2D([], [], color=color, lw=lw, ls=ls, label=label)


def marker_handle(label: str, color: str, *, marker: str = "o", size: float = 8, edgecolor: str = "black") -> Line2D:
    return Line2D([], [], color="none", marker=marker, markersize=size, markerfacecolor=color,
                  markeredgecolor=edgecolor, label=label)


def add_legend(ax: Any, handles: Sequence[Any], *, loc: str = "upper left", fontsize: float = 7,
               title: str | None = None, outside: bool = False) -> Any:
    """A framed legend from handles (:func:`patch_handle`, :func:`line_handle`, ...). Dark map
    backgrounds still read: the frame is opaque light grey. ``outside`` puts it right of the
    axes, so it hides nothing of the map."""
    kw: dict[str, Any] = {"loc": loc}
    if outside:
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    leg = ax.legend(handles=list(handles), fontsize=fontsize, title=title, title_fontsize=fontsize,
                    framealpha=0.9, facecolor="#f2f2f2", edgecolor="#888888", **kw)
    leg.set_zorder(30)
    return leg


def label_inputs(fig_or_ax: Any, *, synthetic: bool, source: str = "") -> Any:
    """Stamp the figure with whether its inputs are synthetic or real (and their source)."""
    fig = getattr(fig_or_ax, "figure", None) or fig_or_ax
    if synthetic:
        text, fc, col = "SYNTHETIC INPUTS - not an observation of a real fire", "#fff0f0", "#b00000"
    else:
        text, fc, col = "Real data", "#f0fff0", "#006000"
    if source:
        text += f" | {source}"
    return fig.text(0.5, 0.005, text, ha="center", va="bottom", fontsize=7, color=col,
                    bbox={"boxstyle": "round,pad=0.25", "facecolor": fc, "edgecolor": col, "linewidth": 0.6})


def save_figure(fig: Any, path: str | os.PathLike[str], *, dpi: int = 120) -> Path:
    """Save ``fig`` as PNG atomically and close it."""
    dst = Path(path)
    with atomic_output(dst) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return dst
