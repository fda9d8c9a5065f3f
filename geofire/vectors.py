"""Reading vector files with errors a user can act on (the vector twin of
:func:`geofire.grid.open_raster`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geofire.errors import InputDataError

if TYPE_CHECKING:
    import geopandas as gpd

__all__ = ["read_vectors", "list_layers"]


def list_layers(path: str | os.PathLike[str]) -> list[str]:
    """Names of the layers of a vector file (GeoPackage, GeoJSON, Shapefile, ...).

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    list of str

    Raises
    ------
    geofire.errors.InputDataError
        The file cannot be opened as vectors.
    """
    import pyogrio

    try:
        return [str(row[0]) for row in pyogrio.list_layers(path)]
    except Exception as exc:
        raise InputDataError(f"{path}: cannot list its vector layers ({exc})") from exc


def read_vectors(path: str | os.PathLike[str], what: str, *, layer: str | None = None, crs: Any = None,
                 require_crs: bool = True) -> gpd.GeoDataFrame:
    """A vector file as a GeoDataFrame, or an error that names the file and what it was for.

    Parameters
    ----------
    path
        The file (any format GDAL reads).
    what
        What the file holds, for messages (e.g. ``"ignition polygons"``).
    layer
        The layer to read (default: the first).
    crs
        Reproject to this CRS (default: keep the file's).
    require_crs
        Refuse a file without a CRS (its coordinates could be anywhere).

    Returns
    -------
    geopandas.GeoDataFrame

    Raises
    ------
    geofire.errors.InputDataError
        The file is unreadable, or has no CRS while ``require_crs`` is set.
    """
    import geopandas as gpd

    p = Path(path)
    try:
        df = gpd.read_file(p, layer=layer) if layer is not None else gpd.read_file(p)
    except Exception as exc:
        raise InputDataError(f"{p}: cannot read the {what} ({exc})") from exc
    if df.crs is None:
        if require_crs:
            raise InputDataError(f"{p}: the {what} has no CRS; save it with one (e.g. as GeoPackage)")
        return df
    return df.to_crs(crs) if crs is not None else df
