"""Several tiles of one satellite pass read as one scene: warped onto the run's grid and mosaicked.

An AOI that straddles two MGRS tiles (or two UTM zones) of one pass is covered by no single
product. :func:`mosaic_tiles` reads each tile onto its part of the processing grid (the tiles may
be in different CRSs: each band is warped by GDAL, as for a single scene) and, band by band, takes
per pixel the tile that sees the ground: a valid pixel (data, and clear in the tile's SCL or cloud
test) wins over one without data or under cloud; among valid ones the tile whose own CRS is the
grid's (read without reprojection) wins, else the one listed first. Where no tile is clear, the
first tile with data gives the pixel, with its cloud or shadow code: that is what the pass saw.
The per-pixel rule is the pre-fire composite's (:func:`geofire.sentinel2.prefire.first_clear`),
with the tiles in this order instead of newest first.

A mosaic is one pass: its tiles' sensing times lie within :data:`PASS_WINDOW`. Passes of other
dates belong in ``satellite.pre_fire``, whose composite takes the newest clear pixel per place.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from rasterio.windows import Window

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, open_raster
from geofire.sentinel2.bands import BAND_NAMES, canonical_band
from geofire.sentinel2.metadata import ProductInfo
from geofire.sentinel2.readers import _RASTER_EXT, SceneExtent, SceneSource
from geofire.sentinel2.stack import MASK_NODATA, iter_blocks, no_overlap_error

__all__ = ["PASS_WINDOW", "Mosaic", "MosaicTile", "mosaic_tiles", "one_pass_time", "scene_label", "scene_tiles",
           "tile_window"]

log = logging.getLogger(__name__)

#: Largest spread of the tiles' sensing times in one mosaic: one satellite pass (the tiles of one
#: datatake are sensed seconds apart; the next pass over a place is days later).
PASS_WINDOW = timedelta(minutes=30)

ScenePaths = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]


def _is_tile_folder(p: Path) -> bool:
    """A folder holding scenes (.SAFE folders, zips, band folders, STAC items), not one scene's bands."""
    if not p.is_dir() or p.suffix.upper() == ".SAFE" or any(p.glob("MTD_MSIL*.xml")):
        return False
    if any(f.is_file() and f.suffix.lower() in _RASTER_EXT for f in p.iterdir()):
        return False  # a folder of band files is one scene
    return bool(_folder_entries(p))


def _folder_entries(p: Path) -> list[Path]:
    return [e for e in sorted(p.iterdir())
            if not e.name.startswith(".") and (e.is_dir() or e.suffix.lower() in (".zip", ".json"))]


def scene_tiles(scene: ScenePaths) -> list[Path]:
    """The tiles ``satellite.scene`` names.

    Parameters
    ----------
    scene
        One scene (any form :func:`geofire.sentinel2.readers.open_source` reads), a list of
        them, or a folder that holds several scenes (``.SAFE`` folders, their zips, band-file
        folders, STAC item JSON files) rather than one scene's band files.

    Returns
    -------
    list of Path
        One path for a single scene; the listed or contained scenes (a folder's in name
        order, hidden entries left out) for a mosaic.
    """
    if not isinstance(scene, (str, os.PathLike)):
        return [Path(os.fspath(s)) for s in scene]
    p = Path(os.fspath(scene))
    return _folder_entries(p) if _is_tile_folder(p) else [p]


def scene_label(scene: ScenePaths) -> str:
    """``T48RXU.SAFE``, or ``a mosaic of a.SAFE, b.SAFE``: the scene in words, for messages."""
    tiles = scene_tiles(scene)
    if len(tiles) == 1:
        return tiles[0].name
    return "mosaic of " + ", ".join(t.name for t in tiles)


def one_pass_time(times: Sequence[tuple[str, datetime | None]], *, window: timedelta = PASS_WINDOW) -> datetime | None:
    """The sensing time of a mosaic: the earliest of its tiles, which must be one pass.

    The earliest time is kept because fire spread starts from the observed fire at that time:
    an earlier start predicts arrival earlier, never later.

    Parameters
    ----------
    times
        (tile label, sensing time or None when unknown) of each tile.
    window
        Largest spread of the known times.

    Returns
    -------
    datetime or None
        The earliest known time; None when no tile carries one.

    Raises
    ------
    InputDataError
        If the known times spread over more than ``window``: the tiles of several passes.
    """
    known = sorted(((t, label) for label, t in times if t is not None), key=lambda x: x[0])
    if not known:
        return None
    (t0, _), (t1, _) = known[0], known[-1]
    if t1 - t0 > window:
        listed = ", ".join(f"{label} ({t:%Y-%m-%d %H:%M} UTC)" for t, label in known)
        raise InputDataError(
            f"satellite.scene: the tiles are not one satellite pass: {listed} span {_span(t1 - t0)}, but the tiles "
            f"of a mosaic must be sensed within {window.total_seconds() / 60:g} minutes of each other. List the "
            "earlier pass(es) under satellite.pre_fire (the change detection's reference), or run each pass "
            "separately (one workflow run per pass)")
    return t0


def _span(d: timedelta) -> str:
    hours = d.total_seconds() / 3600
    return f"{hours / 24:.1f} days" if hours >= 48 else f"{hours:.1f} hours"


def tile_window(grid: GeoGrid, extents: list[SceneExtent]) -> Window | None:
    """The window of ``grid`` a tile covers, from its band files' extents.

    Parameters
    ----------
    grid
        The processing grid.
    extents
        The tile's extents (:func:`geofire.sentinel2.readers.scene_extents`).

    Returns
    -------
    rasterio.windows.Window or None
        Snapped outwards to whole pixels; all of ``grid`` when the extents do not reproject
        into its CRS (the pixels then decide); None when the tile lies outside ``grid``.
    """
    from geofire.processing_grid import clip_window, scene_bounds

    whole = Window(0, 0, grid.width, grid.height)
    bounds = scene_bounds(extents, grid.crs)
    if bounds is None:
        return whole
    try:
        w = clip_window(grid, bounds)
    except InputDataError:
        return None
    return whole if w is None else Window(*w)


def _same_crs(extents: list[SceneExtent], grid: GeoGrid) -> bool:
    """Whether every band file of a tile is in the grid's CRS (read without reprojection)."""
    from pyproj import CRS

    dst = CRS.from_user_input(grid.crs.to_wkt())
    try:
        return bool(extents) and all(CRS.from_user_input(e.crs) == dst for e in extents)
    except Exception:  # an unreadable CRS is not the grid's
        return False


@dataclass
class MosaicTile:
    """One tile of a mosaic.

    Attributes
    ----------
    label
        The tile in words (its file name).
    source
        The opened tile (:func:`geofire.sentinel2.readers.open_source`).
    extents
        Its band files' extents (:func:`geofire.sentinel2.readers.scene_extents`).
    """

    label: str
    source: SceneSource
    extents: list[SceneExtent]


@dataclass
class Mosaic:
    """What :func:`mosaic_tiles` made.

    Attributes
    ----------
    info
        The mosaic's metadata: the earliest sensing time, the tiles' IDs joined with ``+``.
    bands
        Bands of the stack.
    covers
        Tile label -> share of the grid where it has data.
    taken
        Tile label -> share of the grid taken from it.
    dropped
        Labels of the tiles with no data on the grid (left out).
    unfilled
        Share of the grid no tile has data for.
    """

    info: ProductInfo
    bands: list[str]
    covers: dict[str, float] = field(default_factory=dict)
    taken: dict[str, float] = field(default_factory=dict)
    dropped: list[str] = field(default_factory=list)
    unfilled: float = 0.0


def _merged_info(sources: Sequence[SceneSource], when: datetime | None) -> ProductInfo:
    """One ProductInfo for the tiles: each text field the tiles' distinct values joined by ``+``."""
    def join(attr: str) -> str:
        return "+".join(dict.fromkeys(str(getattr(s.info, attr)) for s in sources if getattr(s.info, attr)))

    return ProductInfo(product_id=join("product_id"), level=join("level"), platform=join("platform"),
                       tile=join("tile"), baseline=join("baseline"), sensing_time=when)


def _stack_bands(tiles: Sequence[MosaicTile], bands: Sequence[str] | None) -> list[str]:
    """The bands of the mosaic: those asked for (every tile must have them), else those all tiles have."""
    if bands:
        names = [canonical_band(b) or b for b in bands]
        for t in tiles:
            t.source.require(names, f"the mosaic (tile {t.label})")
    else:
        names = [b for b in BAND_NAMES if all(b in t.source.bands for t in tiles)]
        if not names:
            raise InputDataError("satellite.scene: the tiles have no band in common: "
                                 + "; ".join(f"{t.label}: {', '.join(t.source.band_names)}" for t in tiles))
    return [b for b in BAND_NAMES if b in names]


def _overlap(core: Window, win: Window) -> tuple[tuple[slice, slice], Window] | None:
    """Where window ``win`` (a tile's part of the grid) meets block ``core``: the slices of the
    block and the window of the tile's staged file; None when they do not meet."""
    r0, r1 = max(core.row_off, win.row_off), min(core.row_off + core.height, win.row_off + win.height)
    c0, c1 = max(core.col_off, win.col_off), min(core.col_off + core.width, win.col_off + win.width)
    if r1 <= r0 or c1 <= c0:
        return None
    dst = (slice(int(r0 - core.row_off), int(r1 - core.row_off)), slice(int(c0 - core.col_off), int(c1 - core.col_off)))
    return dst, Window(int(c0 - win.col_off), int(r0 - win.row_off), int(c1 - c0), int(r1 - r0))


def _stage(tile: MosaicTile, sub: GeoGrid, st: Path, ms: Path, names: list[str], kwargs: dict[str, Any]) -> bool:
    """One tile onto its part of the grid; False when it has no data there."""
    from geofire.sentinel2.ingest import ingest

    try:
        ingest(tile.source, sub, st, ms, bands=names, **kwargs)
    except InputDataError as exc:
        if str(exc) != str(no_overlap_error(tile.source, sub)):
            raise
        return False
    return True


def _composite(opened: list[tuple[int, Any, Any, Window]], names: list[str], grid: GeoGrid,
               outs: tuple[Path, Path, Path | None], tags: dict[str, str], labels: list[str], block: int,
               progress: Callable[[str], None] | None) -> tuple[np.ndarray, np.ndarray]:
    """Block by block, each pixel from the first of the ``opened`` staged tiles (priority
    order) that sees it; writes the stack, masks and tile rasters ``outs``. Returns the pixels
    each tile covers and the pixels taken from it."""
    from geofire.sentinel2.ingest import MASK_CODES_TAG, BlockWriter
    from geofire.sentinel2.prefire import first_clear

    out_stack, out_masks, out_tile = outs
    covered = np.zeros(len(opened), dtype="int64")
    taken = np.zeros(len(opened), dtype="int64")
    codes = np.array([0, *(k + 1 for k, *_ in opened)], dtype="uint8")  # priority -> tile number, -1 -> 0
    blocks = list(iter_blocks(grid, block))
    with ExitStack() as writers:  # each writer publishes on success, discards on error
        sw = writers.enter_context(BlockWriter(out_stack, grid, count=len(names), descriptions=names, tags=tags,
                                               cog=False))
        mw = writers.enter_context(BlockWriter(out_masks, grid, count=1, dtype="uint8", cog=False,
                                               tags={"CODES": MASK_CODES_TAG}, overview_resampling="nearest"))
        tw = None if out_tile is None else writers.enter_context(BlockWriter(
            out_tile, grid, count=1, dtype="uint8", nodata=0, overview_resampling="nearest",
            descriptions=["tile of satellite.scene each pixel came from (1 = the first listed; 0 none)"],
            tags={"MOSAIC_TILES": json.dumps(labels)}))
        for bi, (core, _, _) in enumerate(blocks):
            shape = (int(core.height), int(core.width))
            parts = [_overlap(core, w) for *_, w in opened]
            tile_masks = []
            for i, ((_, _, mds, _), part) in enumerate(zip(opened, parts, strict=True)):
                m = np.full(shape, MASK_NODATA, dtype="uint8")
                if part is not None:
                    m[part[0]] = mds.read(1, window=part[1])
                covered[i] += int((m != MASK_NODATA).sum())
                tile_masks.append(m)

            def read(i: int, shape: tuple[int, int] = shape, parts: list[Any] = parts,
                     tile_masks: list[np.ndarray] = tile_masks) -> tuple[np.ndarray, np.ndarray]:
                vals = np.full((len(names), *shape), np.nan, dtype="float32")
                if parts[i] is not None:
                    vals[(slice(None), *parts[i][0])] = opened[i][1].read(window=parts[i][1]).astype("float32")
                return vals, tile_masks[i]

            pick = first_clear(read, len(opened), shape, len(names), fallback=True)
            taken += pick.counts
            for b in range(len(names)):
                sw.write(pick.values[b], core, band=b + 1)
            mw.write(pick.masks, core, band=1)
            if tw is not None:
                tw.write(codes[pick.source + 1], core, band=1)
            if progress and len(blocks) > 1:
                progress(f"mosaic block {bi + 1}/{len(blocks)}")
    return covered, taken


def mosaic_tiles(tiles: Sequence[MosaicTile], grid: GeoGrid, out_stack: Path, out_masks: Path,
                 out_tile: Path | None = None, *, bands: Sequence[str] | None = None, block: int = 1024,
                 resampling: str = "bilinear", progress: Callable[[str], None] | None = None,
                 extra_tags: dict[str, Any] | None = None) -> Mosaic:
    """Mosaic the tiles of one pass onto ``grid``: the ``s2_stack`` / ``s2_masks`` of the whole.

    Each tile is read onto the window of ``grid`` it covers (a staging file beside
    ``out_stack``, removed at the end), then, block by block, each pixel is taken from the first
    tile that sees it clearly, the tiles in the grid's CRS first, then in the order given.

    Parameters
    ----------
    tiles
        The tiles, in the order listed.
    grid
        The processing grid.
    out_stack, out_masks
        The mosaic's band stack and masks (the layout of :func:`geofire.sentinel2.ingest.ingest`).
    out_tile
        Optional uint8 raster of the tile each pixel came from (1 = the first given; 0 none).
    bands
        Bands of the stack (default: those every tile has).
    block
        Block size (pixels).
    resampling
        GDAL resampling for reflectance (masks are always nearest).
    progress
        Called with one message per block.
    extra_tags
        Added to the stack's tags.

    Returns
    -------
    Mosaic
        The merged metadata, each tile's coverage and share taken, the tiles left out.

    Raises
    ------
    InputDataError
        If the tiles are not one pass (:func:`one_pass_time`), have no band in common, or
        none has data on ``grid``.
    MissingBandsError
        If a tile lacks a band in ``bands``.
    """
    when = one_pass_time([(t.label, t.source.info.sensing_time) for t in tiles])
    windows = [tile_window(grid, t.extents) for t in tiles]
    dropped = [t.label for t, w in zip(tiles, windows, strict=True) if w is None]
    inside = [k for k, w in enumerate(windows) if w is not None]
    names = _stack_bands([tiles[k] for k in inside], bands) if inside else []
    # the tile read without reprojection first, then the order given
    order = sorted(inside, key=lambda k: (not _same_crs(tiles[k].extents, grid), k))
    kwargs = {"block": block, "resampling": resampling, "extra_tags": extra_tags}
    staged: list[tuple[int, Path, Path, Window]] = []
    opened: list[tuple[int, Any, Any, Window]] = []
    n = grid.width * grid.height
    try:
        for k in order:
            w = windows[k]
            assert w is not None
            st, ms = out_stack.parent / f"mosaic_tile_{k}_stack.tif", out_stack.parent / f"mosaic_tile_{k}_masks.tif"
            if progress:
                progress(f"reading tile {k + 1}/{len(tiles)} {tiles[k].label}")
            if _stage(tiles[k], grid.window_grid(w), st, ms, names, kwargs):
                staged.append((k, st, ms, w))
            else:
                dropped.append(tiles[k].label)
        if not staged:
            raise InputDataError(
                f"satellite.scene: none of the tiles ({', '.join(t.label for t in tiles)}) has data inside the "
                f"processing grid {tuple(round(b) for b in grid.bounds)} ({grid.crs.to_string()}); does the AOI lie "
                "inside their footprints (and is the AOI in the right CRS)?")
        opened = [(k, open_raster(st), open_raster(ms), w) for k, st, ms, w in staged]
        info = _merged_info([tiles[k].source for k, *_ in staged], when)
        used = [tiles[k].label for k in sorted(k for k, *_ in staged)]  # in the order listed
        tags = {**info.tags(), **(extra_tags or {}), "MOSAIC_TILES": json.dumps(used)}
        covered, taken = _composite(opened, names, grid, (out_stack, out_masks, out_tile), tags,
                                    [t.label for t in tiles], block, progress)
    finally:
        for _, ds, mds, _ in opened:
            ds.close()
            mds.close()
        for _, st, ms, _ in staged:
            st.unlink(missing_ok=True)
            ms.unlink(missing_ok=True)
    result = Mosaic(info, names, dropped=dropped)
    for i, (k, *_) in enumerate(opened):
        result.covers[tiles[k].label] = round(int(covered[i]) / n, 4)
        result.taken[tiles[k].label] = round(int(taken[i]) / n, 4)
    result.unfilled = round(max(0.0, 1.0 - int(taken.sum()) / n), 4)
    log.info("mosaic of %d tiles onto %dx%d: covers %s, taken %s, dropped %s", len(opened), grid.height,
             grid.width, result.covers, result.taken, dropped)
    return result
