"""RFC 7946 GeoJSON: a writer that follows the rules, and a validator that checks them.

RFC 7946 (Butler et al., 2016, https://www.rfc-editor.org/rfc/rfc7946) asks of a GeoJSON file:

* coordinates in WGS 84 longitude, latitude (OGC CRS84, sec. 4), no ``crs`` member (sec. 4 and
  Appendix B.1 dropped it);
* polygon rings closed, at least four positions, exterior rings counter-clockwise and holes
  clockwise (the right-hand rule, sec. 3.1.6);
* positions of two or three numbers (sec. 3.1.1); the precision "SHOULD" be limited — six
  decimal places are about 10 cm (sec. 11.2); geofire writes at most 7 (about 1 cm);
* an optional ``bbox`` of 2*n numbers, west-south-(low)-east-north-(high) (sec. 5), which the
  writer always includes.

Times are not in the RFC; geofire writes them as ISO 8601 UTC strings ending in ``Z``.

The writer is shared: the routing step writes ``routes.geojson`` with :func:`write_geojson`
(feature ids ``<start>/<mode>/<rank>``), the export step writes ``fire.geojson`` (feature ids
``<layer>.<n>``).
"""

from __future__ import annotations

import datetime as _dt
import decimal
import functools
import json
import logging
import math
import os
import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from geofire.errors import CRSError, InputDataError
from geofire.grid import atomic_output

__all__ = [
    "write_geojson",
    "to_rfc7946",
    "validate_geojson",
    "assert_rfc7946",
    "iso_utc",
    "MAX_DECIMALS",
]

log = logging.getLogger(__name__)

#: The most decimals geofire writes (1e-7 degree is about 1.1 cm on the ground).
MAX_DECIMALS = 7

_GEOMETRY_TYPES = {
    "Point", "MultiPoint", "LineString", "MultiLineString", "Polygon", "MultiPolygon",
    "GeometryCollection",
}
_RESERVED_MEMBERS = {"type", "features", "bbox", "crs", "geometry", "properties", "coordinates", "geometries"}
_ISO_RE = re.compile(
    r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?(?P<tz>Z|[+-]\d{2}(:?\d{2})?)?$"
)


# ---- values --------------------------------------------------------------------------------


def iso_utc(value: Any) -> str:
    """ISO 8601 UTC text (``2022-08-24T06:00:00Z``, milliseconds only when non-zero) of a
    datetime, pandas Timestamp or numpy datetime64. Naive values are taken as UTC."""
    import pandas as pd

    ts = pd.Timestamp(value)
    ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
    if ts.microsecond or ts.nanosecond:
        return ts.strftime("%Y-%m-%dT%H:%M:%S.") + f"{ts.microsecond // 1000:03d}Z"
    return ts.strftime("%Y-%m-%dT%H:%M:%SZ")


def _json_value(v: Any) -> Any:
    """A property value as plain JSON (NaN -> null, datetimes -> ISO UTC)."""
    import pandas as pd

    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, str):
        return v
    if isinstance(v, (_dt.datetime, pd.Timestamp, np.datetime64)):
        if pd.isna(v):
            return None
        return iso_utc(v)
    if isinstance(v, _dt.date):
        return v.isoformat()
    if isinstance(v, (pd.Timedelta, _dt.timedelta, np.timedelta64)):
        return None if pd.isna(v) else pd.Timedelta(v).total_seconds()
    if isinstance(v, Mapping):
        return {str(k): _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_json_value(x) for x in v]
    if isinstance(v, bytes):
        return v.hex()
    try:
        if pd.isna(v):
            return None
    except (TypeError, ValueError):
        pass
    return str(v)


# ---- writer --------------------------------------------------------------------------------


def _prepare_geometries(gdf: Any, precision: int) -> Any:
    import shapely

    if gdf.crs is None:
        raise CRSError("the GeoDataFrame has no CRS; set it (gdf.set_crs('EPSG:32648')) before writing GeoJSON")
    geo = gdf.to_crs("OGC:CRS84")  # lon/lat order, WGS 84 (RFC 7946 sec. 4)
    geoms = np.asarray(geo.geometry.values, dtype=object)
    present = np.array([g is not None and not g.is_empty for g in geoms], dtype=bool)
    out = np.array([None] * len(geoms), dtype=object)
    if present.any():
        g = geoms[present]
        g = shapely.transform(g, lambda c: np.round(c, precision), include_z=None)
        # Orient after rounding: rounding can only flip a ring's orientation if it collapses it.
        g = shapely.orient_polygons(g, exterior_cw=False)
        out[present] = g
    return geo, out


def _bbox_of(geoms: Iterable[Any]) -> list[float] | None:
    import shapely

    coords = [shapely.get_coordinates(g, include_z=True) for g in geoms if g is not None]
    if not coords:
        return None
    xyz = np.concatenate(coords)
    if xyz.shape[0] == 0:
        return None
    has_z = np.isfinite(xyz[:, 2]).any()
    lo = [float(np.nanmin(xyz[:, i])) for i in range(3 if has_z else 2)]
    hi = [float(np.nanmax(xyz[:, i])) for i in range(3 if has_z else 2)]
    return lo + hi


_NUMBER_RE = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
#: The same numbers as one group: ``split`` gives text, number, text, ..., text.
_NUMBER_SPLIT = re.compile(f"({_NUMBER_RE.pattern})")


@functools.cache
def _plain_number(precision: int) -> Callable[[str], Any]:
    """A test (``fullmatch``) for number texts that ``repr(round(float(s), precision))`` gives
    back unchanged: a non-zero integer part of at most 8 digits (at most 15 significant digits in
    all, so the text is the shortest that gives its double, and no exponent form), at most
    ``precision`` decimals, the last one not 0 unless it is the only one."""
    last = "0" if precision == 0 else rf"(?:0|\d{{0,{precision - 1}}}[1-9])"
    return re.compile(rf"-?[1-9]\d{{0,7}}\.{last}").fullmatch


def _geometry_texts(geoms: np.ndarray, precision: int) -> list[str | None]:
    """GeoJSON text of each geometry (vectorised GEOS writer), numbers re-rounded: GEOS prints
    doubles in full (106.44917450000001)."""
    import shapely

    out: list[str | None] = [None] * len(geoms)
    present = np.array([g is not None for g in geoms], dtype=bool)
    if present.any():
        texts = shapely.to_geojson(geoms[present])

        plain = _plain_number(precision)

        def rnd(s: str) -> str:
            if plain(s):  # already what round + repr would give (most coordinates)
                return s
            v = round(float(s), precision)
            return repr(v) if math.isfinite(v) else s

        for i, t in zip(np.flatnonzero(present), texts, strict=True):
            pieces = _NUMBER_SPLIT.split(str(t))  # text, number, text, ..., text
            pieces[1::2] = [rnd(s) for s in pieces[1::2]]
            out[int(i)] = "".join(pieces)
    return out


def _bboxes(geoms: np.ndarray) -> list[list[float] | None]:
    import shapely

    out: list[list[float] | None] = [None] * len(geoms)
    present = np.array([g is not None for g in geoms], dtype=bool)
    if not present.any():
        return out
    g = geoms[present]
    b = shapely.bounds(g)
    hz = shapely.has_z(g)
    for k, (i, row, z) in enumerate(zip(np.flatnonzero(present), b, hz, strict=True)):
        out[int(i)] = _bbox_of([g[k]]) if z else [float(v) for v in row]
    return out


def _collection_text(data: Any, *, precision: int, layer_property: str, id_field: str | None,
                     foreign_members: Mapping[str, Any] | None, index_ids: bool = False) -> tuple[str, int]:
    if not 0 <= int(precision) <= MAX_DECIMALS:
        raise ValueError(f"precision must be 0..{MAX_DECIMALS} decimals, got {precision}")
    layers: list[tuple[str | None, Any]]
    if isinstance(data, Mapping):
        layers = [(str(k), v) for k, v in data.items() if v is not None]
    else:
        layers = [(None, data)]
    head: dict[str, Any] = {"type": "FeatureCollection"}
    for k, v in (foreign_members or {}).items():
        if k in _RESERVED_MEMBERS:
            raise ValueError(f"{k!r} cannot be a foreign member of a FeatureCollection (RFC 7946 sec. 6.1)")
        head[k] = _json_value(v)
    feats: list[str] = []
    all_geoms: list[Any] = []
    dumps = json.JSONEncoder(ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode
    for name, gdf in layers:
        if len(gdf) == 0:
            continue
        geo, geoms = _prepare_geometries(gdf, int(precision))
        texts = _geometry_texts(geoms, int(precision))
        boxes = _bboxes(geoms)
        cols = [c for c in geo.columns if c != geo.geometry.name]
        records = geo[cols].to_dict(orient="records") if cols else [{} for _ in range(len(geo))]
        for n, (rec, gt, bb) in enumerate(zip(records, texts, boxes, strict=True), start=1):
            props = {str(k): _json_value(v) for k, v in rec.items()}
            if name is not None:
                props = {layer_property: name, **props}
            parts = ['{"type":"Feature"']
            if id_field is not None and props.get(id_field) is not None:
                parts.append(f'"id":{dumps(props[id_field])}')
            elif index_ids:
                parts.append(f'"id":{dumps(f"{name}.{n}" if name is not None else str(n))}')
            if bb is not None:
                parts.append(f'"bbox":{dumps(bb)}')
            parts.append(f'"geometry":{gt if gt is not None else "null"}')
            parts.append(f'"properties":{dumps(props)}}}')
            feats.append(",".join(parts))
        all_geoms += [g for g in geoms if g is not None]
    bbox = _bbox_of(all_geoms)
    if bbox is not None:
        head["bbox"] = bbox
    text = dumps(head)[:-1] + ',"features":[' + ",".join(feats) + "]}"
    return text, len(feats)


def to_rfc7946(
    data: Any,
    *,
    precision: int = MAX_DECIMALS,
    layer_property: str = "layer",
    id_field: str | None = None,
    foreign_members: Mapping[str, Any] | None = None,
    index_ids: bool = False,
) -> dict[str, Any]:
    """Build an RFC 7946 FeatureCollection (a dict) from a GeoDataFrame, or from a mapping
    ``{layer_name: GeoDataFrame}`` whose features get a ``layer_property`` naming their layer.

    Coordinates are reprojected to CRS84 and rounded to ``precision`` decimals (at most 7),
    polygon exteriors made counter-clockwise and holes clockwise; properties become plain JSON
    (datetimes as ISO UTC strings, NaN as null); the collection and each feature get a ``bbox``.
    ``foreign_members`` are extra top-level members (e.g. ``{"synthetic": True}``). A feature's
    ``id`` is its ``id_field`` property; without one, and with ``index_ids``, it is
    ``<layer>.<n>`` (``<n>`` for a single frame), n counting from 1 in the frame's row order, so
    the same data gives the same ids in every run.
    """
    text, _ = _collection_text(data, precision=precision, layer_property=layer_property, id_field=id_field,
                               foreign_members=foreign_members, index_ids=index_ids)
    return json.loads(text)


def write_geojson(
    data: Any,
    path: str | os.PathLike[str],
    *,
    precision: int = MAX_DECIMALS,
    layer_property: str = "layer",
    id_field: str | None = None,
    foreign_members: Mapping[str, Any] | None = None,
    validate: bool = True,
    index_ids: bool = False,
) -> Path:
    """Write ``data`` (a GeoDataFrame with a CRS, or ``{layer: GeoDataFrame}``) as RFC 7946
    GeoJSON, atomically. See :func:`to_rfc7946` for what is done to the data.

    With ``validate`` the result is checked with :func:`validate_geojson` before it replaces
    ``path`` (a failure is a bug in geofire, raised as ``AssertionError``).
    """
    text, n = _collection_text(data, precision=precision, layer_property=layer_property, id_field=id_field,
                               foreign_members=foreign_members, index_ids=index_ids)
    if validate:
        problems = validate_geojson(text, max_decimals=precision)
        if problems:
            raise AssertionError("geofire wrote invalid RFC 7946 GeoJSON: " + "; ".join(problems[:5]))
    dst = Path(path)
    with atomic_output(dst) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    log.info("wrote %s (%d features)", dst, n)
    return dst


# ---- validator -----------------------------------------------------------------------------


def _ring_area2(ring: np.ndarray) -> float:
    """Twice the signed area (shoelace; > 0 counter-clockwise in lon/lat axes)."""
    x, y = ring[:, 0], ring[:, 1]
    return float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _as_xyz(a: np.ndarray) -> np.ndarray:
    if a.shape[1] == 3:
        return a
    return np.column_stack([a[:, :2], np.full(len(a), np.nan)])


class _Checker:
    def __init__(self, max_decimals: int, require_bbox: bool) -> None:
        self.max_decimals = max_decimals
        self.require_bbox = require_bbox
        self.problems: list[str] = []
        self._limit = 200

    def add(self, where: str, msg: str) -> None:
        if len(self.problems) < self._limit:
            self.problems.append(f"{where}: {msg}")

    # positions ------------------------------------------------------------------------
    def _check_array(self, a: np.ndarray, where: str) -> bool:
        """Vectorised checks of an (n, 2|3) array of positions; False if a problem was found."""
        ok = True
        if not np.isfinite(a).all():
            self.add(where, "non-finite coordinate")
            return False
        bad = (np.abs(a[:, 0]) > 180.0) | (np.abs(a[:, 1]) > 90.0)
        if bad.any():
            i = int(np.argmax(bad))
            self.add(f"{where}[{i}]" if len(a) > 1 else where,
                     f"({a[i, 0]}, {a[i, 1]}) is not longitude, latitude in degrees "
                     "(CRS84; is it still in a projected CRS?)")
            ok = False
        # more than max_decimals decimals: the value differs from itself rounded (tolerance far
        # below 10^-max_decimals, far above the rounding error of doubles of this size)
        off = np.abs(a - np.round(a, self.max_decimals)) > 1e-11 * np.maximum(1.0, np.abs(a))
        if off.any():
            i, j = np.argwhere(off)[0]
            self.add(f"{where}[{i}]" if len(a) > 1 else where,
                     f"{a[i, j]!r} has more than {self.max_decimals} decimals")
            ok = False
        return ok

    def _slow_position(self, p: Any, where: str) -> np.ndarray | None:
        if not isinstance(p, list) or not 2 <= len(p) <= 3:
            self.add(where, f"a position must be 2 or 3 numbers, got {p!r}"[:160])
            return None
        if not all(isinstance(c, (int, float, decimal.Decimal)) and not isinstance(c, bool) for c in p):
            self.add(where, f"a position holds non-numbers: {p!r}"[:160])
            return None
        return np.array([[float(c) for c in p]])

    def position(self, p: Any, where: str, out: list[np.ndarray]) -> None:
        a = self._slow_position(p, where)
        if a is not None:
            self._check_array(a, where)
            out.append(_as_xyz(a))

    def positions(self, arr: Any, where: str, out: list[np.ndarray], min_len: int = 0) -> np.ndarray | None:
        if not isinstance(arr, list):
            self.add(where, "expected an array of positions")
            return None
        if len(arr) < min_len:
            self.add(where, f"needs at least {min_len} positions, has {len(arr)}")
        if not arr:
            return None
        try:
            a = np.asarray(arr, dtype="float64")
            fast = a.ndim == 2 and a.shape[1] in (2, 3)
        except (TypeError, ValueError):
            fast = False
        if not fast:  # ragged or non-numeric: say which position
            rows = []
            for i, p in enumerate(arr):
                r = self._slow_position(p, f"{where}[{i}]")
                if r is not None:
                    rows.append(_as_xyz(r))
            if not rows:
                return None
            a = np.concatenate(rows)
        self._check_array(a, where)
        a = _as_xyz(a)
        out.append(a)
        return a

    def ring(self, ring: Any, where: str, out: list[np.ndarray], exterior: bool) -> None:
        n = len(ring) if isinstance(ring, list) else 0
        a = self.positions(ring, where, out, min_len=4)
        if a is None or n < 4 or len(a) != n:
            return
        if not np.array_equal(a[0, :2], a[-1, :2]):
            self.add(where, "linear ring is not closed (first and last positions differ)")
            return
        area = _ring_area2(a)
        if area == 0.0:
            return
        if exterior and area < 0:
            self.add(where, "exterior ring is clockwise; RFC 7946 sec. 3.1.6 wants counter-clockwise")
        if not exterior and area > 0:
            self.add(where, "hole is counter-clockwise; RFC 7946 sec. 3.1.6 wants clockwise")

    def polygon(self, rings: Any, where: str, out: list[np.ndarray]) -> None:
        if not isinstance(rings, list):
            self.add(where, "polygon coordinates must be an array of rings")
            return
        for i, r in enumerate(rings):
            self.ring(r, f"{where}[{i}]", out, exterior=(i == 0))

    # objects --------------------------------------------------------------------------
    def no_crs(self, obj: dict[str, Any], where: str) -> None:
        if "crs" in obj:
            self.add(where, "has a 'crs' member; RFC 7946 removed it (coordinates are always CRS84)")

    def bbox(self, obj: dict[str, Any], where: str, coords: list[np.ndarray], required: bool) -> None:
        if "bbox" not in obj:
            if required:
                self.add(where, "has no 'bbox'")
            return
        b = obj["bbox"]
        if not isinstance(b, list) or len(b) not in (4, 6) or not all(
                isinstance(x, (int, float, decimal.Decimal)) for x in b):
            self.add(where, f"bbox must be 4 or 6 numbers, got {b!r}"[:160])
            return
        n = len(b) // 2
        lo, hi = [float(x) for x in b[:n]], [float(x) for x in b[n:]]
        for k in range(1, n):  # axis 0 may wrap the antimeridian (west > east), sec. 5.2
            if lo[k] > hi[k]:
                self.add(where, f"bbox has min > max on axis {k}")
        if not coords:
            return
        arr = np.concatenate(coords)
        eps = 10.0 ** -(self.max_decimals + 1)
        wraps = lo[0] > hi[0]
        for k in range(n):
            if k == 0 and wraps:
                continue
            col = arr[:, k]
            if k == 2:
                col = col[np.isfinite(col)]
                if not col.size:
                    continue
            if col.min() < lo[k] - eps or col.max() > hi[k] + eps:
                self.add(where, f"bbox {b} does not contain all coordinates (axis {k}: {col.min()}..{col.max()})")
                break

    def geometry(self, g: Any, where: str, out: list[np.ndarray]) -> None:
        if g is None:
            return
        if not isinstance(g, dict) or g.get("type") not in _GEOMETRY_TYPES:
            self.add(where, f"not a GeoJSON geometry (type {g.get('type') if isinstance(g, dict) else g!r})")
            return
        self.no_crs(g, where)
        t = g["type"]
        mine: list[np.ndarray] = []
        if t == "GeometryCollection":
            gs = g.get("geometries")
            if not isinstance(gs, list):
                self.add(where, "GeometryCollection needs 'geometries'")
            else:
                for i, sub in enumerate(gs):
                    self.geometry(sub, f"{where}.geometries[{i}]", mine)
        else:
            c = g.get("coordinates")
            w = f"{where}.coordinates"
            if c is None:
                self.add(where, "has no 'coordinates'")
            elif t == "Point":
                self.position(c, w, mine)
            elif t == "MultiPoint":
                self.positions(c, w, mine)
            elif t == "LineString":
                self.positions(c, w, mine, min_len=2)
            elif t == "MultiLineString":
                for i, ls in enumerate(c if isinstance(c, list) else []):
                    self.positions(ls, f"{w}[{i}]", mine, min_len=2)
            elif t == "Polygon":
                self.polygon(c, w, mine)
            elif t == "MultiPolygon":
                for i, poly in enumerate(c if isinstance(c, list) else []):
                    self.polygon(poly, f"{w}[{i}]", mine)
        self.bbox(g, where, mine, required=False)
        out.extend(mine)

    def properties(self, props: Any, where: str) -> None:
        if props is None:
            return
        if not isinstance(props, dict):
            self.add(where, "'properties' must be an object or null")
            return
        for k, v in props.items():
            if isinstance(v, str):
                m = _ISO_RE.match(v)
                if m and m.group("tz") not in ("Z", "+00:00", "+0000", "+00"):
                    self.add(f"{where}.{k}", f"time {v!r} is not UTC (write ISO 8601 with 'Z')")

    def feature(self, f: Any, where: str, out: list[np.ndarray]) -> None:
        if not isinstance(f, dict) or f.get("type") != "Feature":
            self.add(where, "not a Feature")
            return
        self.no_crs(f, where)
        if "geometry" not in f:
            self.add(where, "Feature has no 'geometry' member (use null for none)")
        if "properties" not in f:
            self.add(where, "Feature has no 'properties' member (use null for none)")
        if "id" in f and not isinstance(f["id"], (str, int, float, decimal.Decimal)):
            self.add(where, "Feature 'id' must be a string or number")
        mine: list[np.ndarray] = []
        self.geometry(f.get("geometry"), f"{where}.geometry", mine)
        self.bbox(f, where, mine, required=False)
        self.properties(f.get("properties"), f"{where}.properties")
        out.extend(mine)

    def root(self, obj: Any) -> None:
        if not isinstance(obj, dict):
            self.add("$", "GeoJSON text must be a JSON object")
            return
        t = obj.get("type")
        coords: list[np.ndarray] = []
        self.no_crs(obj, "$")
        if t == "FeatureCollection":
            feats = obj.get("features")
            if not isinstance(feats, list):
                self.add("$", "FeatureCollection needs a 'features' array")
                feats = []
            for i, f in enumerate(feats):
                self.feature(f, f"$.features[{i}]", coords)
            self.bbox(obj, "$", coords, required=self.require_bbox and bool(coords))
        elif t == "Feature":
            self.feature(obj, "$", coords)
            if self.require_bbox and coords and "bbox" not in obj:
                self.add("$", "has no 'bbox'")
        elif t in _GEOMETRY_TYPES:
            self.geometry(obj, "$", coords)
            if self.require_bbox and coords and "bbox" not in obj:
                self.add("$", "has no 'bbox'")
        else:
            self.add("$", f"unknown GeoJSON type {t!r}")


def validate_geojson(
    source: Any, *, max_decimals: int = MAX_DECIMALS, require_bbox: bool = True
) -> list[str]:
    """Check GeoJSON against RFC 7946 (and geofire's rules: bbox present, at most
    ``max_decimals`` decimals, times in UTC). ``source`` is a path, JSON text, or a parsed dict
    (decimals are then judged by Python's shortest float repr). Returns the problems found,
    each ``"<where>: <what>"``; an empty list means valid."""
    if isinstance(source, (dict, list)):
        obj = source
    else:
        text = source
        if isinstance(source, os.PathLike) or (isinstance(source, str) and not source.lstrip().startswith(("{", "["))):
            p = Path(source)
            try:
                text = p.read_text(encoding="utf-8")
            except OSError as exc:
                raise InputDataError(f"{p}: cannot read GeoJSON ({exc})") from exc
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            return [f"$: not JSON ({exc})"]
    chk = _Checker(max_decimals, require_bbox)
    chk.root(obj)
    return chk.problems


def assert_rfc7946(source: Any, **kwargs: Any) -> None:
    """Raise :class:`InputDataError` listing the problems when ``source`` is not valid."""
    problems = validate_geojson(source, **kwargs)
    if problems:
        where = source if isinstance(source, (str, os.PathLike)) and len(str(source)) < 300 else "GeoJSON"
        more = f" (+{len(problems) - 10} more)" if len(problems) > 10 else ""
        raise InputDataError(f"{where} is not valid RFC 7946 GeoJSON: " + "; ".join(problems[:10]) + more)
