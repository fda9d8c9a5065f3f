"""Scenes in local inbox folders: ``.SAFE`` folders, ``.zip`` products, per-band COG folders.

Partial arrivals are reported as :class:`~geofire.scenes.records.PendingScene` (never as scenes):

* names that downloaders use while writing (``.part``, ``.tmp``, ``.crdownload``...), dot-files
  (``write_safe`` and ``rsync`` stage into hidden folders) -- also *inside* a scene folder;
* anything modified less than ``settle_s`` seconds ago (a file still growing keeps touching
  its mtime; the default 30 s is far above the gap between writes of any copy tool);
* ``.SAFE`` folders whose ``manifest.safe`` lists files that are missing or have another size
  (ESA's XFDU manifest carries every data object's size), or, without a manifest, whose
  ``MTD_MSI*.xml`` lists band files that are not there;
* zips whose central directory cannot be read (truncated: the directory is at the end) and,
  in :func:`verify_scene`, zips whose members fail their CRC-32 check.

A settled entry that cannot be opened as a scene at all -- a ``.zip`` that is not a zip (no
zip signature at its start), a zip without Sentinel-2 metadata, metadata that does not parse --
is reported as :class:`UnreadableScene` (a PendingScene carrying the file stamp): waiting
cannot fix it, only new bytes can.
"""

from __future__ import annotations

import logging
import re
import time
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from geofire.errors import InputDataError
from geofire.scenes.records import PendingScene, Scene, is_partial_name, stat_stamp

__all__ = ["UnreadableScene", "scan_inbox", "verify_scene", "read_safe_scene", "read_zip_scene", "read_cog_folder"]

log = logging.getLogger(__name__)

_MTD_RE = re.compile(r"(^|/)MTD_MSIL(1C|2A)\.xml$")
_TL_RE = re.compile(r"(^|/)GRANULE/[^/]+/MTD_TL\.xml$")
_SIZE_RE = re.compile(r'<byteStream[^>]*size="(\d+)"[^>]*>\s*<fileLocation[^>]*href="([^"]+)"', re.S)
#: How a zip file starts: a local file header, or the end record of an empty archive.
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


@dataclass(frozen=True)
class UnreadableScene(PendingScene):
    """A settled inbox entry that cannot be opened as a scene (``reason`` says why).

    ``stamp`` (:func:`~geofire.scenes.records.stat_stamp` of its files) changes when its bytes
    change: the watcher reports it once per stamp instead of waiting on it.
    """

    stamp: str = ""


def _unreadable(path: Path, reason: str, source: str) -> UnreadableScene:
    return UnreadableScene(path, reason, source, stat_stamp(list(_files(path))))


def scan_inbox(folder: Path, *, settle_s: float = 30.0, now: float | None = None,
               source: str | None = None) -> tuple[list[Scene], list[PendingScene]]:
    """Scenes and partial arrivals directly inside ``folder`` (one entry = one product)."""
    folder = Path(folder)
    label = source or f"inbox:{folder}"
    if not folder.is_dir():
        raise InputDataError(f"inbox folder {folder} does not exist (create it, or fix watch.inbox)")
    now = time.time() if now is None else now
    scenes: list[Scene] = []
    pending: list[PendingScene] = []
    for entry in sorted(folder.iterdir()):
        try:
            item = _classify(entry, settle_s, now, label)
        except InputDataError as exc:  # unreadable metadata of a settled product: say why, go on
            pending.append(_unreadable(entry, f"unreadable: {exc}", label))
            continue
        if isinstance(item, Scene):
            scenes.append(item)
        elif isinstance(item, PendingScene):
            pending.append(item)
    return scenes, pending


def _files(path: Path) -> Iterator[Path]:
    if path.is_dir():
        yield from (p for p in path.rglob("*") if p.is_file())
    else:
        yield path


def _unsettled(path: Path, settle_s: float, now: float) -> str | None:
    newest, partial = 0.0, None
    for p in _files(path):
        if is_partial_name(p.name):
            partial = p
        try:
            newest = max(newest, p.stat().st_mtime)
        except OSError:  # vanished while we looked: still moving
            return f"{p.name} changed while scanning"
    if path.is_dir():
        newest = max(newest, path.stat().st_mtime)
    if partial is not None:
        return f"contains a partial file {partial.relative_to(path) if path.is_dir() else partial.name}"
    age = now - newest
    if age < settle_s:
        return f"modified {age:.0f} s ago (settle time {settle_s:g} s)"
    return None


def _classify(entry: Path, settle_s: float, now: float, source: str) -> Scene | PendingScene | None:
    if is_partial_name(entry.name):
        return (PendingScene(entry, "partial name (still being written)", source)
                if not entry.name.startswith(".") else None)
    name = entry.name
    if entry.is_dir() and name.upper().endswith(".SAFE"):
        kind = "safe"
    elif entry.is_file() and name.lower().endswith(".zip"):
        kind = "zip"
    elif entry.is_dir() and _band_files(entry):
        kind = "cog_folder"
    else:
        log.debug("inbox %s: ignoring %s (not a .SAFE folder, .zip or band-file folder)", entry.parent, name)
        return None
    reason = _unsettled(entry, settle_s, now)
    if reason:
        return PendingScene(entry, reason, source)
    if kind == "safe":
        return read_safe_scene(entry, source=source)
    if kind == "zip":
        return read_zip_scene(entry, source=source)
    return read_cog_folder(entry, source=source)


# ---- .SAFE -------------------------------------------------------------------------------------


def _footprint_from_tile(tl_path: Path | str, data: bytes | None = None):  # noqa: ANN202
    from shapely.geometry import box

    from geofire.aoi import to_crs
    from geofire.sentinel2.metadata import parse_tile_metadata

    geo = parse_tile_metadata(tl_path, data)
    if not geo.sizes:
        return None
    res = 10 if 10 in geo.sizes else min(geo.sizes)
    rows, cols = geo.sizes[res]
    if not rows or not cols:
        return None
    utm = box(geo.ulx, geo.uly - rows * res, geo.ulx + cols * res, geo.uly)
    return to_crs(utm, f"EPSG:{geo.epsg}", "EPSG:4326")


def _footprint_from_ext_pos(mtd_text: str):  # noqa: ANN202
    """``EXT_POS_LIST`` = "lat lon lat lon ..." (ESA product footprint) -> lon/lat polygon."""
    from shapely.geometry import Polygon

    m = re.search(r"<EXT_POS_LIST>([^<]*)</EXT_POS_LIST>", mtd_text)
    if not m:
        return None
    try:
        v = [float(x) for x in m.group(1).split()]
    except ValueError:
        return None
    if len(v) < 8 or len(v) % 2:
        return None
    return Polygon(list(zip(v[1::2], v[0::2], strict=True)))


def _missing_from_manifest(root: Path, manifest: str) -> list[str]:
    bad = []
    for size, href in _SIZE_RE.findall(manifest):
        p = root / href.lstrip("./")
        try:
            if p.stat().st_size != int(size):
                bad.append(href)
        except OSError:
            bad.append(href)
    return bad


def read_safe_scene(path: Path, *, source: str = "") -> Scene | PendingScene:
    """A ``.SAFE`` folder -> Scene, or PendingScene if files it lists are not all there."""
    from geofire.sentinel2.metadata import parse_product_metadata

    path = Path(path)
    mtds = sorted(path.glob("MTD_MSIL*.xml"))
    if not mtds:
        return PendingScene(path, "no MTD_MSIL1C.xml / MTD_MSIL2A.xml yet", source)
    man = path / "manifest.safe"
    if man.exists():
        bad = _missing_from_manifest(path, man.read_text(errors="replace"))
        if bad:
            return PendingScene(path, f"{len(bad)} file(s) listed in manifest.safe missing or incomplete "
                                      f"(e.g. {bad[0]})", source)
    info = parse_product_metadata(mtds[0])
    if not man.exists():
        missing = [f for f in info.image_files if not (path / f"{f}.jp2").exists() and not (path / f).exists()]
        if missing:
            return PendingScene(path, f"{len(missing)} band file(s) listed in {mtds[0].name} missing "
                                      f"(e.g. {missing[0]})", source)
    fp = _footprint_from_ext_pos(mtds[0].read_text(errors="replace"))
    if fp is None:
        tls = sorted(path.glob("GRANULE/*/MTD_TL.xml"))
        fp = _footprint_from_tile(tls[0]) if tls else None
    pid = info.product_id or path.name.removesuffix(".SAFE")
    return Scene(pid, info.baseline or "unknown", "safe", path, source, info.sensing_time, fp,
                 info.cloud_cover, stat_stamp(list(_files(path))))


# ---- .zip --------------------------------------------------------------------------------------


def read_zip_scene(path: Path, *, source: str = "") -> Scene | PendingScene:
    """A zipped ``.SAFE`` -> Scene (metadata read from inside the zip), or PendingScene."""
    from geofire.sentinel2.metadata import parse_product_metadata

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            mtd = next((n for n in names if _MTD_RE.search(n)), None)
            if mtd is None:
                return _unreadable(path, "zip has no MTD_MSIL1C.xml / MTD_MSIL2A.xml (not a Sentinel-2 product?)",
                                   source)
            text = zf.read(mtd)
            tl = next((n for n in names if _TL_RE.search(n)), None)
            tl_bytes = zf.read(tl) if tl else None
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        head = _head(path)
        if head is not None and not head.startswith(_ZIP_MAGIC):  # a settled file that is no zip at all
            return _unreadable(path, f"not a zip file (starts with {head[:4]!r}): {exc}", source)
        return PendingScene(path, f"not a complete zip yet ({exc})", source)
    except zipfile.LargeZipFile as exc:  # pragma: no cover - zip64 is read fine by zipfile
        return PendingScene(path, f"cannot read zip ({exc})", source)
    info = parse_product_metadata(f"{path}!/{mtd}", text)
    fp = _footprint_from_ext_pos(text.decode("utf-8", "replace"))
    if fp is None and tl_bytes is not None:
        fp = _footprint_from_tile(f"{path}!/{tl}", tl_bytes)
    pid = info.product_id or path.name.removesuffix(".zip").removesuffix(".SAFE")
    return Scene(pid, info.baseline or "unknown", "zip", path, source, info.sensing_time, fp,
                 info.cloud_cover, stat_stamp([path]))


def _head(path: Path) -> bytes | None:
    """The first 4 bytes of ``path`` (None if it cannot be read now)."""
    try:
        with open(path, "rb") as f:
            return f.read(4)
    except OSError:
        return None


def verify_scene(scene: Scene) -> str | None:
    """Full integrity check before a scene is processed; returns why it is incomplete, or None.

    Zips: every member's CRC-32 (``ZipFile.testzip``), which catches a zip whose tail arrived
    but whose middle is still zeros (sparse/parallel downloads). Folders were checked against
    their manifest while scanning; STAC items by their asset files.
    """
    if scene.kind != "zip":
        return None
    try:
        with zipfile.ZipFile(scene.path) as zf:
            bad = zf.testzip()
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:  # zlib errors surface as these
        return f"zip integrity check failed ({exc})"
    except Exception as exc:  # zlib.error on corrupt deflate streams
        return f"zip integrity check failed ({type(exc).__name__}: {exc})"
    if bad is not None:
        return f"zip integrity check failed: member {bad} has a bad CRC"
    return None


# ---- per-band COG folders ----------------------------------------------------------------------


def _band_files(folder: Path) -> dict[str, Path]:
    from geofire.sentinel2.bands import canonical_band

    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in (".tif", ".tiff", ".jp2") and not is_partial_name(p.name):
            band = canonical_band(p.stem)
            if band is not None and band not in out:
                out[band] = p
    return out


def read_cog_folder(path: Path, *, source: str = "") -> Scene | PendingScene:
    """A folder of per-band rasters (``B04.tif``, ``T48RYU_..._B12.tif``, ``swir22.tif``...).

    Identity, in order: a STAC item JSON inside the folder (its ``id`` and ``updated`` /
    ``s2:processing_baseline``); an ESA product name in the folder name (baseline); the
    ``PRODUCT_ID`` / ``PROCESSING_BASELINE`` tags of a band file; else the folder name with
    the content stamp as version (so rewritten bands count as new).
    """
    import json

    from shapely.geometry import box, shape

    from geofire.aoi import to_crs
    from geofire.grid import open_raster
    from geofire.sentinel2.metadata import parse_product_name, parse_time

    path = Path(path)
    bands = _band_files(path)
    if not bands:
        return PendingScene(path, "no band files (B02.tif, ...) yet", source)
    files = list(_files(path))
    stamp = stat_stamp(files)
    pid, version, t, fp, cloud = path.name, "", None, None, None
    for js in sorted(path.glob("*.json")):
        try:
            doc = json.loads(js.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and doc.get("type") == "Feature" and "id" in doc:
            props = doc.get("properties") or {}
            pid = str(doc["id"])
            version = str(props.get("updated") or props.get("s2:processing_baseline") or "")
            if props.get("datetime"):
                t = parse_time(props["datetime"])
            if doc.get("geometry"):
                fp = shape(doc["geometry"])
            cloud = props.get("eo:cloud_cover")
            break
    first = next(iter(bands.values()))
    with open_raster(first) as ds:  # InputDataError naming the file if it is not a raster
        tags = ds.tags()
        if fp is None and ds.crs is not None:
            fp = to_crs(box(*ds.bounds), ds.crs, "EPSG:4326")
    named = parse_product_name(path.name) or parse_product_name(tags.get("PRODUCT_ID", ""))
    if named is not None and pid == path.name:
        pid = named.product_id
        version = version or named.baseline
        t = t or named.sensing_time
    version = version or tags.get("PROCESSING_BASELINE", "")
    if t is None and tags.get("SENSING_TIME"):
        t = parse_time(tags["SENSING_TIME"])
    return Scene(pid, version or f"content-{stamp}", "cog_folder", path, source, t, fp,
                 float(cloud) if cloud is not None else None, stamp, {"bands": sorted(bands)})
