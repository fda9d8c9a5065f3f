"""How routing results are said to people: places in lon/lat, times with their date, in UTC
and in the area's own time zone.

A message such as "leave by 22:44 UTC" is ambiguous on a 48-hour forecast and forces the
reader to convert; "leave by 2019-09-12 22:44 UTC (08:44 AEST on 13 Sep)" is not. The time zone
of the area is looked up offline from its lon/lat (timezonefinder, which ships the IANA zone
polygons), then applied with :mod:`zoneinfo`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta, tzinfo
from typing import Any
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

__all__ = ["Clock", "lonlat_text", "timezone_at"]


@functools.cache
def _finder() -> Any:
    from timezonefinder import TimezoneFinder

    return TimezoneFinder()


def timezone_at(lon: float, lat: float) -> tzinfo:
    """The IANA time zone at a WGS 84 point (the nautical ``Etc/GMT±N`` zone at sea; UTC where
    none is known).

    Parameters
    ----------
    lon, lat
        Degrees, WGS 84.

    Returns
    -------
    datetime.tzinfo
    """
    name = _finder().timezone_at(lng=float(lon), lat=float(lat))
    if not name:
        return UTC
    try:
        return ZoneInfo(name)
    except ZoneInfoNotFoundError:  # the system lacks that zone's rules
        return UTC


def lonlat_text(lon: float, lat: float) -> str:
    """A place as people read it: ``152.6123 E, 29.8012 S`` (4 decimals, about 10 m).

    Parameters
    ----------
    lon, lat
        Degrees, WGS 84.

    Returns
    -------
    str
    """
    return f"{abs(lon):.4f} {'E' if lon >= 0 else 'W'}, {abs(lat):.4f} {'N' if lat >= 0 else 'S'}"


@dataclass(frozen=True)
class Clock:
    """Turns routing times (seconds since the reference time) and map points into words.

    Parameters
    ----------
    reference_time
        The workflow's clock origin (timezone-aware).
    local
        The area's time zone (:func:`timezone_at`), or None for UTC only.
    crs
        The CRS of the map points given to :meth:`where` (default: lon/lat already).
    """

    reference_time: datetime
    local: tzinfo | None = None
    crs: Any = None

    def at(self, seconds: float) -> datetime:
        """The UTC time ``seconds`` after the reference time."""
        return (self.reference_time + timedelta(seconds=float(seconds))).astimezone(UTC)

    def when(self, seconds: float) -> str:
        """``2019-09-12 22:44 UTC (08:44 AEST on 13 Sep)``; ``never`` for infinite times.

        Parameters
        ----------
        seconds
            Seconds since the reference time.

        Returns
        -------
        str
        """
        if not math.isfinite(seconds):
            return "never" if seconds > 0 else "at no time"
        t = self.at(seconds)
        text = f"{t:%Y-%m-%d %H:%M} UTC"
        if self.local is not None and self.local is not UTC:
            lt = t.astimezone(self.local)
            day = "" if lt.date() == t.date() else f" on {lt.day} {lt:%b}"
            text += f" ({lt:%H:%M} {lt.tzname()}{day})"
        return text

    def leave_by(self, seconds: float) -> str:
        """The latest safe departure in words, saying when it has already passed.

        Parameters
        ----------
        seconds
            Latest safe departure, seconds since the reference time (-inf: never safe).

        Returns
        -------
        str
        """
        if seconds == -math.inf:
            return "no safe departure at any time"
        if seconds == math.inf:
            return "not threatened by the forecast fire"
        if seconds < 0:
            return f"already too late: the last safe departure was {self.when(seconds)}"
        return f"leave by {self.when(seconds)}"

    def where(self, x: float, y: float) -> str:
        """A map point (in :attr:`crs`) as lon/lat text.

        Parameters
        ----------
        x, y
            Coordinates in :attr:`crs`.

        Returns
        -------
        str
        """
        lon, lat = (x, y) if self.crs is None else _to_lonlat(self.crs)(x, y)
        return lonlat_text(lon, lat)


@functools.cache
def _to_lonlat(crs: Any) -> Any:
    from pyproj import Transformer

    return Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform


def clock_for(reference_time: datetime, crs: Any, x: float, y: float) -> Clock:
    """A clock for an area: its time zone looked up at the map point ``(x, y)`` in ``crs``.

    Parameters
    ----------
    reference_time
        The workflow's clock origin.
    crs
        CRS of ``x``, ``y`` and of the points later given to :meth:`Clock.where`.
    x, y
        A point of the area (e.g. the AOI centroid).

    Returns
    -------
    Clock
    """
    lon, lat = _to_lonlat(crs)(x, y)
    return Clock(reference_time, timezone_at(lon, lat), crs)
