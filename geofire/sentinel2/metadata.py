"""Sentinel-2 product metadata: product names, ``MTD_MSIL1C.xml`` / ``MTD_MSIL2A.xml`` and
``MTD_TL.xml`` parsing, and the DN -> reflectance rule by processing baseline.

Reflectance rule (ESA, "Sentinel-2 L1C and L2A: new processing baseline 04.00",
COPE-GSEG-EOPG-TN-21-0005, and the product specification S2-PDGS-TAS-DI-PSD v14.9)::

    reflectance = (DN + ADD_OFFSET[band]) / QUANTIFICATION_VALUE

with ``ADD_OFFSET`` = ``RADIO_ADD_OFFSET`` (L1C) or ``BOA_ADD_OFFSET`` (L2A) = -1000 for
processing baseline >= 04.00 and 0 before. The offset is decided by the *baseline*, not the
date (reprocessed archives carry new baselines for old dates). When the metadata lists the
offsets they are used as given; when a baseline >= 04.00 product lacks them (stripped
metadata), -1000 is assumed and a warning logged. DN 0 is "no data", DN 65535 "saturated".
"""

from __future__ import annotations

import logging
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from geofire.errors import InputDataError
from geofire.sentinel2.bands import BANDS

__all__ = [
    "ProductInfo",
    "TileGeocoding",
    "parse_product_name",
    "parse_product_metadata",
    "parse_tile_metadata",
    "parse_time",
    "baseline_tuple",
    "default_offset",
    "NODATA_DN",
    "SATURATED_DN",
]

log = logging.getLogger(__name__)

NODATA_DN = 0
SATURATED_DN = 65535

_NAME_RE = re.compile(
    r"(?P<mission>S2[A-D])_MSI(?P<level>L1C|L2A)_(?P<start>\d{8}T\d{6})_N(?P<baseline>\d{4})_"
    r"R(?P<orbit>\d{3})_(?P<tile>T\d{2}[A-Z]{3})_(?P<gen>\d{8}T\d{6})")
_PLATFORM = {"S2A": "Sentinel-2A", "S2B": "Sentinel-2B", "S2C": "Sentinel-2C", "S2D": "Sentinel-2D"}


def parse_time(text: str) -> datetime:
    """Parse an ESA/ISO time (``2022-08-24T03:35:41.024Z``, ``20220824T033541``) as aware UTC."""
    s = text.strip()
    if re.fullmatch(r"\d{8}T\d{6}", s):
        return datetime.strptime(s, "%Y%m%dT%H%M%S").replace(tzinfo=UTC)
    if s.endswith("Z"):
        s = s[:-1] + "+00:00"
    try:
        t = datetime.fromisoformat(s)
    except ValueError as exc:
        raise InputDataError(f"cannot parse the time {text!r} (expected ISO 8601, e.g. 2022-08-24T03:35:41Z)") from exc
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.astimezone(UTC)


def baseline_tuple(baseline: str | None) -> tuple[int, int] | None:
    """``"05.10"`` or ``"0510"`` -> (5, 10); None if unknown."""
    if not baseline:
        return None
    s = baseline.strip().lstrip("N")
    m = re.fullmatch(r"(\d{1,2})\.(\d{2})", s) or re.fullmatch(r"(\d{2})(\d{2})", s)
    if not m:
        raise InputDataError(f"processing baseline {baseline!r} is not of the form NN.NN")
    return int(m.group(1)), int(m.group(2))


def default_offset(baseline: str | None) -> float:
    """The add-offset ESA applies for ``baseline``: -1000 from 04.00 on, else 0."""
    bt = baseline_tuple(baseline)
    return -1000.0 if bt is not None and bt >= (4, 0) else 0.0


@dataclass
class ProductInfo:
    """What geofire needs from a product's metadata."""

    product_id: str = ""
    level: str = ""
    platform: str = ""
    tile: str = ""
    baseline: str = ""
    sensing_time: datetime | None = None
    quantification: float = 10000.0
    #: band name -> add offset (DN units); bands missing here get ``default_offset``.
    offsets: dict[str, float] = field(default_factory=dict)
    #: relative paths (no extension) of the image files listed in the metadata.
    image_files: list[str] = field(default_factory=list)
    cloud_cover: float | None = None
    #: the sensing time was guessed (from a file name or a date without time of day) ...
    time_guessed: bool = False
    #: ... and how, in words, for the user
    time_note: str = ""

    def offset(self, band: str) -> float:
        if band in self.offsets:
            return self.offsets[band]
        return default_offset(self.baseline)

    def tags(self) -> dict[str, str]:
        return {
            "SENSING_TIME": self.sensing_time.strftime("%Y-%m-%dT%H:%M:%SZ") if self.sensing_time else "",
            "PLATFORM": self.platform,
            "TILE": self.tile,
            "PROCESSING_BASELINE": self.baseline,
            "PRODUCT_ID": self.product_id,
            "PROCESSING_LEVEL": self.level,
        }


def parse_product_name(name: str) -> ProductInfo | None:
    """Fields from an ESA product name (``S2A_MSIL2A_20220824T033541_N0510_R060_T48RYU_...``)."""
    m = _NAME_RE.search(name)
    if not m:
        return None
    b = m.group("baseline")
    return ProductInfo(
        product_id=m.group(0), level=m.group("level"), platform=_PLATFORM[m.group("mission")],
        tile=m.group("tile"), baseline=f"{b[:2]}.{b[2:]}", sensing_time=parse_time(m.group("start")),
    )


def _strip_ns(root: ET.Element) -> ET.Element:
    for el in root.iter():
        if isinstance(el.tag, str) and "}" in el.tag:
            el.tag = el.tag.split("}", 1)[1]
    return root


def _find_text(root: ET.Element, tag: str) -> str | None:
    el = root.find(f".//{tag}")
    return el.text.strip() if el is not None and el.text else None


def _read_xml(path: Path | str, data: bytes | None = None) -> ET.Element:
    try:
        root = ET.fromstring(data) if data is not None else ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputDataError(f"{path}: cannot parse the Sentinel-2 metadata XML ({exc})") from exc
    return _strip_ns(root)


def parse_product_metadata(path: Path | str, data: bytes | None = None) -> ProductInfo:
    """Parse ``MTD_MSIL1C.xml`` / ``MTD_MSIL2A.xml`` (``data`` = its bytes when read from a zip)."""
    root = _read_xml(path, data)
    info = ProductInfo()
    level = _find_text(root, "PROCESSING_LEVEL") or ""
    info.level = ("L2A" if "2A" in level or "Level-2A" in root.tag
                  else ("L1C" if level or "Level-1C" in root.tag else ""))
    info.product_id = (_find_text(root, "PRODUCT_URI") or "").removesuffix(".SAFE")
    info.baseline = _find_text(root, "PROCESSING_BASELINE") or ""
    start = _find_text(root, "PRODUCT_START_TIME") or _find_text(root, "DATATAKE_SENSING_START")
    info.sensing_time = parse_time(start) if start else None
    info.platform = _find_text(root, "SPACECRAFT_NAME") or ""
    from_name = parse_product_name(info.product_id or str(path))
    if from_name:
        info.tile = from_name.tile
        info.product_id = info.product_id or from_name.product_id
        info.platform = info.platform or from_name.platform
        info.baseline = info.baseline or from_name.baseline
        info.sensing_time = info.sensing_time or from_name.sensing_time
        info.level = info.level or from_name.level
    q = _find_text(root, "BOA_QUANTIFICATION_VALUE") or _find_text(root, "QUANTIFICATION_VALUE")
    if q:
        info.quantification = float(q)
    for tag in ("BOA_ADD_OFFSET", "RADIO_ADD_OFFSET"):
        for el in root.iter(tag):
            bid = el.get("band_id")
            if bid is not None and el.text and 0 <= int(bid) < len(BANDS):
                info.offsets[BANDS[int(bid)].name] = float(el.text)
    if not info.offsets and default_offset(info.baseline) != 0:
        log.warning("%s: baseline %s but no ADD_OFFSET in the metadata; assuming -1000 (ESA baseline 04.00 rule)",
                    path, info.baseline)
    info.image_files = [el.text.strip() for el in root.iter("IMAGE_FILE") if el.text]
    cc = _find_text(root, "Cloud_Coverage_Assessment")
    info.cloud_cover = float(cc) if cc else None
    return info


@dataclass(frozen=True)
class TileGeocoding:
    epsg: int
    ulx: float
    uly: float
    sizes: dict[int, tuple[int, int]]  # resolution -> (rows, cols)


def parse_tile_metadata(path: Path | str, data: bytes | None = None) -> TileGeocoding:
    """Tile geocoding from ``GRANULE/*/MTD_TL.xml``."""
    root = _read_xml(path, data)
    code = _find_text(root, "HORIZONTAL_CS_CODE")
    if not code:
        raise InputDataError(f"{path}: no HORIZONTAL_CS_CODE in the tile metadata")
    epsg = int(code.split(":")[-1])
    sizes: dict[int, tuple[int, int]] = {}
    for el in root.iter("Size"):
        r = int(el.get("resolution", "0"))
        sizes[r] = (int(_find_text(el, "NROWS") or 0), int(_find_text(el, "NCOLS") or 0))
    gp = root.find(".//Geoposition")
    if gp is None:
        raise InputDataError(f"{path}: no Geoposition in the tile metadata")
    return TileGeocoding(epsg, float(_find_text(gp, "ULX") or 0), float(_find_text(gp, "ULY") or 0), sizes)
