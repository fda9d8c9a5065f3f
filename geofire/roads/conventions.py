"""The road-graph conventions geofire relies on, and :func:`validate_graph`, which checks them.

Every road graph geofire builds (:func:`geofire.roads.vector.graph_from_vectors` /
:func:`~geofire.roads.vector.graph_from_lines`, :func:`geofire.roads.skeleton.mask_to_graph`,
:func:`geofire.roads.merge.merge_graphs`, :func:`geofire.roads.graph_io.read_graph`) and every graph
the routing reads (:meth:`geofire.routing.csr.CSRGraph.from_networkx`) follows osmnx conventions
plus geofire's own attributes. This is the reference list; each item names the attribute a
:class:`GraphProblem` reports.

Graph
-----
* The graph is a ``networkx.MultiDiGraph`` (one edge per direction a vehicle may drive).
* ``crs`` (``G.graph["crs"]``): required; anything ``pyproj.CRS.from_user_input`` accepts (string,
  EPSG integer, ``pyproj.CRS``); projected, with axes in metres (lengths, speeds and search radii
  are metric).

Nodes
-----
* ``x``, ``y``: required; finite real numbers (float; integers are accepted as they convert
  exactly), map coordinates in the graph CRS.
* ``street_count`` (where present): integer >= 0, the number of physical roads meeting there.

Edges (``where`` is ``(u, v, key)``)
------------------------------------
* ``geometry`` (where present; osmnx leaves it off straight edges and geofire then uses the
  straight ``u``->``v`` line): a non-empty shapely ``LineString`` in the graph CRS, in travel
  direction: its first coordinate is node ``u``, its last node ``v`` (within ``coord_tol_m``).
* ``length``: required; finite, > 0, metres; equal to the geometry length within
  ``length_rtol`` (relative) plus ``coord_tol_m``.
* ``oneway``, ``reversed``, ``bridge``, ``tunnel``, ``gap_bridged`` (where present): ``bool``.
* ``reversed`` = True marks the second copy of a two-way road: a ``v``->``u`` edge that is
  not reversed exists (routing counts each physical road once by skipping these copies).
* ``oneway`` = False: the road is driveable both ways, so an edge ``v``->``u`` exists.
* ``highway`` (where present): a non-empty ``str`` (one road class, not a list).
* ``name`` (where present): plain text: a non-empty ``str``, not JSON text (``["a", "b"]``), not
  NaN, not a missing value spelt out (``"nan"``, ``"None"``, ``"null"``); an unnamed road has no
  ``name``.
* ``source`` (where present): ``str``. ``layer`` (where present): integer (vertical level).
* ``osmid`` (where present): an integer or string id, or a non-empty list of them.
* ``speed_mps``, ``base_speed_mps``, ``walk_speed_mps``, ``walk_speed_reverse_mps`` (where
  present): finite, > 0, m/s (``walk_speed_reverse_mps``: walking against the edge's direction,
  written with a DEM, :func:`geofire.roads.condition.apply_walk_slope`).
* ``travel_time_s``, ``walk_time_s`` (where present): finite, > 0, seconds; equal to
  ``length / speed_mps`` and ``length / walk_speed_mps`` within ``length_rtol`` where that speed
  is present.
* ``speed_kph``, ``travel_time`` (where present; osmnx's names, ``osmnx.routing.add_edge_speeds``
  / ``add_edge_travel_times``): finite, > 0, km/h and seconds; ``speed_kph`` equal to
  ``speed_mps * 3.6`` and ``travel_time`` to ``length / speed_mps`` within ``length_rtol`` where
  ``speed_mps`` is present (else ``travel_time`` to ``length / (speed_kph / 3.6)``).
* ``ndvi``, ``ndvi_p80`` (where present): real numbers in [-1, 1], NaN where no NDVI pixel was
  found.
* ``condition`` (where present): ``"good"``, ``"poor"`` or ``"unknown"``; ``"unknown"`` exactly
  where ``ndvi`` is NaN (when the edge has ``ndvi``).
"""

from __future__ import annotations

import json
import math
import operator
from collections import Counter
from collections.abc import Hashable
from dataclasses import dataclass
from itertools import repeat
from typing import Any, Literal

import networkx as nx
import numpy as np

from geofire.errors import InputDataError

__all__ = ["GraphProblem", "validate_graph", "CONDITIONS"]

#: Values of the edge attribute ``condition`` (written by :mod:`geofire.roads.condition`).
CONDITIONS: frozenset[str] = frozenset({"good", "poor", "unknown"})

_BOOL_ATTRS = ("oneway", "reversed", "bridge", "tunnel", "gap_bridged")
_SPEED_ATTRS = ("speed_mps", "base_speed_mps", "walk_speed_mps", "walk_speed_reverse_mps")
_TIME_ATTRS = {"travel_time_s": "speed_mps", "walk_time_s": "walk_speed_mps"}
_OSMNX_ATTRS = ("speed_kph", "travel_time")
_NDVI_ATTRS = ("ndvi", "ndvi_p80")
_EDGE_ATTRS = frozenset({"geometry", "length", "highway", "name", "source", "layer", "osmid",
                         "condition", *_BOOL_ATTRS, *_SPEED_ATTRS, *_TIME_ATTRS, *_OSMNX_ATTRS,
                         *_NDVI_ATTRS})
_NODE_ATTRS = frozenset({"x", "y", "street_count"})
_REAL_TYPES = frozenset({float, int, np.float64, np.float32, np.int64, np.int32})
_MISSING_TEXT = frozenset({"nan", "none", "null", "na", "n/a"})
_STRICT_SHOWN = 10

Element = Literal["graph", "node", "edge"]


@dataclass(frozen=True)
class GraphProblem:
    """One place where a road graph breaks a convention.

    Parameters
    ----------
    element : {"graph", "node", "edge"}
        What kind of element is wrong.
    where : Hashable
        Its id: ``"graph"`` for the graph itself, the node id, or the edge's ``(u, v, key)``.
    attribute : str or None
        The attribute at fault (``None`` when the element as a whole is, e.g. the graph type).
    message : str
        What is wrong and what the convention asks for.
    """

    element: Element
    where: Hashable
    attribute: str | None
    message: str

    def __str__(self) -> str:
        at = f" {self.attribute!r}" if self.attribute else ""
        where = "graph" if self.element == "graph" else f"{self.element} {self.where!r}"
        return f"{where}{at}: {self.message}"


# ---- column helpers --------------------------------------------------------------------------


class _Columns:
    """Values of the checked attributes of nodes or edges: per attribute, the positions of the
    elements that have it and their values."""

    def __init__(self, dicts: list[dict[str, Any]], names: frozenset[str]) -> None:
        self.pos: dict[str, np.ndarray] = {}
        self.val: dict[str, list[Any]] = {}
        n = len(dicts)
        for k in names:
            try:  # one pass where every element has the attribute (the usual case)
                self.val[k] = list(map(operator.itemgetter(k), dicts))
                self.pos[k] = np.arange(n, dtype=np.int64)
            except KeyError:
                has = np.fromiter(map(operator.contains, dicts, repeat(k)), dtype=bool, count=n)
                self.pos[k] = np.flatnonzero(has)
                self.val[k] = [dicts[i][k] for i in self.pos[k].tolist()]

    def get(self, name: str) -> tuple[np.ndarray, list[Any]]:
        return self.pos[name], self.val[name]


def _is_real(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool | np.bool_)


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _reals(vals: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(values as float64, NaN where not a real number; mask of the real numbers)``."""
    if set(map(type, vals)) <= _REAL_TYPES:
        return np.asarray(vals, dtype=np.float64).reshape(len(vals)), np.ones(len(vals), dtype=bool)
    ok = np.fromiter((_is_real(v) for v in vals), dtype=bool, count=len(vals))
    arr = np.array([float(v) if o else math.nan for v, o in zip(vals, ok, strict=True)], dtype=np.float64)
    return arr, ok


def _idx(mask: np.ndarray) -> list[int]:
    """Positions where ``mask`` is True, as Python ints."""
    return np.flatnonzero(mask).tolist()


def _full(n: int, pos: np.ndarray, values: np.ndarray, fill: float = math.nan) -> np.ndarray:
    out = np.full(n, fill, dtype=np.float64)
    out[pos] = values
    return out


def _text_suspect(s: str) -> bool:
    """Cheap pre-filter of :func:`_text_problem` for strings."""
    return not s or s[0] in "[{ " or s[-1] == " " or len(s) <= 4


def _text_problem(v: Any) -> str | None:
    """Why ``v`` is not plain text (None when it is)."""
    if not isinstance(v, str):
        if isinstance(v, float) and math.isnan(v):
            return "is NaN; an unnamed road has no 'name' attribute"
        return f"is a {type(v).__name__} ({v!r}), not plain text"
    s = v.strip()
    if not s:
        return "is empty; an unnamed road has no 'name' attribute"
    if s.lower() in _MISSING_TEXT:
        return f"is {v!r}, a missing value written as text; an unnamed road has no 'name' attribute"
    if s[0] in "[{":
        try:
            parsed = json.loads(s)
        except ValueError:
            return None
        if isinstance(parsed, list | dict):
            return f"is JSON text ({v!r}), not plain text; keep one name"
    return None


# ---- checks ----------------------------------------------------------------------------------


def _check_crs(G: nx.Graph, out: list[GraphProblem]) -> None:
    crs = G.graph.get("crs")
    if crs is None:
        out.append(GraphProblem("graph", "graph", "crs", "missing; set G.graph['crs'] to the projected "
                                "CRS of the node coordinates (e.g. 'EPSG:32631')"))
        return
    from pyproj import CRS
    from pyproj.exceptions import CRSError as PyprojCRSError

    try:
        c = CRS.from_user_input(crs)
    except PyprojCRSError as exc:
        out.append(GraphProblem("graph", "graph", "crs", f"{crs!r} is not a CRS pyproj understands ({exc})"))
        return
    if not c.is_projected:
        kind = "geographic" if c.is_geographic else "not projected"
        out.append(GraphProblem("graph", "graph", "crs", f"{c.to_string()} is {kind}; road graphs are in a "
                                "projected CRS in metres (e.g. the UTM zone of the area)"))
        return
    units = {(a.unit_name or "").lower() for a in c.axis_info[:2]}
    if not units <= {"metre", "meter"}:
        out.append(GraphProblem("graph", "graph", "crs", f"{c.to_string()} has axes in {', '.join(sorted(units))}, "
                                "not metres; reproject the graph to a metric CRS"))


def _check_nodes(node_ids: list[Any], cols: _Columns, out: list[GraphProblem]) -> tuple[np.ndarray, np.ndarray]:
    """Node checks; returns the node coordinates (NaN where unusable)."""
    n = len(node_ids)
    xy = []
    for name in ("x", "y"):
        pos, vals = cols.get(name)
        arr, ok = _reals(vals)
        have = np.zeros(n, dtype=bool)
        have[pos] = True
        for i in _idx(~have):
            out.append(GraphProblem("node", node_ids[i], name, "missing; every node needs map coordinates 'x' and 'y'"))
        for j in _idx(~ok | ~np.isfinite(arr)):
            v = vals[j]
            why = "is not finite" if ok[j] else f"is a {type(v).__name__}, not a number"
            out.append(GraphProblem("node", node_ids[pos[j]], name, f"{v!r} {why}"))
        xy.append(_full(n, pos, np.where(ok, arr, math.nan)))
    pos, vals = cols.get("street_count")
    for j, v in enumerate(vals):
        if not _is_int(v) or v < 0:
            out.append(GraphProblem("node", node_ids[pos[j]], "street_count", f"{v!r} is not an integer >= 0"))
    return xy[0], xy[1]


def _check_geometry(where: list[Any], u: np.ndarray, v: np.ndarray, x: np.ndarray, y: np.ndarray,
                    cols: _Columns, tol: float, out: list[GraphProblem]) -> np.ndarray:
    """Geometry checks; returns each edge's geometry length (NaN without a usable geometry)."""
    import shapely

    m = len(where)
    glen = np.full(m, math.nan)
    pos, vals = cols.get("geometry")
    if not vals:
        return glen
    if set(map(type, vals)) == {shapely.LineString}:
        is_line = np.ones(len(vals), dtype=bool)
    else:
        is_line = np.fromiter((isinstance(g, shapely.LineString) for g in vals), dtype=bool, count=len(vals))
    for j in _idx(~is_line):
        g = vals[j]
        kind = g.geom_type if isinstance(g, shapely.Geometry) else type(g).__name__
        out.append(GraphProblem("edge", where[pos[j]], "geometry", f"is a {kind}, not a shapely LineString"))
    pos = pos[is_line]
    geoms = np.array([g for g, ok in zip(vals, is_line, strict=True) if ok], dtype=object)
    if not len(geoms):
        return glen
    empty = shapely.is_empty(geoms) | (shapely.get_num_coordinates(geoms) < 2)
    lengths = shapely.length(geoms)
    for j in _idx(empty):
        out.append(GraphProblem("edge", where[pos[j]], "geometry", "is empty or has fewer than 2 points"))
    bad_xy = ~empty & ~np.isfinite(lengths)
    for j in _idx(bad_xy):
        out.append(GraphProblem("edge", where[pos[j]], "geometry", "has non-finite coordinates"))
    good = ~empty & ~bad_xy
    pos, geoms, lengths = pos[good], geoms[good], lengths[good]
    glen[pos] = lengths
    coords = shapely.get_coordinates(geoms)
    ends = np.cumsum(shapely.get_num_coordinates(geoms))
    (fx, fy), (lx, ly) = coords[np.r_[0, ends[:-1]]].T, coords[ends - 1].T
    ux, uy, vx, vy = x[u[pos]], y[u[pos]], x[v[pos]], y[v[pos]]
    known = np.isfinite(ux) & np.isfinite(uy) & np.isfinite(vx) & np.isfinite(vy)
    d_start = np.hypot(fx - ux, fy - uy)
    d_end = np.hypot(lx - vx, ly - vy)
    off = known & ((d_start > tol) | (d_end > tol))
    flipped = off & (np.hypot(fx - vx, fy - vy) <= tol) & (np.hypot(lx - ux, ly - uy) <= tol)
    for j in _idx(off):
        e = where[pos[j]]
        if flipped[j]:
            msg = ("runs from node v to node u; an edge's geometry follows its travel direction "
                   "(reverse the LineString)")
        else:
            parts = []
            if d_start[j] > tol:
                parts.append(f"starts {d_start[j]:.3g} m from node u ({ux[j]:.3f}, {uy[j]:.3f})")
            if d_end[j] > tol:
                parts.append(f"ends {d_end[j]:.3g} m from node v ({vx[j]:.3f}, {vy[j]:.3f})")
            msg = " and ".join(parts) + f"; its ends must be the edge's nodes (within {tol:g} m)"
        out.append(GraphProblem("edge", e, "geometry", msg))
    return glen


def _positive(name: str, unit: str, where: list[Any], cols: _Columns, m: int,
              out: list[GraphProblem]) -> np.ndarray:
    """Check a "finite, > 0" edge attribute; returns it per edge (NaN where absent or bad)."""
    pos, vals = cols.get(name)
    arr, ok = _reals(vals)
    good = ok & np.isfinite(arr) & (arr > 0)
    for j in _idx(~good):
        val = vals[j]
        why = f"is a {type(val).__name__}, not a number" if not ok[j] else f"is not a finite number > 0 ({unit})"
        out.append(GraphProblem("edge", where[pos[j]], name, f"{val!r} {why}"))
    return _full(m, pos[good], arr[good])


def _check_length(where: list[Any], cols: _Columns, glen: np.ndarray, tol: float, rtol: float, m: int,
                  out: list[GraphProblem]) -> np.ndarray:
    """Check 'length' (required, > 0, matches the geometry length ``glen``); returns it per edge (m)."""
    pos, _ = cols.get("length")
    have = np.zeros(m, dtype=bool)
    have[pos] = True
    for i in _idx(~have):
        out.append(GraphProblem("edge", where[i], "length", "missing; every edge needs its length in metres"))
    length = _positive("length", "m", where, cols, m, out)
    mism = np.isfinite(length) & np.isfinite(glen) & (np.abs(length - glen) > tol + rtol * glen)
    for i in _idx(mism):
        out.append(GraphProblem("edge", where[i], "length", f"{length[i]:.6g} m differs from the geometry length "
                                f"{glen[i]:.6g} m; recompute it from the geometry"))
    return length


def _check_times(where: list[Any], cols: _Columns, length: np.ndarray, rtol: float, m: int,
                 out: list[GraphProblem]) -> None:
    """Check the speeds (m/s) and the travel times (s) derived from them and ``length`` (m)."""
    def derived(name: str, unit: str, expect: np.ndarray, formula: str, changed: str) -> np.ndarray:
        got = _positive(name, unit, where, cols, m, out)
        bad = np.isfinite(got) & np.isfinite(expect) & (np.abs(got - expect) > rtol * expect)
        for i in _idx(bad):
            out.append(GraphProblem("edge", where[i], name, f"{got[i]:.6g} {unit} is not {formula} = "
                                    f"{expect[i]:.6g} {unit}; recompute it after changing {changed}"))
        return got

    speeds = {s: _positive(s, "m/s", where, cols, m, out) for s in _SPEED_ATTRS}
    for t, s in _TIME_ATTRS.items():
        derived(t, "s", length / speeds[s], f"length / {s}", "a length or speed")
    mps = speeds["speed_mps"]
    kph = derived("speed_kph", "km/h", 3.6 * mps, "speed_mps * 3.6", "speed_mps")
    derived("travel_time", "s", length / np.where(np.isfinite(mps), mps, kph / 3.6), "length / speed_mps",
            "a length or speed")


def _check_flags(where: list[Any], cols: _Columns, m: int, out: list[GraphProblem]) -> dict[str, np.ndarray]:
    """Check the boolean attributes; returns per attribute an int8 state per edge (-1 absent or not a
    bool, 0 False, 1 True)."""
    flags: dict[str, np.ndarray] = {}
    for name in _BOOL_ATTRS:
        pos, vals = cols.get(name)
        if set(map(type, vals)) <= {bool, np.bool_}:
            isb = np.ones(len(vals), dtype=bool)
        else:
            isb = np.fromiter((isinstance(val, bool | np.bool_) for val in vals), dtype=bool, count=len(vals))
        for j in _idx(~isb):
            out.append(GraphProblem("edge", where[pos[j]], name, f"{vals[j]!r} is not a bool"))
        state = np.full(m, -1, dtype=np.int8)  # -1 absent or not a bool, 0 False, 1 True
        state[pos[isb]] = np.array([bool(val) for val, ok in zip(vals, isb, strict=True) if ok], dtype=np.int8)
        flags[name] = state
    return flags


def _check_twins(where: list[Any], u: np.ndarray, v: np.ndarray, flags: dict[str, np.ndarray],
                 out: list[GraphProblem]) -> None:
    """Check that 'reversed' and two-way ('oneway' False) edges have their v->u twin."""
    pairs = set(zip(u.tolist(), v.tolist(), strict=True))
    # (an edge with a non-bool 'reversed' counts as a forward copy: it has its own problem)
    forward = {(a, b) for a, b, r in zip(u.tolist(), v.tolist(), flags["reversed"].tolist(), strict=True) if r != 1}
    for i in _idx(flags["reversed"] == 1):
        if (int(v[i]), int(u[i])) not in forward:
            out.append(GraphProblem("edge", where[i], "reversed", "is True but there is no v->u edge that is not "
                                    "reversed; only the second copy of a two-way road is marked reversed"))
    for i in _idx(flags["oneway"] == 0):
        if (int(v[i]), int(u[i])) not in pairs:
            out.append(GraphProblem("edge", where[i], "oneway", "is False but there is no v->u edge; a two-way "
                                    "road has one edge per direction"))


def _check_texts(where: list[Any], cols: _Columns, out: list[GraphProblem]) -> None:
    """Check the text attributes 'highway', 'name' and 'source'."""
    pos, vals = cols.get("highway")
    for j, val in enumerate(vals):
        if not isinstance(val, str) or not val.strip():
            out.append(GraphProblem("edge", where[pos[j]], "highway",
                                    f"{val!r} is not a road class name (a non-empty str)"))
    pos, vals = cols.get("name")
    suspect = [j for j, val in enumerate(vals) if type(val) is not str or _text_suspect(val)]
    for j in suspect:
        val = vals[j]
        why = _text_problem(val)
        if why is not None:
            out.append(GraphProblem("edge", where[pos[j]], "name", why))
    pos, vals = cols.get("source")
    for j, val in enumerate(vals):
        if not isinstance(val, str):
            out.append(GraphProblem("edge", where[pos[j]], "source", f"{val!r} is not a str"))


def _check_ids(where: list[Any], cols: _Columns, out: list[GraphProblem]) -> None:
    """Check the integer 'layer' and the 'osmid' (an id, or a non-empty list of ids)."""
    pos, vals = cols.get("layer")
    for j, val in enumerate(vals):
        if not _is_int(val):
            out.append(GraphProblem("edge", where[pos[j]], "layer", f"{val!r} is not an integer"))
    pos, vals = cols.get("osmid")
    for j, val in enumerate(vals):
        ids = val if isinstance(val, list) and val else [val]
        if not all(_is_int(o) or isinstance(o, str) for o in ids):
            out.append(GraphProblem("edge", where[pos[j]], "osmid", f"{val!r} is not an id (int or str) or a "
                                    "non-empty list of ids"))


def _check_ndvi(where: list[Any], cols: _Columns, m: int, out: list[GraphProblem]) -> tuple[np.ndarray, np.ndarray]:
    """Check the NDVI attributes; returns 'ndvi' per edge (NaN where absent or bad) and where it is valid."""
    ndvi = np.full(m, math.nan)
    has_ndvi = np.zeros(m, dtype=bool)
    for name in _NDVI_ATTRS:
        pos, vals = cols.get(name)
        arr, ok = _reals(vals)
        bad = ~ok | (np.isfinite(arr) & ((arr < -1) | (arr > 1))) | np.isinf(arr)
        for j in _idx(bad):
            out.append(GraphProblem("edge", where[pos[j]], name, f"{vals[j]!r} is not an NDVI value (a number in "
                                    "[-1, 1], or NaN where unknown)"))
        if name == "ndvi":
            ndvi[pos[~bad]] = arr[~bad]
            has_ndvi[pos[~bad]] = True
    return ndvi, has_ndvi


def _check_condition(where: list[Any], cols: _Columns, ndvi: np.ndarray, has_ndvi: np.ndarray,
                     out: list[GraphProblem]) -> None:
    """Check 'condition': one of CONDITIONS, 'unknown' exactly where a valid 'ndvi' is NaN."""
    pos, vals = cols.get("condition")
    for j, val in enumerate(vals):
        i = int(pos[j])
        if not isinstance(val, str) or val not in CONDITIONS:
            out.append(GraphProblem("edge", where[i], "condition",
                                    f"{val!r} is not one of {', '.join(sorted(CONDITIONS))}"))
        elif has_ndvi[i] and (val == "unknown") != bool(np.isnan(ndvi[i])):
            out.append(GraphProblem("edge", where[i], "condition", f"{val!r} with ndvi {ndvi[i]!r}: the condition is "
                                    "'unknown' exactly where ndvi is NaN"))


def _check_edges(where: list[Any], u: np.ndarray, v: np.ndarray, x: np.ndarray, y: np.ndarray,
                 cols: _Columns, tol: float, rtol: float, out: list[GraphProblem]) -> None:
    m = len(where)
    glen = _check_geometry(where, u, v, x, y, cols, tol, out)
    length = _check_length(where, cols, glen, tol, rtol, m, out)
    _check_times(where, cols, length, rtol, m, out)
    flags = _check_flags(where, cols, m, out)
    _check_twins(where, u, v, flags, out)
    _check_texts(where, cols, out)
    _check_ids(where, cols, out)
    ndvi, has_ndvi = _check_ndvi(where, cols, m, out)
    _check_condition(where, cols, ndvi, has_ndvi, out)


def _raise(problems: list[GraphProblem]) -> None:
    counts = Counter((p.element, p.attribute) for p in problems)
    summary = "; ".join(f"{n} x {el} {attr!r}" if attr else f"{n} x {el}" for (el, attr), n in counts.most_common())
    shown = "\n".join(f"  {p}" for p in problems[:_STRICT_SHOWN])
    more = f"\n  ... and {len(problems) - _STRICT_SHOWN} more" if len(problems) > _STRICT_SHOWN else ""
    raise InputDataError(f"the road graph breaks {len(problems)} of geofire's road-graph conventions "
                         f"(geofire.roads.conventions): {summary}\n{shown}{more}")


# ---- public API ------------------------------------------------------------------------------


def validate_graph(G: nx.MultiDiGraph, *, strict: bool = False, coord_tol_m: float = 0.01,
                   length_rtol: float = 0.01) -> list[GraphProblem]:
    """Check a road graph against the conventions listed in :mod:`geofire.roads.conventions`.

    The checked attributes are gathered one column at a time and checked with array operations
    (shapely / numpy): a 100 000-edge graph with every attribute takes about 1.7 s of one CPU
    core, 0.3 s of it networkx's own iteration over the edges.

    Parameters
    ----------
    G : networkx.MultiDiGraph
        The road graph.
    strict : bool
        Raise instead of returning the problems.
    coord_tol_m : float
        How far (m) a geometry's end may lie from its node, and the absolute slack of the
        length check (default 0.01 m, the snapping grid of ``graph_from_vectors``).
    length_rtol : float
        Relative slack of ``length`` against the geometry length and of the travel times
        against ``length / speed`` (default 1 %: reprojecting a graph between UTM zones
        changes lengths by up to about 0.1 %; wrong units or stale values are far off).

    Returns
    -------
    list of GraphProblem
        Every problem found, graph first, then nodes and edges in graph order per check;
        empty for a graph that follows the conventions.

    Raises
    ------
    geofire.errors.InputDataError
        With ``strict=True``, when there is any problem: the message counts them per
        attribute and lists the first ones.
    """
    out: list[GraphProblem] = []
    if not isinstance(G, nx.Graph):
        out.append(GraphProblem("graph", "graph", None, f"is a {type(G).__name__}, not a networkx MultiDiGraph"))
    else:
        if not isinstance(G, nx.MultiDiGraph):
            out.append(GraphProblem("graph", "graph", None, f"is a networkx {type(G).__name__}, not a MultiDiGraph "
                                    "(directed, parallel edges allowed, as osmnx builds)"))
        _check_crs(G, out)
        node_ids = list(G.nodes)
        index = {n: i for i, n in enumerate(node_ids)}
        x, y = _check_nodes(node_ids, _Columns([d for _, d in G.nodes(data=True)], _NODE_ATTRS), out)
        if G.is_multigraph():  # (comprehensions: list() would count the edge view first)
            edges = [e for e in G.edges(keys=True, data=True)]  # noqa: C416
        else:
            edges = [(a, b, None, d) for a, b, d in G.edges(data=True)]
        where = [(a, b, k) for a, b, k, _ in edges]
        u = np.fromiter((index[e[0]] for e in edges), dtype=np.int64, count=len(edges))
        v = np.fromiter((index[e[1]] for e in edges), dtype=np.int64, count=len(edges))
        cols = _Columns([e[3] for e in edges], _EDGE_ATTRS)
        _check_edges(where, u, v, x, y, cols, coord_tol_m, length_rtol, out)
    if strict and out:
        _raise(out)
    return out
