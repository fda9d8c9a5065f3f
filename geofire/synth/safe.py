"""Write a synthetic Sentinel-2 product in the real ``.SAFE`` folder layout.

Used by test fixtures and the demo scenario to build scenes that the geofire readers (and
GDAL's SENTINEL2 driver) read exactly like products downloaded from the Copernicus Data
Space: same folder structure, file names, metadata fields, JPEG 2000 band files.

Layout written (ESA "Sentinel-2 Products Specification Document", S2-PDGS-TAS-DI-PSD v14.9)::

    S2A_MSIL2A_20220824T033541_N0510_R060_T48RYU_20220824T070802.SAFE/
        MTD_MSIL2A.xml                       (L1C: MTD_MSIL1C.xml)
        manifest.safe
        DATASTRIP/DS_.../MTD_DS.xml
        GRANULE/L2A_T48RYU_A037386_20220824T033541/
            MTD_TL.xml                       tile geocoding (EPSG code, sizes, UL corner)
            QI_DATA/
            IMG_DATA/R10m/T48RYU_20220824T033541_B02_10m.jp2   (L2A, one folder per resolution)
                     R20m/..._B11_20m.jp2, ..._SCL_20m.jp2
                     R60m/..._B01_60m.jp2
            IMG_DATA/T48RYU_20220824T033541_B02.jp2              (L1C, one flat folder)

DNs are written as given: for processing baseline >= 04.00 the caller's DNs must already
contain the +1000 radiometric offset (``DN = reflectance * 10000 + 1000``); use
:func:`reflectance_to_dn` to get it right. The metadata then lists ``BOA_ADD_OFFSET`` (L2A) or
``RADIO_ADD_OFFSET`` (L1C) = -1000 for every band, exactly as ESA products since 25 January
2022 do (ESA, "Sentinel-2: New processing baseline 04.00", COPE-GSEG-EOPG-TN-21-0005).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, Literal
from xml.sax.saxutils import escape

import numpy as np
from affine import Affine
from pyproj import CRS

from geofire.errors import ConfigError
from geofire.sentinel2.bands import BANDS, BY_NAME, L2A_BANDS, canonical_band

__all__ = ["write_safe", "reflectance_to_dn", "product_name", "baseline_has_offset"]

QUANTIFICATION = 10000
OFFSET = -1000
_PLATFORMS = {"Sentinel-2A": "S2A", "Sentinel-2B": "S2B", "Sentinel-2C": "S2C", "Sentinel-2D": "S2D"}
# Reference for the (synthetic but plausible) absolute orbit number: S2A orbit 37386 started
# about 2022-08-24T02:30Z; the orbit period is 100.6 minutes (ESA Sentinel-2 mission guide).
_ORBIT_EPOCH = {"S2A": (datetime(2022, 8, 24, 2, 30, tzinfo=UTC), 37386),
                "S2B": (datetime(2022, 8, 24, 2, 30, tzinfo=UTC), 28553),
                "S2C": (datetime(2025, 1, 21, 0, 0, tzinfo=UTC), 1900),
                "S2D": (datetime(2026, 1, 1, 0, 0, tzinfo=UTC), 100)}
_ORBIT_PERIOD_S = 100.6 * 60.0
_PLATFORM_NAMES = {v: k for k, v in _PLATFORMS.items()}


def baseline_has_offset(baseline: str) -> bool:
    """True for processing baselines >= 04.00, which add the -1000 DN offset."""
    try:
        major, minor = (int(p) for p in str(baseline).strip().split("."))
    except ValueError as exc:
        raise ConfigError(f"processing baseline {baseline!r} is not of the form 'NN.NN' (e.g. '05.10')") from exc
    return (major, minor) >= (4, 0)


def reflectance_to_dn(reflectance: np.ndarray, baseline: str) -> np.ndarray:
    """Reflectance (0-1, NaN = nodata) -> uint16 DN as ESA stores it for ``baseline``.

    ``DN = round(reflectance * 10000) - offset`` with offset -1000 for baselines >= 04.00 and 0
    before; NaN becomes 0 (nodata), values above the range become 65535 (saturated), valid
    pixels never become 0 (clipped to 1).
    """
    r = np.asarray(reflectance, dtype="float64")
    add = 1000.0 if baseline_has_offset(baseline) else 0.0
    dn = np.round(r * QUANTIFICATION + add)
    dn = np.where(np.isfinite(dn), np.clip(dn, 1, 65535), 0)
    return dn.astype("uint16")


def _platform_code(platform: str) -> str:
    code = _PLATFORMS.get(platform) or (platform if platform in _PLATFORMS.values() else None)
    if code is None:
        raise ConfigError(f"unknown platform {platform!r}; use one of {', '.join(_PLATFORMS)}")
    return code


def _utc(t: datetime) -> datetime:
    if t.tzinfo is None:
        raise ConfigError(f"sensing_time {t.isoformat()} has no timezone; pass an aware UTC datetime")
    return t.astimezone(UTC)


def product_name(*, level: str, baseline: str, sensing_time: datetime, tile: str = "T48RYU",
                 platform: str = "Sentinel-2A") -> str:
    """ESA product name, e.g. ``S2A_MSIL2A_20220824T033541_N0510_R060_T48RYU_20220824T070802.SAFE``.

    The relative orbit and the generation time (sensing + 3 h 32 min 21 s, a typical
    latency) are derived deterministically from the inputs.
    """
    t = _utc(sensing_time)
    code = _platform_code(platform)
    gen = t + timedelta(hours=3, minutes=32, seconds=21)
    rel = _relative_orbit(code, t)
    return (f"{code}_MSI{level}_{t:%Y%m%dT%H%M%S}_N{baseline.replace('.', '')}_R{rel:03d}_"
            f"{tile}_{gen:%Y%m%dT%H%M%S}.SAFE")


def _absolute_orbit(code: str, t: datetime) -> int:
    epoch, orbit = _ORBIT_EPOCH[code]
    return max(1, orbit + int((t - epoch).total_seconds() // _ORBIT_PERIOD_S))


def _relative_orbit(code: str, t: datetime) -> int:
    # 143 orbits per 10-day repeat cycle; orbit 37386 of S2A is relative orbit 60.
    return (_absolute_orbit(code, t) - 37386 + 60 - 1) % 143 + 1 if code == "S2A" else \
        (_absolute_orbit(code, t) % 143) + 1


def _normalise_bands(bands: dict[str, np.ndarray], level: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key, arr in bands.items():
        name = canonical_band(key)
        if name is None:
            raise ConfigError(f"write_safe: {key!r} is not a Sentinel-2 band name (use B01..B12, B8A)")
        if level == "L2A" and name not in L2A_BANDS:
            raise ConfigError(f"write_safe: Level-2A products have no {name} (cirrus); drop it or write L1C")
        if name in out:
            raise ConfigError(f"write_safe: band {name} given twice ({key!r})")
        a = np.asarray(arr)
        if a.ndim != 2:
            raise ConfigError(f"write_safe: band {name} must be a 2-D array, got shape {a.shape}")
        if a.dtype != np.uint16:
            if not np.issubdtype(a.dtype, np.integer) or (a.size and (a.min() < 0 or a.max() > 65535)):
                raise ConfigError(f"write_safe: band {name} must hold uint16 DNs, got {a.dtype}"
                                  " (convert reflectance with reflectance_to_dn)")
            a = a.astype("uint16")
        out[name] = a
    # product order
    order = [b.name for b in BANDS]
    return {n: out[n] for n in sorted(out, key=order.index)}


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


def _tile_shape(bands: dict[str, np.ndarray], scl: np.ndarray | None) -> tuple[int, int]:
    """The 10 m (rows, cols) implied by the bands, checking they all agree."""
    cands: list[tuple[str, int, tuple[int, int]]] = []
    for name, a in bands.items():
        cands.append((name, BY_NAME[name].resolution_m // 10, a.shape))
    if scl is not None:
        cands.append(("SCL", 2, np.asarray(scl).shape))
    if not cands:
        raise ConfigError("write_safe: no bands given")
    # The finest band fixes the shape exactly; coarser ones must equal ceil(H / factor).
    cands.sort(key=lambda c: c[1])
    name0, f0, (h0, w0) = cands[0]
    H, W = h0 * f0, w0 * f0
    for name, f, shp in cands:
        want = (_ceil_div(H, f), _ceil_div(W, f))
        if f == f0:
            want = (h0, w0)
        if tuple(shp) != want:
            raise ConfigError(
                f"write_safe: band {name} (native {f * 10} m) has shape {tuple(shp)}, expected {want} "
                f"for a {H}x{W} 10 m tile (from {name0}); give each band at its native resolution "
                "(10 m bands HxW, 20 m H/2xW/2, 60 m H/6xW/6)")
    return H, W


def _write_jp2(path: Path, arr: np.ndarray, transform: Affine, crs: CRS) -> None:
    """Lossless (reversible 5/3 wavelet) JPEG 2000 through GDAL's JP2OpenJPEG driver."""
    import rasterio
    import rasterio.shutil
    from rasterio.io import MemoryFile

    profile = {"driver": "GTiff", "width": arr.shape[1], "height": arr.shape[0], "count": 1,
               "dtype": "uint16", "crs": crs.to_wkt(), "transform": transform, "nodata": 0}
    with rasterio.Env(GDAL_PAM_ENABLED="NO"), MemoryFile() as mem:
        with mem.open(**profile) as src:
            src.write(arr, 1)
        with mem.open() as src:
            opts = {"QUALITY": "100", "REVERSIBLE": "YES", "YCBCR420": "NO"}
            if min(arr.shape) >= 1024:  # ESA products use 1024x1024 codeblocks/tiles
                opts.update(BLOCKXSIZE="1024", BLOCKYSIZE="1024")
            rasterio.shutil.copy(src, path, driver="JP2OpenJPEG", **opts)


def _res_transform(t10: Affine, factor: int) -> Affine:
    return t10 @ Affine.scale(factor)


def write_safe(
    parent_dir: Path,
    *,
    level: Literal["L1C", "L2A"],
    baseline: str,
    sensing_time: datetime,
    bands: dict[str, np.ndarray],
    crs: Any,
    transform_10m: Affine,
    tile: str = "T48RYU",
    platform: str = "Sentinel-2A",
    scl: np.ndarray | None = None,
) -> Path:
    """Write a Sentinel-2 ``.SAFE`` product folder into ``parent_dir`` and return its path.

    Parameters
    ----------
    parent_dir
        Folder to create the product in (created if missing). An existing product of the same
        name is replaced (the new one is built in a temporary folder and renamed into place).
    level
        ``"L1C"`` (top-of-atmosphere) or ``"L2A"`` (bottom-of-atmosphere, per-resolution
        folders, optional SCL).
    baseline
        Processing baseline ``"NN.NN"``; >= ``"04.00"`` writes the -1000 add-offsets.
    sensing_time
        Aware datetime of the datatake start (``PRODUCT_START_TIME``).
    bands
        Band name (``B02``/``B2``/``blue``...) -> uint16 DN array at the band's native
        resolution: 10 m bands HxW, 20 m bands H/2 x W/2, 60 m bands H/6 x W/6 (ceil).
        DN 0 = nodata, 65535 = saturated, as in ESA products.
    crs, transform_10m
        CRS of the tile (a UTM zone) and the affine transform of the 10 m grid.
    tile, platform
        MGRS tile id with the leading ``T`` and ``Sentinel-2A``/``-2B``/``-2C``.
    scl
        Level-2A scene classification (uint8, values 0-11) at 20 m; L2A only.

    Returns
    -------
    Path of the ``.SAFE`` folder. The same inputs give byte-identical files.
    """
    if level not in ("L1C", "L2A"):
        raise ConfigError(f"write_safe: level must be 'L1C' or 'L2A', got {level!r}")
    if scl is not None and level != "L2A":
        raise ConfigError("write_safe: an SCL layer exists only in Level-2A products")
    if not (len(tile) == 6 and tile[0] == "T"):
        raise ConfigError(f"write_safe: tile {tile!r} must look like 'T48RYU' (T + MGRS tile id)")
    crs_obj = CRS.from_user_input(crs)
    epsg = crs_obj.to_epsg()
    if epsg is None or not crs_obj.is_projected:
        raise ConfigError(f"write_safe: Sentinel-2 tiles are in a UTM zone with an EPSG code; got {crs_obj.name}")
    t = _utc(sensing_time)
    has_offset = baseline_has_offset(baseline)
    code = _platform_code(platform)
    bands = _normalise_bands(bands, level)
    if scl is not None:
        scl = np.asarray(scl)
        if scl.ndim != 2 or (scl.size and (scl.min() < 0 or scl.max() > 11)):
            raise ConfigError("write_safe: scl must be a 2-D array of SCL classes 0-11")
        scl = scl.astype("uint8")
    H, W = _tile_shape(bands, scl)
    if abs(transform_10m.a - 10) > 1e-6 or abs(transform_10m.e + 10) > 1e-6 or transform_10m.b or transform_10m.d:
        raise ConfigError(f"write_safe: transform_10m must be a north-up 10 m grid, got {tuple(transform_10m)[:6]}")

    name = product_name(level=level, baseline=baseline, sensing_time=t, tile=tile, platform=platform)
    abs_orbit = _absolute_orbit(code, t)
    stamp = f"{t:%Y%m%dT%H%M%S}"
    gen = t + timedelta(hours=3, minutes=32, seconds=21)
    granule_id = f"{level}_{tile}_A{abs_orbit:06d}_{stamp}"
    ds_id = f"DS_2APS_{gen:%Y%m%dT%H%M%S}_S{stamp}"
    prefix = f"{tile}_{stamp}"

    parent = Path(parent_dir)
    parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".safe-", dir=parent))
    try:
        root = staging / name
        gran = root / "GRANULE" / granule_id
        img = gran / "IMG_DATA"
        for d in (img, gran / "QI_DATA", gran / "AUX_DATA", root / "DATASTRIP" / ds_id / "QI_DATA",
                  root / "AUX_DATA", root / "HTML", root / "rep_info"):
            d.mkdir(parents=True, exist_ok=True)
        image_files: list[str] = []
        layers: list[tuple[str, int, np.ndarray]] = [(n, BY_NAME[n].resolution_m, a) for n, a in bands.items()]
        if scl is not None:
            layers.append(("SCL", 20, scl))
        for bname, res, arr in layers:
            if level == "L2A":
                folder = img / f"R{res}m"
                folder.mkdir(exist_ok=True)
                fname = f"{prefix}_{bname}_{res}m"
            else:
                folder = img
                fname = f"{prefix}_{bname}"
            _write_jp2(folder / f"{fname}.jp2", arr, _res_transform(transform_10m, res // 10), crs_obj)
            image_files.append(str((folder / fname).relative_to(root)))

        product_type = "S2MSI2A" if level == "L2A" else "S2MSI1C"
        ctx: dict[str, Any] = dict(level=level, baseline=baseline, t=t, gen=gen, code=code, platform=platform,
                   name=name, granule_id=granule_id, ds_id=ds_id, abs_orbit=abs_orbit,
                   rel_orbit=_relative_orbit(code, t), product_type=product_type,
                   has_offset=has_offset, image_files=image_files, tile=tile)
        _write_text(root / f"MTD_MSI{level}.xml", _product_xml(**ctx))
        _write_text(gran / "MTD_TL.xml", _tile_xml(level=level, tile=tile, t=t, code=code, ds_id=ds_id,
                                                  gen=gen, crs=crs_obj, epsg=epsg, H=H, W=W,
                                                  t10=transform_10m, baseline=baseline))
        _write_text(root / "DATASTRIP" / ds_id / "MTD_DS.xml", _datastrip_xml(level=level, t=t, code=code,
                                                                              baseline=baseline, ds_id=ds_id))
        _write_text(root / "INSPIRE.xml", _inspire_xml(name=name, t=t))
        _write_text(root / "manifest.safe", _manifest(root, name, level))

        dst = parent / name
        if dst.exists():
            shutil.rmtree(dst)
        os.replace(root, dst)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return dst


# ---- metadata ------------------------------------------------------------------------------

def _iso(t: datetime, ms: bool = True) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%S") + (f".{t.microsecond // 1000:03d}Z" if ms else "Z")


def _write_text(path: Path, text: str) -> None:
    path.write_bytes(text.encode("utf-8"))


def _product_xml(*, level: str, baseline: str, t: datetime, gen: datetime, code: str, platform: str,
                 name: str, granule_id: str, ds_id: str, abs_orbit: int, rel_orbit: int,
                 product_type: str, has_offset: bool, image_files: list[str], tile: str) -> str:
    l2a = level == "L2A"
    ns = ("https://psd-14.sentinel2.eo.esa.int/PSD/User_Product_Level-2A.xsd" if l2a
          else "https://psd-14.sentinel2.eo.esa.int/PSD/User_Product_Level-1C.xsd")
    root_tag = "Level-2A_User_Product" if l2a else "Level-1C_User_Product"
    stop = t + timedelta(seconds=5)
    files = "\n".join(f"              <IMAGE_FILE>{escape(f)}</IMAGE_FILE>" for f in image_files)
    band_list = "\n".join(f"            <BAND_NAME>{b.physical}</BAND_NAME>" for b in BANDS
                          if l2a is False or b.name != "B10")
    if l2a:
        quant = ("        <QUANTIFICATION_VALUES_LIST>\n"
                 f"          <BOA_QUANTIFICATION_VALUE unit=\"none\">{QUANTIFICATION}</BOA_QUANTIFICATION_VALUE>\n"
                 "          <AOT_QUANTIFICATION_VALUE unit=\"none\">1000.0</AOT_QUANTIFICATION_VALUE>\n"
                 "          <WVP_QUANTIFICATION_VALUE unit=\"cm\">1000.0</WVP_QUANTIFICATION_VALUE>\n"
                 "        </QUANTIFICATION_VALUES_LIST>\n")
        scl_legend = "".join(
            f"        <Scene_Classification_ID>\n"
            f"          <SCENE_CLASSIFICATION_TEXT>SC_{v}</SCENE_CLASSIFICATION_TEXT>\n"
            f"          <SCENE_CLASSIFICATION_INDEX>{k}</SCENE_CLASSIFICATION_INDEX>\n"
            f"        </Scene_Classification_ID>\n"
            for k, v in _SCL_TEXT.items())
        scl_list = f"      <Scene_Classification_List>\n{scl_legend}      </Scene_Classification_List>\n"
    else:
        quant = f"        <QUANTIFICATION_VALUE unit=\"none\">{QUANTIFICATION}</QUANTIFICATION_VALUE>\n"
        scl_list = ""
    # the radiometric offsets (baseline >= 04.00): same list, named per level
    list_tag, item_tag = ("BOA_ADD_OFFSET_VALUES_LIST", "BOA_ADD_OFFSET") if l2a else \
        ("Radiometric_Offset_List", "RADIO_ADD_OFFSET")
    offs = ""
    if has_offset:
        offs = (f"        <{list_tag}>\n"
                + "".join(f"          <{item_tag} band_id=\"{i}\">{OFFSET}</{item_tag}>\n" for i in range(len(BANDS)))
                + f"        </{list_tag}>\n")
    spectral = "".join(
        f"          <Spectral_Information bandId=\"{i}\" physicalBand=\"{b.physical}\">\n"
        f"            <RESOLUTION>{b.resolution_m}</RESOLUTION>\n"
        f"            <Wavelength>\n"
        f"              <CENTRAL unit=\"nm\">{b.wavelength_nm}</CENTRAL>\n"
        f"            </Wavelength>\n"
        f"          </Spectral_Information>\n" for i, b in enumerate(BANDS))
    datastrip_id = f"{code}_OPER_MSI_{level}_{ds_id}_N{baseline}"
    return f"""<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<n1:{root_tag} xmlns:n1="{ns}" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
  <n1:General_Info>
    <Product_Info>
      <PRODUCT_START_TIME>{_iso(t)}</PRODUCT_START_TIME>
      <PRODUCT_STOP_TIME>{_iso(stop)}</PRODUCT_STOP_TIME>
      <PRODUCT_URI>{name}</PRODUCT_URI>
      <PROCESSING_LEVEL>Level-{level[1:]}</PROCESSING_LEVEL>
      <PRODUCT_TYPE>{product_type}</PRODUCT_TYPE>
      <PROCESSING_BASELINE>{baseline}</PROCESSING_BASELINE>
      <PRODUCT_DOI>https://doi.org/10.5270/S2_-{'znk9xsj' if l2a else '742ikth'}</PRODUCT_DOI>
      <GENERATION_TIME>{_iso(gen)}</GENERATION_TIME>
      <PREVIEW_IMAGE_URL>Not applicable</PREVIEW_IMAGE_URL>
      <PREVIEW_GEO_INFO>Not applicable</PREVIEW_GEO_INFO>
      <Datatake datatakeIdentifier="G{code}_{t:%Y%m%dT%H%M%S}_{abs_orbit:06d}_N{baseline}">
        <SPACECRAFT_NAME>{platform}</SPACECRAFT_NAME>
        <DATATAKE_TYPE>INS-NOBS</DATATAKE_TYPE>
        <DATATAKE_SENSING_START>{_iso(t)}</DATATAKE_SENSING_START>
        <SENSING_ORBIT_NUMBER>{rel_orbit}</SENSING_ORBIT_NUMBER>
        <SENSING_ORBIT_DIRECTION>DESCENDING</SENSING_ORBIT_DIRECTION>
      </Datatake>
      <Query_Options completeSingleTile="true">
        <PRODUCT_FORMAT>SAFE_COMPACT</PRODUCT_FORMAT>
      </Query_Options>
      <Product_Organisation>
        <Granule_List>
          <Granule datastripIdentifier="{datastrip_id}" granuleIdentifier="{granule_id}" imageFormat="JPEG2000">
{files}
          </Granule>
        </Granule_List>
      </Product_Organisation>
      <BAND_LIST>
{band_list}
      </BAND_LIST>
    </Product_Info>
    <Product_Image_Characteristics>
      <Special_Values>
        <SPECIAL_VALUE_TEXT>NODATA</SPECIAL_VALUE_TEXT>
        <SPECIAL_VALUE_INDEX>0</SPECIAL_VALUE_INDEX>
      </Special_Values>
      <Special_Values>
        <SPECIAL_VALUE_TEXT>SATURATED</SPECIAL_VALUE_TEXT>
        <SPECIAL_VALUE_INDEX>65535</SPECIAL_VALUE_INDEX>
      </Special_Values>
      <Image_Display_Order>
        <RED_CHANNEL>3</RED_CHANNEL>
        <GREEN_CHANNEL>2</GREEN_CHANNEL>
        <BLUE_CHANNEL>1</BLUE_CHANNEL>
      </Image_Display_Order>
      <Reflectance_Conversion>
        <U>0.97</U>
      </Reflectance_Conversion>
{quant}{offs}      <Spectral_Information_List>
{spectral}      </Spectral_Information_List>
      <PHYSICAL_GAINS>1.0</PHYSICAL_GAINS>
      <REFERENCE_BAND>B2</REFERENCE_BAND>
{scl_list}    </Product_Image_Characteristics>
  </n1:General_Info>
  <n1:Geometric_Info>
    <Product_Footprint>
      <Product_Footprint>
        <Global_Footprint>
          <EXT_POS_LIST>see GRANULE/{granule_id}/MTD_TL.xml</EXT_POS_LIST>
        </Global_Footprint>
      </Product_Footprint>
      <RASTER_CS_TYPE>POINT</RASTER_CS_TYPE>
      <PIXEL_ORIGIN>1</PIXEL_ORIGIN>
    </Product_Footprint>
    <Coordinate_Reference_System>
      <GEO_TABLES version="1">EPSG</GEO_TABLES>
      <HORIZONTAL_CS_TYPE>GEOGRAPHIC</HORIZONTAL_CS_TYPE>
    </Coordinate_Reference_System>
  </n1:Geometric_Info>
  <n1:Quality_Indicators_Info>
    <Cloud_Coverage_Assessment>0.0</Cloud_Coverage_Assessment>
  </n1:Quality_Indicators_Info>
</n1:{root_tag}>
"""


_SCL_TEXT = {0: "NODATA", 1: "SATURATED_DEFECTIVE", 2: "CAST_SHADOWS", 3: "CLOUD_SHADOWS",
             4: "VEGETATION", 5: "NOT_VEGETATED", 6: "WATER", 7: "UNCLASSIFIED",
             8: "CLOUD_MEDIUM_PROBA", 9: "CLOUD_HIGH_PROBA", 10: "THIN_CIRRUS", 11: "SNOW_ICE"}


def _tile_xml(*, level: str, tile: str, t: datetime, code: str, ds_id: str, gen: datetime, crs: CRS,
              epsg: int, H: int, W: int, t10: Affine, baseline: str) -> str:
    l2a = level == "L2A"
    ns = ("https://psd-14.sentinel2.eo.esa.int/PSD/S2_PDI_Level-2A_Tile_Metadata.xsd" if l2a
          else "https://psd-14.sentinel2.eo.esa.int/PSD/S2_PDI_Level-1C_Tile_Metadata.xsd")
    root_tag = "Level-2A_Tile_ID" if l2a else "Level-1C_Tile_ID"
    sizes = "".join(
        f"      <Size resolution=\"{r}\">\n        <NROWS>{_ceil_div(H, r // 10)}</NROWS>\n"
        f"        <NCOLS>{_ceil_div(W, r // 10)}</NCOLS>\n      </Size>\n" for r in (10, 20, 60))
    geopos = "".join(
        f"      <Geoposition resolution=\"{r}\">\n        <ULX>{_num(t10.c)}</ULX>\n        <ULY>{_num(t10.f)}</ULY>\n"
        f"        <XDIM>{r}</XDIM>\n        <YDIM>-{r}</YDIM>\n      </Geoposition>\n" for r in (10, 20, 60))
    sensing = t + timedelta(minutes=8, seconds=27)  # tile sensing is later than datatake start
    tile_id = f"{code}_OPER_MSI_{level}_TL_{ds_id[3:]}_A{_absolute_orbit(code, t):06d}_{tile}_N{baseline}"
    return f"""<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<n1:{root_tag} xmlns:n1="{ns}" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
  <n1:General_Info>
    <TILE_ID metadataLevel="Brief">{tile_id}</TILE_ID>
    <DATASTRIP_ID metadataLevel="Standard">{code}_OPER_MSI_{level}_{ds_id}_N{baseline}</DATASTRIP_ID>
    <DOWNLINK_PRIORITY metadataLevel="Standard">NOMINAL</DOWNLINK_PRIORITY>
    <SENSING_TIME metadataLevel="Standard">{_iso(sensing)}</SENSING_TIME>
    <Archiving_Info metadataLevel="Expertise">
      <ARCHIVING_CENTRE>2APS</ARCHIVING_CENTRE>
      <ARCHIVING_TIME>{_iso(gen)}</ARCHIVING_TIME>
    </Archiving_Info>
  </n1:General_Info>
  <n1:Geometric_Info>
    <Tile_Geocoding metadataLevel="Brief">
      <HORIZONTAL_CS_NAME>{escape(crs.name)}</HORIZONTAL_CS_NAME>
      <HORIZONTAL_CS_CODE>EPSG:{epsg}</HORIZONTAL_CS_CODE>
{sizes}{geopos}    </Tile_Geocoding>
  </n1:Geometric_Info>
  <n1:Quality_Indicators_Info metadataLevel="Full">
    <Image_Content_QI>
      <CLOUDY_PIXEL_PERCENTAGE>0.0</CLOUDY_PIXEL_PERCENTAGE>
    </Image_Content_QI>
  </n1:Quality_Indicators_Info>
</n1:{root_tag}>
"""


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def _datastrip_xml(*, level: str, t: datetime, code: str, baseline: str, ds_id: str) -> str:
    return f"""<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<n1:Level-{level[1:]}_DataStrip_ID xmlns:n1="https://psd-14.sentinel2.eo.esa.int/PSD/S2_PDI_Level-{level[1:]}_Datastrip_Metadata.xsd">
  <n1:General_Info>
    <DATASTRIP_ID>{code}_OPER_MSI_{level}_{ds_id}_N{baseline}</DATASTRIP_ID>
    <SPACECRAFT_NAME>{_PLATFORM_NAMES[code]}</SPACECRAFT_NAME>
    <DATATAKE_SENSING_START>{_iso(t)}</DATATAKE_SENSING_START>
    <Processing_Info>
      <PROCESSING_BASELINE>{baseline}</PROCESSING_BASELINE>
    </Processing_Info>
  </n1:General_Info>
</n1:Level-{level[1:]}_DataStrip_ID>
"""


def _inspire_xml(*, name: str, t: datetime) -> str:
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<gmd:MD_Metadata xmlns:gmd="http://www.isotc211.org/2005/gmd" xmlns:gco="http://www.isotc211.org/2005/gco">
  <gmd:fileIdentifier><gco:CharacterString>{name[:-5]}</gco:CharacterString></gmd:fileIdentifier>
  <gmd:dateStamp><gco:Date>{t:%Y-%m-%d}</gco:Date></gmd:dateStamp>
</gmd:MD_Metadata>
"""


def _manifest(root: Path, name: str, level: str) -> str:
    """An XFDU manifest listing every data object with its size and MD5 (as ESA products do)."""
    items = []
    for p in sorted(q for q in root.rglob("*") if q.is_file()):
        rel = p.relative_to(root).as_posix()
        md5 = hashlib.md5(p.read_bytes()).hexdigest()
        oid = rel.replace("/", "_").replace(".", "_")
        items.append(
            f"    <dataObject ID=\"{escape(oid)}\">\n"
            f"      <byteStream mimeType=\"application/octet-stream\" size=\"{p.stat().st_size}\">\n"
            f"        <fileLocation locatorType=\"URL\" href=\"./{escape(rel)}\"/>\n"
            f"        <checksum checksumName=\"MD5\">{md5}</checksum>\n      </byteStream>\n    </dataObject>\n")
    version = f"esa/safe/sentinel/1.1/sentinel-2/msi/archive_l{level[1:].lower()}_user_product"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<xfdu:XFDU xmlns:xfdu="urn:ccsds:schema:xfdu:1" version="{version}">
  <informationPackageMap>
    <xfdu:contentUnit unitType="Product_Level-{level[1:]}" textInfo="{name[:-5]}"/>
  </informationPackageMap>
  <dataObjectSection>
{''.join(items)}  </dataObjectSection>
</xfdu:XFDU>
"""
