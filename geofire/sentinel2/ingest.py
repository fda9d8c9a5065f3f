"""Strip-wise ingest: a scene source -> the ``s2_stack`` and ``s2_masks`` files on a grid.

The grid is processed in full-width strips of ``block`` rows, top to bottom. Every band file
stays open for the whole pass (:class:`geofire.sentinel2.stack.BandReader`): on a grid aligned
with the bands (a tile on its own footprint) each strip reads only the band rows it needs,
whole block rows at a time so that each JPEG 2000 tile is decoded once, and resamples them
without GDAL's warper; on any other grid GDAL warps each strip. The bands of a strip are read
in parallel threads (GDAL and the resampling kernels release the GIL). The strip is
converted to reflectance and written into tiled GeoTIFFs (the stack and masks are work files
read back block by block: no overviews). Peak memory is about
``(n_bands + 1) x block x width x 4`` bytes plus two block rows per band file and GDAL's cache,
independent of the grid's height (a full 10980 x 10980 tile at 10 m with 12 bands: ~1 GB with
the default block of 1024).

A :class:`StripConsumer` (e.g. the per-pixel fire products, :mod:`geofire.fire.onepass`) gets
every strip with a halo of rows above and below, in a worker thread while the next strip is
read; the ingest then holds two strip buffers (of 512 rows on an aligned grid).
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from rasterio.enums import Resampling
from rasterio.windows import Window

from geofire.grid import GeoGrid, atomic_output, cog_copy
from geofire.sentinel2.bands import BAND_NAMES, canonical_band
from geofire.sentinel2.readers import SceneSource
from geofire.sentinel2.stack import (
    BandReader,
    Scene,
    masks_from_bands,
    masks_from_scl,
    no_overlap_error,
    scl_to_uint8,
)

__all__ = ["BlockWriter", "StripConsumer", "ingest", "iter_strips", "stack_band_names", "MASK_CODES_TAG"]

log = logging.getLogger(__name__)

MASK_CODES_TAG = "0 clear, 1 cloud, 2 cloud shadow, 3 water, 4 snow, 255 no data"


class StripConsumer(Protocol):
    """What :func:`ingest` hands every strip to while it reads the scene (e.g. the per-pixel
    fire products, so that they need no second read of the stack).

    ``halo`` rows of context above and below each core; the consumer is called once per
    strip, in order, from one worker thread while the next strip is read, with the bands
    and mask codes of the rows ``padded`` (full width) and the rows ``core`` it owns: the
    cores cover the grid exactly once, top to bottom. The arrays are views of the ingest's
    buffers, valid only during the call.
    """

    halo: int

    def __call__(self, bands: dict[str, np.ndarray], masks: np.ndarray, padded: Window, core: Window) -> None:
        ...


class BlockWriter:
    """Write a raster window by window into a tiled GeoTIFF, then publish it as a COG
    atomically (:meth:`close`). Use as a context manager; on error nothing is published."""

    def __init__(self, path: str | Path, grid: GeoGrid, *, count: int = 1, dtype: str = "float32",
                 nodata: float | None = None, descriptions: Sequence[str] | None = None,
                 tags: dict[str, Any] | None = None, overview_resampling: str = "average",
                 cog: bool = True, compress: str | None = "zstd") -> None:
        """``cog=False``: a tiled GeoTIFF without overviews, written in place of the staging
        file (for work files read back block by block, e.g. the stack), compressed with
        ``compress`` (ZSTD level 1 with a predictor; None: uncompressed)."""
        import rasterio

        self.cog = cog
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.is_float = np.dtype(dtype).kind == "f"
        if nodata is None and self.is_float:
            nodata = float("nan")
        self.overview_resampling = overview_resampling
        self._td = tempfile.TemporaryDirectory(dir=self.path.parent, prefix=".blk-")
        self.staging = Path(self._td.name) / "staging.tif"
        profile = grid.profile(dtype=dtype, count=count, nodata=nodata)
        small = grid.width < 256 or grid.height < 256
        # a COG's staging file is uncompressed (written once, read once by the COG conversion)
        profile.update(tiled=not small, BIGTIFF="IF_SAFER")
        if not cog and compress:  # ZSTD 1: ~2x faster than DEFLATE 1 to write and read, as small
            profile.update(compress=compress, zstd_level=1, predictor=3 if self.is_float else 2,
                           num_threads=str(_threads()))
        if not small:
            profile.update(blockxsize=256, blockysize=256)
        self._ds = rasterio.open(self.staging, "w", **profile)
        if descriptions:
            for i, d in enumerate(descriptions, start=1):
                self._ds.set_band_description(i, d)
        if tags:
            self._ds.update_tags(**{k: str(v) for k, v in tags.items()})

    def write(self, arr: np.ndarray, window: Window, band: int | None = None) -> None:
        if band is None:
            self._ds.write(arr if arr.ndim == 3 else arr[np.newaxis], window=window)
        else:
            self._ds.write(arr, band, window=window)

    def finish_staging(self) -> Path:
        """Close the staging file, so that it can be read (at the returned path) before
        :meth:`close` publishes it."""
        if not self._ds.closed:
            self._ds.close()
        return self.staging

    def close(self) -> Path:
        self.finish_staging()
        try:
            if not self.cog:
                os.replace(self.staging, self.path)
                return self.path
            with atomic_output(self.path) as tmp:
                # DEFLATE level 1: about half the time of the default level 6 for ~1 % more bytes
                cog_copy(self.staging, tmp, is_float=self.is_float, overview_resampling=self.overview_resampling,
                         NUM_THREADS=str(_threads()), LEVEL="1")
        finally:
            self._td.cleanup()
        return self.path

    def abort(self) -> None:
        try:
            self.finish_staging()
        finally:
            self._td.cleanup()

    def __enter__(self) -> BlockWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


#: Strip height (rows) of an ingest that feeds a :class:`StripConsumer` on an aligned grid.
CONSUMER_STRIP_ROWS = 512

#: GDAL block cache (MB) for block-wise work: bounded, so peak memory does not depend on the
#: grid size (GDAL's default is 5 % of the machine's RAM).
GDAL_CACHE_MB = 256


def ingest(source: SceneSource, grid: GeoGrid, stack_path: str | Path, masks_path: str | Path, **kwargs: Any) -> Scene:
    """Read ``bands`` (default: all present) of ``source`` onto ``grid`` block by block and
    write the stack and mask files, with GDAL's block cache bounded to :data:`GDAL_CACHE_MB`.

    Parameters
    ----------
    source
        The opened scene (:func:`geofire.sentinel2.readers.open_source`).
    grid
        Processing grid the bands are resampled onto.
    stack_path
        Output float32 reflectance stack, one band per Sentinel-2 band, in band order.
    masks_path
        Output uint8 mask codes (from SCL when present, else from the bands).
    **kwargs
        ``bands`` (band names, default all present), ``block`` (block size in pixels, default
        1024), ``resampling`` (GDAL resampling name, default ``"bilinear"``), ``progress``
        (callable given a message per block), ``extra_tags`` (added to the stack's tags) and
        ``consumer`` (a :class:`StripConsumer` given every strip while the next one is read).

    Returns
    -------
    Scene
        Metadata and grid of the ingested scene *without pixels*; read the files for them.

    Raises
    ------
    MissingBandsError
        If a requested band is not in ``source``.
    InputDataError
        If the scene has no valid pixel on ``grid``.
    """
    import rasterio

    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
        return _ingest(source, grid, stack_path, masks_path, **kwargs)


def _ingest(source: SceneSource, grid: GeoGrid, stack_path: str | Path, masks_path: str | Path, *,
            bands: Sequence[str] | None = None, block: int = 1024, resampling: str = "bilinear",
            progress: Callable[[str], None] | None = None, extra_tags: dict[str, Any] | None = None,
            consumer: StripConsumer | None = None) -> Scene:
    """Read ``bands`` (default: all present) of ``source`` onto ``grid`` strip by strip and
    write the stack and mask files; each strip also goes to ``consumer`` (in a worker thread,
    beside the reading of the next strip). Returns a :class:`Scene` *without pixels*."""
    names = stack_band_names(source, bands)
    rs = Resampling[resampling]
    tags = source.info.tags()
    tags.update(extra_tags or {})
    any_data = False
    halo = consumer.halo if consumer is not None else 0
    if consumer is not None and grid.height > block and block < 2 * halo:
        raise ValueError(f"ingest: a block of {block} rows is too small for a halo of {halo} rows "
                         f"(at least {2 * halo})")
    with ExitStack() as stack:
        # every band file stays open for the whole pass: a JPEG 2000 tile is decoded once and
        # stays in GDAL's cache while the strips that need it are read
        readers = [stack.enter_context(BandReader(source.bands[n], grid, resampling=rs)) for n in names]
        if source.scl is not None:
            readers.append(stack.enter_context(BandReader(source.scl, grid, resampling=Resampling.nearest,
                                                          as_reflectance=False)))
        if consumer is not None and all(r.aligned is not None for r in readers):
            # a consumer holds two strip buffers: half-height strips keep the pass's memory near the
            # ingest's. On an aligned grid each pixel is resampled on its own, so the stack is the
            # same whatever the strips' height (the warper's may depend on its windows: left alone)
            block = max(min(block, CONSUMER_STRIP_ROWS), 2 * halo)
        strips = list(iter_strips(grid, block))
        # work files, tiled, no overviews (read back block by block, never displayed). The stack is
        # not compressed: float reflectance with its noisy low bits shrinks only to ~70 % under
        # ZSTD + predictor, for ~4x the CPU time of writing and reading it back plain
        sw = stack.enter_context(BlockWriter(stack_path, grid, count=len(names), descriptions=names, tags=tags,
                                             cog=False, compress=None))
        mw = stack.enter_context(BlockWriter(masks_path, grid, count=1, dtype="uint8", nodata=None, cog=False,
                                             tags={"CODES": MASK_CODES_TAG}, overview_resampling="nearest"))
        # one reader per thread: GDAL decodes and the resampling kernel runs without the GIL
        pool = stack.enter_context(ThreadPoolExecutor(max_workers=min(len(readers), _threads())))
        feed = stack.enter_context(_StripFeed(consumer, grid, names, len(readers), min(block, grid.height)))
        for i, win in enumerate(strips):
            arr = feed.next_buffer(int(win.height))
            list(pool.map(BandReader.read, readers, [win] * len(readers), arr))
            band_arr = arr[:len(names)]
            sub = Scene(grid.window_grid(win), {n: band_arr[k] for k, n in enumerate(names)}, source.info)
            valid = sub.valid()
            any_data |= bool(valid.any())
            if source.scl is not None:
                masks = masks_from_scl(scl_to_uint8(arr[-1]), valid)
            else:
                masks = masks_from_bands(sub)
            sw.write(band_arr, win)
            mw.write(masks, win, band=1)
            feed.submit(win, masks, last=i == len(strips) - 1)
            if progress and len(strips) > 1:
                progress(f"ingest strip {i + 1}/{len(strips)}")
        feed.drain()
        if not any_data:
            raise no_overlap_error(source, grid)
    log.info("ingest: %s -> %s (%d bands, %dx%d, %d strips)", source.path, stack_path, len(names),
             grid.height, grid.width, len(strips))
    return Scene(grid, {}, source.info, None, None)


class _StripFeed:
    """The strip buffers of one ingest and, with a consumer, its hand-over: two buffers in turn
    (one is read into while the consumer works on the other), each with ``2 x halo`` rows above
    the strip holding the previous strip's last rows, so that a core's context is in one array.
    A core ends ``halo`` rows above its strip's end (the rows below it are the next strip's),
    the last core at the grid's end."""

    def __init__(self, consumer: StripConsumer | None, grid: GeoGrid, names: list[str], n_read: int,
                 rows: int) -> None:
        self.consumer, self.grid, self.names = consumer, grid, names
        self.halo = consumer.halo if consumer is not None else 0
        top = 2 * self.halo
        n_buf = 2 if consumer is not None else 1
        self.bufs = [np.empty((n_read, top + rows, grid.width), dtype="float32") for _ in range(n_buf)]
        self.mbufs = [np.empty((top + rows, grid.width), dtype="uint8") for _ in range(n_buf if consumer else 0)]
        self.pool = ThreadPoolExecutor(max_workers=1) if consumer is not None else None
        self.futures: deque[Future[None]] = deque()
        self.k = 0  # strips handed over so far
        self.prev_rows = 0  # rows of the previous strip
        self.c0 = 0  # first row of the next core

    def next_buffer(self, rows: int) -> np.ndarray:
        """The array the next strip of ``rows`` rows is read into."""
        top = 2 * self.halo
        b = self.bufs[self.k % len(self.bufs)]
        if self.consumer is not None:
            mb = self.mbufs[self.k % 2]
            if len(self.futures) >= len(self.bufs):  # the consumer of the strip this buffer held
                self.futures.popleft().result()
            if self.k > 0 and top:  # the previous strip's last rows: the context above this one
                pb, pmb = self.bufs[(self.k - 1) % 2], self.mbufs[(self.k - 1) % 2]
                b[:, :top] = pb[:, self.prev_rows:self.prev_rows + top]
                mb[:top] = pmb[self.prev_rows:self.prev_rows + top]
        return b[:, top:top + rows]

    def submit(self, win: Window, masks: np.ndarray, *, last: bool) -> None:
        """Hand the strip just read (``win``, its mask codes ``masks``) to the consumer: the core
        it completes."""
        rows = int(win.height)
        if self.consumer is not None and self.pool is not None:
            h, top, height = self.halo, 2 * self.halo, self.grid.height
            self.mbufs[self.k % 2][top:top + rows] = masks
            r0 = int(win.row_off)
            c1 = height if last else r0 + rows - h
            p0, p1 = max(0, self.c0 - h), min(height, c1 + h)
            off = r0 - top  # the buffer's row 0 in grid rows
            b, mb = self.bufs[self.k % 2], self.mbufs[self.k % 2]
            sl = slice(p0 - off, p1 - off)
            bands = {n: b[j, sl] for j, n in enumerate(self.names)}
            padded, core = Window(0, p0, self.grid.width, p1 - p0), Window(0, self.c0, self.grid.width, c1 - self.c0)
            self.futures.append(self.pool.submit(self.consumer, bands, mb[sl], padded, core))
            self.c0 = c1
        self.prev_rows = rows
        self.k += 1

    def drain(self) -> None:
        """Wait for the consumer to finish every strip (its first error is raised here)."""
        while self.futures:
            self.futures.popleft().result()

    def __enter__(self) -> _StripFeed:
        return self

    def __exit__(self, *_: object) -> None:
        if self.pool is not None:
            for f in self.futures:
                f.cancel()
            self.pool.shutdown(wait=True)


def stack_band_names(source: SceneSource, bands: Sequence[str] | None) -> list[str]:
    """The stack's bands: ``bands`` (default: all of ``source``) by their canonical names, in
    band order.

    Raises
    ------
    MissingBandsError
        If a requested band is not in ``source``.
    """
    names = [canonical_band(b) or b for b in (bands or source.band_names)]
    source.require(names, "the requested stack")
    return [b for b in BAND_NAMES if b in names]


def _threads() -> int:
    """Worker threads: ``GDAL_NUM_THREADS`` when it is a number, else the machine's cores."""
    v = os.environ.get("GDAL_NUM_THREADS", "")
    return max(1, int(v)) if v.isdigit() else max(1, os.cpu_count() or 1)


def iter_strips(grid: GeoGrid, rows: int) -> Iterator[Window]:
    """Full-width windows of ``rows`` rows (the last one shorter) covering ``grid``.

    Parameters
    ----------
    grid
        The grid to cover.
    rows
        Rows per strip.

    Returns
    -------
    Iterator of Window
        The strips, top to bottom.
    """
    for r0 in range(0, grid.height, rows):
        yield Window(0, r0, grid.width, min(rows, grid.height - r0))
