"""Who leaves, from where, in how many vehicles, grouped into zones.

Evacuees come as points with a head count, or as buildings (points or footprints) that hold
households: ``households x vehicles per household`` vehicles and ``households x persons per
household`` people. Zones are the given polygons (each source in the one that contains it,
else the nearest), or square cells of ``zone_size_m`` laid on the map (``zone-<col>-<row>``).
Vehicle counts are whole numbers; rounding keeps each zone's total (largest remainder).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["Source", "Zone", "sources_from_points", "sources_from_buildings", "assign_zones", "whole_vehicles"]


@dataclass(frozen=True)
class Source:
    """People leaving from one place.

    Attributes
    ----------
    id
        Identifier (the point or building).
    x, y
        Position in the graph CRS, m.
    persons
        People there.
    vehicles
        Vehicles they take (fractional before :func:`whole_vehicles`).
    zone
        Zone id ("" until :func:`assign_zones`).
    """

    id: str
    x: float
    y: float
    persons: float
    vehicles: float
    zone: str = ""


@dataclass(frozen=True)
class Zone:
    """A group of sources that is told to leave at one time.

    Attributes
    ----------
    id
        Zone id.
    geometry
        Its polygon in the graph CRS (shapely).
    name
        Human-readable name.
    """

    id: str
    geometry: Any
    name: str = ""


def sources_from_points(ids: Sequence[str], x: Sequence[float], y: Sequence[float], persons: Sequence[float], *,
                        persons_per_vehicle: float) -> list[Source]:
    """Evacuee points with a head count.

    Parameters
    ----------
    ids, x, y
        Identifier and position (graph CRS, m) per point.
    persons
        People per point.
    persons_per_vehicle
        Occupancy of an evacuating vehicle.

    Returns
    -------
    list of Source
    """
    return [Source(str(i), float(a), float(b), float(p), float(p) / persons_per_vehicle)
            for i, a, b, p in zip(ids, x, y, persons, strict=True)]


def sources_from_buildings(ids: Sequence[str], x: Sequence[float], y: Sequence[float],
                           households: Sequence[float], *, vehicles_per_household: float,
                           persons_per_household: float) -> list[Source]:
    """Buildings (points or footprints' representative points) as households.

    Parameters
    ----------
    ids, x, y
        Identifier and position (graph CRS, m) per building.
    households
        Households per building.
    vehicles_per_household
        Vehicles a household evacuates in.
    persons_per_household
        People per household.

    Returns
    -------
    list of Source
    """
    return [Source(str(i), float(a), float(b), float(h) * persons_per_household, float(h) * vehicles_per_household)
            for i, a, b, h in zip(ids, x, y, households, strict=True)]


def assign_zones(sources: Sequence[Source], zones: Sequence[Zone] | None = None, *,
                 zone_size_m: float = 2000.0) -> tuple[list[Source], list[Zone]]:
    """Put each source in a zone.

    Parameters
    ----------
    sources
        The sources.
    zones
        Zone polygons (graph CRS), or None: square cells of ``zone_size_m``.
    zone_size_m
        Cell size of derived zones, m.

    Returns
    -------
    sources : list of Source
        With their ``zone``.
    zones : list of Zone
        The zones that hold at least one source, in id order.
    """
    import shapely

    if not sources:
        return [], []
    pts = shapely.points([s.x for s in sources], [s.y for s in sources])
    if zones:
        geoms = [z.geometry for z in zones]
        tree = shapely.STRtree(geoms)
        idx = tree.query_nearest(pts, all_matches=False)
        order = np.argsort(idx[0])
        which = idx[1][order]
        out = [replace(s, zone=zones[int(k)].id) for s, k in zip(sources, which, strict=True)]
        used = {s.zone for s in out}
        return out, sorted((z for z in zones if z.id in used), key=lambda z: z.id)
    cells: dict[str, Any] = {}
    out = []
    for s in sources:
        c, r = math.floor(s.x / zone_size_m), math.floor(s.y / zone_size_m)
        zid = f"zone-{c}-{r}"
        if zid not in cells:
            cells[zid] = shapely.box(c * zone_size_m, r * zone_size_m, (c + 1) * zone_size_m, (r + 1) * zone_size_m)
        out.append(replace(s, zone=zid))
    return out, [Zone(z, g) for z, g in sorted(cells.items())]


def whole_vehicles(sources: Sequence[Source]) -> np.ndarray:
    """Whole vehicles per source, keeping each zone's rounded total (largest remainder).

    Parameters
    ----------
    sources
        Sources with fractional ``vehicles`` and their ``zone``.

    Returns
    -------
    numpy.ndarray
        (n,) int: vehicles per source; every source with people gets at least one.
    """
    v = np.array([s.vehicles for s in sources], float)
    out = np.floor(v).astype(np.int64)
    zones = np.array([s.zone for s in sources], dtype=object)
    for z in np.unique(zones):
        idx = np.flatnonzero(zones == z)
        target = int(round(v[idx].sum()))
        rem = v[idx] - out[idx]
        extra = max(target - int(out[idx].sum()), 0)
        if extra:
            out[idx[np.argsort(-rem, kind="stable")[:extra]]] += 1
    persons = np.array([s.persons for s in sources], float)
    out[(out == 0) & (persons > 0)] = 1
    return out
