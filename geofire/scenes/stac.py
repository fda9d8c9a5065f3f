"""Scenes from STAC: a local static catalog (pystac) and, when configured, a STAC API search
(pystac-client; optional, imported only when used -- tests never touch the network).

Identity of an item: its ``id`` plus ``properties.updated`` (STAC common metadata: "date and
time the metadata was updated"), falling back to ``s2:processing_baseline`` and then the
item's ``datetime``; an item republished with a new ``updated`` is a new scene.

An item of a static catalog is *pending* while any of its local asset files is missing, has a
partial name, or was modified within the settle time (assets are often copied after the
catalog was updated).
"""

from __future__ import annotations

import json
import logging
import os
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from geofire.errors import ConfigError, InputDataError
from geofire.scenes.records import PendingScene, Scene, is_partial_name, stat_stamp

__all__ = ["scan_static_catalog", "search_stac_api", "item_to_scene"]

log = logging.getLogger(__name__)


def _version(props: dict[str, Any], dt: datetime | None) -> str:
    for k in ("updated", "s2:processing_baseline", "processing:version"):
        if props.get(k):
            return str(props[k])
    return dt.isoformat() if dt else "unknown"


def item_to_scene(item: Any, path: Path, source: str, stamp: str = "") -> Scene:
    """A ``pystac.Item`` (whose JSON lives at ``path``) -> Scene."""
    from shapely.geometry import shape

    props = dict(item.properties or {})
    dt = item.datetime
    if dt is None and props.get("start_datetime"):
        from geofire.sentinel2.metadata import parse_time

        dt = parse_time(props["start_datetime"])
    cloud = props.get("eo:cloud_cover")
    fp = shape(item.geometry) if item.geometry else None
    return Scene(item.id, _version(props, dt), "stac_item", path, source, dt, fp,
                 float(cloud) if cloud is not None else None, stamp,
                 {"collection": item.collection_id})


def _local_asset(href: str) -> Path | None:
    if href.startswith("file://"):
        href = href[7:]
    if "://" in href or href.startswith("/vsi"):
        return None
    return Path(href)


def _catalog_items(catalog: Path, label: str) -> list[Any] | PendingScene:
    """The items of the static catalog (or the single item) at ``catalog``, or a PendingScene
    while it cannot be read (a catalog being rewritten in place reads as truncated JSON)."""
    import pystac

    try:
        root = pystac.read_file(os.fspath(catalog))
    except (OSError, ValueError, pystac.STACError) as exc:
        # a catalog being rewritten in place reads as truncated JSON: try again next round
        return PendingScene(catalog, f"catalog not readable yet ({exc})", label)
    if isinstance(root, pystac.Item):
        return [root]
    if isinstance(root, pystac.Catalog):
        try:
            return list(root.get_items(recursive=True))
        except (OSError, ValueError, pystac.STACError) as exc:
            return PendingScene(catalog, f"catalog not readable yet ({exc})", label)
    raise InputDataError(f"{catalog}: not a STAC catalog, collection or item")


def _asset_files(item: Any, files: list[Path]) -> str | None:
    """Add the item's local asset files to ``files`` (a folder asset with all its files); returns why
    the item must wait (an asset partial or not there yet), or None."""
    for name, asset in item.assets.items():
        local = _local_asset(asset.get_absolute_href() or asset.href)
        if local is None:
            continue
        if is_partial_name(local.name):
            return f"asset {name} has a partial name ({local.name})"
        if not local.exists():
            return f"asset {name} not there yet ({local})"
        if local.is_dir():  # e.g. a .SAFE folder as one asset
            files += [local, *(q for q in local.rglob("*") if q.is_file())]
            bad = next((q for q in files if is_partial_name(q.name)), None)
            if bad is not None:
                return f"asset {name} contains a partial file {bad.name}"
        else:
            files.append(local)
    return None


def _unsettled(files: list[Path], now: float, settle_s: float) -> str | None:
    """Why the item must wait when one of its ``files`` changed less than ``settle_s`` (s) before
    ``now`` (epoch s), or None."""
    try:
        newest = max(p.stat().st_mtime for p in files) if files else now - settle_s
    except OSError:
        newest = now
    if now - newest < settle_s:
        return f"modified {now - newest:.0f} s ago (settle time {settle_s:g} s)"
    return None


def scan_static_catalog(catalog: Path, *, settle_s: float = 30.0, now: float | None = None,
                        source: str | None = None) -> tuple[list[Scene], list[PendingScene]]:
    """Every item reachable from a static catalog (``catalog.json`` or ``collection.json``).

    Parameters
    ----------
    catalog : Path
        A static STAC catalog, collection or item file.
    settle_s : float
        An item waits until its files are unchanged for this long (s).
    now : float or None
        The current time (epoch s); None: the clock.
    source : str or None
        The scenes' source label; None: ``stac:<catalog>``.

    Returns
    -------
    tuple of (list of Scene, list of PendingScene)
        The items ready to process, and those that wait (with the reason).

    Raises
    ------
    InputDataError
        If the catalog does not exist or is not a STAC catalog, collection or item.
    """
    catalog = Path(catalog)
    label = source or f"stac:{catalog}"
    now = time.time() if now is None else now
    if not catalog.exists():
        raise InputDataError(f"STAC catalog {catalog} does not exist (fix watch.stac_catalog)")
    items = _catalog_items(catalog, label)
    if isinstance(items, PendingScene):
        return [], [items]
    scenes: list[Scene] = []
    pending: list[PendingScene] = []
    for item in items:
        href = item.get_self_href()
        path = Path(href) if href else catalog
        files = [path] if path.exists() else []
        reason = _asset_files(item, files)
        if reason is None:
            reason = _unsettled(files, now, settle_s)
        if reason:
            pending.append(PendingScene(path, f"item {item.id}: {reason}", label))
            continue
        scenes.append(item_to_scene(item, path, label, stat_stamp(files)))
    return scenes, pending


def search_stac_api(url: str, *, collections: list[str], aoi_lonlat: Any, start: datetime | None,
                    end: datetime | None, max_cloud_cover: float | None, max_items: int,
                    cache_dir: Path, source: str | None = None) -> list[Scene]:
    """Search a STAC API (pystac-client) and save each item as JSON in ``cache_dir``.

    The satellite step then reads the saved item file (its asset hrefs stay remote; GDAL reads
    them over HTTP). Needs network access; never called by the test suite.
    """
    try:
        from pystac_client import Client
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ConfigError("watch.stac_api needs the pystac-client package: pip install pystac-client") from exc
    from shapely.geometry import mapping

    label = source or f"stac-api:{url}"
    dt = None
    if start or end:
        dt = f"{start.isoformat() if start else '..'}/{end.isoformat() if end else '..'}"
    query = {"eo:cloud_cover": {"lte": max_cloud_cover}} if max_cloud_cover is not None else None
    try:
        client = Client.open(url)
        search = client.search(collections=collections, intersects=mapping(aoi_lonlat), datetime=dt,
                               query=query, max_items=max_items)
        items = list(search.items())
    except Exception as exc:  # network, HTTP, JSON: one clear line, the caller logs it
        raise InputDataError(f"STAC API search at {url} failed: {type(exc).__name__}: {exc}") from exc
    cache_dir.mkdir(parents=True, exist_ok=True)
    scenes = []
    for item in items:
        dst = cache_dir / f"{item.id}.json"
        from geofire.grid import atomic_output

        with atomic_output(dst) as tmp:
            tmp.write_text(json.dumps(item.to_dict(), indent=1))
        scenes.append(item_to_scene(item, dst, label, stat_stamp([dst])))
    return scenes
