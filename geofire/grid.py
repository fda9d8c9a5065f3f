"""GeoGrid and raster helpers: the one place that knows about affine transforms.

Conventions (see docs/architecture.md): pixel -> map uses pixel *centres*,
``transform * (col + 0.5, row + 0.5)``; arrays are indexed ``[row, col]``; rasters of time are
float32 minutes with NaN = never.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rasterio
import rasterio.shutil
from affine import Affine
from pyproj import CRS
from rasterio.enums import Resampling
from rasterio.warp import reproject as _rio_reproject
from rasterio.windows import Window, from_bounds

from geofire.errors import CRSError, InputDataError

__all__ = [
    "GeoGrid",
    "atomic_output",
    "cog_copy",
    "read_strided",
    "read_to_grid",
    "reading_pixels",
    "reproject_array",
    "sample_along_line",
    "write_raster",
]


def _as_crs(crs: Any) -> CRS:
    if crs is None:
        raise CRSError("no CRS given: every raster and vector must carry its CRS (e.g. 'EPSG:32648')")
    try:
        return CRS.from_user_input(crs)
    except Exception as exc:  # pyproj raises its own CRSError
        raise CRSError(f"unknown CRS {crs!r}: {exc}. Use an EPSG code such as 'EPSG:32648'.") from exc


@dataclass(frozen=True)
class GeoGrid:
    """A raster grid in map coordinates: ``height`` x ``width`` pixels, an affine ``transform``
    (north-up or not) and a ``crs``.

    Parameters
    ----------
    width
        Number of columns, > 0.
    height
        Number of rows, > 0.
    transform
        Affine map from (col, row) of pixel corners to map coordinates (CRS units).
    crs
        Coordinate reference system (anything ``pyproj.CRS.from_user_input`` accepts; stored
        as a ``pyproj.CRS``).

    Raises
    ------
    ValueError
        If ``width`` or ``height`` is not positive.
    CRSError
        If ``crs`` is missing or unknown.
    """

    width: int
    height: int
    transform: Affine
    crs: CRS

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"grid shape must be positive, got {self.height}x{self.width}")
        object.__setattr__(self, "crs", _as_crs(self.crs))

    # ---- constructors -------------------------------------------------------------------
    @classmethod
    def from_bounds(
        cls, bounds: Sequence[float], resolution: float, crs: Any, *, snap: bool = True
    ) -> GeoGrid:
        """North-up grid covering ``bounds`` = (minx, miny, maxx, maxy) at square ``resolution``.
        With ``snap`` the origin is aligned to a multiple of the resolution, so grids of the
        same resolution built from overlapping AOIs share pixel edges.

        Parameters
        ----------
        bounds
            (minx, miny, maxx, maxy) in ``crs`` units.
        resolution
            Square pixel size in ``crs`` units, > 0.
        crs
            Coordinate reference system of ``bounds``.
        snap
            Grow the bounds outwards to multiples of ``resolution``.

        Returns
        -------
        GeoGrid
            The north-up grid.

        Raises
        ------
        ValueError
            If the bounds are empty or ``resolution`` is not positive.
        """
        minx, miny, maxx, maxy = (float(b) for b in bounds)
        if not (maxx > minx and maxy > miny):
            raise ValueError(f"empty bounds {bounds}")
        r = float(resolution)
        if r <= 0:
            raise ValueError(f"resolution must be > 0, got {resolution}")
        if snap:
            minx, miny = math.floor(minx / r) * r, math.floor(miny / r) * r
            maxx, maxy = math.ceil(maxx / r) * r, math.ceil(maxy / r) * r
        width = max(1, round((maxx - minx) / r))
        height = max(1, round((maxy - miny) / r))
        return cls(width, height, Affine(r, 0.0, minx, 0.0, -r, maxy), _as_crs(crs))

    @classmethod
    def from_dataset(cls, ds: Any) -> GeoGrid:
        """Grid of an open rasterio dataset.

        Parameters
        ----------
        ds
            An open ``rasterio`` dataset (reader or writer).

        Returns
        -------
        GeoGrid
            The dataset's width, height, transform and CRS.

        Raises
        ------
        CRSError
            If the dataset has no CRS.
        """
        if ds.crs is None:
            raise CRSError(f"{ds.name}: the raster has no CRS; assign one (gdal_edit.py -a_srs) first")
        return cls(ds.width, ds.height, ds.transform, CRS.from_user_input(ds.crs))

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> GeoGrid:
        """Grid of a raster file.

        Parameters
        ----------
        path
            Raster file (anything GDAL reads, or a ``/vsi...`` path).

        Returns
        -------
        GeoGrid
            The file's width, height, transform and CRS.

        Raises
        ------
        InputDataError
            If the file is missing or not a raster.
        CRSError
            If the raster has no CRS.
        """
        with open_raster(path) as ds:
            return cls.from_dataset(ds)

    # ---- properties ---------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def res(self) -> tuple[float, float]:
        """Pixel size (x, y) in CRS units, both positive."""
        t = self.transform
        return (math.hypot(t.a, t.d), math.hypot(t.b, t.e))

    @property
    def cell_size(self) -> float:
        """Mean pixel size (square grids: the pixel size)."""
        rx, ry = self.res
        return 0.5 * (rx + ry)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(minx, miny, maxx, maxy) of the outer pixel edges."""
        xs, ys = [], []
        for c, r in ((0, 0), (self.width, 0), (0, self.height), (self.width, self.height)):
            x, y = self.transform @ (c, r)
            xs.append(x)
            ys.append(y)
        return (min(xs), min(ys), max(xs), max(ys))

    # ---- coordinates --------------------------------------------------------------------
    def pixel_to_map(self, rows: Any, cols: Any) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of pixel centres."""
        r = np.asarray(rows, dtype="float64") + 0.5
        c = np.asarray(cols, dtype="float64") + 0.5
        t = self.transform
        return (t.a * c + t.b * r + t.c, t.d * c + t.e * r + t.f)

    def map_to_pixel(self, xs: Any, ys: Any) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (row, col) of map coordinates, in the centre convention: the centre of
        pixel (r, c) maps back to exactly (r, c)."""
        inv = ~self.transform
        x = np.asarray(xs, dtype="float64")
        y = np.asarray(ys, dtype="float64")
        c = inv.a * x + inv.b * y + inv.c
        r = inv.d * x + inv.e * y + inv.f
        return (r - 0.5, c - 0.5)

    def index(self, xs: Any, ys: Any) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the pixels containing the points (may be outside the grid)."""
        r, c = self.map_to_pixel(xs, ys)
        return (np.floor(r + 0.5).astype("int64"), np.floor(c + 0.5).astype("int64"))

    def contains_pixel(self, rows: Any, cols: Any) -> np.ndarray:
        r, c = np.asarray(rows), np.asarray(cols)
        return (r >= 0) & (r < self.height) & (c >= 0) & (c < self.width)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """2-D arrays (X, Y) of every pixel centre."""
        rows, cols = np.mgrid[0 : self.height, 0 : self.width]
        return self.pixel_to_map(rows, cols)

    # ---- derived grids ------------------------------------------------------------------
    def window_grid(self, window: Window) -> GeoGrid:
        w = window.round_offsets().round_lengths()
        return GeoGrid(int(w.width), int(w.height), rasterio.windows.transform(w, self.transform), self.crs)

    def window_for_bounds(self, bounds: Sequence[float], margin: float = 0.0) -> Window:
        """Pixel window (clipped to the grid) covering ``bounds`` grown by ``margin`` map units."""
        minx, miny, maxx, maxy = bounds
        win = from_bounds(minx - margin, miny - margin, maxx + margin, maxy + margin, self.transform)
        win = win.round_offsets(op="floor").round_lengths(op="ceil")
        full = Window(0, 0, self.width, self.height)
        try:
            return win.intersection(full)
        except rasterio.errors.WindowError as exc:
            raise InputDataError(
                f"the area {tuple(round(b, 1) for b in bounds)} does not overlap the raster "
                f"(raster bounds {tuple(round(b, 1) for b in self.bounds)}, {self.crs.to_string()})"
            ) from exc

    def resampled(self, resolution: float) -> GeoGrid:
        """Same extent (north-up), another square resolution."""
        return GeoGrid.from_bounds(self.bounds, resolution, self.crs, snap=False)

    def profile(self, *, dtype: str = "float32", count: int = 1, nodata: float | None = None) -> dict[str, Any]:
        return {
            "driver": "GTiff",
            "width": self.width,
            "height": self.height,
            "count": count,
            "dtype": dtype,
            "crs": self.crs.to_wkt(),
            "transform": self.transform,
            "nodata": nodata,
        }

    def same_as(self, other: GeoGrid, tol: float = 1e-6) -> bool:
        return (
            self.shape == other.shape
            and self.transform.almost_equals(other.transform, precision=tol)
            and self.crs == other.crs
        )


# ---- file helpers ---------------------------------------------------------------------------


def read_strided(ds: Any, step: int, indexes: Sequence[int] | None = None, *, rows_per_read: int = 512) -> np.ndarray:
    """Every ``step``-th pixel of every ``step``-th row of an open raster, read in full-width
    row bands with all bands at once.

    GDAL's own decimated read (``out_shape``) of a pixel-interleaved file without overviews
    decompresses each tile again for every output line and every band: 30 s for one band of a
    2000 x 1800 stack, where this takes a fraction of a second.

    Parameters
    ----------
    ds
        An open rasterio dataset.
    step
        Keep rows and columns 0, step, 2 step, ... (1: the whole raster).
    indexes
        1-based bands to read (default: all).
    rows_per_read
        Rows per read (rounded to a multiple of ``step``); bounds the memory to
        ``rows_per_read x width x bands`` values.

    Returns
    -------
    numpy.ndarray
        ``(bands, ceil(height / step), ceil(width / step))`` in the file's data type.
    """
    from rasterio.windows import Window

    idx = list(indexes) if indexes is not None else list(range(1, ds.count + 1))
    step = max(1, int(step))
    chunk = max(step, (rows_per_read // step) * step)
    out = np.empty((len(idx), -(-ds.height // step), -(-ds.width // step)), dtype=ds.dtypes[idx[0] - 1])
    for r0 in range(0, ds.height, chunk):
        n = min(chunk, ds.height - r0)
        a = ds.read(idx, window=Window(0, r0, ds.width, n))
        out[:, r0 // step: r0 // step + -(-n // step)] = a[:, ::step, ::step]
    return out


def open_raster(path: str | os.PathLike[str], **kwargs: Any) -> Any:
    """``rasterio.open`` with an error that names the file instead of a GDAL traceback.

    Parameters
    ----------
    path
        Raster file, or a GDAL ``/vsi...`` path (not checked for existence).
    **kwargs
        Passed on to ``rasterio.open`` (e.g. ``mode``, ``driver``).

    Returns
    -------
    Any
        The open ``rasterio`` dataset; use it as a context manager.

    Raises
    ------
    InputDataError
        If the file does not exist or GDAL cannot read it.
    """
    p = os.fspath(path)
    if not p.startswith("/vsi") and not Path(p).exists():
        raise InputDataError(f"{p}: file not found. "
                             "Check the path (relative paths are resolved from the workflow file).")
    try:
        return rasterio.open(p, **kwargs)
    except rasterio.errors.RasterioIOError as exc:
        raise InputDataError(f"{p}: cannot read as a raster ({exc}). Is it a GeoTIFF/JP2/ENVI file?") from exc


@contextmanager
def reading_pixels(path: str | os.PathLike[str]) -> Iterator[None]:
    """Report GDAL failing to read or warp the pixels of ``path`` (a truncated or corrupt file:
    GDAL says only "Chunk and warp failed" or "Read failed") as an error naming the file, GDAL's
    own reason and what to do.

    Parameters
    ----------
    path
        The raster file being read inside the ``with`` block.

    Raises
    ------
    InputDataError
        If reading or warping its pixels fails inside the block.
    """
    try:
        yield
    except rasterio.errors.RasterioError as exc:
        reason, cur, depth = str(exc), exc.__cause__ or exc.__context__, 0
        while cur is not None and depth < 16:  # GDAL's first complaint, last in the chain, says why
            reason = str(cur.args[-1]) if cur.args else str(cur)
            cur, depth = cur.__cause__ or cur.__context__, depth + 1
        p = os.fspath(path)
        raise InputDataError(
            f"{p}: cannot read its pixels ({reason}): the file is truncated or corrupt (an interrupted "
            f"download or copy?). Copy or export it again (`gdalinfo -checksum {p}` reads every pixel), "
            "then run again") from exc


@contextmanager
def atomic_output(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the same folder; on success it replaces ``path`` atomically,
    on failure it is removed and ``path`` (if any) is left untouched."""
    dst = Path(path)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.stem}.", suffix=suffix or dst.suffix, dir=dst.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    tmp_path.unlink()  # let the writer create it (some drivers refuse an existing empty file)
    try:
        yield tmp_path
        os.replace(tmp_path, dst)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
        for side in tmp_path.parent.glob(tmp_path.name + ".*"):  # e.g. .aux.xml
            side.unlink(missing_ok=True)


def write_raster(
    path: str | os.PathLike[str],
    data: np.ndarray,
    grid: GeoGrid,
    *,
    nodata: float | None = None,
    descriptions: Sequence[str] | None = None,
    tags: dict[str, Any] | None = None,
    cog: bool = True,
    overview_resampling: str = "average",
) -> Path:
    """Write a 2-D (or bands-first 3-D) array on ``grid`` atomically.

    With ``cog`` (default) the file is a Cloud-Optimized GeoTIFF (internal tiles, overviews,
    DEFLATE + predictor); float rasters use NaN as nodata unless told otherwise.

    Parameters
    ----------
    path
        Output GeoTIFF; its folder is created, an existing file is replaced.
    data
        (rows, cols) or (bands, rows, cols) array matching ``grid.shape``; booleans are
        written as uint8.
    grid
        Grid (transform and CRS) of ``data``.
    nodata
        Nodata value; default NaN for float arrays, none otherwise.
    descriptions
        Band descriptions, one per band.
    tags
        Dataset metadata tags (values written as strings).
    cog
        Write a Cloud-Optimized GeoTIFF; otherwise a plain (tiled when >= 256 px) GeoTIFF.
    overview_resampling
        GDAL resampling of the COG overviews.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        If the array shape does not match the grid.
    """
    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[np.newaxis]
    if arr.shape[1:] != grid.shape:
        raise ValueError(f"array shape {arr.shape[1:]} does not match grid shape {grid.shape}")
    if arr.dtype == np.bool_:
        arr = arr.astype("uint8")
    is_float = np.issubdtype(arr.dtype, np.floating)
    if nodata is None and is_float:
        nodata = float("nan")
    dst = Path(path)
    profile = grid.profile(dtype=arr.dtype.name, count=arr.shape[0], nodata=nodata)
    profile.update(tiled=True, blockxsize=256, blockysize=256, compress="deflate",
                   predictor=3 if is_float else 2)
    if grid.width < 256 or grid.height < 256:
        profile.pop("blockxsize")
        profile.pop("blockysize")
        profile["tiled"] = False
    with atomic_output(dst) as tmp:
        if not cog:
            _write(tmp, arr, profile, descriptions, tags)
        else:
            with tempfile.TemporaryDirectory(dir=dst.parent) as td:
                staging = Path(td) / "staging.tif"
                profile.update(tiled=False)
                profile.pop("blockxsize", None)
                profile.pop("blockysize", None)
                _write(staging, arr, profile, descriptions, tags)
                cog_copy(staging, tmp, is_float=is_float, overview_resampling=overview_resampling)
    return dst


def cog_copy(src: str | os.PathLike[str], dst: str | os.PathLike[str], *, is_float: bool,
             overview_resampling: str | None = None, **options: Any) -> None:
    """Copy a GeoTIFF to a Cloud-Optimized GeoTIFF with geofire's settings (DEFLATE with the
    floating-point or horizontal predictor, 256 px blocks, BigTIFF when needed); every COG
    geofire writes goes through here. ``options``: further COG creation options."""
    opts: dict[str, Any] = {"compress": "DEFLATE", "predictor": "FLOATING_POINT" if is_float else "YES",
                            "blocksize": 256, "BIGTIFF": "IF_SAFER", **options}
    if overview_resampling is not None:
        opts["overview_resampling"] = overview_resampling
    rasterio.shutil.copy(src, dst, driver="COG", **opts)


def _write(path: Path, arr: np.ndarray, profile: dict[str, Any], descriptions: Sequence[str] | None,
           tags: dict[str, Any] | None) -> None:
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(arr)
        if descriptions:
            for i, d in enumerate(descriptions, start=1):
                ds.set_band_description(i, d)
        if tags:
            ds.update_tags(**{k: str(v) for k, v in tags.items()})


def reproject_array(
    src: np.ndarray,
    src_grid: GeoGrid,
    dst_grid: GeoGrid,
    *,
    resampling: Resampling | str = Resampling.bilinear,
    src_nodata: float | None = None,
    dst_nodata: float | None = None,
    dtype: str | None = None,
) -> np.ndarray:
    """Resample/reproject a 2-D or 3-D array from one grid onto another (GDAL warp).

    Parameters
    ----------
    src
        (rows, cols) or (bands, rows, cols) array on ``src_grid``.
    src_grid
        Grid of ``src``.
    dst_grid
        Target grid.
    resampling
        GDAL resampling method (a ``Resampling`` or its name, e.g. ``"nearest"``).
    src_nodata
        Nodata value of ``src``; default none.
    dst_nodata
        Fill of target pixels with no source data; default NaN for float outputs, 0 otherwise.
    dtype
        Output dtype; default the dtype of ``src``.

    Returns
    -------
    numpy.ndarray
        The array on ``dst_grid``, with as many dimensions as ``src``.
    """
    if isinstance(resampling, str):
        resampling = Resampling[resampling]
    a = np.asarray(src)
    squeeze = a.ndim == 2
    if squeeze:
        a = a[np.newaxis]
    out_dtype = np.dtype(dtype or a.dtype)
    fill = dst_nodata if dst_nodata is not None else (np.nan if np.issubdtype(out_dtype, np.floating) else 0)
    out = np.full((a.shape[0], *dst_grid.shape), fill, dtype=out_dtype)
    _rio_reproject(
        a, out,
        src_transform=src_grid.transform, src_crs=src_grid.crs.to_wkt(),
        dst_transform=dst_grid.transform, dst_crs=dst_grid.crs.to_wkt(),
        resampling=resampling, src_nodata=src_nodata, dst_nodata=fill,
    )
    return out[0] if squeeze else out


def read_to_grid(
    path: str | os.PathLike[str],
    grid: GeoGrid,
    *,
    bands: Sequence[int] | None = None,
    resampling: Resampling | str = Resampling.bilinear,
    dtype: str = "float32",
) -> np.ndarray:
    """Read a raster file onto ``grid`` (reading only the window it needs; warping if the CRS
    or resolution differ). Returns (bands, rows, cols), nodata as NaN for float dtypes.

    Parameters
    ----------
    path
        Raster file.
    grid
        Target grid.
    bands
        1-based band indices to read; default all bands.
    resampling
        GDAL resampling method (a ``Resampling`` or its name).
    dtype
        Output dtype.

    Returns
    -------
    numpy.ndarray
        (bands, rows, cols) array on ``grid``; the file's nodata and pixels outside it are NaN
        for float dtypes, 0 otherwise.

    Raises
    ------
    InputDataError
        If the file is missing, not a raster, or truncated or corrupt (:func:`reading_pixels`).
    """
    if isinstance(resampling, str):
        resampling = Resampling[resampling]
    with open_raster(path) as ds, reading_pixels(path):
        idx = list(bands) if bands else list(range(1, ds.count + 1))
        out = np.full((len(idx), *grid.shape), np.nan if np.dtype(dtype).kind == "f" else 0, dtype=dtype)
        for k, b in enumerate(idx):
            _rio_reproject(
                rasterio.band(ds, b), out[k],
                dst_transform=grid.transform, dst_crs=grid.crs.to_wkt(),
                resampling=resampling, src_nodata=ds.nodata,
                dst_nodata=np.nan if np.dtype(dtype).kind == "f" else 0,
            )
        return out


def sample_along_line(
    array: np.ndarray,
    grid: GeoGrid,
    line: Any,
    *,
    spacing: float | None = None,
    reducer: str | None = None,
) -> np.ndarray | float:
    """Sample a 2-D raster at points every ``spacing`` map units along a shapely line (ends
    included; default spacing = half a pixel, so no pixel the line crosses is skipped).
    Nearest-pixel values; points outside the grid give NaN. With ``reducer`` ('min', 'max',
    'median', 'mean') returns the NaN-aware reduction instead of the samples.

    Parameters
    ----------
    array
        2-D raster on ``grid``.
    grid
        Grid of ``array``.
    line
        Shapely LineString in the grid's CRS.
    spacing
        Distance between samples, map units; default half a pixel.
    reducer
        ``"min"``, ``"max"``, ``"median"`` or ``"mean"``; default none (return all samples).

    Returns
    -------
    numpy.ndarray or float
        Float64 samples along the line, or, with ``reducer``, their NaN-aware reduction (NaN
        when every sample is NaN).

    Raises
    ------
    ValueError
        If ``reducer`` is not one of the names above.
    """
    step = spacing or grid.cell_size / 2.0
    length = float(line.length)
    n = max(2, int(math.ceil(length / step)) + 1)
    dists = np.linspace(0.0, length, n)
    import shapely

    pts = shapely.line_interpolate_point(line, dists)
    xy = shapely.get_coordinates(pts)
    rows, cols = grid.index(xy[:, 0], xy[:, 1])
    inside = grid.contains_pixel(rows, cols)
    vals = np.full(n, np.nan, dtype="float64")
    vals[inside] = array[rows[inside], cols[inside]]
    if reducer is None:
        return vals
    if np.all(np.isnan(vals)):
        return float("nan")
    reducers: dict[str, Any] = {"min": np.nanmin, "max": np.nanmax, "median": np.nanmedian, "mean": np.nanmean}
    if reducer not in reducers:
        raise ValueError(f"reducer must be one of {sorted(reducers)}, got {reducer!r}")
    return float(reducers[reducer](vals))
