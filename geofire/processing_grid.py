"""The processing grid of a run: the AOI grid, clipped to the satellite scene the run reads.

The AOI grid is the AOI bounds plus ``margin_m`` at ``resolution_m``, its pixel edges on
multiples of the resolution (:meth:`geofire.aoi.AOI.grid`). With a ``satellite`` section the
grid of the run is the part of it the post-fire scene covers: the extents of the scene's band
files, read from their headers (:func:`geofire.sentinel2.readers.scene_extents`), reprojected
into the processing CRS along densified edges and snapped *outwards* onto the AOI grid's pixel
lattice, so the clipped grid is an exact sub-window of the AOI grid (same pixel edges, same
resolution). A scene that covers the whole AOI grid leaves it as it is. For a mosaic (several
tiles of one pass, :mod:`geofire.sentinel2.mosaic`) the footprint is the union of the tiles'
that overlap the AOI grid.

:func:`workflow_grid` decides it once per run (the runner, ``geofire validate`` and the resource
guard call it); the runner hands the window to every step in
:attr:`geofire.stages.contract.RunSettings.grid_window`, and
:meth:`geofire.stages.contract.StepContext.grid` rebuilds the same grid from it without
reading anything.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geofire.errors import GeofireError, InputDataError
from geofire.grid import GeoGrid

if TYPE_CHECKING:
    from geofire.aoi import AOI
    from geofire.sentinel2.readers import SceneExtent

__all__ = ["ProcessingGrid", "clip_window", "processing_grid", "scene_bounds", "window_of", "workflow_grid"]

log = logging.getLogger(__name__)

#: A scene edge within this fraction of a pixel of a pixel edge counts as on it (no extra
#: column or row for the rounding of a reprojection).
_EDGE_TOL_PX = 1e-6

#: Points added along each edge when a scene's bounds are reprojected.
DENSIFY_PTS = 21

#: (col_off, row_off, width, height) of a window on the AOI grid, in pixels.
Window4 = tuple[int, int, int, int]


@dataclass(frozen=True)
class ProcessingGrid:
    """The grid of one run and how it relates to the AOI grid.

    Attributes
    ----------
    aoi
        The AOI (processing CRS).
    aoi_grid
        The AOI bounds plus ``margin_m`` at ``resolution_m``.
    window
        (col_off, row_off, width, height) of the run's grid on ``aoi_grid``, pixels; None when
        the run uses the whole of it.
    scene
        The scene the grid was clipped to (for messages), or None.
    """

    aoi: AOI
    aoi_grid: GeoGrid
    window: Window4 | None = None
    scene: str | None = None

    @property
    def clipped(self) -> bool:
        """Whether the run's grid is smaller than the AOI grid."""
        return self.window is not None

    @property
    def grid(self) -> GeoGrid:
        """The run's grid: ``aoi_grid``, or its ``window``."""
        if self.window is None:
            return self.aoi_grid
        from rasterio.windows import Window

        return self.aoi_grid.window_grid(Window(*self.window))

    def share_outside(self) -> float:
        """The share of the AOI that lies outside the run's grid.

        Returns
        -------
        float
            0 to 1: of the AOI polygon's area, or of the AOI grid's pixels for an AOI without
            area (a point or a line with a margin).
        """
        if self.window is None:
            return 0.0
        import shapely

        geom = self.aoi.geometry
        area = float(geom.area)
        if area > 0:
            inside = float(geom.intersection(shapely.box(*self.grid.bounds)).area)
            return min(1.0, max(0.0, 1.0 - inside / area))
        g = self.grid
        return 1.0 - (g.width * g.height) / (self.aoi_grid.width * self.aoi_grid.height)

    def notice(self, scene: str | None = None) -> str | None:
        """What the run's reader must know about the clipping, in words (None when not clipped).

        Parameters
        ----------
        scene
            Name of the scene for the message (default: :attr:`scene`'s file name).

        Returns
        -------
        str or None
            The AOI extends beyond the scene; the clipped extent (km, pixels) against the AOI
            grid's; the share of the AOI outside; and that fire and arrival times there are unknown.
        """
        if self.window is None:
            return None
        name = scene or (Path(self.scene).name if self.scene else "the satellite scene")
        g, a = self.grid, self.aoi_grid
        res = g.res[0]
        return (f"the AOI {self.aoi.name!r} extends beyond the satellite scene {name}: the processing grid is "
                f"clipped to the scene, {_km(g)} ({g.width} x {g.height} pixels at {res:g} m) instead of the "
                f"{_km(a)} of the AOI plus margin_m. {_percent(self.share_outside())} of the AOI lies outside the "
                "scene: fire, burned area and fire arrival times there are unknown (not mapped; no data is not "
                "'no fire'). Give a scene that covers the AOI, or an AOI inside the scene")


def _km(g: GeoGrid) -> str:
    """``109.8 x 54.9 km``: the extent of a grid."""
    minx, miny, maxx, maxy = g.bounds
    return f"{(maxx - minx) / 1000:.4g} x {(maxy - miny) / 1000:.4g} km"


def _percent(share: float) -> str:
    """``99.4%``, ``0.03%``, ``over 99.9%``: a share with the digits that say something."""
    p = 100.0 * share
    if 99.9 < p < 100.0:
        return "over 99.9%"
    return f"{p:.2g}%" if p < 10 else f"{p:.1f}%"


def scene_bounds(extents: list[SceneExtent], crs: Any) -> tuple[float, float, float, float] | None:
    """The bounds of a scene's extents in ``crs``: their union, reprojected along densified edges.

    Parameters
    ----------
    extents
        The scene's band-file extents (:func:`geofire.sentinel2.readers.scene_extents`).
    crs
        The processing CRS.

    Returns
    -------
    tuple of float or None
        (minx, miny, maxx, maxy) in ``crs``; None when an extent does not reproject into it
        (a scene far outside the CRS's area of use).
    """
    from pyproj import CRS
    from rasterio.warp import transform_bounds

    dst = CRS.from_user_input(crs)
    boxes = []
    for ext in extents:
        try:
            src = CRS.from_user_input(ext.crs)
            b = ext.bounds if src == dst else transform_bounds(src.to_wkt(), dst.to_wkt(), *ext.bounds,
                                                               densify_pts=DENSIFY_PTS)
        except Exception as exc:  # rasterio and PROJ raise their own kinds
            log.debug("scene extent %s does not reproject into %s: %s", ext.source, dst.to_string(), exc)
            return None
        if not all(math.isfinite(v) for v in b) or not (b[2] > b[0] and b[3] > b[1]):
            return None
        boxes.append(b)
    if not boxes:
        return None
    return _union(boxes)


def clip_window(aoi_grid: GeoGrid, bounds: tuple[float, float, float, float], *, aoi_name: str = "aoi",
                scene: str = "the satellite scene") -> Window4 | None:
    """The window of ``aoi_grid`` that covers ``bounds``, snapped outwards to its pixel edges.

    Parameters
    ----------
    aoi_grid
        The north-up AOI grid.
    bounds
        (minx, miny, maxx, maxy) of the scene in the grid's CRS.
    aoi_name
        The AOI's name, for the error.
    scene
        The scene, for the error.

    Returns
    -------
    tuple of int or None
        (col_off, row_off, width, height) on ``aoi_grid``; None when ``bounds`` cover all of it.

    Raises
    ------
    InputDataError
        If ``bounds`` and the grid do not overlap: the message gives both bounds in the grid's CRS.
    """
    t = aoi_grid.transform
    res_x, res_y = t.a, -t.e
    x0, y0, x1, y1 = bounds
    c0 = max(0, math.floor((x0 - t.c) / res_x + _EDGE_TOL_PX))
    c1 = min(aoi_grid.width, math.ceil((x1 - t.c) / res_x - _EDGE_TOL_PX))
    r0 = max(0, math.floor((t.f - y1) / res_y + _EDGE_TOL_PX))
    r1 = min(aoi_grid.height, math.ceil((t.f - y0) / res_y - _EDGE_TOL_PX))
    if c1 <= c0 or r1 <= r0:
        raise _no_overlap(aoi_grid, bounds, aoi_name, scene)
    if (c0, r0, c1, r1) == (0, 0, aoi_grid.width, aoi_grid.height):
        return None
    return (c0, r0, c1 - c0, r1 - r0)


def _no_overlap(aoi_grid: GeoGrid, bounds: tuple[float, float, float, float], aoi_name: str,
                scene: str) -> InputDataError:
    def fmt(b: tuple[float, float, float, float]) -> str:
        return "(" + ", ".join(f"{v:.0f}" for v in b) + ")"

    crs = aoi_grid.crs
    lonlat = ""
    try:
        from rasterio.warp import transform_bounds

        s, a = (transform_bounds(crs.to_wkt(), "EPSG:4326", *b, densify_pts=DENSIFY_PTS)
                for b in (bounds, aoi_grid.bounds))
        lonlat = (f"; in lon/lat the scene is ({', '.join(f'{v:.3f}' for v in s)}) and the AOI "
                  f"({', '.join(f'{v:.3f}' for v in a)})")
    except Exception:  # the lon/lat are a help, not the message
        lonlat = ""
    return InputDataError(
        f"the satellite scene {scene} does not overlap the AOI {aoi_name!r}: the scene covers {fmt(bounds)} and "
        f"the AOI plus margin_m {fmt(aoi_grid.bounds)}, both (minx, miny, maxx, maxy) in {crs.to_string()}"
        f"{lonlat}. Give satellite.scene a scene over the AOI (check its tile and date), or check the AOI file "
        "and its CRS")


def processing_grid(aoi: AOI, resolution: float, margin: float = 0.0, *,
                    scene: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
                    item_id: str | None = None) -> ProcessingGrid:
    """The processing grid of a run: the AOI grid, clipped to ``scene`` when one is given.

    Reads the headers of the scene's band files, never their pixels. A scene whose extent cannot
    be read (a missing or damaged file) leaves the AOI grid as it is: the satellite step then
    says what is wrong with it.

    Parameters
    ----------
    aoi
        The AOI in the processing CRS.
    resolution
        Pixel size, metres.
    margin
        Margin around the AOI bounds, metres.
    scene
        The post-fire scene (``satellite.scene``: one scene, a list of tiles or a folder of
        them, whose footprints' union clips the grid), or None for the AOI grid.
    item_id
        ``satellite.item_id``: the item of a STAC catalog.

    Returns
    -------
    ProcessingGrid
        The grid, and its window on the AOI grid when clipped.

    Raises
    ------
    InputDataError
        If the scene and the AOI grid do not overlap (both bounds in the message).
    ConfigError
        If the AOI plus margin has no area.
    """
    aoi_grid = aoi.grid(resolution, margin)
    if scene is None:
        return ProcessingGrid(aoi, aoi_grid)
    from geofire.sentinel2.mosaic import scene_label, scene_tiles

    tiles = scene_tiles(scene)
    name = scene_label(scene)
    boxes = []
    for tile in tiles:  # a mosaic's footprint is the union of its tiles'
        b = _tile_bounds(tile, aoi.crs, item_id)
        if b is None:
            return ProcessingGrid(aoi, aoi_grid)
        boxes.append(b)
    hits = [b for b in boxes if _overlaps(b, aoi_grid.bounds)] if len(boxes) > 1 else boxes
    # a tile beside the AOI neither widens the grid nor stops the run (the satellite step drops it)
    bounds = _union(hits or boxes)
    window = clip_window(aoi_grid, bounds, aoi_name=aoi.name, scene=name)
    if window is None:
        return ProcessingGrid(aoi, aoi_grid)
    return ProcessingGrid(aoi, aoi_grid, window, os.fspath(tiles[0]) if len(tiles) == 1 else name)


def _tile_bounds(tile: Path, crs: Any, item_id: str | None) -> tuple[float, float, float, float] | None:
    """A scene's bounds in ``crs``, None when unknown (a missing or damaged file: the satellite
    step then says what is wrong with it) or not reprojectable."""
    from geofire.sentinel2.readers import scene_extents

    try:
        bounds = scene_bounds(scene_extents(tile, item_id=item_id), crs)
    except (GeofireError, ValueError) as exc:
        log.debug("the extent of %s is unknown (%s): the processing grid is the AOI grid", tile, exc)
        return None
    if bounds is None:
        log.debug("the extent of %s does not reproject into %s: the processing grid is the AOI grid", tile,
                  crs.to_string())
    return bounds


def _overlaps(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _union(boxes: list[tuple[float, float, float, float]]) -> tuple[float, float, float, float]:
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))


def workflow_grid(workflow: Any, aoi: AOI | None = None) -> ProcessingGrid:
    """The processing grid of a run of ``workflow``: :func:`processing_grid` with its
    ``satellite.scene`` (the AOI grid without a ``satellite`` section).

    Parameters
    ----------
    workflow : geofire.workflow.schema.Workflow
        The validated workflow.
    aoi
        The AOI already loaded (default: load ``workflow.aoi`` in ``workflow.crs``).

    Returns
    -------
    ProcessingGrid

    Raises
    ------
    InputDataError
        If the AOI file cannot be read, or the scene and the AOI do not overlap.
    ConfigError
        If the AOI plus margin has no area.
    """
    if aoi is None:
        from geofire.aoi import load_aoi

        aoi = load_aoi(workflow.aoi, crs=workflow.crs, name=workflow.name)
    sat = getattr(workflow, "satellite", None)
    scene = getattr(sat, "scene", None) if sat is not None else None
    return processing_grid(aoi, workflow.resolution_m, workflow.margin_m, scene=scene,
                           item_id=getattr(sat, "item_id", None))


def window_of(aoi: AOI, resolution: float, margin: float, window: Window4 | None) -> ProcessingGrid:
    """The :class:`ProcessingGrid` of a window :func:`workflow_grid` decided, rebuilt without reading
    anything (what every step of a run gets).

    Parameters
    ----------
    aoi
        The AOI in the processing CRS.
    resolution
        Pixel size, metres.
    margin
        Margin around the AOI bounds, metres.
    window
        (col_off, row_off, width, height) on the AOI grid, or None for all of it.

    Returns
    -------
    ProcessingGrid
    """
    w = None if window is None else (int(window[0]), int(window[1]), int(window[2]), int(window[3]))
    return ProcessingGrid(aoi, aoi.grid(resolution, margin), w)
