"""Areas of interest: load a polygon from a file or WKT, pick the processing CRS."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely
from pyproj import CRS, Transformer
from shapely.geometry.base import BaseGeometry

from geofire.errors import ConfigError, CRSError, InputDataError

if TYPE_CHECKING:  # geofire.grid imports rasterio (0.3 s), which a CRS pick does not need
    from geofire.grid import GeoGrid

__all__ = ["AOI", "load_aoi", "utm_crs_for", "to_crs"]

WGS84 = CRS.from_epsg(4326)


def utm_crs_for(lon: float, lat: float) -> CRS:
    """The WGS 84 / UTM zone containing (lon, lat) (EPSG:326xx north, 327xx south)."""
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise CRSError(f"({lon}, {lat}) is not a lon/lat position; is the AOI in a projected CRS without a CRS tag?")
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def to_crs(geom: BaseGeometry, src: Any, dst: Any) -> BaseGeometry:
    """Reproject a shapely geometry (always_xy: x = easting/longitude)."""
    src_crs, dst_crs = CRS.from_user_input(src), CRS.from_user_input(dst)
    if src_crs == dst_crs:
        return geom
    tr = Transformer.from_crs(src_crs, dst_crs, always_xy=True)
    return shapely.transform(geom, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))


@dataclass(frozen=True)
class AOI:
    """An area of interest: ``geometry`` in ``crs`` (the processing CRS, projected, metres).

    Parameters
    ----------
    geometry
        The area, in ``crs`` coordinates (metres).
    crs
        The processing CRS; projected, metric.
    name
        Label used in messages and output names.
    """

    geometry: BaseGeometry
    crs: CRS
    name: str = "aoi"

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        minx, miny, maxx, maxy = self.geometry.bounds
        return (minx, miny, maxx, maxy)

    def lonlat(self) -> BaseGeometry:
        """The AOI geometry in WGS 84 longitude/latitude.

        Returns
        -------
        BaseGeometry
            ``geometry`` reprojected to EPSG:4326 (x = longitude, y = latitude, degrees).
        """
        return to_crs(self.geometry, self.crs, WGS84)

    def grid(self, resolution: float, margin: float = 0.0) -> GeoGrid:
        """North-up processing grid over the AOI bounds (+ margin), snapped to ``resolution``.

        Parameters
        ----------
        resolution
            Square pixel size, metres (CRS units).
        margin
            Distance added on every side of the AOI bounds, metres.

        Returns
        -------
        GeoGrid
            Grid in ``crs`` whose origin is aligned to a multiple of ``resolution``.

        Raises
        ------
        ConfigError
            If the AOI plus margin has no area (a point or an axis-parallel line).
        """
        from geofire.grid import GeoGrid

        minx, miny, maxx, maxy = self.bounds
        if not (maxx - minx + 2 * margin > 0 and maxy - miny + 2 * margin > 0):
            raise ConfigError(
                f"AOI {self.name!r} has no area (a point or a straight line at {minx:.1f}, {miny:.1f} in "
                f"{self.crs.to_string()}); give a polygon, or a margin_m around it")
        return GeoGrid.from_bounds((minx - margin, miny - margin, maxx + margin, maxy + margin), resolution, self.crs)


def load_aoi(source: str | os.PathLike[str] | BaseGeometry, *, crs: Any = None, source_crs: Any = None,
             name: str | None = None) -> AOI:
    """Load an AOI from a vector file (GeoJSON, GeoPackage, anything pyogrio reads), a WKT
    string, or a shapely geometry; all its features are dissolved into one geometry.

    Parameters
    ----------
    source
        A vector file path, a WKT string or a shapely geometry. Invalid geometries are repaired
        with ``shapely.make_valid``.
    crs
        The processing CRS (anything ``pyproj.CRS.from_user_input`` accepts); must be
        projected. Default: the WGS 84 / UTM zone of the AOI's centroid.
    source_crs
        CRS of WKT or shapely input (default lon/lat, EPSG:4326); files carry their own.
    name
        Label of the AOI; default: the file stem, or ``"aoi"``.

    Returns
    -------
    AOI
        The dissolved geometry reprojected to the processing CRS.

    Raises
    ------
    InputDataError
        If the file is missing, unreadable or has no features, the text is neither a file nor
        WKT, or the geometry is empty.
    CRSError
        If the file has no CRS, ``crs`` is not projected, or the centroid is not a lon/lat
        position.
    """
    geom, src_crs = _read_geometry(source, source_crs)
    if geom.is_empty:
        raise InputDataError(f"{source}: the AOI geometry is empty")
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    if crs is None:
        c = to_crs(geom, src_crs, WGS84).centroid
        dst = utm_crs_for(c.x, c.y)
    else:
        dst = CRS.from_user_input(crs)
        if not dst.is_projected:
            raise CRSError(f"processing CRS {dst.to_string()} is not projected; "
                           "use a metric CRS (e.g. a UTM zone) or leave crs unset")
    label = name or (Path(os.fspath(source)).stem
                     if isinstance(source, (str, os.PathLike)) and Path(os.fspath(source)).suffix else "aoi")
    return AOI(to_crs(geom, src_crs, dst), dst, label)


def _read_geometry(source: Any, source_crs: Any) -> tuple[BaseGeometry, CRS]:
    if isinstance(source, BaseGeometry):
        return source, CRS.from_user_input(source_crs or WGS84)
    text = os.fspath(source)
    path = Path(text)
    if path.suffix and (path.exists() or "/" in text or "\\" in text):
        if not path.exists():
            raise InputDataError(f"{path}: AOI file not found")
        import geopandas as gpd

        try:
            df = gpd.read_file(path)
        except Exception as exc:
            raise InputDataError(f"{path}: cannot read the AOI as vector data ({exc})") from exc
        if df.empty:
            raise InputDataError(f"{path}: the AOI file has no features")
        if df.crs is None:
            raise CRSError(f"{path}: the AOI file has no CRS; "
                           "GeoJSON without one is lon/lat, other formats must declare it")
        return shapely.union_all(df.geometry.values), CRS.from_user_input(df.crs)
    try:
        return shapely.from_wkt(text), CRS.from_user_input(source_crs or WGS84)
    except Exception as exc:
        raise InputDataError(f"AOI {text[:60]!r} is neither an existing file nor valid WKT ({exc})") from exc
