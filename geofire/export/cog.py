"""Cloud-Optimized GeoTIFF checks for the raster products.

The layout rules (tiles, overviews for images larger than 512 px, IFDs before the image data,
overview data before full-resolution data, a ghost area naming the layout) are checked with
rio-cogeo's ``cog_validate``, a port of GDAL's ``validate_cloud_optimized_geotiff.py`` (Rouault,
https://gdal.org/drivers/raster/cog.html). On top of it geofire requires what the products
promise (issue "GIS outputs"): lossless DEFLATE, ZSTD or LZW compression with a predictor
(2 for integers, 3 for floats), a nodata value and a CRS. :func:`ensure_cog` rewrites a file
that fails the layout check as a COG, atomically.
"""

from __future__ import annotations

import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from geofire.errors import InputDataError
from geofire.grid import GeoGrid, atomic_output, open_raster, write_raster

__all__ = ["CogReport", "validate_cog", "ensure_cog", "COG_MEDIA_TYPE"]

log = logging.getLogger(__name__)

COG_MEDIA_TYPE = "image/tiff; application=geotiff; profile=cloud-optimized"
GOOD_CODECS = {"DEFLATE", "ZSTD", "LZW"}


@dataclass
class CogReport:
    """Result of :func:`validate_cog`: ``valid`` is False when ``errors`` is not empty."""

    path: str
    valid: bool
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    width: int = 0
    height: int = 0
    count: int = 0
    dtype: str = ""
    crs: str | None = None
    compression: str | None = None
    predictor: int | None = None
    nodata: float | None = None
    blocksize: tuple[int, int] | None = None
    overviews: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["nodata"] is not None and d["nodata"] != d["nodata"]:
            d["nodata"] = "nan"
        return d


def validate_cog(path: str | os.PathLike[str], *, require_nodata: bool = True,
                 require_overviews_above: int = 512) -> CogReport:
    """Check ``path`` is a valid COG with lossless compression + predictor, nodata and CRS.

    ``require_overviews_above``: images wider or taller than this many pixels must have
    internal overviews (GDAL's validator only warns; geofire makes it an error).
    """
    from rio_cogeo.cogeo import cog_validate

    p = Path(path)
    with open_raster(p) as ds:
        rep = CogReport(str(p), True, width=ds.width, height=ds.height, count=ds.count, dtype=ds.dtypes[0],
                        crs=ds.crs.to_string() if ds.crs else None, nodata=ds.nodata,
                        blocksize=tuple(ds.block_shapes[0]) if ds.block_shapes else None,
                        overviews=list(ds.overviews(1)))
        img = ds.tags(ns="IMAGE_STRUCTURE")
        rep.compression = (img.get("COMPRESSION") or (ds.compression.name if ds.compression else None))
        rep.compression = rep.compression.upper() if rep.compression else None
        pred = img.get("PREDICTOR")
        rep.predictor = int(pred) if pred and pred.isdigit() else None
        is_float = ds.dtypes[0].startswith("float")
    ok, errors, warnings = cog_validate(str(p), strict=False, quiet=True)
    rep.errors += [str(e) for e in errors]
    for w in warnings:
        if "overview" in str(w).lower() and max(rep.width, rep.height) > require_overviews_above:
            rep.errors.append(f"{w} (geofire requires internal overviews above {require_overviews_above} px)")
        else:
            rep.warnings.append(str(w))
    if rep.crs is None:
        rep.errors.append("no CRS")
    if rep.compression is None or rep.compression == "NONE":
        rep.errors.append("not compressed (use DEFLATE or ZSTD with a predictor)")
    elif rep.compression not in GOOD_CODECS:
        rep.warnings.append(f"compression {rep.compression} (lossy or unusual; expected DEFLATE/ZSTD)")
    if rep.compression in GOOD_CODECS:
        want = 3 if is_float else 2
        if rep.predictor is None or rep.predictor == 1:
            rep.errors.append(f"no predictor (expected PREDICTOR={want} for {rep.dtype})")
        elif rep.predictor != want:
            rep.warnings.append(f"PREDICTOR={rep.predictor} (PREDICTOR={want} is usual for {rep.dtype})")
    if require_nodata and rep.nodata is None:
        rep.errors.append("no nodata value set (float rasters: NaN; masks: e.g. 255)")
    if max(rep.width, rep.height) > require_overviews_above and not rep.overviews:
        msg = "no internal overviews"
        if msg not in " ".join(rep.errors):
            rep.errors.append(msg)
    if Path(str(p) + ".ovr").exists():
        rep.warnings.append("an external .ovr sits next to it (overviews should be internal)")
    rep.valid = not rep.errors
    return rep


def ensure_cog(path: str | os.PathLike[str], *, resampling: str | None = None) -> bool:
    """Rewrite ``path`` as a COG (DEFLATE + predictor, overviews, float nodata NaN if unset),
    atomically, unless it already passes :func:`validate_cog`. Returns True if rewritten.
    Overviews use nearest resampling for integer rasters (masks, classes), average for floats,
    unless ``resampling`` says otherwise."""
    import numpy as np
    import rasterio
    import rasterio.shutil

    p = Path(path)
    rep = validate_cog(p)
    if rep.valid:
        return False
    is_float = rep.dtype.startswith("float")
    opts: dict[str, Any] = {"driver": "COG", "compress": "DEFLATE",
                            "predictor": "FLOATING_POINT" if is_float else "YES",
                            "overview_resampling": resampling or ("average" if is_float else "nearest"),
                            "blocksize": 256}
    try:
        if rep.nodata is None and is_float:  # rewrite the pixels with NaN declared as nodata
            with open_raster(p) as src:
                grid = GeoGrid.from_dataset(src)
                data, tags, desc = src.read(), src.tags(), [d or "" for d in src.descriptions]
            write_raster(p, data, grid, nodata=np.nan, descriptions=desc if any(desc) else None, tags=tags,
                         overview_resampling=opts["overview_resampling"])
        else:
            with atomic_output(p) as tmp:
                rasterio.shutil.copy(p, tmp, **opts)
    except rasterio.errors.RasterioError as exc:
        raise InputDataError(f"{p}: cannot rewrite as a Cloud-Optimized GeoTIFF ({exc})") from exc
    log.warning("%s was not a valid COG (%s); rewrote it", p, "; ".join(rep.errors))
    return True
