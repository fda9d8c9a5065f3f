"""Who leaves, from where, in how many vehicles, grouped into zones.

Evacuees come as points with a head count, as buildings (points or footprints) that hold
households: ``households x vehicles per household`` vehicles and ``households x persons per
household`` people, or as a population raster (persons per cell, WorldPop / GHS-POP style):
every cell with people inside the AOI is a place at its cell centre. Zones are the given
polygons (each source in the one that contains it, else the nearest), or square cells of
``zone_size_m`` laid on the map (``zone-<col>-<row>``). Vehicle counts are whole numbers;
rounding keeps each zone's total (largest remainder). A point or building with people gets at
least one vehicle; a raster cell is a density, not a household: its zone's raster cells share
their zone's rounded vehicles and people (:func:`vehicle_occupancy`), so a thousand cells of a
tenth of a person each make 40 vehicles at 2.5 people, not a thousand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from os import PathLike
from typing import Any

import numpy as np

from geofire.errors import InputDataError

__all__ = ["Source", "Zone", "PopulationSources", "sources_from_points", "sources_from_buildings",
           "sources_from_population_raster", "assign_zones", "whole_vehicles", "vehicle_occupancy"]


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
    pooled
        A share of a population density (a raster cell) rather than a household: no vehicle of
        its own guaranteed; the pooled sources of a zone share its vehicles and people.
    """

    id: str
    x: float
    y: float
    persons: float
    vehicles: float
    zone: str = ""
    pooled: bool = False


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


@dataclass(frozen=True)
class PopulationSources:
    """The sources of a population raster and what was left out on the way.

    Attributes
    ----------
    sources
        One per cell with people whose centre is in the AOI (``pooled``).
    persons
        Their people: the sum of those cells.
    crs
        The raster's CRS (WKT).
    window
        ``(row_off, col_off, height, width)``: the part of the raster read.
    negative_cells
        Cells in the AOI with a negative count (skipped; a damaged or mislabelled raster).
    below_min_cells, below_min_persons
        Cells in the AOI with people but fewer than ``min_persons`` (skipped), and their people.
    """

    sources: list[Source]
    persons: float
    crs: str
    window: tuple[int, int, int, int]
    negative_cells: int = 0
    below_min_cells: int = 0
    below_min_persons: float = 0.0


def _bounds(b: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in b) + ")"


def sources_from_population_raster(path: str | PathLike[str], *, crs: Any, persons_per_vehicle: float,
                                   aoi_geometry: Any = None, band: int = 1,
                                   min_persons: float = 0.0) -> PopulationSources:
    """Every cell of a population raster (persons per cell) with people in the AOI as a source.

    Only the window of the raster under the AOI's bounds (reprojected to the raster's CRS) is
    read. A cell is taken when its centre, transformed to ``crs``, lies in ``aoi_geometry``
    (boundary included) and it holds more than zero people: nodata (the band's nodata value or
    mask), NaN and negative cells are skipped, negative ones counted. The source sits at the cell
    centre, with ``persons`` the cell value and ``persons / persons_per_vehicle`` vehicles; the
    persons of the sources add up to the sum of the cells taken.

    Parameters
    ----------
    path
        The raster (GeoTIFF or any GDAL raster), in any CRS.
    crs
        The graph CRS (projected, m): source positions and ``aoi_geometry`` are in it.
    persons_per_vehicle
        Occupancy of an evacuating vehicle.
    aoi_geometry
        The area (shapely polygon in ``crs``), or None: the whole raster.
    band
        The band with the persons per cell (1-based).
    min_persons
        Cells with fewer people than this are skipped (counted in ``below_min_*``); 0 keeps
        every cell with people.

    Returns
    -------
    PopulationSources
        The sources (ids ``pop-<row>-<col>`` of the raster, ``pooled``) and the counts of cells
        left out.

    Raises
    ------
    InputDataError
        If the file cannot be read, has no CRS or no such band, does not overlap the AOI, or
        holds no people in it.
    """
    import shapely
    from pyproj import CRS, Transformer
    from rasterio.windows import Window

    from geofire.grid import open_raster, reading_pixels

    dst = CRS.from_user_input(crs)
    with open_raster(path) as ds:
        if ds.crs is None:
            raise InputDataError(f"{path}: the population raster has no CRS, so its cells cannot be placed on the "
                                 "map; assign the one it was made in (e.g. `gdal_edit.py -a_srs EPSG:4326` for "
                                 "WorldPop) and run again")
        if not 1 <= band <= ds.count:
            raise InputDataError(f"{path}: the population raster has {ds.count} band(s); population_band is {band}")
        src = CRS.from_user_input(ds.crs.to_wkt())
        T = ds.transform
        r0, r1, c0, c1 = 0, ds.height, 0, ds.width
        if aoi_geometry is not None:
            left, bottom, right, top = (float(b) for b in aoi_geometry.bounds)
            aoi_b = (left, bottom, right, top) if src == dst else \
                Transformer.from_crs(dst, src, always_xy=True).transform_bounds(left, bottom, right, top,
                                                                                densify_pts=21)
            rb = tuple(ds.bounds)
            overlap = all(math.isfinite(v) for v in aoi_b)
            if overlap:
                inv = ~T
                px, py = zip(*(inv * (x, y) for x in (aoi_b[0], aoi_b[2]) for y in (aoi_b[1], aoi_b[3])),
                             strict=True)
                c0, c1 = max(0, math.floor(min(px))), min(ds.width, math.ceil(max(px)))
                r0, r1 = max(0, math.floor(min(py))), min(ds.height, math.ceil(max(py)))
                overlap = c0 < c1 and r0 < r1
            if not overlap:
                raise InputDataError(
                    f"{path}: the population raster does not overlap the AOI: raster bounds {_bounds(rb)}, AOI "
                    f"bounds {_bounds(aoi_b)} (left, bottom, right, top in the raster's CRS, {src.name}); give a "
                    "raster that covers the area")
        with reading_pixels(path):
            a = ds.read(band, window=Window(c0, r0, c1 - c0, r1 - r0), masked=True)
    val = np.ma.filled(a.astype(np.float64), np.nan)
    rows, cols = np.nonzero(np.isfinite(val) & (val != 0))
    v = val[rows, cols]
    rows, cols = rows + r0, cols + c0
    cx, cy = cols + 0.5, rows + 0.5
    x, y = T.a * cx + T.b * cy + T.c, T.d * cx + T.e * cy + T.f
    if src != dst and len(v):
        x, y = Transformer.from_crs(src, dst, always_xy=True).transform(x, y)
    x, y = np.asarray(x, float), np.asarray(y, float)
    inside = np.isfinite(x) & np.isfinite(y)
    if aoi_geometry is not None:
        shapely.prepare(aoi_geometry)
        inside &= shapely.intersects_xy(aoi_geometry, x, y)
    negative = inside & (v < 0)
    small = inside & (v > 0) & (v < min_persons)
    take = inside & (v > 0) & (v >= min_persons)
    if not take.any():
        extra = f"; {int(negative.sum())} cell(s) there are negative" if negative.any() else ""
        extra += f"; {int(small.sum())} have fewer than min_persons {min_persons:g}" if small.any() else ""
        where = "in the AOI" if aoi_geometry is not None else "anywhere"
        raise InputDataError(f"{path}: the population raster holds no people {where} (band {band}: no cell with a "
                             f"count above 0 has its centre there{extra}); is it the right raster and band?")
    sources = [Source(f"pop-{r}-{c}", float(a_), float(b_), float(p), float(p) / persons_per_vehicle, pooled=True)
               for r, c, a_, b_, p in zip(rows[take], cols[take], x[take], y[take], v[take], strict=True)]
    return PopulationSources(sources, float(v[take].sum()), src.to_wkt(), (r0, c0, r1 - r0, c1 - c0),
                             negative_cells=int(negative.sum()), below_min_cells=int(small.sum()),
                             below_min_persons=float(v[small].sum()))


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


def _groups(sources: Sequence[Source]) -> tuple[np.ndarray, int]:
    """Group number per source: one group per (zone, pooled)."""
    seen: dict[tuple[str, bool], int] = {}
    gid = np.array([seen.setdefault((s.zone, s.pooled), len(seen)) for s in sources], dtype=np.int64)
    return gid, len(seen)


def whole_vehicles(sources: Sequence[Source]) -> np.ndarray:
    """Whole vehicles per source, keeping each zone's rounded total (largest remainder).

    A zone's pooled sources (raster cells) and its other sources are rounded apart. Every
    point or building with people gets at least one vehicle; pooled cells need not, but a zone
    with pooled people gets at least one for them (its most remainder, i.e. its fullest cell).

    Parameters
    ----------
    sources
        Sources with fractional ``vehicles`` and their ``zone``.

    Returns
    -------
    numpy.ndarray
        (n,) int: vehicles per source.
    """
    n = len(sources)
    if not n:
        return np.zeros(0, np.int64)
    v = np.array([s.vehicles for s in sources], float)
    persons = np.array([s.persons for s in sources], float)
    pooled = np.array([s.pooled for s in sources], bool)
    gid, ng = _groups(sources)
    out = np.floor(v).astype(np.int64)
    by_group = np.argsort(gid, kind="stable")
    cuts = np.searchsorted(gid[by_group], np.arange(ng + 1))
    target = np.array([round(float(v[by_group[a:b]].sum())) for a, b in zip(cuts[:-1], cuts[1:], strict=True)],
                      dtype=np.int64)
    extra = np.maximum(target - np.bincount(gid, weights=out, minlength=ng).astype(np.int64), 0)
    order = np.lexsort((np.arange(n), -(v - out), gid))  # by group, most remainder first, then input order
    g_sorted = gid[order]
    rank = np.arange(n) - np.searchsorted(g_sorted, g_sorted, side="left")
    out[order[rank < extra[g_sorted]]] += 1
    out[(out == 0) & (persons > 0) & ~pooled] = 1
    has_people = np.bincount(gid, weights=persons * pooled, minlength=ng) > 0
    empty = has_people & (np.bincount(gid, weights=out * pooled, minlength=ng) == 0)
    out[order[(rank == 0) & empty[g_sorted]]] = 1
    return out


def vehicle_occupancy(sources: Sequence[Source], vehicles: Sequence[int] | np.ndarray) -> np.ndarray:
    """People in each vehicle of each source.

    A point or building's people share its own vehicles; the pooled sources (raster cells) of a
    zone share the zone's pooled people over its pooled vehicles, so a cell without a vehicle
    of its own rides with its zone. Summed over the vehicles this gives the people of every
    zone back.

    Parameters
    ----------
    sources
        The sources with their ``zone``.
    vehicles
        Whole vehicles per source (:func:`whole_vehicles`).

    Returns
    -------
    numpy.ndarray
        (n,) float: people per vehicle of each source (a source without a vehicle: its people,
        or the zone's pooled share).
    """
    n = np.asarray(vehicles, np.int64)
    persons = np.array([s.persons for s in sources], float)
    pooled = np.array([s.pooled for s in sources], bool)
    out = persons / np.maximum(n, 1)
    if pooled.any():
        gid, ng = _groups(sources)
        people = np.bincount(gid, weights=persons * pooled, minlength=ng)
        cars = np.bincount(gid, weights=n * pooled, minlength=ng)
        share = np.divide(people, cars, out=np.zeros(ng), where=cars > 0)
        out[pooled] = share[gid[pooled]]
    return out
