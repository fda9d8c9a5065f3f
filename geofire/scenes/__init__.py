"""Scene discovery for ``geofire watch``: local inboxes, static STAC catalogs, STAC APIs.

:func:`discover` lists what the configured sources hold now (complete scenes and partial
arrivals); :func:`filter_scenes` keeps the ones that matter for an AOI.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geofire.scenes.config import StacApiConfig, WatchConfig
from geofire.scenes.local import scan_inbox, verify_scene
from geofire.scenes.records import PendingScene, Scene
from geofire.scenes.stac import scan_static_catalog, search_stac_api

__all__ = ["Scene", "PendingScene", "WatchConfig", "StacApiConfig", "Discovery", "discover",
           "filter_scenes", "verify_scene", "scan_inbox", "scan_static_catalog"]

log = logging.getLogger(__name__)


@dataclass
class Discovery:
    scenes: list[Scene] = field(default_factory=list)
    pending: list[PendingScene] = field(default_factory=list)
    #: (source, message) for sources that could not be read at all
    errors: list[tuple[str, str]] = field(default_factory=list)


def discover(config: WatchConfig, *, aoi_lonlat: Any = None, cache_dir: Path | None = None,
             now: float | None = None) -> Discovery:
    """Scan every source of ``config``; one unreadable source never hides the others."""
    from geofire.errors import GeofireError

    out = Discovery()
    local: list[tuple[str, Callable[..., tuple[list[Scene], list[PendingScene]]], Any]]
    local = [("inbox", scan_inbox, folder) for folder in config.inbox]
    local += [("stac", scan_static_catalog, cat) for cat in config.stac_catalog]
    for label, scan, where in local:
        try:
            s, p = scan(Path(where), settle_s=config.settle_s, now=now)
        except GeofireError as exc:
            out.errors.append((f"{label}:{where}", str(exc)))
            continue
        out.scenes += s
        out.pending += p
    api = config.stac_api
    if api is not None:
        if aoi_lonlat is None or cache_dir is None:
            raise ValueError("a STAC API search needs the AOI (lon/lat) and a cache folder")
        try:
            out.scenes += search_stac_api(api.url, collections=api.collections, aoi_lonlat=aoi_lonlat,
                                          start=config.start, end=config.end,
                                          max_cloud_cover=config.max_cloud_cover,
                                          max_items=api.max_items, cache_dir=cache_dir)
        except GeofireError as exc:
            out.errors.append((f"stac-api:{api.url}", str(exc)))
    return out


def filter_scenes(scenes: list[Scene], config: WatchConfig, aoi_lonlat: Any = None
                  ) -> tuple[list[Scene], list[tuple[Scene, str]]]:
    """Keep scenes over the AOI, inside the time range, under the cloud limit.

    Returns (kept, [(rejected scene, reason)]). Kept scenes are sorted by sensing time (then
    key), so a watcher processes passes in the order they were acquired and ``latest`` ends on
    the newest.
    """
    kept: list[Scene] = []
    rejected: list[tuple[Scene, str]] = []
    for sc in scenes:
        reason = None
        t = sc.sensing_time
        if t is not None and config.start is not None and t < config.start:
            reason = f"sensed {t.isoformat()} before watch.start {config.start.isoformat()}"
        elif t is not None and config.end is not None and t >= config.end:
            reason = f"sensed {t.isoformat()} not before watch.end {config.end.isoformat()}"
        elif sc.cloud_cover is not None and config.max_cloud_cover is not None \
                and sc.cloud_cover > config.max_cloud_cover:
            reason = f"cloud cover {sc.cloud_cover:g}% above watch.max_cloud_cover {config.max_cloud_cover:g}%"
        elif aoi_lonlat is not None and sc.footprint is not None:
            if not sc.footprint.intersects(aoi_lonlat):
                reason = "footprint does not intersect the AOI"
            elif config.min_overlap > 0:
                frac = sc.footprint.intersection(aoi_lonlat).area / max(aoi_lonlat.area, 1e-30)
                if frac < config.min_overlap:
                    reason = f"footprint covers {frac:.0%} of the AOI (watch.min_overlap {config.min_overlap:.0%})"
        if reason:
            rejected.append((sc, reason))
        else:
            kept.append(sc)
    kept.sort(key=lambda s: (s.sensing_time.timestamp() if s.sensing_time else float("inf"), s.key))
    return kept, rejected
