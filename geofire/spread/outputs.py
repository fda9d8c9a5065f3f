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

__all__ = ["isochrones", "write_isochrones", "quicklook_frames"]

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


def quicklook_frames(arrival_min: np.ndarray, grid: GeoGrid, times_min: Sequence[float],
                     out_dir: str | os.PathLike[str], reference_time: datetime, *, synthetic: bool = False,
                     prefix: str = "fire_spread",
                     background: np.ndarray | None = None, max_pixels: int = 1200) -> tuple[list[Path], Path | None]:
    """PNG frames (burned by t in red, burning front in orange) and an animated GIF; rasters
    larger than ``max_pixels`` are subsampled for display."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a = np.asarray(arrival_min, dtype="float32")
    stride = max(1, int(np.ceil(max(a.shape) / max_pixels)))  # display resolution only
    if stride > 1:
        a = a[::stride, ::stride]
        if background is not None:
            background = np.asarray(background)[::stride, ::stride]
    minx, miny, maxx, maxy = grid.bounds
    frames: list[Path] = []
    prev = -np.inf
    for i, t in enumerate(times_min):
        fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
        if background is not None:
            ax.imshow(background, extent=(minx, maxx, miny, maxy), cmap="Greens", alpha=0.6)
        rgba = np.zeros((*a.shape, 4), dtype="uint8")
        burnt = np.isfinite(a) & (a <= t)
        front = burnt & (a > prev)
        rgba[burnt] = (140, 0, 0, 217)
        rgba[front] = (255, 140, 0, 255)
        ax.imshow(rgba, extent=(minx, maxx, miny, maxy), interpolation="nearest")
        when = (reference_time + timedelta(minutes=float(t))).strftime("%Y-%m-%d %H:%M UTC")
        title = f"fire spread {when} (+{t / 60:.1f} h)"
        if synthetic:
            title = "SYNTHETIC INPUTS - " + title
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"x ({grid.crs.to_string()})", fontsize=7)
        ax.tick_params(labelsize=6)
        p = out / f"{prefix}_{i:03d}.png"
        with atomic_output(p) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        frames.append(p)
        prev = t
    gif = None
    if frames:
        gif = out / f"{prefix}.gif"
        imgs = [Image.open(f).convert("P", palette=Image.Palette.ADAPTIVE) for f in frames]
        with atomic_output(gif) as tmp:
            imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:], duration=400, loop=0)
    return frames, gif
