"""Road vectors (OpenStreetMap, Copernicus EMS, any line file) -> routable road graph.

``graph_from_vectors`` reads

* OpenStreetMap ``.osm.pbf`` / ``.osm`` (also ``.osm.gz``, ``.osm.bz2``) through GDAL's OSM
  driver (its ``lines`` layer; tags outside the default columns come from ``other_tags``), and
* GeoJSON / GeoPackage / Shapefile lines (``.geojson.gz`` read through ``/vsigzip/``), e.g. the
  Copernicus EMS rapid-mapping ``transportationL`` layer (roads are ``obj_type`` 211; railways
  212 and airfield runways 213 are dropped; the road class comes from the ``info`` code),

and builds a graph in osmnx conventions: an ``nx.MultiDiGraph`` in a projected CRS (the UTM zone
of the data unless told), nodes with ``x``, ``y``, ``street_count``; one edge per direction a
vehicle may drive (two-way roads get both, like ``osmnx.graph_from_xml``), each with
``geometry`` (LineString in the graph CRS, in travel direction), ``length`` (m), ``highway``,
``name``, ``oneway``, ``reversed``, ``osmid`` (source feature id or list of ids), ``bridge``,
``tunnel``, ``layer``, ``speed_mps``, ``travel_time_s`` (and osmnx's ``speed_kph``, ``travel_time``, the
same speed and time in osmnx's units) and the travel-mode rules
``access_drive``, ``access_walk``, ``access_bicycle`` (may the mode use the way at all) and
``oneway_bicycle`` (does the one-way rule bind cyclists too). ``oneway`` (and so which
directions get an edge) is the *car* rule; a mode-aware view
(:meth:`geofire.routing.csr.CSRGraph.from_networkx` with ``mode``) lets walkers use every
walkable edge both ways.

Access per mode (:func:`mode_access`): the class default of :data:`CLASS_MODES`, then the OSM
access tags, the most specific first -- drive ``motorcar``, ``motor_vehicle``, ``vehicle``;
walk ``foot``; bicycle ``bicycle``, ``vehicle`` -- and last the general ``access``. A value in
:data:`ACCESS_DENIED` (``no``, ``private``, ...) closes the way to the mode; any other value of a
mode's own tag opens it; the general ``access`` tag only closes.

Topology:

* coordinates are snapped to a ``precision_m`` grid (default 1 cm) so that vertices the data
  shares are recognised as one point;
* the same stretch digitised twice (overlapping copies, typical of EMS products) is kept once:
  lines are split into vertex-to-vertex segments and identical segments are deduplicated
  (the copy from the more important road class wins);
* nodes sit at line ends, at vertices shared by lines (degree != 2), where road attributes
  change, and -- for non-OSM data (``node_crossings``) -- where two lines cross or touch
  without a shared vertex, *unless* their vertical levels differ (``layer`` / ``bridge`` /
  ``tunnel`` attributes: a bridge over a road is not a junction). OSM data is already noded:
  ways that meet share a node, ways that merely cross (bridges, tunnels, untagged
  overpasses) do not, so crossings are never noded there;
* chains of degree-2 vertices with equal attributes become one edge (osmnx "simplified").

Speeds: a parsed ``maxspeed`` tag when present, else ``default_speeds[highway]``
(:data:`DEFAULT_SPEEDS_MPS`, the free-flow car speeds of the OSRM car profile,
``profiles/car.lua``, for classes OSRM drives; ``track`` 15 km/h, ``path``-like 5 km/h).
"""

from __future__ import annotations

import bz2
import contextlib
import gc
import logging
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from geofire.errors import CRSError, InputDataError

__all__ = [
    "graph_from_vectors",
    "graph_from_lines",
    "read_road_lines",
    "DEFAULT_SPEEDS_MPS",
    "DEFAULT_HIGHWAY_TYPES",
    "CEMS_ROAD_CLASSES",
    "CLASS_MODES",
    "ACCESS_DENIED",
    "MODES",
    "mode_access",
    "parse_maxspeed",
]

log = logging.getLogger(__name__)

_KPH = 1.0 / 3.6

#: Free-flow speeds (m/s) per OSM ``highway`` value. Car classes: OSRM car profile
#: (``profiles/car.lua``, ``speeds.highway``), in km/h: motorway 90, trunk 85, primary 65,
#: secondary 55, tertiary 40, unclassified/residential 25, living_street 10, service 15 and the
#: links at about half. Not in OSRM's car profile: ``track`` 15 km/h (unpaved forest/farm
#: roads, EMS "cart track"), ``road`` (unknown class) 25 km/h, foot-only classes 5 km/h (a
#: walking pace). ``default`` is used for any other value.
DEFAULT_SPEEDS_MPS: dict[str, float] = {
    k: v * _KPH
    for k, v in {
        "motorway": 90, "motorway_link": 45, "trunk": 85, "trunk_link": 40,
        "primary": 65, "primary_link": 30, "secondary": 55, "secondary_link": 25,
        "tertiary": 40, "tertiary_link": 20, "unclassified": 25, "residential": 25,
        "living_street": 10, "service": 15, "track": 15, "road": 25,
        "path": 5, "footway": 5, "pedestrian": 5, "bridleway": 5, "steps": 2, "cycleway": 5,
        "default": 20,
    }.items()
}

#: Highway values kept by default: everything a vehicle (fire engine, evacuating car) can use,
#: tracks included (in wildfire country the escape road is often a track), and the foot and
#: cycle ways evacuees on foot or by bicycle need (footway, path, steps, pedestrian, cycleway,
#: bridleway); drive never uses those (:data:`CLASS_MODES`). Construction and proposals are
#: dropped; pass ``highway_types`` to change it.
DEFAULT_HIGHWAY_TYPES: frozenset[str] = frozenset({
    "motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link",
    "secondary", "secondary_link", "tertiary", "tertiary_link", "unclassified", "residential",
    "living_street", "service", "track", "road",
    "footway", "path", "steps", "pedestrian", "cycleway", "bridleway",
})

#: The travel modes of the access rules.
MODES: tuple[str, ...] = ("drive", "walk", "bicycle")

#: Modes allowed on each ``highway`` class before access tags, after osmnx's ``network_type``
#: filters (``osmnx._overpass._get_network_filter``: "drive" drops foot/cycle ways, "walk" drops
#: ``motor*`` and cycleways, "bike" drops ``motor*``, footways and steps) and the OSRM
#: car/foot/bicycle profiles. Deliberate differences: drive keeps ``track`` and ``service``
#: (the escape road in wildfire country is often a forest track) and walk keeps ``cycleway``
#: (a cycleway is walkable in an evacuation unless tagged ``foot=no``). A class not listed
#: (``road`` = unknown class, any other value) is open to every mode.
CLASS_MODES: dict[str, frozenset[str]] = {
    **dict.fromkeys(("motorway", "motorway_link"), frozenset({"drive"})),
    **dict.fromkeys(("trunk", "trunk_link", "primary", "primary_link", "secondary", "secondary_link",
                     "tertiary", "tertiary_link", "unclassified", "residential", "living_street",
                     "service", "track", "road"), frozenset(MODES)),
    **dict.fromkeys(("path", "pedestrian", "cycleway", "bridleway"), frozenset({"walk", "bicycle"})),
    **dict.fromkeys(("footway", "steps", "corridor"), frozenset({"walk"})),
}

#: Access tag values that close a way to a mode (the union of the OSRM car, foot and bicycle
#: profiles' ``access_tag_blacklist``).
ACCESS_DENIED: frozenset[str] = frozenset({
    "no", "private", "agricultural", "forestry", "emergency", "psv", "customers", "delivery",
})

#: The OSM tags that decide a mode's access, the most specific first (``access`` last).
_ACCESS_TAGS: dict[str, tuple[str, ...]] = {
    "drive": ("motorcar", "motor_vehicle", "vehicle"),
    "walk": ("foot",),
    "bicycle": ("bicycle", "vehicle"),
}

#: Copernicus EMS ``info`` codes of ``obj_type`` 211 (Highways, Streets and Roads), mapped to
#: OSM-style classes (EMS Rapid Mapping data model, transportation feature codes; the names are
#: those the EMS products write after the code, e.g. ``21124-Cart Track``). 21123 "No
#: Driveway" holds hiking trails ("Sendero ...", "Camino ...") and is a ``path``: walkable,
#: never driven. Every code found in the bundled EMS products is listed; another code is
#: logged as a warning and gets the unknown class ``road``.
CEMS_ROAD_CLASSES: dict[str, str] = {
    "21120": "primary",      # Primary Road
    "21121": "secondary",    # Secondary Road
    "21122": "unclassified", # Local Road
    "21123": "path",         # No Driveway (trails)
    "21124": "track",        # Cart Track
}

#: Importance order used when two copies of the same stretch disagree (first wins).
_RANK = [
    "motorway", "trunk", "primary", "secondary", "tertiary", "motorway_link", "trunk_link",
    "primary_link", "secondary_link", "tertiary_link", "unclassified", "residential",
    "living_street", "road", "service", "track",
]

_HSTORE = re.compile(r'"((?:[^"\\]|\\.)*)"=>"((?:[^"\\]|\\.)*)"')


def _parse_hstore(text: Any) -> dict[str, str]:
    if not isinstance(text, str) or not text:
        return {}
    return {k.replace('\\"', '"'): v.replace('\\"', '"') for k, v in _HSTORE.findall(text)}


def parse_maxspeed(value: Any) -> float | None:
    """OSM ``maxspeed`` -> m/s, or None when it is not a number ("none", "signals", "FR:urban").

    "50" and "50 km/h" are km/h, "30 mph" miles per hour, "10 knots" knots; with several values
    ("50;70") the first is used.

    Parameters
    ----------
    value : Any
        The tag value: a string, a number (km/h), None or NaN.

    Returns
    -------
    float or None
        The speed in m/s; None when missing, not a number or not positive.
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, int | float):
        return float(value) * _KPH if value > 0 else None
    s = str(value).strip().lower().split(";")[0].split(",")[0]
    m = re.match(r"^\s*([0-9]+(?:\.[0-9]+)?)\s*(km/h|kmh|kph|mph|knots)?\s*$", s)
    if not m:
        return None
    v = float(m.group(1))
    if v <= 0:
        return None
    unit = m.group(2) or "km/h"
    factor = {"mph": 1609.344 / 3600.0, "knots": 1852.0 / 3600.0}.get(unit, _KPH)
    return v * factor


def _truthy(value: Any) -> bool:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating):
        return value != 0
    return str(value).strip().lower() not in ("", "no", "false", "0", "f", "n", "none", "null")


def _tag_text(value: Any) -> str:
    return "" if _missing(value) else str(value).strip().lower()


def mode_access(highway: str, tags: Mapping[str, Any]) -> dict[str, bool]:
    """May each travel mode use a way of class ``highway`` with these OSM tags?

    Parameters
    ----------
    highway : str
        The ``highway`` class (EMS codes already mapped to classes).
    tags : mapping of str to Any
        The way's tags (``access``, ``motor_vehicle``, ``motorcar``, ``vehicle``, ``foot``,
        ``bicycle``, ``motorroad``); missing keys or None/NaN values are untagged.

    Returns
    -------
    dict of str to bool
        ``{"drive": ..., "walk": ..., "bicycle": ...}``: the class default of
        :data:`CLASS_MODES`, overridden by the most specific access tag present (a value in
        :data:`ACCESS_DENIED` closes, any other value of a mode's own tag opens; ``access``
        only closes). ``motorroad=yes`` closes the way to walkers and cyclists.
    """
    allowed = CLASS_MODES.get(highway, frozenset(MODES))
    general_denied = _tag_text(tags.get("access")) in ACCESS_DENIED
    motorroad = _tag_text(tags.get("motorroad")) == "yes"
    out: dict[str, bool] = {}
    for mode in MODES:
        ok = mode in allowed and not (motorroad and mode != "drive")
        decided = False
        for key in _ACCESS_TAGS[mode]:
            v = _tag_text(tags.get(key))
            if v:
                ok, decided = v not in ACCESS_DENIED, True
                break
        if not decided and general_denied:
            ok = False
        out[mode] = ok
    return out


def _bicycle_contraflow(tags: Mapping[str, Any]) -> bool:
    """Cyclists may ride a one-way road both ways (``oneway:bicycle=no``, ``cycleway=opposite*``)."""
    if _tag_text(tags.get("oneway:bicycle")) in ("no", "false", "0"):
        return True
    return any(_tag_text(tags.get(k)).startswith("opposite")
               for k in ("cycleway", "cycleway:left", "cycleway:right", "cycleway:both"))


def _oneway(value: Any, junction: Any = None) -> int:
    """+1 = one-way in digitised direction, -1 = against it, 0 = two-way (osmnx semantics)."""
    s = "" if value is None or (isinstance(value, float) and math.isnan(value)) else str(value).strip().lower()
    if s in ("yes", "true", "1", "t"):
        return 1
    if s in ("-1", "reverse"):
        return -1
    if s in ("no", "false", "0", "reversible", "alternating", "f"):
        return 0
    j = "" if junction is None or (isinstance(junction, float) and math.isnan(junction)) else str(junction).lower()
    return 1 if j in ("roundabout", "circular") else 0


def _layer(value: Any) -> int | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    try:
        return int(round(float(str(value).split(";")[0])))
    except ValueError:
        return None


def _open_osm(path: Path, stack: Any) -> str:
    name = path.name.lower()
    if name.endswith(".gz"):
        return "/vsigzip/" + str(path.resolve())
    if name.endswith(".bz2"):
        td = stack.enter_context(tempfile.TemporaryDirectory(prefix="geofire-osm-"))
        out = Path(td) / path.name[:-4]
        if not out.suffix:
            out = out.with_suffix(".osm")
        with bz2.open(path, "rb") as src, open(out, "wb") as dst:
            shutil.copyfileobj(src, dst)
        return str(out)
    return str(path)


def _is_osm(path: Path) -> bool:
    n = path.name.lower()
    return n.endswith((".osm", ".pbf", ".osm.gz", ".osm.bz2", ".osm.pbf"))


def read_road_lines(
    path: str | os.PathLike[str],
    *,
    crs: Any = None,
    layer: str | None = None,
    highway_types: Iterable[str] | None = None,
    highway_field: str | None = None,
) -> Any:
    """Read road lines from a vector file into a GeoDataFrame in a projected CRS.

    Parameters
    ----------
    path : str or os.PathLike
        ``.osm.pbf`` / ``.osm`` (``.gz``, ``.bz2``) or any GDAL line layer (GeoJSON, GPKG,
        Shapefile; ``.gz`` read through ``/vsigzip/``).
    crs : Any, optional
        Output CRS (projected; anything :meth:`pyproj.CRS.from_user_input` takes). Default:
        the UTM zone of the data's centre.
    layer : str or None, optional
        Layer to read (default: ``lines`` for OSM, the first layer otherwise).
    highway_types : iterable of str or None, optional
        Road classes to keep (default :data:`DEFAULT_HIGHWAY_TYPES`).
    highway_field : str or None, optional
        Column holding the road class for generic files (case-insensitive; default
        ``highway`` if present).

    Returns
    -------
    GeoDataFrame
        Columns ``highway``, ``name``, ``oneway`` (+1/-1/0), ``maxspeed_mps`` (m/s, NaN when
        untagged), ``bridge``, ``tunnel`` (bool), ``layer`` (int, 0 unless tagged), ``level``
        (vertical level used for noding: ``layer`` if tagged, else +1 bridge / -1 tunnel / 0),
        ``access_drive``, ``access_walk``, ``access_bicycle`` (bool, :func:`mode_access`),
        ``oneway_bicycle`` (bool: one-way and cyclists not exempt), ``osmid`` (source
        feature id), ``geometry`` (2-D LineStrings, multi-lines exploded);
        ``attrs`` holds ``is_osm`` and ``source`` (the path).

    Raises
    ------
    InputDataError
        The file is missing or unreadable, ``highway_field`` is not a column, or (without
        ``crs``) no road line is left after the class filter.
    CRSError
        The file has no CRS, or ``crs`` is not projected.
    """
    import shapely

    p = Path(path)
    if not p.exists():
        raise InputDataError(f"{p}: road vector file not found")
    osm = _is_osm(p)
    keep = set(DEFAULT_HIGHWAY_TYPES if highway_types is None else highway_types)
    df = _read_vector_file(p, osm, layer)
    if df.crs is None:
        raise CRSError(f"{p}: the vector file has no CRS; set one (e.g. ogr2ogr -a_srs EPSG:4326)")
    n_in = len(df)
    highway, is_road = _road_classes(p, _Fields(df), highway_field)
    mask = np.array([r and h in keep for r, h in zip(is_road, highway, strict=True)], dtype=bool)
    # the tags of the kept features only (other_tags parsing is the costly part)
    out = _road_frame(_Fields(df[mask]), [h for h, m in zip(highway, mask, strict=True) if m])
    out = out[~out.geometry.isna() & ~out.geometry.is_empty]
    out = out[out.geom_type.isin(["LineString", "MultiLineString"])]
    out = out.explode(index_parts=False, ignore_index=True)
    out = out.to_crs(_target_crs(out, crs, p, keep))
    out.geometry = shapely.force_2d(out.geometry.values)
    out.attrs["is_osm"] = osm
    out.attrs["source"] = str(p)
    log.info("%s: %d of %d lines are roads of the kept classes", p.name, len(out), n_in)
    return out


def _read_vector_file(p: Path, osm: bool, layer: str | None) -> Any:
    """The file's features as a GeoDataFrame (OSM: the ``lines`` layer unless ``layer`` is given)."""
    import pyogrio

    with contextlib.ExitStack() as stack:
        if osm:
            src = _open_osm(p, stack)
            stack.enter_context(_osm_temp_size(p))
        elif p.name.lower().endswith(".gz"):
            src = "/vsigzip/" + str(p.resolve())
        else:
            src = str(p)
        try:
            if osm:
                return pyogrio.read_dataframe(src, layer=layer or "lines")
            return pyogrio.read_dataframe(src, layer=layer)
        except Exception as exc:
            raise InputDataError(
                f"{p}: cannot read road vectors ({exc}). Supported: OSM .osm.pbf/.osm(.gz/.bz2), "
                "GeoJSON, GeoPackage, Shapefile with LineString features."
            ) from exc


@contextlib.contextmanager
def _osm_temp_size(p: Path) -> Iterator[None]:
    """GDAL's OSM driver keeps its node and way index in an in-memory file of
    ``OSM_MAX_TMPFILE_SIZE`` MB (default 100) that it allocates up front, which costs a small
    extract more time (~0.2 s) and memory (~100 MB) than reading it; size it to 20 times the
    file (the index of an extract is a few times its size; beyond the size GDAL goes on on
    disk), never above the default. A value the user set is kept."""
    import pyogrio

    key = "OSM_MAX_TMPFILE_SIZE"
    if pyogrio.get_gdal_config_option(key) is not None or os.environ.get(key):
        yield
        return
    size_mb = min(100, 1 + math.ceil(20 * p.stat().st_size / 2**20))
    pyogrio.set_gdal_config_options({key: str(size_mb)})
    try:
        yield
    finally:
        pyogrio.set_gdal_config_options({key: None})


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


class _Fields:
    """Case-insensitive columns of a feature table, and OSM tags from a column or ``other_tags``."""

    def __init__(self, df: Any) -> None:
        self.df = df
        self.n = len(df)
        self.cols = {c.lower(): c for c in df.columns}
        self._tags: list[dict[str, str]] | None = None

    @property
    def tags(self) -> list[dict[str, str]]:
        """The parsed ``other_tags`` of every feature (parsed on first use)."""
        if self._tags is None:
            self._tags = ([_parse_hstore(t) for t in self.df["other_tags"]] if "other_tags" in self.df.columns
                          else [{} for _ in range(self.n)])
        return self._tags

    def col(self, name: str) -> Any:
        c = self.cols.get(name)
        return self.df[c] if c is not None else None

    def tag(self, name: str) -> list[Any]:
        c = self.col(name)
        if c is not None:
            vals = c.tolist()
            return [v if not _missing(v) else t.get(name) for v, t in zip(vals, self.tags, strict=True)]
        return [t.get(name) for t in self.tags]


def _road_classes(p: Path, fields: _Fields, highway_field: str | None) -> tuple[list[Any], list[bool]]:
    """Road class per feature (``highway``, EMS ``info`` codes, or ``road``) and whether it is a road."""
    cols, n_in = fields.cols, fields.n
    hf = highway_field.lower() if highway_field else None
    if hf is not None and hf not in cols:
        raise InputDataError(f"{p}: no column {highway_field!r} (columns: {', '.join(fields.df.columns)})")
    if hf is None and "highway" in cols:
        hf = "highway"
    if hf is not None:
        highway = [None if _missing(v) else str(v) for v in fields.col(hf)]
        return highway, [h is not None for h in highway]
    if "obj_type" in cols:  # Copernicus EMS transportationL
        ot = [str(v) for v in fields.col("obj_type")]
        info = [str(v) if v is not None else "" for v in (fields.col("info") if "info" in cols else [""] * n_in)]
        is_road = [o.strip().startswith("211") for o in ot]
        dropped = n_in - sum(is_road)
        if dropped:
            log.info("%s: dropped %d non-road EMS lines (railways, airfield runways, ...)", p.name, dropped)
        return _cems_classes(p, info, is_road), is_road
    return ["road"] * n_in, [True] * n_in


def _cems_classes(p: Path, info: list[str], is_road: list[bool]) -> list[str]:
    """The class of every EMS feature from its ``info`` code; unknown road codes are logged."""
    codes = [i.split("-")[0].strip() for i in info]
    unknown: dict[str, int] = {}
    for c, r in zip(codes, is_road, strict=True):
        if r and c not in CEMS_ROAD_CLASSES:
            unknown[c] = unknown.get(c, 0) + 1
    for c, n in sorted(unknown.items()):
        log.warning("%s: %d EMS road lines have the unknown info code %r: class 'road' (open to every mode); "
                    "known codes: %s", p.name, n, c, ", ".join(sorted(CEMS_ROAD_CLASSES)))
    return [CEMS_ROAD_CLASSES.get(c, "road") for c in codes]


def _feature_ids(fields: _Fields) -> list[Any]:
    """``osm_id`` as int (or str when not a number), else the row number in the file."""
    if "osm_id" not in fields.cols:
        return [int(i) for i in fields.df.index]  # the reader's row numbers, kept by the row filter
    ids: list[Any] = []
    for v in fields.col("osm_id"):
        try:
            ids.append(int(v))
        except (TypeError, ValueError):
            ids.append(str(v))
    return ids


def _road_frame(fields: _Fields, highway: list[Any]) -> Any:
    """The road attributes of every feature (before filtering), on the source geometry and CRS."""
    import geopandas as gpd

    tag = fields.tag
    oneway = [_oneway(o, j) for o, j in zip(tag("oneway"), tag("junction"), strict=True)]
    maxspeed = [parse_maxspeed(v) for v in tag("maxspeed")]
    bridge = [_truthy(v) for v in tag("bridge")]
    tunnel = [_truthy(v) for v in tag("tunnel")]
    layer_v = [_layer(v) for v in tag("layer")]
    level = [(lv if lv is not None else (1 if b else (-1 if t else 0)))
             for lv, b, t in zip(layer_v, bridge, tunnel, strict=True)]
    names = [None if _missing(v) else str(v) for v in tag("name")]
    keys = ("access", "motorcar", "motor_vehicle", "vehicle", "foot", "bicycle", "motorroad",
            "oneway:bicycle", "cycleway", "cycleway:left", "cycleway:right", "cycleway:both")
    way_tags = [dict(zip(keys, vals, strict=True)) for vals in zip(*(tag(k) for k in keys), strict=True)]
    access = [mode_access(h if isinstance(h, str) else "road", t) for h, t in zip(highway, way_tags, strict=True)]
    return gpd.GeoDataFrame(
        {
            "highway": highway, "name": names, "oneway": oneway,
            **{f"access_{m}": [a[m] for a in access] for m in MODES},
            "oneway_bicycle": [o != 0 and not _bicycle_contraflow(t) for o, t in zip(oneway, way_tags, strict=True)],
            "maxspeed_mps": [np.nan if m is None else m for m in maxspeed],
            "bridge": bridge, "tunnel": tunnel, "layer": [lv or 0 for lv in layer_v], "level": level,
            "osmid": _feature_ids(fields),
        },
        geometry=fields.df.geometry.values, crs=fields.df.crs,
    )


def _target_crs(out: Any, crs: Any, p: Path, keep: set[str]) -> Any:
    """``crs`` checked to be projected, or the UTM zone of the centre of the lines."""
    from pyproj import CRS

    from geofire.aoi import utm_crs_for

    if crs is None:
        if len(out) == 0:
            raise InputDataError(f"{p}: no road lines (after the highway filter {sorted(keep)})")
        ll = out.to_crs(4326) if not out.crs.is_geographic else out
        b = ll.total_bounds
        return utm_crs_for(0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]))
    dst = CRS.from_user_input(crs)
    if not dst.is_projected:
        raise CRSError(f"road graph CRS {dst.to_string()} is not projected; use metres (e.g. a UTM zone)")
    return dst


def graph_from_vectors(
    path: str | os.PathLike[str],
    *,
    crs: Any = None,
    highway_types: Iterable[str] | None = None,
    default_speeds: Mapping[str, float] | None = None,
    layer: str | None = None,
    highway_field: str | None = None,
    node_crossings: bool | None = None,
    precision_m: float = 0.01,
    clip: Any = None,
) -> nx.MultiDiGraph:
    """Build a routable road graph from a road vector file.

    Parameters
    ----------
    path : str or os.PathLike
        ``.osm.pbf`` / ``.osm`` (``.gz``, ``.bz2``) or any GDAL line layer (GeoJSON, GPKG...).
    crs : Any, optional
        Graph CRS (projected). Default: the UTM zone of the data's centre.
    highway_types : iterable of str or None, optional
        Road classes to keep (OSM ``highway`` values; EMS classes are mapped first with
        :data:`CEMS_ROAD_CLASSES`). Default :data:`DEFAULT_HIGHWAY_TYPES`.
    default_speeds : mapping of str to float or None, optional
        ``{highway: m/s}`` overriding entries of :data:`DEFAULT_SPEEDS_MPS` (key ``default``
        for unknown classes). Used where no ``maxspeed`` is tagged.
    layer : str or None, optional
        Layer to read (default: ``lines`` for OSM, the first layer otherwise).
    highway_field : str or None, optional
        Column holding the road class for generic files (default ``highway`` if present).
    node_crossings : bool or None, optional
        Add junctions where lines cross without a shared vertex (same vertical level only).
        Default: False for OSM (already noded), True for other files.
    precision_m : float, optional
        Snapping grid for coordinates (m): vertices closer than this are one point.
    clip : shapely geometry or None, optional
        Keep only the parts of roads inside it (in the graph CRS).

    Returns
    -------
    networkx.MultiDiGraph
        The graph (see the module docstring); graph attributes ``crs``, ``simplified`` and
        ``source`` (``path``).

    Raises
    ------
    InputDataError
        As :func:`read_road_lines` and :func:`graph_from_lines`.
    CRSError
        As :func:`read_road_lines`.
    """
    with _gc_paused():
        return _graph_from_vectors(path, crs, highway_types, default_speeds, layer, highway_field, node_crossings,
                                   precision_m, clip)


def _graph_from_vectors(path: str | os.PathLike[str], crs: Any, highway_types: Iterable[str] | None,
                        default_speeds: Mapping[str, float] | None, layer: str | None, highway_field: str | None,
                        node_crossings: bool | None, precision_m: float, clip: Any) -> nx.MultiDiGraph:
    lines = read_road_lines(path, crs=crs, layer=layer, highway_types=highway_types,
                            highway_field=highway_field)
    if clip is not None and len(lines):
        import shapely

        g = shapely.intersection(lines.geometry.values, clip)
        lines = lines.set_geometry(g)
        lines = lines[~lines.geometry.is_empty].explode(index_parts=False, ignore_index=True)
        lines = lines[lines.geom_type == "LineString"]
    if node_crossings is None:
        node_crossings = not lines.attrs.get("is_osm", False)
    G = graph_from_lines(lines, default_speeds=default_speeds, node_crossings=node_crossings,
                         precision_m=precision_m)
    G.graph["source"] = os.fspath(path)
    return G


# ---- graph building ---------------------------------------------------------------------------


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector while a graph is built: the build allocates
    hundreds of thousands of small containers (attribute dicts, networkx adjacency), which
    trigger full collections over everything built so far, a quarter to a third of the
    build time on a country extract; nothing built here is garbage."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _speed_table(default_speeds: Mapping[str, float] | None) -> dict[str, float]:
    table = dict(DEFAULT_SPEEDS_MPS)
    if default_speeds:
        for k, v in default_speeds.items():
            if not (isinstance(v, int | float) and v > 0):
                raise InputDataError(f"default_speeds[{k!r}] = {v!r}: speeds must be positive m/s")
            table[str(k)] = float(v)
    return table


def graph_from_lines(
    lines: Any,
    *,
    default_speeds: Mapping[str, float] | None = None,
    node_crossings: bool = True,
    precision_m: float = 0.01,
) -> nx.MultiDiGraph:
    """Build the road graph from road lines (topology and speeds as in the module docstring).

    Parameters
    ----------
    lines : GeoDataFrame
        LineStrings in a projected CRS (metres), as returned by :func:`read_road_lines`;
        missing attribute columns get defaults (``highway`` ``road``, two-way, no bridge or
        tunnel, level 0, ``osmid`` the row number).
    default_speeds : mapping of str to float or None, optional
        ``{highway: m/s}`` overriding entries of :data:`DEFAULT_SPEEDS_MPS`.
    node_crossings : bool, optional
        Add junctions where lines of the same vertical level cross without a shared vertex.
    precision_m : float, optional
        Snapping grid for coordinates (m).

    Returns
    -------
    networkx.MultiDiGraph
        The graph in osmnx conventions (graph attributes ``crs`` and ``simplified``); empty
        when no line has two vertices.

    Raises
    ------
    InputDataError
        ``precision_m`` is not positive, or a speed in ``default_speeds`` is not a positive number.
    CRSError
        ``lines`` has no CRS or a geographic one.
    """
    if precision_m <= 0:
        raise InputDataError(f"precision_m must be > 0, got {precision_m}")
    if lines.crs is None or not lines.crs.is_projected:
        raise CRSError("graph_from_lines needs lines in a projected CRS (metres)")
    with _gc_paused():
        return _graph_from_lines(lines, default_speeds, node_crossings, precision_m)


def _graph_from_lines(lines: Any, default_speeds: Mapping[str, float] | None, node_crossings: bool,
                      precision_m: float) -> nx.MultiDiGraph:
    speeds = _speed_table(default_speeds)
    attrs = _line_attributes(lines)
    G = nx.MultiDiGraph(crs=lines.crs.to_string(), simplified=True)
    segments = _segments(lines.geometry.values, attrs["highway"], precision_m)
    if segments is None:
        return G
    segs, seg_feat = segments
    if node_crossings:
        segs, seg_feat = _split_at_crossings(segs, seg_feat, np.asarray(attrs["level"], dtype=np.int64), precision_m)
    oneway = np.asarray(attrs["oneway"], dtype=np.int64)
    topo = _Topology.build(segs, seg_feat, precision_m, _attribute_groups(attrs), oneway)
    chains = topo.chains()  # (makes a node of one vertex of each closed loop without one)
    km = _add_chains(G, topo, chains, attrs, speeds)
    log.info("road graph: %d nodes, %d edges, %.1f km of road", G.number_of_nodes(), G.number_of_edges(), km)
    return G


def _line_attributes(lines: Any) -> dict[str, list[Any]]:
    """The per-line attribute columns of :func:`read_road_lines`, defaults for those missing."""
    n = len(lines)

    def column(name: str, default: Any) -> list[Any]:
        return lines[name].tolist() if name in lines.columns else [default] * n

    highway = [h if isinstance(h, str) else "road" for h in column("highway", "road")]
    oneway = [int(o) for o in column("oneway", 0)]
    # lines without access columns: the class defaults
    access = {m: ([bool(v) for v in lines[f"access_{m}"]] if f"access_{m}" in lines.columns
                  else [m in CLASS_MODES.get(h, frozenset(MODES)) for h in highway]) for m in MODES}
    return {
        "highway": highway,
        **{f"access_{m}": access[m] for m in MODES},
        "oneway_bicycle": [bool(v) for v in lines["oneway_bicycle"]] if "oneway_bicycle" in lines.columns
        else [o != 0 for o in oneway],
        # pandas turns a missing name into NaN: an unnamed road has no name, not the text "nan"
        "name": [None if _missing(v) or str(v).strip() == "" else str(v) for v in column("name", None)],
        "oneway": oneway,
        "maxspeed_mps": column("maxspeed_mps", np.nan),
        "bridge": [bool(b) for b in column("bridge", False)],
        "tunnel": [bool(t) for t in column("tunnel", False)],
        "layer": [int(v) for v in column("layer", 0)],
        "level": [int(v) for v in column("level", 0)],
        "osmid": column("osmid", None) if "osmid" in lines.columns else list(range(n)),
        "source": column("source", None),
    }


def _attribute_groups(attrs: dict[str, list[Any]]) -> np.ndarray:
    """Group id per line: lines with equal attributes share one (edges merge across vertices
    only within a group)."""
    group_key: dict[tuple[Any, ...], int] = {}
    n = len(attrs["highway"])
    feat_group = np.empty(n, dtype=np.int64)
    for i in range(n):
        ms = attrs["maxspeed_mps"][i]
        key = (attrs["highway"][i], attrs["name"][i], attrs["oneway"][i], attrs["source"][i],
               None if _missing(ms) else round(float(ms), 6),
               attrs["bridge"][i], attrs["tunnel"][i], attrs["layer"][i], attrs["level"][i],
               *(attrs[f"access_{m}"][i] for m in MODES), attrs["oneway_bicycle"][i])
        feat_group[i] = group_key.setdefault(key, len(group_key))
    return feat_group


def _segments(geoms: Any, highway: list[str], precision_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Snapped vertex-to-vertex segments ``(x0, y0, x1, y1)`` and their line index, the lines of
    the more important classes first (the copy that wins when deduplicating); None if none."""
    import shapely

    rank = {h: i for i, h in enumerate(_RANK)}
    order = np.argsort(np.array([rank.get(h, len(_RANK)) for h in highway], dtype=np.int64), kind="stable")
    c, line = shapely.get_coordinates(np.asarray(geoms, dtype=object)[order], return_index=True)
    c = np.round(c / precision_m) * precision_m
    same = line[:-1] == line[1:]  # consecutive vertices of one line make a segment
    if not same.any():
        return None
    return np.hstack([c[:-1][same], c[1:][same]]), order[line[:-1][same]].astype(np.int64)


def _unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, axis=0, return_index=True, return_inverse=True)[1:]`` for two int64
    columns, through one int64 key per row when the value ranges allow (same lexicographic
    order, so the same ids; many times faster than sorting rows)."""
    lo = keys.min(axis=0)
    span = keys.max(axis=0) - lo + 1
    if len(keys) and int(span[0]) * int(span[1]) < 2**62:
        flat = (keys[:, 0] - lo[0]) * span[1] + (keys[:, 1] - lo[1])
        _, first, inv = np.unique(flat, return_index=True, return_inverse=True)
    else:
        _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first, inv.ravel()


@dataclass
class _Topology:
    """Deduplicated segments between vertex ids ``a`` -> ``b`` (digitised direction), the vertex
    coordinates, the vertex -> segment incidence (CSR: ``inc[ptr[v]:ptr[v + 1]]``) and which
    vertices are graph nodes."""

    a: np.ndarray
    b: np.ndarray
    seg_feat: np.ndarray
    vxy: np.ndarray
    inc: np.ndarray
    ptr: np.ndarray
    is_node: np.ndarray

    @classmethod
    def build(cls, segs: np.ndarray, seg_feat: np.ndarray, precision_m: float, feat_group: np.ndarray,
              oneway: np.ndarray) -> _Topology:
        # vertex ids
        pts = np.vstack([segs[:, :2], segs[:, 2:]])
        keys = np.round(pts / precision_m).astype(np.int64)
        first, inv = _unique_rows(keys)
        m = len(segs)
        a, b = inv[:m], inv[m:]
        vxy = pts[first]
        ok = a != b
        a, b, seg_feat = a[ok], b[ok], seg_feat[ok]
        # dedupe identical undirected segments, first (most important) copy wins
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        keep_idx, _ = _unique_rows(np.stack([lo, hi], axis=1))
        keep_idx = np.sort(keep_idx)
        a, b, seg_feat = a[keep_idx], b[keep_idx], seg_feat[keep_idx]
        nseg = len(a)
        # incidence (CSR): vertex -> segments
        ends = np.concatenate([a, b])
        seg_of = np.concatenate([np.arange(nseg), np.arange(nseg)])
        deg = np.bincount(ends, minlength=len(vxy))
        inc = seg_of[np.argsort(ends, kind="stable")]
        ptr = np.concatenate([[0], np.cumsum(deg)])
        is_node = _node_vertices(a, b, deg, inc, ptr, feat_group[seg_feat], oneway[seg_feat])
        return cls(a, b, seg_feat, vxy, inc, ptr, is_node)

    def chains(self) -> list[tuple[list[int], list[int]]]:
        """Every segment in exactly one chain ``(vertex list, segment list)`` from node to node;
        closed loops without any node get one of their vertices made a node."""
        # plain lists: the walk indexes one element at a time, far faster than numpy scalars
        lists = (self.a.tolist(), self.b.tolist(), self.inc.tolist(), self.ptr.tolist())
        is_node = self.is_node.tolist()
        visited = [False] * len(self.a)
        chains: list[tuple[list[int], list[int]]] = []
        ptr = lists[3]
        for nv_ in np.flatnonzero(self.is_node).tolist():
            for k in range(ptr[nv_], ptr[nv_ + 1]):
                sk = lists[2][k]
                if not visited[sk]:
                    chains.append(_walk(nv_, sk, visited, is_node, *lists))
        for sk in range(len(visited)):
            if not visited[sk]:
                v0 = lists[0][sk]
                self.is_node[v0] = is_node[v0] = True
                chains.append(_walk(v0, sk, visited, is_node, *lists))
        return chains


def _walk(start_v: int, s: int, visited: list[bool], is_node: list[bool], a: list[int], b: list[int],
          inc: list[int], ptr: list[int]) -> tuple[list[int], list[int]]:
    """The chain leaving ``start_v`` along segment ``s``, up to the next node (or back)."""
    vs = [start_v]
    ss = []
    v = start_v
    while True:
        visited[s] = True
        ss.append(s)
        w = b[s] if a[s] == v else a[s]
        vs.append(w)
        if is_node[w] or w == start_v:
            break
        i0 = ptr[w]
        nxt = inc[i0] if inc[i0] != s else inc[i0 + 1]
        if visited[nxt]:
            break
        v, s = w, nxt
    return vs, ss


def _node_vertices(a: np.ndarray, b: np.ndarray, deg: np.ndarray, inc: np.ndarray, ptr: np.ndarray,
                   seg_group: np.ndarray, seg_oneway: np.ndarray) -> np.ndarray:
    """Node vertices: degree != 2, an attribute change, or a one-way direction flip."""
    is_node = deg != 2
    two = np.flatnonzero(deg == 2)
    s1 = inc[ptr[two]]
    s2 = inc[ptr[two] + 1]
    diff = seg_group[s1] != seg_group[s2]
    ow = seg_oneway[s1] != 0
    # for one-way chains, the vertex must be the end of one segment and the start of the other
    flip = ow & ~(((b[s1] == two) & (a[s2] == two)) | ((b[s2] == two) & (a[s1] == two)))
    is_node[two[diff | flip]] = True
    return is_node


def _add_chains(G: nx.MultiDiGraph, topo: _Topology, chains: list[tuple[list[int], list[int]]],
                attrs: dict[str, list[Any]], speeds: dict[str, float]) -> float:
    """The nodes and, per chain, one edge per direction a vehicle may drive; returns the km of
    road (each chain once)."""
    import shapely

    node_vertices = np.flatnonzero(topo.is_node)
    node_id = {v: i for i, v in enumerate(node_vertices.tolist())}
    G.add_nodes_from((i, {"x": x, "y": y}) for i, (x, y) in enumerate(topo.vxy[node_vertices].tolist()))
    street_count = dict.fromkeys(node_id.values(), 0)
    if not chains:
        nx.set_node_attributes(G, street_count, "street_count")
        return 0.0
    # every chain's line at once (one shapely call instead of one per chain)
    n_vert = np.fromiter((len(vs) for vs, _ in chains), dtype=np.int64, count=len(chains))
    flat = np.fromiter((v for vs, _ in chains for v in vs), dtype=np.int64, count=int(n_vert.sum()))
    lines = shapely.linestrings(topo.vxy[flat], indices=np.repeat(np.arange(len(chains)), n_vert))
    lengths = shapely.length(lines).tolist()
    back = shapely.reverse(lines)
    seg_feat = topo.seg_feat.tolist()
    seg_a = topo.a.tolist()
    static: dict[int, dict[str, Any]] = {}
    for (vs, ss), line, line_back, length in zip(chains, lines, back, lengths, strict=True):
        f = seg_feat[ss[0]]
        base = _edge_attributes(attrs, f, [seg_feat[s] for s in ss], length, speeds, static)
        n_u, n_v = node_id[vs[0]], node_id[vs[-1]]
        street_count[n_u] += 1
        street_count[n_v] += 1
        ow = attrs["oneway"][f]
        if ow == 0:
            G.add_edge(n_u, n_v, geometry=line, reversed=False, **base)
            G.add_edge(n_v, n_u, geometry=line_back, reversed=True, **base)
        # one-way: along the chain when its direction (that of its first segment's digitising)
        # agrees with the one-way direction
        elif (ow == 1) == (seg_a[ss[0]] == vs[0]):
            G.add_edge(n_u, n_v, geometry=line, reversed=False, **base)
        else:
            G.add_edge(n_v, n_u, geometry=line_back, reversed=False, **base)
    nx.set_node_attributes(G, street_count, "street_count")
    return float(sum(lengths)) / 1000.0


def _edge_attributes(attrs: dict[str, list[Any]], f: int, feats: list[int], length: float,
                     speeds: dict[str, float], static: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The attributes of a chain's edges from its first line ``f`` (ids of all lines ``feats``);
    ``static`` caches each line's attributes that do not depend on the chain."""
    fixed = static.get(f)
    if fixed is None:
        ms = attrs["maxspeed_mps"][f]
        hw = attrs["highway"][f]
        speed = float(ms if not _missing(ms) else speeds.get(hw, speeds["default"]))
        fixed = static[f] = {
            "highway": hw,
            "oneway": bool(attrs["oneway"][f] != 0),
            "bridge": attrs["bridge"][f],
            "tunnel": attrs["tunnel"][f],
            "layer": attrs["layer"][f],
            "speed_mps": speed,
            **{f"access_{m}": bool(attrs[f"access_{m}"][f]) for m in MODES},
            "oneway_bicycle": bool(attrs["oneway_bicycle"][f]),
        }
        if attrs["name"][f] is not None:
            fixed["name"] = attrs["name"][f]
        if isinstance(attrs["source"][f], str):
            fixed["source"] = attrs["source"][f]
    osmid = attrs["osmid"]
    fids = list(dict.fromkeys(osmid[i] for i in feats))
    speed = fixed["speed_mps"]
    return {
        "osmid": fids[0] if len(fids) == 1 else fids,
        "highway": fixed["highway"],
        "oneway": fixed["oneway"],
        "length": length,
        "bridge": fixed["bridge"],
        "tunnel": fixed["tunnel"],
        "layer": fixed["layer"],
        "speed_mps": speed,
        "travel_time_s": length / speed,
        "speed_kph": speed * 3.6,
        "travel_time": length / speed,
        **{k: fixed[k] for k in ("access_drive", "access_walk", "access_bicycle", "oneway_bicycle")},
        **{k: fixed[k] for k in ("name", "source") if k in fixed},
    }


def total_length_km(G: nx.MultiDiGraph) -> float:
    """Length of the road network, each physical stretch counted once.

    Two-way roads have an edge per direction; the ``reversed`` copy is skipped.

    Parameters
    ----------
    G : networkx.MultiDiGraph
        A road graph with edge attribute ``length`` (m).

    Returns
    -------
    float
        The length in km.
    """
    return sum(d["length"] for _, _, d in G.edges(data=True) if not d.get("reversed", False)) / 1000.0


def _split_at_crossings(segs: np.ndarray, seg_feat: np.ndarray, level: np.ndarray,
                        precision_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Split segments where they cross/touch another segment of the same vertical level in
    their interior (a T-junction without a shared vertex, an X crossing, a collinear overlap)."""
    import shapely

    lines = shapely.linestrings(segs.reshape(-1, 2, 2))
    tree = shapely.STRtree(lines)
    i, j = tree.query(lines, predicate="intersects")
    sel = i < j
    i, j = i[sel], j[sel]
    if len(i) == 0:
        return segs, seg_feat
    tol = precision_m * 0.5
    # pairs sharing an endpoint meet there already (consecutive segments, shared vertices)
    ei = segs[i].reshape(-1, 2, 2)
    ej = segs[j].reshape(-1, 2, 2)
    share = np.zeros(len(i), dtype=bool)
    for p in range(2):
        for q in range(2):
            share |= np.all(np.abs(ei[:, p] - ej[:, q]) <= tol, axis=1)
    same_level = level[seg_feat[i]] == level[seg_feat[j]]
    cand = ~share & same_level
    i, j = i[cand], j[cand]
    if len(i) == 0:
        return segs, seg_feat
    inter = shapely.intersection(lines[i], lines[j])
    splits: dict[int, list[np.ndarray]] = {}
    for k in range(len(i)):
        pts = shapely.get_coordinates(inter[k])
        if len(pts) == 0:
            continue
        for s in (int(i[k]), int(j[k])):
            splits.setdefault(s, []).append(pts)
    if not splits:
        return segs, seg_feat
    out_segs = []
    out_feat = []
    keep = np.ones(len(segs), dtype=bool)
    for s, plist in splits.items():
        p0, p1 = segs[s, :2], segs[s, 2:]
        d = p1 - p0
        L2 = float(d @ d)
        pts = np.vstack(plist)
        t = ((pts - p0) @ d) / L2
        t = np.unique(np.round(t[(t > 1e-12) & (t < 1 - 1e-12)], 12))
        if len(t) == 0:
            continue
        cut = np.vstack([p0, p0 + t[:, None] * d, p1])
        cut = np.round(cut / precision_m) * precision_m
        keep[s] = False
        out_segs.append(np.hstack([cut[:-1], cut[1:]]))
        out_feat.append(np.full(len(cut) - 1, seg_feat[s]))
    if not out_segs:
        return segs, seg_feat
    log.debug("split %d segments at %d crossings", len(out_segs), len(i))
    return np.vstack([segs[keep], *out_segs]), np.concatenate([seg_feat[keep], *out_feat])
