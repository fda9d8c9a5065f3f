"""Read a scene's bands onto one processing grid, as float32 reflectance, and the masks.

* Only the part of each band file that the grid needs is read (GDAL's warper reads source
  windows chunk by chunk), so an AOI in a 10980 x 10980 tile costs the AOI, not the tile.
* All bands land on the same grid: bilinear for reflectance, nearest for SCL (classes);
  the grid may be in another CRS than the files (reprojected on the fly).
* ``reflectance = (DN + offset) / quantification`` per band (offset by processing baseline,
  see :mod:`geofire.sentinel2.metadata`); DN 0 becomes NaN; saturated DN 65535 are kept (they
  become reflectance ~6.45, far above any fire threshold, so fire cores stay fire).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rasterio.enums import Resampling
from rasterio.windows import Window

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, open_raster
from geofire.sentinel2.bands import BAND_NAMES, canonical_band
from geofire.sentinel2.metadata import ProductInfo, parse_time
from geofire.sentinel2.readers import BandRef, SceneSource

__all__ = [
    "Scene",
    "BandReader",
    "read_scene",
    "read_band",
    "iter_blocks",
    "masks_from_scl",
    "masks_from_bands",
    "load_stack",
    "MASK_CLEAR",
    "MASK_CLOUD",
    "MASK_SHADOW",
    "MASK_WATER",
    "MASK_SNOW",
    "MASK_NODATA",
]

log = logging.getLogger(__name__)

MASK_CLEAR, MASK_CLOUD, MASK_SHADOW, MASK_WATER, MASK_SNOW, MASK_NODATA = 0, 1, 2, 3, 4, 255


@dataclass
class Scene:
    """Bands on one grid: ``bands[name]`` float32 reflectance (NaN = no data)."""

    grid: GeoGrid
    bands: dict[str, np.ndarray]
    info: ProductInfo = field(default_factory=ProductInfo)
    scl: np.ndarray | None = None
    masks: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.bands[name]

    @property
    def band_names(self) -> list[str]:
        return [b for b in BAND_NAMES if b in self.bands]

    def has(self, *names: str) -> bool:
        return all(n in self.bands for n in names)

    def valid(self) -> np.ndarray:
        """Pixels where every band has data."""
        ok = np.ones(self.grid.shape, dtype=bool)
        for a in self.bands.values():
            ok &= np.isfinite(a)
        return ok


def _require_crs(ds: Any, ref: BandRef) -> None:
    if ds.crs is None:
        raise InputDataError(f"{ref.path}: the band file has no CRS/georeferencing; cannot place it on the grid")


def _to_reflectance(dst: np.ndarray, ref: BandRef) -> None:
    """DNs to reflectance in place with the band's offset and scale."""
    if ref.offset != 0.0 or ref.scale != 1.0:
        dst += np.float32(ref.offset)
        dst /= np.float32(ref.scale)


def read_band(ref: BandRef, grid: GeoGrid, *, resampling: Resampling = Resampling.bilinear,
              as_reflectance: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """One band onto ``grid`` (float32; NaN where no data)."""
    import rasterio
    from rasterio.warp import reproject

    dst = out if out is not None else np.empty(grid.shape, dtype="float32")
    dst.fill(np.nan)
    try:
        with rasterio.Env(GDAL_PAM_ENABLED="NO"), open_raster(ref.path, sharing=False) as ds:
            _require_crs(ds, ref)
            nodata = ref.nodata if ref.nodata is not None else ds.nodata
            reproject(
                rasterio.band(ds, ref.index), dst,
                dst_transform=grid.transform, dst_crs=grid.crs.to_wkt(),
                resampling=resampling, src_nodata=nodata, dst_nodata=np.nan,
                init_dest_nodata=True, num_threads=1,
            )
    except rasterio.errors.RasterioError as exc:
        raise InputDataError(f"{ref.path}: cannot read band {ref.index} ({exc})") from exc
    if as_reflectance:
        _to_reflectance(dst, ref)
    return dst


class BandReader:
    """One band file kept open while windows of one grid are read from it, in any order.

    When the grid is aligned with the band (same CRS, a whole-number pixel-size ratio, the
    origin on a pixel corner: a tile on its own footprint) each window reads only the band
    pixels it needs and resamples them in :mod:`geofire.sentinel2.resample`, which gives
    GDAL's bilinear / nearest values; the open file keeps its decoded blocks (JPEG 2000 tiles)
    in GDAL's cache for the next window. Otherwise each window goes through GDAL's warper
    (:func:`read_band`). Not thread-safe: one reader per thread at a time.

    Parameters
    ----------
    ref
        The band.
    grid
        The grid the windows are taken from.
    resampling
        ``bilinear`` or ``nearest`` use the aligned path; others always warp.
    as_reflectance
        Convert DNs to reflectance with the band's offset and scale.
    """

    def __init__(self, ref: BandRef, grid: GeoGrid, *, resampling: Resampling = Resampling.bilinear,
                 as_reflectance: bool = True) -> None:
        from geofire.sentinel2.resample import alignment

        self.ref, self.grid, self.resampling, self.as_reflectance = ref, grid, resampling, as_reflectance
        self._ds = open_raster(ref.path, sharing=False)
        try:
            ds = self._ds
            _require_crs(ds, ref)
            self.nodata = ref.nodata if ref.nodata is not None else ds.nodata
            integer = np.dtype(ds.dtypes[ref.index - 1]).kind in "ui"  # NaN no data: left to the warper
            # rows per read: the file's block height (a JPEG 2000 tile), within reason for untiled files
            self._block_rows = int(min(max(ds.block_shapes[ref.index - 1][0], 1), 1024))
            self._buf: tuple[int, int, np.ndarray] | None = None  # (first row, first col, rows) kept
            self.aligned = (alignment(ds.transform, ds.crs, ds.shape, grid)
                            if integer and resampling in (Resampling.bilinear, Resampling.nearest) else None)
        except BaseException:
            self._ds.close()
            raise

    def read(self, window: Window, out: np.ndarray | None = None) -> np.ndarray:
        """The grid window as float32 (NaN where no data), reflectance unless told otherwise."""
        import rasterio

        from geofire.sentinel2.resample import resample_aligned, source_window

        h, w = int(window.height), int(window.width)
        dst = out if out is not None else np.empty((h, w), dtype="float32")
        al = self.aligned
        if al is None:
            read_band(self.ref, self.grid.window_grid(window), resampling=self.resampling,
                      as_reflectance=self.as_reflectance, out=dst)
            return dst
        r0, c0 = int(window.row_off), int(window.col_off)
        bilinear = self.resampling == Resampling.bilinear
        sw = source_window(al, r0, c0, h, w, bilinear)
        if sw is None:
            dst.fill(np.nan)
            return dst
        try:
            src = self._rows(sw)
        except rasterio.errors.RasterioError as exc:
            raise InputDataError(f"{self.ref.path}: cannot read band {self.ref.index} ({exc})") from exc
        resample_aligned(src, sw, al, r0, c0, dst, bilinear=bilinear, nodata=self.nodata)
        if self.as_reflectance:
            _to_reflectance(dst, self.ref)
        return dst

    def _rows(self, sw: tuple[int, int, int, int]) -> np.ndarray:
        """Band rows ``sw`` from the file, read in whole block rows and kept for the next call.

        A JPEG 2000 tile is decoded whole for any window that touches it (GDAL keeps no decoded
        tiles between reads), so a window that cuts a tile row -- a 20 m band's half tile row
        per 10 m strip, the one-row bilinear halo -- would decode it again. Reading from block
        row to block row and keeping the last rows decodes each tile once when the windows
        come top to bottom (as strips do)."""
        r0, c0, h, w = sw
        buf = self._buf
        same_cols = buf is not None and buf[1] == c0 and buf[2].shape[1] == w
        if buf is not None and same_cols and buf[0] <= r0 and r0 + h <= buf[0] + len(buf[2]):
            return buf[2][r0 - buf[0]:r0 - buf[0] + h]
        bh = self._block_rows
        stop = min(self._ds.height, -(-(r0 + h) // bh) * bh)
        have = None
        if buf is not None and same_cols and buf[0] <= r0 < buf[0] + len(buf[2]):
            first, start = r0, buf[0] + len(buf[2])  # go on below the rows kept
            have = buf[2][r0 - buf[0]:]
        else:
            first = start = (r0 // bh) * bh
        rows = self._ds.read(self.ref.index, window=Window(c0, start, w, stop - start))
        if have is not None and len(have):
            rows = np.concatenate([have, rows])
        self._buf = (first, c0, rows)
        return rows[r0 - first:r0 - first + h]

    def close(self) -> None:
        self._buf = None
        self._ds.close()

    def __enter__(self) -> BandReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def scl_to_uint8(a: np.ndarray) -> np.ndarray:
    """A float SCL read (NaN = no data) as uint8 classes (0 = no data)."""
    return np.where(np.isfinite(a), a, 0).astype("uint8")


def read_scl(ref: BandRef, grid: GeoGrid) -> np.ndarray:
    """The L2A scene classification onto ``grid`` (nearest; 0 = no data)."""
    return scl_to_uint8(read_band(ref, grid, resampling=Resampling.nearest, as_reflectance=False))


def read_scene(source: SceneSource, grid: GeoGrid, *, bands: Sequence[str] | None = None,
               resampling: str | Resampling = "bilinear", require_overlap: bool = True) -> Scene:
    """Read ``bands`` (default: all) of ``source`` onto ``grid`` as reflectance."""
    rs = Resampling[resampling] if isinstance(resampling, str) else resampling
    names = [canonical_band(b) or b for b in (bands or source.band_names)]
    source.require(names, "the requested stack")
    out: dict[str, np.ndarray] = {}
    for name in names:
        out[name] = read_band(source.bands[name], grid, resampling=rs)
    scl = read_scl(source.scl, grid) if source.scl is not None else None
    scene = Scene(grid, out, source.info, scl)
    if require_overlap and out and not any(np.isfinite(a).any() for a in out.values()):
        raise no_overlap_error(source, grid)
    scene.masks = masks_from_scl(scl, scene.valid()) if scl is not None else masks_from_bands(scene)
    return scene


def no_overlap_error(source: SceneSource, grid: GeoGrid) -> InputDataError:
    """The error for a scene that has no valid pixel on the processing grid."""
    return InputDataError(
        f"{source.path}: the scene has no data inside the processing grid "
        f"{tuple(round(b) for b in grid.bounds)} ({grid.crs.to_string()}); does the AOI lie inside the "
        "scene footprint (and is the AOI in the right CRS)?")


def iter_blocks(grid: GeoGrid, block: int = 2048, halo: int = 0) -> Iterator[tuple[Window, Window, GeoGrid]]:
    """Tile ``grid`` into blocks of ``block`` pixels. Yields ``(core, padded, padded_grid)``:
    ``core`` the block's own window, ``padded`` the block grown by ``halo`` pixels (clipped
    to the grid) for contextual filters, and the grid of the padded window."""
    for r0 in range(0, grid.height, block):
        for c0 in range(0, grid.width, block):
            h = min(block, grid.height - r0)
            w = min(block, grid.width - c0)
            core = Window(c0, r0, w, h)
            pr0, pc0 = max(0, r0 - halo), max(0, c0 - halo)
            pr1, pc1 = min(grid.height, r0 + h + halo), min(grid.width, c0 + w + halo)
            padded = Window(pc0, pr0, pc1 - pc0, pr1 - pr0)
            yield core, padded, grid.window_grid(padded)


# ---- masks ----------------------------------------------------------------------------------

#: SCL class -> geofire mask code (ESA L2A ATBD, S2-PDGS-MPC-ATBD-L2A, SCL legend).
#: SCL 1 (saturated/defective) stays *clear*: fire cores saturate B12 and Sen2Cor flags them.
_SCL_TO_MASK = np.full(256, MASK_NODATA, dtype="uint8")
_SCL_TO_MASK[[1, 2, 4, 5, 7]] = MASK_CLEAR
_SCL_TO_MASK[[8, 9, 10]] = MASK_CLOUD
_SCL_TO_MASK[3] = MASK_SHADOW
_SCL_TO_MASK[6] = MASK_WATER
_SCL_TO_MASK[11] = MASK_SNOW


def masks_from_scl(scl: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """SCL classes -> mask codes (0 clear, 1 cloud, 2 cloud shadow, 3 water, 4 snow, 255 no data)."""
    m = _SCL_TO_MASK[np.asarray(scl, dtype="uint8")]
    if valid is not None:
        m = np.where(valid, m, MASK_NODATA).astype("uint8")
    return m


def masks_from_bands(scene: Scene) -> np.ndarray:
    """Mask codes without an SCL (L1C, GeoTIFF): the Sentinel Hub cloud test
    (B02 > 0.5, or B02 > 0.2 and B02 > B03; Sentinel Hub custom script "active fire
    detection", 2020) where B02/B03 exist, never on hot pixels (B12 > 1, saturated), which
    are observed fire; water/snow are not flagged (no reliable test without SCL)."""
    valid = scene.valid()
    m = np.where(valid, MASK_CLEAR, MASK_NODATA).astype("uint8")
    if scene.has("B02", "B03"):
        b2, b3 = scene["B02"], scene["B03"]
        with np.errstate(invalid="ignore"):
            cloud = (b2 > 0.5) | ((b2 > 0.2) & (b2 > b3))
            if "B12" in scene.bands:
                cloud &= ~(scene["B12"] > 1.0)
        m[cloud & valid] = MASK_CLOUD
    return m


# ---- stack files ----------------------------------------------------------------------------

def load_stack(path: str | Path, masks_path: str | Path | None = None, *,
               window: Window | None = None) -> Scene:
    """Read an ``s2_stack`` file (and optionally ``s2_masks``) back into a :class:`Scene`."""
    with open_raster(path) as ds:
        grid = GeoGrid.from_dataset(ds)
        if window is not None:
            grid = grid.window_grid(window)
        bands: dict[str, np.ndarray] = {}
        for i, d in enumerate(ds.descriptions, start=1):
            name = canonical_band(d or "")
            if name is None:
                raise InputDataError(f"{path}: band {i} has description {d!r}, not a Sentinel-2 band name")
            bands[name] = ds.read(i, window=window).astype("float32", copy=False)
        tags = ds.tags()
    info = ProductInfo(product_id=tags.get("PRODUCT_ID", ""), level=tags.get("PROCESSING_LEVEL", ""),
                       platform=tags.get("PLATFORM", ""), tile=tags.get("TILE", ""),
                       baseline=tags.get("PROCESSING_BASELINE", ""),
                       sensing_time=parse_time(tags["SENSING_TIME"]) if tags.get("SENSING_TIME") else None)
    masks = None
    if masks_path is not None and Path(masks_path).exists():
        with open_raster(masks_path) as ds:
            masks = ds.read(1, window=window)
    return Scene(grid, bands, info, None, masks)


def grid_for_source(source: SceneSource, resolution: float) -> GeoGrid:
    """The scene's own footprint as a north-up grid at ``resolution`` (for whole-tile runs)."""
    grids = [GeoGrid.from_file(ref.path) for ref in source.bands.values()]
    g = min(grids, key=lambda gr: gr.cell_size)  # the finest band fixes the footprint
    if math.isclose(g.cell_size, resolution, rel_tol=1e-6):
        return g
    return GeoGrid.from_bounds(g.bounds, resolution, g.crs, snap=False)
