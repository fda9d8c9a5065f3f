"""Find the band files of a Sentinel-2 scene, whatever form it comes in.

:func:`open_source` turns a path into a :class:`SceneSource`: for each band, where its pixels
are (a GDAL-readable path + band index) and how to turn them into reflectance (scale and
offset), plus the product metadata. Reading pixels onto a grid is :mod:`geofire.sentinel2.stack`.

Supported inputs

* a ``.SAFE`` folder (L1C or L2A, JPEG 2000 per band) or the ``.zip`` it was delivered in
  (read in place through GDAL's ``/vsizip/``); also the ``MTD_MSIL*.xml`` file itself;
* a folder of per-band GeoTIFF/COG files named by band (``B02.tif``, ``T48RYU_..._B02_10m.tif``)
  or by STAC asset name (``blue.tif``, ``swir22.tif``, ``scl.tif``);
* one multi-band GeoTIFF or ENVI file whose band descriptions name the bands
  (``"20230514 20m: B12 2190nm"``);
* a local STAC item or static catalog (JSON, read with pystac; asset keys ``B02``/``blue``...,
  ``raster:bands`` scale/offset honoured).
"""

from __future__ import annotations

import json
import logging
import os
import re
import zipfile
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire.errors import InputDataError
from geofire.sentinel2.bands import BAND_NAMES, BY_NAME, canonical_band
from geofire.sentinel2.metadata import (
    ProductInfo,
    default_offset,
    parse_product_metadata,
    parse_product_name,
    parse_time,
)

__all__ = ["BandRef", "SceneExtent", "SceneSource", "open_source", "scene_extents"]

log = logging.getLogger(__name__)

_RASTER_EXT = (".tif", ".tiff", ".jp2", ".vrt", ".img", ".bin", ".dat")


@dataclass(frozen=True)
class BandRef:
    """Where one band's pixels are and how to convert them to reflectance:
    ``reflectance = (value + offset) / scale``; values equal to ``nodata`` are no data."""

    path: str
    index: int = 1
    scale: float = 10000.0
    offset: float = 0.0
    nodata: float | None = 0.0


@dataclass
class SceneSource:
    """A scene's band files and metadata (no pixels read yet)."""

    path: Path
    kind: str  # "safe", "safe-zip", "folder", "multiband", "stac"
    bands: dict[str, BandRef]
    info: ProductInfo = field(default_factory=ProductInfo)
    scl: BandRef | None = None
    #: facts the user should hear about how the scene was read (a guessed time, an assumed offset)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.bands = dict(sorted(self.bands.items(), key=lambda kv: BAND_NAMES.index(kv[0])))  # product order

    @property
    def band_names(self) -> list[str]:
        return [b for b in BAND_NAMES if b in self.bands]

    def require(self, needed: list[str] | set[str], what: str = "") -> None:
        from geofire.errors import MissingBandsError

        if not set(needed) <= set(self.bands):
            raise MissingBandsError(needed, self.band_names, what)


# ---- entry point ----------------------------------------------------------------------------

def open_source(
    path: str | os.PathLike[str],
    *,
    band_names: list[str | None] | None = None,
    dn_scale: float | None = None,
    dn_offset: float | None = None,
    sensing_time: datetime | None = None,
    item_id: str | None = None,
) -> SceneSource:
    """Inspect ``path`` and return its :class:`SceneSource`.

    ``band_names`` names the bands of a multi-band file in order (overrides descriptions).
    ``dn_scale``/``dn_offset`` override the DN -> reflectance conversion of GeoTIFF/ENVI/COG
    inputs (default: integer data and float data above 1.5 are DNs with quantification
    10000 and the baseline offset when the file says its baseline, else offset 0; float data
    at most 1.5 are reflectance). ``sensing_time`` fills in a time the file does not carry.
    ``item_id`` picks one item of a STAC catalog (default: the latest).

    Parameters
    ----------
    path
        A .SAFE folder or .zip, an ``MTD_MSIL1C/2A.xml``, a folder of band GeoTIFFs, a
        multi-band GeoTIFF/ENVI file or a STAC item/catalog JSON.
    band_names
        Band names (e.g. ``"B04"``) of a multi-band file, in band order; None for a layer to
        ignore (a true-colour or any other non-Sentinel-2 layer).
    dn_scale
        Quantification value: reflectance = (DN + ``dn_offset``) / ``dn_scale``.
    dn_offset
        DN offset (the processing-baseline offset, e.g. -1000).
    sensing_time
        Sensing time (UTC) to use when the input does not carry one.
    item_id
        ID of the STAC item to open from a catalog.

    Returns
    -------
    SceneSource
        The bands found (by name), the SCL layer if any, and the scene metadata.

    Raises
    ------
    InputDataError
        If ``path`` does not exist, is not a recognised Sentinel-2 input, or holds no
        Sentinel-2 band.
    """
    p = Path(os.fspath(path)).expanduser()
    if not p.exists():
        raise InputDataError(f"{p}: Sentinel-2 scene not found. Give a .SAFE folder or .zip, a folder of band "
                             "GeoTIFFs, a multi-band GeoTIFF/ENVI file or a STAC item/catalog JSON.")
    if p.is_dir() and (p.suffix.upper() == ".SAFE" or any(p.glob("MTD_MSIL*.xml"))):
        src = _open_safe_dir(p)
    elif p.is_file() and p.suffix.lower() == ".zip":
        src = _open_safe_zip(p)
    elif p.is_file() and re.fullmatch(r"MTD_MSIL(1C|2A)\.xml", p.name):
        src = _open_safe_dir(p.parent)
    elif p.is_file() and p.suffix.lower() == ".json":
        src = _open_stac(p, item_id=item_id, dn_scale=dn_scale, dn_offset=dn_offset)
    elif p.is_dir():
        src = _open_folder(p, dn_scale=dn_scale, dn_offset=dn_offset)
    elif p.is_file():
        src = _open_multiband(p, band_names=band_names, dn_scale=dn_scale, dn_offset=dn_offset)
    else:
        raise InputDataError(f"{p}: not a recognised Sentinel-2 input")
    if src.info.time_note:
        src.notes.append(src.info.time_note)
    if sensing_time is not None and (src.info.sensing_time is None or src.info.time_guessed):
        src.info.sensing_time = sensing_time
        src.notes = [n for n in src.notes if "sensing" not in n]
    elif src.info.sensing_time is None:
        src.notes.append(f"{p.name}: the scene carries no sensing time; set satellite.sensing_time so the fire "
                         "is placed in time (until then the workflow's reference time is used)")
    for note in src.notes:
        log.warning("%s", note)
    if not src.bands:
        raise InputDataError(f"{p}: no Sentinel-2 band found (looked for B01..B12/B8A by file name, band "
                             "description or STAC asset key)")
    log.info("%s: %s scene with bands %s%s", p, src.kind, ", ".join(src.band_names),
             " + SCL" if src.scl else "")
    return src


@dataclass(frozen=True)
class SceneExtent:
    """Where one band file of a scene lies: its outer pixel edges in its own CRS.

    Attributes
    ----------
    bounds
        (minx, miny, maxx, maxy) in ``crs`` units.
    crs
        The file's CRS (WKT, or ``EPSG:n`` for a STAC ``proj:code`` or the lon/lat of an item's bbox).
    source
        The file (or STAC item) the extent was read from, for messages.
    """

    bounds: tuple[float, float, float, float]
    crs: str
    source: str


def scene_extents(path: str | os.PathLike[str], *, item_id: str | None = None) -> list[SceneExtent]:
    """The extents of a scene's band files, from their headers: no pixel is read.

    The band files are found as :func:`open_source` finds them (a .SAFE folder or .zip, its
    ``MTD_MSIL*.xml``, a folder of band rasters, a multi-band GeoTIFF/ENVI file). A STAC item's
    local assets are opened; a remote asset gives the ``proj:bbox`` and ``proj:code`` (or
    ``proj:epsg``) it declares, and an item without either gives its ``bbox`` (lon/lat).

    Parameters
    ----------
    path
        The scene, as ``satellite.scene`` names it.
    item_id
        ID of the STAC item to use from a catalog (default: the latest).

    Returns
    -------
    list of SceneExtent
        One per distinct extent (the bands of one product usually share a single one).

    Raises
    ------
    InputDataError
        If the scene is missing, not a recognised input, a band file is unreadable or has no
        CRS, or a STAC item says nowhere where it lies.
    """
    p = Path(os.fspath(path)).expanduser()
    if not p.exists():
        raise InputDataError(f"{p}: Sentinel-2 scene not found")
    if p.is_dir() and (p.suffix.upper() == ".SAFE" or any(p.glob("MTD_MSIL*.xml"))):
        files = list(_pick_safe_files(_safe_members(p))[0].values())
    elif p.is_file() and re.fullmatch(r"MTD_MSIL(1C|2A)\.xml", p.name):
        files = list(_pick_safe_files(_safe_members(p.parent))[0].values())
    elif p.is_file() and p.suffix.lower() == ".zip":
        try:
            with zipfile.ZipFile(p) as zf:
                names = zf.namelist()
        except zipfile.BadZipFile as exc:
            raise InputDataError(f"{p}: not a valid zip file ({exc})") from exc
        files = list(_pick_safe_files(_zip_members(p, names))[0].values())
    elif p.is_file() and p.suffix.lower() == ".json":
        return _stac_extents(p, item_id)
    elif p.is_dir():
        files = [str(f) for f in _folder_files(p)[0].values()]
    else:
        files = [str(p)]
    if not files:
        raise InputDataError(f"{p}: no Sentinel-2 band file found")
    return _distinct([_file_extent(f) for f in files])


def _distinct(extents: list[SceneExtent]) -> list[SceneExtent]:
    """``extents`` without repeats of the same bounds in the same CRS (the first file names it)."""
    seen: dict[tuple[tuple[float, float, float, float], str], SceneExtent] = {}
    for e in extents:
        seen.setdefault((e.bounds, e.crs), e)
    return list(seen.values())


def _file_extent(path: str) -> SceneExtent:
    """The extent of one raster file from its header."""
    import rasterio

    from geofire.grid import open_raster

    with rasterio.Env(GDAL_PAM_ENABLED="NO"), open_raster(path) as ds:  # no .aux.xml beside the scene
        if ds.crs is None:
            raise InputDataError(f"{path}: the band file has no CRS/georeferencing")
        b = ds.bounds
        return SceneExtent((float(b.left), float(b.bottom), float(b.right), float(b.top)), ds.crs.to_wkt(), path)


def _stac_extents(path: Path, item_id: str | None) -> list[SceneExtent]:
    """The extents of a STAC item's band assets (see :func:`scene_extents`)."""
    item = _stac_item(path, item_id)
    out: list[SceneExtent] = []
    for key, asset in item.assets.items():
        href = asset.get_absolute_href() or asset.href
        if not href.lower().split("?")[0].endswith(_RASTER_EXT) or key.lower() == "scl":
            continue
        if _stac_band_name(key, _stac_band_fields(asset)) is None:
            continue
        local = href.removeprefix("file://")
        if "://" not in local and not local.startswith("/vsi") and Path(local).is_file():
            out.append(_file_extent(local))
            continue
        fields = {**item.properties, **asset.extra_fields}  # the asset's own fields win
        code = fields.get("proj:code") or (f"EPSG:{fields['proj:epsg']}" if fields.get("proj:epsg") else None)
        bbox = _bbox_2d(fields.get("proj:bbox"))
        if code and bbox:
            out.append(SceneExtent(bbox, str(code), f"{path}#{key}"))
    bbox = _bbox_2d(item.bbox)
    if not out and bbox:
        out.append(SceneExtent(bbox, "EPSG:4326", f"{path}#{item.id}"))
    if not out:
        raise InputDataError(f"{path}: STAC item {item.id} has no bbox and no band asset that says where it lies")
    return _distinct(out)


def _bbox_2d(bbox: Any) -> tuple[float, float, float, float] | None:
    """(minx, miny, maxx, maxy) of a STAC bbox (2-D or 3-D), or None when there is none."""
    if not isinstance(bbox, (list, tuple)) or len(bbox) not in (4, 6):
        return None
    b = [float(v) for v in bbox]
    half = len(b) // 2
    return (b[0], b[1], b[half], b[half + 1])


# ---- .SAFE ----------------------------------------------------------------------------------

_SAFE_BAND_RE = re.compile(r"_(B\d[\dA])(?:_(\d{2})m)?\.jp2$", re.IGNORECASE)
_SAFE_SCL_RE = re.compile(r"_SCL_(\d{2})m\.jp2$", re.IGNORECASE)


def _pick_safe_files(members: list[str]) -> tuple[dict[str, str], str | None]:
    """From the image file paths of a product pick, per band, the file at its native
    resolution (L2A has B02 at 10, 20 and 60 m); and the finest SCL."""
    best: dict[str, tuple[int, str]] = {}
    scl: tuple[int, str] | None = None
    for m in members:
        if "/IMG_DATA/" not in m.replace("\\", "/"):
            continue
        hit = _SAFE_BAND_RE.search(m)
        if hit:
            name = canonical_band(hit.group(1))
            if name is None:
                continue
            res = int(hit.group(2)) if hit.group(2) else BY_NAME[name].resolution_m
            # prefer the native resolution, else the finest available
            rank = 0 if res == BY_NAME[name].resolution_m else res
            if name not in best or rank < best[name][0]:
                best[name] = (rank, m)
            continue
        hit = _SAFE_SCL_RE.search(m)
        if hit:
            res = int(hit.group(1))
            if scl is None or res < scl[0]:
                scl = (res, m)
    return {k: v[1] for k, v in best.items()}, (scl[1] if scl else None)


def _safe_source(path: Path, kind: str, info: ProductInfo, files: dict[str, str], scl: str | None) -> SceneSource:
    if not info.baseline:
        log.warning("%s: no PROCESSING_BASELINE in the metadata; assuming no radiometric offset", path)
    bands = {b: BandRef(f, 1, info.quantification, info.offset(b), 0.0) for b, f in files.items()}
    scl_ref = BandRef(scl, 1, 1.0, 0.0, None) if scl else None
    if info.level == "L1C" and scl_ref is not None:
        scl_ref = None
    return SceneSource(path, kind, bands, info, scl_ref)


def _open_safe_dir(root: Path) -> SceneSource:
    mtds = sorted(root.glob("MTD_MSIL*.xml"))
    if not mtds:
        raise InputDataError(f"{root}: a .SAFE folder must contain MTD_MSIL1C.xml or MTD_MSIL2A.xml; "
                             "is the download complete?")
    info = parse_product_metadata(mtds[0])
    if not info.tile:
        info.tile = _tile_from_granule(root)
    files, scl = _pick_safe_files(_safe_members(root))
    return _safe_source(root, "safe", info, files, scl)


def _safe_members(root: Path) -> list[str]:
    """The JPEG 2000 image files of a .SAFE folder."""
    members = [str(p) for p in sorted((root / "GRANULE").glob("*/IMG_DATA/**/*.jp2"))]
    if not members:
        raise InputDataError(f"{root}: no JPEG 2000 band files under GRANULE/*/IMG_DATA")
    return members


def _tile_from_granule(root: Path) -> str:
    for g in (root / "GRANULE").glob("*"):
        m = re.search(r"_(T\d{2}[A-Z]{3})_", g.name)
        if m:
            return m.group(1)
    return ""


def _open_safe_zip(zpath: Path) -> SceneSource:
    try:
        with zipfile.ZipFile(zpath) as zf:
            names = zf.namelist()
            mtd = next((n for n in names if re.search(r"(^|/)MTD_MSIL(1C|2A)\.xml$", n)), None)
            if mtd is None:
                raise InputDataError(f"{zpath}: the zip holds no MTD_MSIL1C.xml/MTD_MSIL2A.xml; "
                                     "not a Sentinel-2 product")
            info = parse_product_metadata(f"{zpath}!{mtd}", zf.read(mtd))
    except zipfile.BadZipFile as exc:
        raise InputDataError(f"{zpath}: not a valid zip file ({exc})") from exc
    if not info.tile:
        m = re.search(r"_(T\d{2}[A-Z]{3})_", " ".join(names))
        info.tile = m.group(1) if m else ""
    files, scl = _pick_safe_files(_zip_members(zpath, names))
    if not files:
        raise InputDataError(f"{zpath}: no JPEG 2000 band files under GRANULE/*/IMG_DATA in the zip")
    return _safe_source(zpath, "safe-zip", info, files, scl)


def _zip_members(zpath: Path, names: list[str]) -> list[str]:
    """GDAL paths (``/vsizip/``) of the JPEG 2000 files among the members ``names`` of a zip."""
    return [f"/vsizip/{zpath.resolve()}/{n}" for n in names if n.lower().endswith(".jp2")]


# ---- per-band files, multi-band files -------------------------------------------------------

def _raster_meta(path: str) -> dict[str, Any]:
    from geofire.grid import open_raster

    with open_raster(path) as ds:
        return {"dtype": ds.dtypes[0], "count": ds.count, "nodata": ds.nodata,
                "descriptions": list(ds.descriptions), "tags": ds.tags(),
                "band_tags": [ds.tags(i) for i in range(1, ds.count + 1)],
                "sample_max": _sample_max(ds),
                "sample_max_by_band": [_sample_max(ds, i) for i in range(1, ds.count + 1)]}


def _sample_max(ds: Any, band: int = 1) -> float:
    """Max of a decimated read of one band (cheap: overview or strided read)."""
    import numpy as np

    h, w = max(1, min(ds.height, 256)), max(1, min(ds.width, 256))
    arr = ds.read(band, out_shape=(h, w), masked=True)
    vals = np.asarray(arr.compressed(), dtype="float64")
    vals = vals[np.isfinite(vals)]
    return float(vals.max()) if vals.size else 0.0


def _conversion(meta: dict[str, Any], baseline: str, dn_scale: float | None,
                dn_offset: float | None) -> tuple[float, float, float | None]:
    """(scale, offset, nodata) of a GeoTIFF/ENVI band file; ``baseline`` from the product info
    (else the file's ``s2:processing_baseline`` tag). DNs without a nodata value: 0 is no data."""
    baseline = baseline or meta["tags"].get("s2:processing_baseline")
    is_int = meta["dtype"].startswith(("uint", "int"))
    if dn_scale is not None:
        scale = float(dn_scale)
    elif is_int or meta["sample_max"] > 1.5:
        scale = 10000.0
    else:
        scale = 1.0
    if dn_offset is not None:
        offset = float(dn_offset)
    elif scale != 1.0 and baseline:
        offset = default_offset(baseline)
    else:
        offset = 0.0
    nodata = meta["nodata"] if meta["nodata"] is not None else (0.0 if scale != 1.0 else None)
    return scale, offset, nodata


def _info_from_tags(tags: dict[str, str], name_hint: str) -> ProductInfo:
    info = parse_product_name(tags.get("PRODUCT_ID", "") or name_hint) or ProductInfo()
    if tags.get("SENSING_TIME"):
        info.sensing_time = parse_time(tags["SENSING_TIME"])
    for key, attr in (("PLATFORM", "platform"), ("TILE", "tile"), ("PROCESSING_BASELINE", "baseline"),
                      ("PRODUCT_ID", "product_id"), ("PROCESSING_LEVEL", "level")):
        if tags.get(key):
            setattr(info, attr, tags[key])
    if info.sensing_time is None:
        m = re.search(r"(20\d{6})(?:T(\d{6}))?", name_hint)
        if m:
            info.sensing_time = parse_time(m.group(1) + "T" + (m.group(2) or "000000"))
            info.time_guessed = True
            info.time_note = (f"{name_hint}: sensing time {info.sensing_time:%Y-%m-%d %H:%M} UTC taken from the file "
                              "name" + ("" if m.group(2) else " (no time of day there: midnight assumed)")
                              + "; set satellite.sensing_time if it is wrong")
    return info


def _open_folder(folder: Path, *, dn_scale: float | None, dn_offset: float | None) -> SceneSource:
    found, scl = _folder_files(folder)
    bands: dict[str, BandRef] = {}
    info: ProductInfo | None = None
    for name, f in found.items():
        meta = _raster_meta(str(f))
        if info is None:
            info = _info_from_tags(meta["tags"], folder.name)
        scale, offset, nodata = _conversion(meta, info.baseline, dn_scale, dn_offset)
        bands[name] = BandRef(str(f), 1, scale, offset, nodata)
    scl_ref = BandRef(str(scl), 1, 1.0, 0.0, None) if scl else None
    return SceneSource(folder, "folder", bands, info or ProductInfo(), scl_ref)


def _folder_files(folder: Path) -> tuple[dict[str, Path], Path | None]:
    """The band files of a folder of per-band rasters by band name, and its SCL file."""
    files = sorted(f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in _RASTER_EXT)
    found: dict[str, Path] = {}
    scl: Path | None = None
    for f in files:
        stem = f.stem
        if re.search(r"(^|_)scl(_\d+m)?$", stem, re.IGNORECASE):
            scl = f
            continue
        token = re.split(r"[_\-.]", stem)
        name = canonical_band(stem)
        if name is None:
            for t in reversed(token):
                name = canonical_band(t)
                if name:
                    break
        if name is None:
            continue
        if name in found:
            raise InputDataError(f"{folder}: two files for band {name}: {found[name].name} and {f.name}")
        found[name] = f
    if not found:
        raise InputDataError(f"{folder}: no band files found; name them by band (B02.tif, ..._B12_20m.tif) or by "
                             "STAC asset (blue.tif, swir22.tif)")
    return found, scl


def _open_multiband(path: Path, *, band_names: list[str | None] | None, dn_scale: float | None,
                    dn_offset: float | None) -> SceneSource:
    meta = _raster_meta(str(path))
    n = meta["count"]
    labels: list[str | None]
    if band_names is not None:
        if len(band_names) != n:
            raise InputDataError(f"{path}: band_names lists {len(band_names)} names but the file has {n} bands")
        labels = list(band_names)
    else:
        labels = []
        for i in range(n):
            cands = [meta["descriptions"][i] or "", meta["tags"].get(f"Band_{i + 1}", ""),
                     *meta["band_tags"][i].values()]
            labels.append(next((c for c in cands if c and canonical_band(c)), None))
    bands: dict[str, BandRef] = {}
    scl: BandRef | None = None
    info = _info_from_tags(meta["tags"], path.name)
    if info.sensing_time is None:
        # band descriptions like "20230514 20m: B12 2190nm" (bcgov/wps-research convention)
        m = re.search(r"(?<!\d)(20\d{2}[01]\d[0-3]\d)(?!\d)", " ".join(d or "" for d in meta["descriptions"]))
        if m:
            info.sensing_time = parse_time(m.group(1) + "T000000")
            info.time_guessed = True
            info.time_note = (f"{path.name}: sensing date {m.group(1)} taken from the band descriptions (no time of "
                              "day there: midnight UTC assumed); set satellite.sensing_time if it is wrong")
    for i, lab in enumerate(labels, start=1):
        if lab and re.fullmatch(r"scl", str(lab).strip(), re.IGNORECASE):
            scl = BandRef(str(path), i, 1.0, 0.0, None)
            continue
        name = canonical_band(lab) if lab else None
        if name is None:
            continue
        if name in bands:
            raise InputDataError(f"{path}: bands {bands[name].index} and {i} are both {name}")
        # each layer on its own: a file may mix 8-bit true colour, DNs and reflectance
        scale, offset, nodata = _conversion({**meta, "sample_max": meta["sample_max_by_band"][i - 1]},
                                            info.baseline, dn_scale, dn_offset)
        bands[name] = BandRef(str(path), i, scale, offset, nodata)
    if not bands:
        raise InputDataError(
            f"{path}: none of the {n} band descriptions names a Sentinel-2 band ({meta['descriptions']}); "
            "set satellite.band_names in the workflow (e.g. [B12, B11, B09])")
    return SceneSource(path, "multiband", bands, info, scl)


# ---- STAC -----------------------------------------------------------------------------------

def _stac_band_fields(asset: Any) -> dict[str, Any]:
    """The band name and the value conversion of a single-band STAC asset, from STAC 1.1
    ``bands`` (``raster:scale``, ``raster:offset``, ``nodata``, ``eo:common_name``), asset-level
    fields, or the STAC 1.0 ``eo:bands`` / ``raster:bands`` arrays."""
    x = asset.extra_fields
    b11 = (x.get("bands") or [{}])[0]
    rb = (x.get("raster:bands") or [{}])[0]
    eo = (x.get("eo:bands") or [{}])[0]
    out: dict[str, Any] = {"names": [b11.get("name"), b11.get("eo:common_name"), eo.get("name"),
                                     eo.get("common_name")]}
    for key, legacy in (("raster:scale", "scale"), ("raster:offset", "offset"), ("nodata", "nodata")):
        for where in (b11, x, rb):
            k = key if where is not rb else legacy
            if k in where:
                out[legacy] = where[k]
                break
    return out


def _stac_conversion(fields: dict[str, Any], baseline: str, dn_scale: float | None,
                     dn_offset: float | None) -> tuple[float, float, bool]:
    """(scale, offset, offset known) of a STAC band: the user's override, else the asset's
    scale/offset, else quantification 10000 with the offset of the processing baseline."""
    if dn_scale is not None or dn_offset is not None:
        scale = float(dn_scale) if dn_scale is not None else 10000.0
        return scale, float(dn_offset) if dn_offset is not None else default_offset(baseline), True
    if "scale" in fields:
        # STAC: reflectance = value * scale + offset  ->  (value + offset/scale) / (1/scale)
        s = float(fields["scale"])
        o = float(fields.get("offset", 0.0))
        return 1.0 / s, o / s, True
    return 10000.0, default_offset(baseline), bool(baseline)


def _stac_item(path: Path, item_id: str | None) -> Any:
    """The ``pystac.Item`` a STAC item file or catalog stands for (``item_id``, else the latest),
    its asset hrefs made absolute."""
    import pystac

    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputDataError(f"{path}: cannot read the STAC JSON ({exc})") from exc
    try:
        if doc.get("type") == "Feature":
            item = pystac.Item.from_file(str(path))
        else:
            cat = pystac.read_file(str(path))
            items = list(cat.get_items(recursive=True)) if hasattr(cat, "get_items") else []
            if item_id is not None:
                items = [i for i in items if i.id == item_id]
            if not items:
                raise InputDataError(f"{path}: the STAC catalog has no item{' ' + repr(item_id) if item_id else ''}")
            item = max(items, key=lambda i: i.datetime or datetime.min.replace(tzinfo=UTC))
    except InputDataError:
        raise
    except Exception as exc:  # pystac raises many kinds
        raise InputDataError(f"{path}: not a valid STAC item or catalog ({exc})") from exc
    item.make_asset_hrefs_absolute()
    return item


def _stac_band_name(key: str, fields: dict[str, Any]) -> str | None:
    """The Sentinel-2 band a STAC asset holds: by its key, else by the names its fields give."""
    name = canonical_band(key)
    for cand in fields["names"]:
        name = name or (canonical_band(str(cand)) if cand else None)
    return name


def _open_stac(path: Path, *, item_id: str | None, dn_scale: float | None = None,
               dn_offset: float | None = None) -> SceneSource:
    item = _stac_item(path, item_id)
    props = item.properties
    info = ProductInfo(
        product_id=str(props.get("s2:product_uri", item.id)).removesuffix(".SAFE"),
        platform=_platform_name(props.get("platform", "")),
        tile=_stac_tile(props, item.id),
        baseline=str(props.get("s2:processing_baseline", "") or ""),
        sensing_time=item.datetime.astimezone(UTC) if item.datetime else None,
        level="L2A" if "L2A" in item.id.upper() or "l2a" in str(item.collection_id or "").lower() else "L1C"
        if "L1C" in item.id.upper() else "",
    )
    named = parse_product_name(info.product_id)
    if named:
        info.tile = info.tile or named.tile
        info.baseline = info.baseline or named.baseline
        info.level = info.level or named.level
    bands: dict[str, BandRef] = {}
    scl: BandRef | None = None
    unknown_offset: list[str] = []
    for key, asset in item.assets.items():
        href = asset.get_absolute_href() or asset.href
        if not href.lower().split("?")[0].endswith(_RASTER_EXT):
            continue
        if key.lower() in ("scl",):
            scl = BandRef(href, 1, 1.0, 0.0, None)
            continue
        fields = _stac_band_fields(asset)
        name = _stac_band_name(key, fields)
        if name is None or key.lower().endswith(("-jp2", "_jp2")) and name in bands:
            continue
        scale, offset, known = _stac_conversion(fields, info.baseline, dn_scale, dn_offset)
        if not known:
            unknown_offset.append(name)
        nodata = fields.get("nodata", 0.0)
        bands[name] = BandRef(href, 1, scale, offset, None if nodata is None else float(nodata))
    src = SceneSource(path, "stac", bands, info, scl)
    if unknown_offset:
        src.notes.append(
            f"{path.name}: item {item.id} gives neither raster:scale/raster:offset nor the processing baseline for "
            f"{', '.join(sorted(unknown_offset))}: reflectance = DN / 10000 with no offset was assumed. Scenes of "
            "processing baseline 04.00 or later (from 2022-01-25, and reprocessed archives) need offset -1000: "
            "set satellite.dn_offset: -1000 for them")
    return src


def _platform_name(p: str) -> str:
    s = str(p).lower().replace("sentinel-", "").replace("sentinel", "")
    return f"Sentinel-{s.upper()}" if s in ("2a", "2b", "2c", "2d") else str(p)


def _stac_tile(props: dict[str, Any], item_id: str) -> str:
    if "s2:mgrs_tile" in props:
        return "T" + str(props["s2:mgrs_tile"]).lstrip("T")
    if "mgrs:utm_zone" in props:
        return (f"T{int(props['mgrs:utm_zone']):02d}"
                f"{props.get('mgrs:latitude_band', '')}{props.get('mgrs:grid_square', '')}")
    m = re.search(r"(\d{2}[A-Z]{3})", item_id)
    return "T" + m.group(1) if m else ""
