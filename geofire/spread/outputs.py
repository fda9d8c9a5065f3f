"""Spread outputs: isochrone polygons (QGIS temporal controller), PNG frames and a GIF."""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np

from geofire import layers as L
from geofire.grid import GeoGrid, atomic_output

__all__ = ["isochrones", "write_isochrones", "quicklook_frames", "FRAME_DPI", "FRAME_MIN_TEXT_PX"]

log = logging.getLogger(__name__)


def isochrones(arrival_min: np.ndarray, grid: GeoGrid, times_min: Sequence[float], reference_time: datetime,
               *, simplify_m: float | None = None):
    """One (multi)polygon per time ``t``: the area with ``arrival <= t``.

    Returns a GeoDataFrame (grid CRS) with ``minutes`` (since the reference time), ``valid_at``
    (ISO 8601 UTC string, e.g. ``2019-11-08T06:00:00Z``), ``area_ha`` and ``geometry``; empty
    times are skipped.
    """
    import geopandas as gpd
    import shapely
    from rasterio.features import shapes

    rows = []
    a = np.asarray(arrival_min, dtype="float64")
    for t in times_min:
        m = np.isfinite(a) & (a <= t)
        if not m.any():
            continue
        polys = [shapely.geometry.shape(g) for g, v in shapes(m.astype("uint8"), mask=m, transform=grid.transform)
                 if v == 1]
        geom = shapely.union_all(polys)
        if simplify_m:
            geom = geom.simplify(simplify_m, preserve_topology=True)
        when = reference_time + timedelta(minutes=float(t))
        rows.append({"minutes": float(t), "valid_at": when.strftime("%Y-%m-%dT%H:%M:%SZ"),
                     "area_ha": float(m.sum() * grid.res[0] * grid.res[1] / 1e4),
                     "geometry": shapely.geometry.MultiPolygon([geom]) if geom.geom_type == "Polygon" else geom})
    return gpd.GeoDataFrame(rows, columns=["minutes", "valid_at", "area_ha", "geometry"], geometry="geometry",
                            crs=grid.crs.to_wkt())


def write_isochrones(path: str | os.PathLike[str], gdf, *, layer: str = L.FIRE_ISOCHRONES) -> Path:
    """Write the isochrones as a GeoPackage layer atomically."""
    dst = Path(path)
    with atomic_output(dst) as tmp:
        gdf.to_file(tmp, layer=layer, driver="GPKG")
    return dst


#: Smallest text of the frames (they make the GIF too), pixels at :data:`FRAME_DPI`.
FRAME_MIN_TEXT_PX = 11.0
#: Resolution of the PNG frames.
FRAME_DPI = 100


def quicklook_frames(arrival_min: np.ndarray, grid: GeoGrid, times_min: Sequence[float],
                     out_dir: str | os.PathLike[str], reference_time: datetime, *, synthetic: bool = False,
                     prefix: str = "fire_spread", background: np.ndarray | None = None, max_pixels: int = 1200,
                     name: str = "") -> tuple[list[Path], Path | None]:
    """PNG frames of the fire by ``times_min`` and an animated GIF of them.

    Drawn with :mod:`geofire.cartography`, as the export's maps: the fire by arrival time on the
    fire ramp (dark red early, pale yellow late: the front is the palest), one scale for every
    frame (colour bar), ticks in km, scale bar, north arrow, a title with the valid time (UTC)
    and the synthetic/real stamp below the map. Every frame has one size.

    Parameters
    ----------
    arrival_min : ndarray
        Fire arrival, minutes since ``reference_time`` (NaN: never), on ``grid``.
    grid : GeoGrid
        Its grid.
    times_min : sequence of float
        The frames' times, minutes since ``reference_time``.
    out_dir : path-like
        Folder of ``<prefix>_NNN.png`` and ``<prefix>.gif``.
    reference_time : datetime
        The clock origin.
    synthetic : bool, optional
        Synthetic inputs (stamp).
    prefix : str, optional
        File name prefix.
    background : ndarray, optional
        A raster on ``grid`` shown underneath (greens, e.g. NDVI).
    max_pixels : int, optional
        Rasters larger than this on a side are subsampled for display.
    name : str, optional
        Place or workflow name (titles).

    Returns
    -------
    tuple
        (the PNG frames, the GIF or None without frames).
    """
    import matplotlib.pyplot as plt
    from PIL import Image

    from geofire import cartography as C

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    full = np.asarray(arrival_min, dtype="float32")
    finite = np.isfinite(full)
    norm = C.fire_norm(float(full[finite].min()) if finite.any() else 0.0,
                       float(full[finite].max()) if finite.any() else max(times_min, default=60.0))
    stride = max(1, int(np.ceil(max(full.shape) / max_pixels)))  # display resolution only
    a = full[::stride, ::stride] if stride > 1 else full
    if background is not None and stride > 1:
        background = np.asarray(background)[::stride, ::stride]
    times = [float(t) for t in times_min]
    if not times:
        return [], None

    def title(t: float) -> str:
        return C.map_title(name, f"fire at +{t:.0f} min", reference_time + timedelta(minutes=t))

    pt = FRAME_MIN_TEXT_PX * 72.0 / FRAME_DPI
    fig, ax = C.map_axes(extent=grid.bounds, crs=grid.crs, title=title(times[0]), facecolor="#202020",
                         figsize=(6.6, 6.0), fontsize=pt)
    if background is not None:
        ax.imshow(background, extent=C.imshow_extent(grid.bounds), cmap="Greens", alpha=0.6, zorder=1)
    fire = C.draw_fire(ax, a, grid.bounds, norm=norm, until=times[0], zorder=3)
    C.add_scale_bar(ax, fontsize=pt)
    C.add_north_arrow(ax, crs=grid.crs, fontsize=pt + 2)
    C.add_fire_colorbar(ax, fire, reference_time=reference_time, fontsize=pt, rect=(1.04, 0.0, 0.04, 0.6))
    C.label_inputs(fig, synthetic=synthetic, fontsize=pt)
    C.legible(fig, min_px=FRAME_MIN_TEXT_PX, dpi=FRAME_DPI)
    maker = C.FrameMaker(fig, dpi=FRAME_DPI, maps=[ax])
    frames: list[Path] = []
    images = []
    for i, t in enumerate(times):
        ax.title.set_text(title(t))
        fire.set_data(np.ma.masked_where(~(np.isfinite(a) & (a <= t)), a))
        img = maker.frame()
        p = out / f"{prefix}_{i:03d}.png"
        with atomic_output(p) as tmp:
            img.save(tmp, format="PNG")
        frames.append(p)
        images.append(img.convert("P", palette=Image.Palette.ADAPTIVE, colors=256))
    plt.close(fig)
    gif = out / f"{prefix}.gif"
    with atomic_output(gif) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=400, loop=0)
    return frames, gif
