"""STAC static catalog of a workflow's runs (SpatioTemporal Asset Catalog 1.x, via pystac).

Layout (relative links only, so the folder can be copied or served as static files)::

    outputs/NAME/catalog.json            # the AOI's catalog: one child per run
    outputs/NAME/<run id>/catalog.json   # the run's catalog: its one item
    outputs/NAME/<run id>/item.json      # the run: geometry = AOI (lon/lat), datetime =
                                         # observation (or reference) time, one asset per file

Assets carry roles and media types (COG: ``image/tiff; application=geotiff;
profile=cloud-optimized``, GeoPackage: ``application/geopackage+sqlite3``, GeoJSON:
``application/geo+json``). The AOI catalog is rebuilt from the run folders that have a
``catalog.json`` each time, so it lists every exported run and nothing else.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire.export.cog import COG_MEDIA_TYPE
from geofire.grid import atomic_output

__all__ = ["write_run_catalog", "catalog_run_folder", "run_folder_assets", "asset_media_type", "asset_roles"]

log = logging.getLogger(__name__)

MEDIA_TYPES = {
    ".tif": COG_MEDIA_TYPE,
    ".tiff": COG_MEDIA_TYPE,
    ".gpkg": "application/geopackage+sqlite3",
    ".geojson": "application/geo+json",
    ".json": "application/json",
    ".png": "image/png",
    ".gif": "image/gif",
    ".qgz": "application/x-qgis-project+zip",
    ".qml": "application/xml",
}


def asset_media_type(path: Path) -> str:
    return MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream")


def asset_roles(key: str, path: Path) -> list[str]:
    if key == "quicklook_overview":
        return ["thumbnail", "overview", "visual"]
    if path.suffix.lower() in (".png", ".gif"):
        return ["overview", "visual"]
    if path.name in ("manifest.json", "validation.json"):
        return ["metadata"]
    if path.suffix.lower() == ".qgz":
        return ["metadata", "qgis-project"]
    return ["data"]


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1) + "\n", encoding="utf-8")


def write_run_catalog(run_dir: str | Path, name: str, *, files: Mapping[str, Path], geometry: Any,
                      synthetic: bool, reference_time: datetime, observed_at: datetime | None = None,
                      title: str | None = None) -> dict[str, Path]:
    """Write the run's item and catalog, and (re)build the AOI catalog in ``run_dir.parent``.

    ``files``: logical name -> file in the run folder (assets); ``geometry``: AOI footprint,
    a shapely geometry in lon/lat (CRS84). Returns ``{"stac_item", "stac_catalog", "stac_root"}``.
    """
    import pystac
    import shapely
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
    for key, p in sorted(files.items()):
        p = Path(p).resolve()
        if not p.exists() or not p.is_relative_to(run):
            continue
        rel = p.relative_to(run).as_posix()
        item.add_asset(key, pystac.Asset(href=f"./{rel}", media_type=asset_media_type(p), roles=asset_roles(key, p),
                                         title=p.name))
    item_path = run / "item.json"
    cat_path = run / "catalog.json"
    root_path = root_dir / "catalog.json"
    d = item.to_dict(include_self_link=False, transform_hrefs=False)
    d["links"] = [{"rel": "root", "href": "../catalog.json", "type": "application/json"},
                  {"rel": "parent", "href": "./catalog.json", "type": "application/json"}]
    _write_json(item_path, d)
    run_cat = {"type": "Catalog", "stac_version": d["stac_version"], "id": f"{name}-{run_id}",
               "title": f"{name}: run {run_id}",
               "description": f"geofire run {run_id} of workflow {name}" + (" (synthetic inputs)" if synthetic else ""),
               "links": [{"rel": "root", "href": "../catalog.json", "type": "application/json"},
                         {"rel": "parent", "href": "../catalog.json", "type": "application/json"},
                         {"rel": "item", "href": "./item.json", "type": "application/geo+json",
                          "title": item.properties["title"]}]}
    _write_json(cat_path, run_cat)
    children = []
    for sub in sorted(root_dir.iterdir()):
        if (sub.is_symlink() or not sub.is_dir() or not (sub / "catalog.json").exists()
                or not (sub / "item.json").exists()):
            continue
        children.append({"rel": "child", "href": f"./{sub.name}/catalog.json", "type": "application/json",
                         "title": f"run {sub.name}"})
    root = {"type": "Catalog", "stac_version": d["stac_version"], "id": name, "title": f"geofire: {name}",
            "description": f"Every exported geofire run of workflow {name}, one item per run.",
            "links": [{"rel": "root", "href": "./catalog.json", "type": "application/json"}, *children]}
    _write_json(root_path, root)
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
             f"{name}.qgz": "qgis_project", "manifest.json": "manifest", "validation.json": "export_validation"}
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
