"""What a discovered satellite scene is, and how it is identified.

A scene is identified by its **product ID plus a version**: the processing baseline for ESA
products (``S2A_MSIL2A_..._N0510_...`` -> ``05.10``) or the STAC ``updated`` time for catalogue
items. A reprocessed product (new baseline, or a STAC item updated in place) therefore gets a
new :attr:`Scene.key` and counts as a new pass; copying the same product twice does not.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

__all__ = ["Scene", "PendingScene", "PARTIAL_SUFFIXES", "is_partial_name"]

#: Name endings of files that are still being written by downloaders / copy tools
#: (curl/wget ``.part``, rsync/our own ``.tmp``, browsers ``.crdownload``, aria2 ``.aria2``).
PARTIAL_SUFFIXES = (".part", ".tmp", ".partial", ".crdownload", ".download", ".aria2", ".filepart")


def is_partial_name(name: str) -> bool:
    """True for names of files that are still arriving (partial-download suffixes, dot-files)."""
    low = name.lower()
    return low.startswith(".") or low.startswith("~") or any(low.endswith(s) for s in PARTIAL_SUFFIXES)


@dataclass(frozen=True)
class Scene:
    """One satellite pass as found by a source.

    ``path`` is what the satellite step reads: a ``.SAFE`` folder, a ``.zip`` of one, a
    folder of per-band COGs, or a STAC item JSON file. ``footprint`` is a shapely geometry in
    EPSG:4326 (lon/lat) or None when the source does not say; ``cloud_cover`` is 0-100 or None.
    ``stamp`` changes whenever the bytes on disk change (sizes and mtimes): it lets the watcher
    retry a scene that failed once its file was replaced, without changing its identity.
    """

    product_id: str
    version: str
    kind: str  # safe | zip | cog_folder | stac_item
    path: Path
    source: str
    sensing_time: datetime | None = None
    footprint: Any = None
    cloud_cover: float | None = None
    stamp: str = ""
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def key(self) -> str:
        """Identity used by the watch state: ``PRODUCT_ID@VERSION``."""
        return f"{self.product_id}@{self.version}"

    def describe(self) -> str:
        t = self.sensing_time.strftime("%Y-%m-%dT%H:%M:%SZ") if self.sensing_time else "unknown time"
        return f"{self.key} ({self.kind}, sensed {t}, {self.path})"


@dataclass(frozen=True)
class PendingScene:
    """Something in a source that looks like a scene but is not complete yet (reason says why)."""

    path: Path
    reason: str
    source: str


def stat_stamp(paths: list[Path]) -> str:
    """Short hash of (relative name, size, mtime_ns) of files: changes when any byte is rewritten."""
    h = hashlib.sha256()
    for p in sorted(paths):
        try:
            st = p.stat()
        except OSError:
            continue
        h.update(f"{p}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]
