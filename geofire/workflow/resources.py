"""A resource guard for a workflow, before anything is allocated or written.

:func:`check_resources` estimates, from the AOI bounds and the headers of the input rasters
(no pixel is allocated or read), what a run would need and lists every estimate that is out of
reach:

* the processing grid: the grid of the run (:func:`geofire.processing_grid.workflow_grid`: the
  AOI bounds plus ``margin_m`` at ``resolution_m``, clipped to the satellite scene's extent),
  against at most :data:`DEFAULT_MAX_GRID_PIXELS` pixels (environment variable
  ``GEOFIRE_MAX_GRID_PIXELS`` overrides it);
* the roads step's UAV orthomosaic (its header only), against the same pixel limit;
* the staging files, uncompressed: the satellite stack (pixels x bands x 4 bytes, plus the
  1-byte mask band; twice with a pre-fire scene) and the rasters the roads step writes on the
  ortho's grid, against the free disk space of the output folder.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from geofire.errors import ConfigError, GeofireError

__all__ = ["DEFAULT_MAX_GRID_PIXELS", "MAX_GRID_PIXELS_ENV", "check_resources", "grid_shape", "max_grid_pixels"]

#: Default limit on the pixels of one raster grid (a full Sentinel-2 tile at 10 m is 120 M).
DEFAULT_MAX_GRID_PIXELS = 400_000_000
#: Environment variable that replaces :data:`DEFAULT_MAX_GRID_PIXELS`.
MAX_GRID_PIXELS_ENV = "GEOFIRE_MAX_GRID_PIXELS"

#: Bytes per pixel of the rasters the roads step writes on the ortho's grid: road
#: probability (float32) and road mask (uint8), plus the UAV NDVI (float32) with a NIR band.
_ROADS_BYTES = 4 + 1
_ROADS_NDVI_BYTES = 4


def max_grid_pixels() -> int:
    """The largest raster grid a run may allocate, in pixels.

    Returns
    -------
    int
        ``GEOFIRE_MAX_GRID_PIXELS`` when set (an integer, ``4e8`` notation allowed), else
        :data:`DEFAULT_MAX_GRID_PIXELS`.

    Raises
    ------
    geofire.errors.ConfigError
        If the environment variable is set but is not a positive number.
    """
    text = os.environ.get(MAX_GRID_PIXELS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_GRID_PIXELS
    try:
        value = float(text.replace("_", ""))
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value >= 1):
        raise ConfigError(f"{MAX_GRID_PIXELS_ENV}={text!r} is not a positive number of pixels (e.g. 400000000)")
    return int(value)


def grid_shape(bounds: Sequence[float], resolution: float, margin: float = 0.0) -> tuple[int, int]:
    """(height, width) of the grid :meth:`geofire.aoi.AOI.grid` would build, without building it.

    Parameters
    ----------
    bounds
        (minx, miny, maxx, maxy) of the AOI, CRS units (metres).
    resolution
        Square pixel size, metres, > 0.
    margin
        Distance added on every side of the bounds, metres.

    Returns
    -------
    tuple of int
        (rows, columns), each >= 1; Python integers, so an absurd grid does not overflow.

    Raises
    ------
    ValueError
        If the bounds plus margin have no area or ``resolution`` is not positive.
    """
    minx, miny, maxx, maxy = (float(b) for b in bounds)
    minx, miny, maxx, maxy = minx - margin, miny - margin, maxx + margin, maxy + margin
    r = float(resolution)
    if not (maxx > minx and maxy > miny):
        raise ValueError(f"empty bounds {tuple(bounds)} with margin {margin}")
    if not r > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    # the snapping of geofire.grid.GeoGrid.from_bounds
    minx, miny = math.floor(minx / r) * r, math.floor(miny / r) * r
    maxx, maxy = math.ceil(maxx / r) * r, math.ceil(maxy / r) * r
    return max(1, round((maxy - miny) / r)), max(1, round((maxx - minx) / r))


def _si(n: float, unit: str = "") -> str:
    """``11.8 G``, ``400 M``, ``950 k`` (three significant digits at most; ``5.87e+19`` beyond tera)."""
    if n >= 1e15:
        return f"{n:.3g} {unit}".rstrip()
    for factor, prefix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if n >= factor:
            return f"{n / factor:.3g} {prefix}{unit}"
    return f"{n:.3g} {unit}".rstrip()


def _free_bytes(folder: Path) -> tuple[Path, int]:
    """Free bytes of the file system ``folder`` will be on (its nearest existing ancestor)."""
    p = folder.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p, shutil.disk_usage(p).free


def _stack_bands(satellite: Any) -> int:
    from geofire.sentinel2.bands import BAND_NAMES

    # default "all bands present": at most the 13 Sentinel-2 bands
    bands = getattr(satellite, "bands", None)
    return len(bands) if bands else len(BAND_NAMES)


def check_resources(workflow: Any, *, out_root: str | os.PathLike[str] | None = None, aoi: Any = None,
                    max_pixels: int | None = None, grid: Any = None, notices: list[str] | None = None) -> list[str]:
    """Problems a run of ``workflow`` would hit for lack of memory or disk, found before it starts.

    Reads the AOI vector file and the headers of the satellite scene's band files and of the
    roads ortho, nothing else; allocates no grid.

    Parameters
    ----------
    workflow : geofire.workflow.schema.Workflow
        The validated workflow.
    out_root
        Folder the run folders go into (default ``./outputs/NAME``, as the runner); the free
        disk space of its file system is what the staging files are compared with.
    aoi : geofire.aoi.AOI, optional
        The AOI already loaded (default: load ``workflow.aoi`` in ``workflow.crs``).
    max_pixels
        Pixel limit of one grid (default :func:`max_grid_pixels`).
    grid : geofire.processing_grid.ProcessingGrid, optional
        The run's grid already decided (default: :func:`geofire.processing_grid.workflow_grid`).
    notices
        When given, what the person running it should know although nothing is wrong is appended
        to it (the grid clipped to the satellite scene, with the share of the AOI outside it).

    Returns
    -------
    list of str
        One sentence per problem, each with its estimate and what to change; empty when the
        run fits.
    """
    from geofire.grid import open_raster
    from geofire.processing_grid import workflow_grid

    problems: list[str] = []
    try:
        limit = max_grid_pixels() if max_pixels is None else int(max_pixels)
    except ConfigError as exc:
        return [str(exc)]
    try:
        if grid is None:
            grid = workflow_grid(workflow, aoi)
    except (GeofireError, ValueError) as exc:
        return [f"cannot estimate the processing grid: {exc}"]
    rows, cols = grid.grid.shape
    pixels = rows * cols
    res = f"{workflow.resolution_m:g} m"
    clipped = ", clipped to the satellite scene" if grid.clipped else ""
    if pixels > limit:
        problems.append(
            f"the grid would be {cols} x {rows} = {_si(pixels)} pixels at {res} (AOI {grid.aoi.name!r} plus "
            f"margin_m={workflow.margin_m:g}{clipped}); the limit is {_si(limit)}: use a coarser resolution_m, a "
            f"smaller AOI or margin_m, or raise {MAX_GRID_PIXELS_ENV}")
    if grid.clipped and notices is not None:
        notices.append(str(grid.notice()))
    staging: list[tuple[str, int]] = []
    sat = getattr(workflow, "satellite", None)
    if sat is not None:
        bands = _stack_bands(sat)
        pre = getattr(sat, "pre_fire", None)
        # each pre-fire scene is staged, then their composite
        n_pre = 0 if pre is None else len(pre) if isinstance(pre, list) else \
            int(getattr(sat, "pre_fire_max_scenes", 4)) if pre == "auto" else 1
        scenes = 1 + (n_pre + 1 if n_pre else 0)
        from geofire.sentinel2.mosaic import scene_tiles

        n_tiles = len(scene_tiles(sat.scene))
        n_tiles = n_tiles if n_tiles > 1 else 0  # a mosaic stages each tile (at most the whole grid) first
        staging.append((f"satellite stack ({cols} x {rows} pixels x {bands} bands x 4 bytes + masks"
                        f"{f', {scenes} times with the pre-fire scenes and their composite' if n_pre else ''}"
                        f"{f', plus {n_tiles} mosaic tiles at most' if n_tiles else ''})",
                        (scenes + n_tiles) * pixels * (bands * 4 + 1)))
    roads = getattr(workflow, "roads", None)
    if roads is not None and getattr(roads, "ortho", None) is not None:
        try:
            with open_raster(roads.ortho) as ds:
                o_cols, o_rows, o_count = int(ds.width), int(ds.height), int(ds.count)
        except GeofireError as exc:
            problems.append(f"roads.ortho: {exc}")
        else:
            o_pixels = o_cols * o_rows
            if o_pixels > limit:
                problems.append(
                    f"roads.ortho {Path(roads.ortho).name} is {o_cols} x {o_rows} = {_si(o_pixels)} pixels; the "
                    f"limit is {_si(limit)}: crop or downsample the orthomosaic, or raise {MAX_GRID_PIXELS_ENV}")
            per_px = _ROADS_BYTES + (_ROADS_NDVI_BYTES if o_count >= 4 else 0)
            staging.append((f"roads rasters on the ortho grid ({o_cols} x {o_rows} pixels x {per_px} bytes)",
                            o_pixels * per_px))
    if staging:
        need = sum(n for _, n in staging)
        folder = Path(out_root) if out_root is not None else Path.cwd() / "outputs" / workflow.name
        where, free = _free_bytes(folder)
        if need > free:
            parts = "; ".join(f"{what}: {_si(n, 'B')}" for what, n in staging)
            problems.append(
                f"the staging files would take {_si(need, 'B')} ({parts}) but {where} has {_si(free, 'B')} free: "
                "use a coarser resolution_m, a smaller AOI or margin_m, fewer satellite.bands, or an output "
                "folder on a larger disk")
    return problems
