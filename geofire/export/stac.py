"""STAC static catalog of a workflow's runs (SpatioTemporal Asset Catalog 1.1, built with pystac).

Layout (relative links only; every run folder is a self-contained catalog of its own, so it
can be copied, archived or served on its own and still resolves and validates)::

    outputs/NAME/catalog.json            # the AOI's catalog: one child per run
    outputs/NAME/<run id>/catalog.json   # the run's catalog (its own root): its one item
    outputs/NAME/<run id>/item.json      # the run: geometry = AOI (lon/lat), datetime =
                                         # observation (or reference) time, one asset per file

The item and its assets are :class:`pystac.Item` / :class:`pystac.Asset` objects. Assets
carry roles and media types (COG: ``image/tiff; application=geotiff; profile=cloud-optimized``,
GeoPackage: ``application/geopackage+sqlite3``, GeoJSON: ``application/geo+json``). Every
raster asset describes its grid with the projection extension v2 (``proj:code``, ``proj:shape``,
``proj:transform``, ``proj:bbox``; the item repeats ``proj:code`` when all rasters share it)
and its bands twice: as STAC 1.1 common ``bands`` and as the raster extension's
``raster:bands`` (data type, nodata, unit, resolution, statistics), both written through
pystac's extension API where it has one, so readers of either convention need not be told
the CRS or the data type. The AOI catalog is rebuilt from the run
folders that have a ``catalog.json`` each time, so it lists every exported run and nothing else.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire.export.cog import COG_MEDIA_TYPE
from geofire.jsonio import write_json

__all__ = ["write_run_catalog", "catalog_run_folder", "run_folder_assets", "asset_media_type", "asset_roles",
           "describe_raster_asset"]

log = logging.getLogger(__name__)

MEDIA_TYPES = {
    ".tif": COG_MEDIA_TYPE,
    ".tiff": COG_MEDIA_TYPE,
    ".gpkg": "application/geopackage+sqlite3",
    ".geojson": "application/geo+json",
    ".json": "application/json",
    ".png": "image/png",
    ".gif": "image/gif",
    ".pdf": "application/pdf",
    ".html": "text/html",
    ".qgz": "application/x-qgis-project+zip",
    ".qml": "application/xml",
    ".sld": "application/vnd.ogc.sld+xml",
}

#: Rasters with more pixels than this get no ``statistics`` (they would be read whole).
STATISTICS_MAX_PIXELS = 1 << 24

#: Raster ``UNITS`` tags in UDUNITS spelling (STAC's ``unit``); others are left out.
_UNITS = {"minutes since reference_time": "min"}

_JSON = "application/json"


def asset_media_type(path: Path) -> str:
    """The media type of a run-folder file, from its suffix.

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    str
        IANA media type (``application/octet-stream`` for unknown suffixes).
    """
    return MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream")


def asset_roles(key: str, path: Path) -> list[str]:
    """The STAC roles of an asset: ``thumbnail`` for the overview map, ``overview``/``visual``
    for pictures, ``metadata`` for the manifest, the validation report and the QGIS project,
    else ``data``.

    Parameters
    ----------
    key : str
        The asset key.
    path : Path
        The file.

    Returns
    -------
    list of str
        The roles.
    """
    if key == "quicklook_overview":
        return ["thumbnail", "overview", "visual"]
    if path.suffix.lower() in (".png", ".gif", ".pdf", ".html"):
        return ["overview", "visual"]
    if path.name in ("manifest.json", "validation.json"):
        return ["metadata"]
    if path.suffix.lower() == ".qgz":
        return ["metadata", "qgis-project"]
    return ["data"]


def describe_raster_asset(asset: Any, path: Path) -> str | None:
    """Describe a GeoTIFF asset's grid and bands with the projection and raster extensions.

    The asset must already belong to its item (the extensions are declared on the item).

    Parameters
    ----------
    asset : pystac.Asset
        The asset, added to its item.
    path : Path
        The GeoTIFF.

    Returns
    -------
    str or None
        The asset's ``proj:code`` (``EPSG:n``), or None when its CRS has no EPSG code (then
        ``proj:wkt2`` is written) or it has no CRS.
    """
    from pystac.extensions.projection import ProjectionExtension
    from pystac.extensions.raster import DataType, RasterBand, RasterExtension

    from geofire.grid import open_raster

    with open_raster(path) as ds:
        epsg = ds.crs.to_epsg() if ds.crs else None
        code = f"EPSG:{epsg}" if epsg else None
        b = ds.bounds
        ProjectionExtension.ext(asset, add_if_missing=True).apply(
            code=code, wkt2=ds.crs.to_wkt() if ds.crs and not epsg else None, shape=[ds.height, ds.width],
            transform=[float(v) for v in list(ds.transform)[:6]], bbox=[b.left, b.bottom, b.right, b.top])
        unit = _UNITS.get(ds.tags().get("UNITS", ""))
        nodata = _nodata(ds.nodata)
        res = float(abs(ds.transform.a))
        stats = _band_statistics(ds)
        bands = []
        raster_bands = []
        for i in range(ds.count):
            name = ds.descriptions[i] or (path.stem if ds.count == 1 else f"b{i + 1}")
            band: dict[str, Any] = {"name": name, "data_type": ds.dtypes[i]}
            if nodata is not None:
                band["nodata"] = nodata if isinstance(nodata, int | float) else nodata.value
            if unit:
                band["unit"] = unit
            if stats:
                band["statistics"] = stats[i]
            bands.append(band)
            raster_bands.append(RasterBand.create(nodata=nodata, data_type=DataType(ds.dtypes[i]), unit=unit,
                                                  spatial_resolution=res,
                                                  statistics=_raster_statistics(stats[i]) if stats else None))
        RasterExtension.ext(asset, add_if_missing=True).bands = raster_bands
        asset.extra_fields["bands"] = bands  # STAC 1.1 common metadata (pystac has no API for it)
    return code


def _nodata(v: float | None) -> Any:
    """A nodata value as STAC writes it: a number, or ``"nan"``/``"inf"``/``"-inf"``."""
    from pystac.extensions.raster import NoDataStrings

    if v is None:
        return None
    if math.isnan(v):
        return NoDataStrings.NAN
    if math.isinf(v):
        return NoDataStrings.INF if v > 0 else NoDataStrings.NINF
    return int(v) if float(v).is_integer() else float(v)


def _band_statistics(ds: Any) -> list[dict[str, float]] | None:
    """Exact minimum, maximum, mean, standard deviation and valid percentage of each band
    (None above :data:`STATISTICS_MAX_PIXELS` or for a band without valid pixels)."""
    import numpy as np

    if ds.width * ds.height > STATISTICS_MAX_PIXELS:
        return None
    out = []
    for i in range(1, ds.count + 1):
        a = ds.read(i, masked=True).astype("float64")
        v = a.compressed()
        v = v[np.isfinite(v)]
        if not v.size:
            return None
        out.append({"minimum": float(v.min()), "maximum": float(v.max()), "mean": float(v.mean()),
                    "stddev": float(v.std()), "valid_percent": round(100.0 * v.size / a.size, 4)})
    return out


def _raster_statistics(s: Mapping[str, float]) -> Any:
    from pystac.extensions.raster import Statistics

    return Statistics.create(minimum=s["minimum"], maximum=s["maximum"], mean=s["mean"], stddev=s["stddev"],
                             valid_percent=s["valid_percent"])


def _link(rel: str, href: str, media_type: str = _JSON, title: str | None = None) -> Any:
    import pystac

    return pystac.Link(rel, href, media_type=media_type, title=title)


def _save(obj: Any, path: Path, links: list[Any]) -> None:
    """Write a pystac object with exactly ``links`` (relative hrefs, no self link)."""
    obj.clear_links()
    obj.add_links(links)
    write_json(path, obj.to_dict(include_self_link=False, transform_hrefs=False), indent=1)


def write_run_catalog(run_dir: str | Path, name: str, *, files: Mapping[str, Path], geometry: Any,
                      synthetic: bool, reference_time: datetime, observed_at: datetime | None = None,
                      title: str | None = None) -> dict[str, Path]:
    """Write the run's item and catalog, and (re)build the AOI catalog in ``run_dir.parent``.

    Parameters
    ----------
    run_dir : str or Path
        The run folder.
    name : str
        The workflow name.
    files : mapping of str to Path
        Asset key -> file in the run folder (files elsewhere are left out).
    geometry : shapely geometry, GeoJSON mapping or None
        The AOI footprint in lon/lat (CRS84).
    synthetic : bool
        The inputs are synthetic (said in the description and ``geofire:synthetic``).
    reference_time : datetime
        The run's reference time (timezone-aware).
    observed_at : datetime or None, optional
        The item's datetime; default ``reference_time``.
    title : str or None, optional
        The item's title; default ``geofire run <run id> of <name>``.

    Returns
    -------
    dict of str to Path
        ``stac_item``, ``stac_catalog`` and ``stac_root``: the files written.
    """
    import pystac
    import shapely
    from pystac.extensions.projection import ProjectionExtension
    from shapely.geometry import mapping

    import geofire

    run = Path(run_dir).resolve()
    root_dir = run.parent
    run_id = run.name
    when = (observed_at or reference_time).astimezone(UTC)
    geom = shapely.geometry.shape(geometry) if isinstance(geometry, dict) else geometry
    if geom is not None:
        geom = shapely.orient_polygons(shapely.set_precision(geom, 1e-7), exterior_cw=False)
    item = pystac.Item(
        id=run_id,
        geometry=mapping(geom) if geom is not None else None,
        bbox=list(geom.bounds) if geom is not None else None,
        datetime=when,
        properties={
            "title": title or f"geofire run {run_id} of {name}",
            "description": ("Synthetic inputs: not an observation of a real fire. " if synthetic else "")
            + "Fire products, road graph, fire spread and escape routes from one geofire run.",
            "created": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "geofire:workflow": name,
            "geofire:synthetic": bool(synthetic),
            "geofire:reference_time": reference_time.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "geofire:version": getattr(geofire, "__version__", "unknown"),
        },
    )
    codes = set()
    for key, p in sorted(files.items()):
        p = Path(p).resolve()
        if not p.exists() or not p.is_relative_to(run):
            continue
        rel = p.relative_to(run).as_posix()
        item.add_asset(key, pystac.Asset(href=f"./{rel}", media_type=asset_media_type(p), roles=asset_roles(key, p),
                                         title=p.name))
        if p.suffix.lower() in (".tif", ".tiff"):
            codes.add(describe_raster_asset(item.assets[key], p))
    if len(codes) == 1 and None not in codes:
        ProjectionExtension.ext(item, add_if_missing=True).apply(code=codes.pop())
    item_path = run / "item.json"
    cat_path = run / "catalog.json"
    root_path = root_dir / "catalog.json"
    _save(item, item_path, [_link("root", "./catalog.json"), _link("parent", "./catalog.json")])
    description = f"geofire run {run_id} of workflow {name}" + (" (synthetic inputs)" if synthetic else "")
    run_cat = pystac.Catalog(f"{name}-{run_id}", description, title=f"{name}: run {run_id}")
    _save(run_cat, cat_path, [_link("root", "./catalog.json"),
                              _link("item", "./item.json", "application/geo+json", item.properties["title"])])
    children = [_link("child", f"./{sub.name}/catalog.json", title=f"run {sub.name}")
                for sub in sorted(root_dir.iterdir())
                if not sub.is_symlink() and sub.is_dir() and (sub / "catalog.json").exists()
                and (sub / "item.json").exists()]
    root = pystac.Catalog(name, f"Every exported geofire run of workflow {name}, one item per run.",
                          title=f"geofire: {name}")
    _save(root, root_path, [_link("root", "./catalog.json"), *children])
    log.info("STAC: %s (%d runs)", root_path, len(children))
    return {"stac_item": item_path, "stac_catalog": cat_path, "stac_root": root_path}


def run_folder_assets(run_dir: str | Path, name: str,
                      logical: Mapping[str, str | Path] | None = None) -> dict[str, Path]:
    """The files of a run folder worth cataloguing, keyed by logical name where the manifest
    (``logical``: name -> path relative to the run folder) gives one, else by a name derived
    from the file: ``gpkg``, ``fire_geojson``, ``routes_geojson``, ``qgis_project``,
    ``raster_<stem>``, ``quicklook_<stem>``, ``manifest``, ``export_validation``."""
    run = Path(run_dir)
    found: dict[str, Path] = {}
    fixed = {f"{name}.gpkg": "gpkg", "fire.geojson": "fire_geojson", "routes.geojson": "routes_geojson",
             f"{name}.qgz": "qgis_project", "manifest.json": "manifest", "validation.json": "export_validation",
             "map.pdf": "map_pdf", "map.png": "map_png", "map.html": "web_map"}
    for fname, key in fixed.items():
        if (run / fname).exists():
            found[key] = run / fname
    for p in sorted((run / "rasters").glob("*.tif")):
        found[f"raster_{p.stem}"] = p
    for p in sorted((run / "quicklooks").glob("*")):
        if p.suffix.lower() in (".png", ".gif"):
            key = p.stem if p.stem.startswith("map_") else f"quicklook_{p.stem}"
            found[key.replace("map_overview", "quicklook_overview")] = p
    by_path = {v.resolve(): k for k, v in found.items()}
    for key, rel in (logical or {}).items():
        p = (run / rel).resolve()
        if p in by_path and by_path[p] != key and not by_path[p].startswith(("quicklook_overview",)):
            old = by_path.pop(p)
            found.pop(old, None)
            found[key] = p
            by_path[p] = key
    return found


def catalog_run_folder(run_dir: str | Path, name: str, *, geometry: Any, synthetic: bool, reference_time: datetime,
                       observed_at: datetime | None = None) -> dict[str, Path]:
    """:func:`write_run_catalog` for every product file found in ``run_dir`` (logical names
    from its ``manifest.json`` where present).

    Parameters
    ----------
    run_dir
        The run folder; its parent holds the AOI catalog, which is (re)built.
    name
        Workflow name, recorded in the item.
    geometry
        AOI footprint: a shapely geometry (or GeoJSON mapping) in lon/lat (CRS84), or None.
    synthetic
        Mark the item as made from synthetic inputs.
    reference_time
        The run's reference time (timezone-aware).
    observed_at
        Observation time used as the item's datetime; default ``reference_time``.

    Returns
    -------
    dict of str to Path
        ``stac_item``, ``stac_catalog`` and ``stac_root``: the files written.
    """
    run = Path(run_dir)
    logical: dict[str, str] = {}
    try:
        man = json.loads((run / "manifest.json").read_text())
        for st in man.get("steps", []):
            logical.update(st.get("outputs") or {})
    except (OSError, ValueError):
        pass
    files = run_folder_assets(run, name, logical)
    return write_run_catalog(run, name, files=files, geometry=geometry, synthetic=synthetic,
                             reference_time=reference_time, observed_at=observed_at)
