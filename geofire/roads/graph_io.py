"""Road graph <-> GeoPackage (layers ``road_nodes`` and ``road_edges``).

The graph follows osmnx conventions (``nx.MultiDiGraph``, ``G.graph["crs"]``, node ``x``/``y``,
edge ``geometry``/``length``); this module stores it losslessly:

* ``road_nodes``: one row per node, in graph order: ``osmid`` (the node id), ``x``, ``y``,
  every other node attribute, Point geometry.
* ``road_edges``: one row per edge, in graph order: ``u``, ``v``, ``key``, ``length``, every other
  edge attribute, LineString geometry (a straight ``u``->``v`` line when the edge has none).

Every plain value (``str``, ``int``, ``float``, ``bool``) is a plain column value, so QGIS and
SQL see ``Kalevankatu``, not ``"Kalevankatu"``; a missing value (``None``, NaN, attribute absent)
is NULL. Only lists, dicts and other non-scalar values are JSON text. A column holds one SQL
type: the kind most of its values have; where a value of another kind must share it (an
``osmid`` that is an int on most edges and a list on a few), the column is TEXT and the value
is its text (``"123"``, ``"[10, 11]"``). What a column cannot say itself is recorded beside it:

* layer metadata ``GEOFIRE_FORMAT`` (the format version, ``2``) and ``GEOFIRE_SCHEMA`` (JSON:
  the kind of every column's values);
* a ``_kinds`` column: per row, JSON ``{column: kind}`` for the values whose kind differs from
  their column's (``"none"`` for ``None``, ``"float"`` for a NaN in a text column, ``"json"``
  for a list); NULL where every value has its column's kind;
* a ``_absent`` column: per row, the JSON list of the attributes the element does not have.

Graph attributes go to ``GEOFIRE_GRAPH`` (JSON), the CRS to both the layer CRS and that JSON, so
``read_graph(write_graph(G))`` gives back the same nodes, edges, keys, attribute values, value
types and order. Files of format 1 (no ``GEOFIRE_FORMAT``: every value of a mixed column JSON
text, no ``_kinds``) still read.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from geofire import layers as L
from geofire.errors import InputDataError

__all__ = ["write_graph", "read_graph", "NODE_LAYER", "EDGE_LAYER"]

log = logging.getLogger(__name__)

NODE_LAYER = L.ROAD_NODES
EDGE_LAYER = L.ROAD_EDGES
_SCHEMA_KEY = "GEOFIRE_SCHEMA"
_GRAPH_KEY = "GEOFIRE_GRAPH"
_FORMAT_KEY = "GEOFIRE_FORMAT"
_ABSENT = "_absent"
_KINDS = "_kinds"
_FORMAT_VERSION = 2
#: Largest integer magnitude a float64 holds exactly: an INTEGER column with NULLs reads back as
#: float64, so an int column with a NULL and a larger value is stored as text.
_FLOAT_EXACT_INT = 2**53
_PLAIN_KINDS = ("bool", "int", "float", "str")

_NODE_RESERVED = {"osmid", "x", "y", "geometry", _ABSENT, _KINDS, "fid"}
_EDGE_RESERVED = {"u", "v", "key", "geometry", _ABSENT, _KINDS, "fid"}


# ---- value encoding --------------------------------------------------------------------------


def _scalar_kind(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "bool"
    if isinstance(value, int | np.integer):
        return "int" if -(2**63) <= int(value) < 2**63 else "json"
    if isinstance(value, float | np.floating):
        return "float"
    if isinstance(value, str):
        return "str"
    return "json"


def _cell_kind(value: Any) -> str:
    """Kind of one value: a plain kind, ``"none"`` for ``None`` or ``"json"``."""
    return "none" if value is None else _scalar_kind(value)


def _is_null(value: Any) -> bool:
    """Whether ``value`` is stored as NULL (``None`` or a float NaN)."""
    return value is None or (isinstance(value, float | np.floating) and math.isnan(value))


def _to_text(kind: str, value: Any) -> str:
    """``value`` (of ``kind``) as the text of a TEXT column."""
    if kind == "str":
        return str(value)
    if kind == "float":
        return repr(float(value))
    if kind in ("int", "bool"):
        return str(int(value)) if kind == "int" else str(bool(value))
    return _to_json(value)


def _column(values: list[Any], present: list[bool]) -> tuple[Any, str, dict[int, str]]:
    """One GeoPackage column from a column of values.

    Parameters
    ----------
    values : list
        The values, one per row (ignored where ``present`` is False).
    present : list of bool
        Whether the row has the attribute.

    Returns
    -------
    column : pandas.Series
        The stored values: plain values in a typed column (NULL for None, NaN and absent), or
        text in an object column where values of several kinds share it.
    kind : str
        The kind of most values (``"str"``, ``"int"``, ``"float"``, ``"bool"``, ``"json"`` or
        ``"none"``), recorded in the schema.
    other : dict of int to str
        Row -> kind of the values whose kind differs from ``kind``.
    """
    import pandas as pd

    cell = [_cell_kind(v) if ok else "" for v, ok in zip(values, present, strict=True)]
    counts: dict[str, int] = {}
    for c in cell:
        if c:
            counts[c] = counts.get(c, 0) + 1
    kind = max(counts, key=lambda k: counts[k]) if counts else "none"
    other = {i: c for i, c in enumerate(cell) if c and c != kind}
    stored = [v if ok and not _is_null(v) else None for v, ok in zip(values, present, strict=True)]
    typed = kind in _PLAIN_KINDS and all(c == "none" or (c == "float" and _is_null(values[i]))
                                         for i, c in other.items())
    if typed and kind == "int" and any(v is None for v in stored):
        typed = all(abs(int(v)) <= _FLOAT_EXACT_INT for v in stored if v is not None)
    if typed and kind != "str":
        dtype = {"int": "Int64", "bool": "boolean", "float": "float64"}[kind]
        conv = {"int": int, "bool": bool, "float": float}[kind]
        return pd.Series([None if v is None else conv(v) for v in stored], dtype=dtype), kind, other
    text = [None if v is None else _to_text(cell[i], v) for i, v in enumerate(stored)]
    return pd.Series(text, dtype=object), kind, other


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "wkt") and hasattr(obj, "geom_type"):  # shapely geometry
        return {"__wkt__": obj.wkt}
    return str(obj)


def _json_object_hook(d: dict[str, Any]) -> Any:
    if set(d) == {"__wkt__"}:
        import shapely

        return shapely.from_wkt(d["__wkt__"])
    return d


def _to_json(value: Any) -> str:
    """``value`` as JSON text (tuples tagged, numpy scalars and shapely geometries encoded)."""
    if isinstance(value, tuple):
        return json.dumps({"__tuple__": list(value)}, default=_json_default)
    return json.dumps(value, default=_json_default)


def _decode(kind: str, value: Any) -> Any:
    """A stored, non-NULL value of ``kind`` back as its Python value (typed or text column)."""
    if kind == "bool":
        return value == "True" if isinstance(value, str) else bool(value)
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "str":
        return str(value)
    if kind == "none":
        return None
    out = json.loads(value, object_hook=_json_object_hook)
    if isinstance(out, dict) and set(out) == {"__tuple__"}:
        return tuple(out["__tuple__"])
    return out


def _table(items: list[dict[str, Any]], reserved: set[str], what: str
           ) -> tuple[dict[str, Any], dict[str, str], list[dict[str, str]]]:
    """Columns of the attributes of ``items`` (one row each): the columns, their kinds and, per row,
    ``{column: kind}`` of the values whose kind differs from their column's; the ``_absent``
    column lists the attributes a row does not have."""
    names: dict[str, None] = {}
    for d in items:
        for k in d:
            if k not in reserved:
                if not isinstance(k, str):
                    raise InputDataError(f"{what} attribute name {k!r} is not a string; a GeoPackage column needs one")
                names[k] = None
    lowered: dict[str, str] = {}
    for k in names:
        if k.lower() in lowered:
            raise InputDataError(
                f"{what} attributes {lowered[k.lower()]!r} and {k!r} differ only in case; "
                "GeoPackage column names are case-insensitive. Rename one of them.")
        if k.lower() in {r.lower() for r in reserved}:
            raise InputDataError(f"{what} attribute {k!r} collides with a reserved column name; rename it")
        lowered[k.lower()] = k
    cols: dict[str, Any] = {}
    kinds: dict[str, str] = {}
    other: list[dict[str, str]] = [{} for _ in items]
    absent: list[list[str]] = [[] for _ in items]
    for k in names:
        present = [k in d for d in items]
        cols[k], kinds[k], exceptions = _column([d.get(k) for d in items], present)
        for i, c in exceptions.items():
            other[i][k] = c
        for i, ok in enumerate(present):
            if not ok:
                absent[i].append(k)
    if any(absent):
        cols[_ABSENT] = [json.dumps(a) if a else None for a in absent]
        kinds[_ABSENT] = "absent"
    return cols, kinds, other


def _graph_meta(G: nx.MultiDiGraph) -> tuple[str, Any]:
    meta = dict(G.graph)
    crs = meta.get("crs")
    crs_kind = "none"
    if crs is not None:
        from pyproj import CRS

        if isinstance(crs, CRS):
            crs_kind = "pyproj"
            meta["crs"] = crs.to_wkt()
        else:
            crs_kind = "str"
            meta["crs"] = str(crs) if not isinstance(crs, int) else crs
            if isinstance(crs, int):
                crs_kind = "int"
        layer_crs = CRS.from_user_input(crs)
    else:
        layer_crs = None
    payload = json.dumps({"version": _FORMAT_VERSION, "crs_kind": crs_kind, "graph": meta}, default=_json_default)
    return payload, layer_crs


def _id_columns(columns: dict[str, list[Any]], other: list[dict[str, str]]
                ) -> tuple[dict[str, Any], dict[str, str]]:
    """The id / coordinate columns (every row has them): ``(columns, kinds)``; kinds that differ
    from their column's go to ``other`` (row -> {column: kind})."""
    data: dict[str, Any] = {}
    kinds: dict[str, str] = {}
    for name, values in columns.items():
        data[name], kinds[name], exceptions = _column(values, [True] * len(values))
        for i, c in exceptions.items():
            other[i][name] = c
    return data, kinds


def _add_kinds_column(data: dict[str, Any], kinds: dict[str, str], other: list[dict[str, str]]) -> None:
    """Add the ``_kinds`` column (per row, JSON ``{column: kind}``) where some row needs it."""
    if any(other):
        data[_KINDS] = [json.dumps(o) if o else None for o in other]
        kinds[_KINDS] = "kinds"


# ---- public API ------------------------------------------------------------------------------


def write_graph(G: nx.MultiDiGraph, path: str | os.PathLike[str]) -> Path:
    """Write a road graph to a GeoPackage (layers ``road_nodes``, ``road_edges``), atomically.

    Parameters
    ----------
    G
        A graph in osmnx conventions: every node needs ``x`` and ``y``; edges may carry any
        attributes (``geometry`` a shapely LineString in the graph CRS). ``G.graph["crs"]``
        names the CRS (string, EPSG int or ``pyproj.CRS``).
    path
        Output ``.gpkg``; replaced atomically (a failed write leaves the old file intact).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputDataError
        If a node has no ``x``/``y`` coordinates.
    """
    import geopandas as gpd
    import pyogrio
    import shapely

    from geofire.grid import atomic_output

    dst = Path(path)
    graph_json, layer_crs = _graph_meta(G)

    node_ids = list(G.nodes)
    node_dicts = [G.nodes[n] for n in node_ids]
    xs = np.empty(len(node_ids), dtype="float64")
    ys = np.empty(len(node_ids), dtype="float64")
    for i, (n, d) in enumerate(zip(node_ids, node_dicts, strict=True)):
        if "x" not in d or "y" not in d:
            raise InputDataError(f"node {n!r} has no 'x'/'y' coordinates; every road graph node needs them")
        xs[i], ys[i] = float(d["x"]), float(d["y"])
    node_cols, node_kinds, node_other = _table(node_dicts, _NODE_RESERVED, "node")
    ndata, nkinds = _id_columns({"osmid": node_ids, "x": [d["x"] for d in node_dicts],
                                 "y": [d["y"] for d in node_dicts]}, node_other)
    ndata.update(node_cols)
    nkinds.update(node_kinds)
    _add_kinds_column(ndata, nkinds, node_other)
    nodes = gpd.GeoDataFrame(ndata, geometry=shapely.points(xs, ys) if len(xs) else gpd.GeoSeries([]),
                             crs=layer_crs)

    edges = list(G.edges(keys=True, data=True))
    pos = {n: (x, y) for n, x, y in zip(node_ids, xs, ys, strict=True)}
    geoms = []
    edge_dicts = []
    for u, v, _k, d in edges:
        g = d.get("geometry")
        if g is None:
            g = shapely.linestrings([pos[u], pos[v]])
        geoms.append(g)
        edge_dicts.append(d)
    edge_cols, edge_kinds, edge_other = _table(edge_dicts, _EDGE_RESERVED, "edge")
    # edges without geometry: record that the geometry is synthesised
    missing_geom = [("geometry" not in d) for d in edge_dicts]
    if any(missing_geom):
        absent = edge_cols.get(_ABSENT, [None] * len(edges))
        for i, miss in enumerate(missing_geom):
            if miss:
                lst = json.loads(absent[i]) if absent[i] else []
                lst.append("geometry")
                absent[i] = json.dumps(lst)
        edge_cols[_ABSENT] = absent
        edge_kinds[_ABSENT] = "absent"
    edata, ekinds = _id_columns({"u": [e[0] for e in edges], "v": [e[1] for e in edges],
                                 "key": [e[2] for e in edges]}, edge_other)
    edata.update(edge_cols)
    ekinds.update(edge_kinds)
    _add_kinds_column(edata, ekinds, edge_other)
    edges_df = gpd.GeoDataFrame(edata, geometry=gpd.GeoSeries(geoms) if geoms else gpd.GeoSeries([]),
                                crs=layer_crs)

    with atomic_output(dst, suffix=".gpkg") as tmp:
        pyogrio.write_dataframe(
            nodes, tmp, layer=NODE_LAYER, driver="GPKG", geometry_type="Point",
            layer_metadata={_FORMAT_KEY: str(_FORMAT_VERSION), _SCHEMA_KEY: json.dumps(nkinds),
                            _GRAPH_KEY: graph_json},
        )
        pyogrio.write_dataframe(
            edges_df, tmp, layer=EDGE_LAYER, driver="GPKG", geometry_type="LineString", append=False,
            layer_metadata={_FORMAT_KEY: str(_FORMAT_VERSION), _SCHEMA_KEY: json.dumps(ekinds)},
        )
    log.info("wrote road graph (%d nodes, %d edges) to %s", len(node_ids), len(edges), dst)
    return dst


def _read_layer(path: Path, layer: str) -> tuple[Any, dict[str, str], dict[str, str]]:
    import pyogrio

    try:
        info = pyogrio.read_info(path, layer=layer)
    except Exception as exc:
        raise InputDataError(
            f"{path}: no layer {layer!r} ({exc}). A road graph GeoPackage has layers "
            f"{NODE_LAYER!r} and {EDGE_LAYER!r} (written by geofire.roads.graph_io.write_graph)."
        ) from exc
    meta = info.get("layer_metadata") or {}
    df = pyogrio.read_dataframe(path, layer=layer, fid_as_index=True)
    kinds = json.loads(meta[_SCHEMA_KEY]) if _SCHEMA_KEY in meta else {}
    return df, kinds, meta


def _kind_of(kinds: dict[str, str], col: str, series: Any) -> str:
    """Value kind of column ``col``: from the stored schema ``kinds``, else from the pandas dtype."""
    if col in kinds:
        return kinds[col]
    dt = series.dtype
    if dt.kind == "b":
        return "bool"
    if dt.kind in "iu":
        return "int"
    if dt.kind == "f":
        return "float"
    return "str"


def _row_attrs(data: dict[str, list[Any]], ks: dict[str, str], i: int, gone: set[str],
               other: dict[str, str]) -> dict[str, Any]:
    """Decoded attributes of row ``i``: columns in ``gone`` and missing values are left out, except a
    missing float, which is NaN, and a missing ``"none"``, which is None. ``other``: the row's
    values whose kind differs from their column's (``{column: kind}``)."""
    d: dict[str, Any] = {}
    for c, vals in data.items():
        if c in gone:
            continue
        kind = other.get(c, ks[c])
        val = vals[i]
        if val is None or (isinstance(val, float) and math.isnan(val) and kind != "float"):
            if kind == "float":
                d[c] = float("nan")
            elif kind == "none":
                d[c] = None
            continue
        d[c] = _decode(kind, val)
    return d


def _json_cells(values: list[Any]) -> list[Any]:
    """The JSON values of a sidecar column (``_absent``, ``_kinds``); None where NULL."""
    return [json.loads(a) if isinstance(a, str) and a else None for a in values]


def _rows(df: Any, kinds: dict[str, str], meta: dict[str, str]) -> list[dict[str, Any]]:
    """Attribute dicts of the layer's rows, ids and coordinates included (the geometry left out);
    each has ``"__gone__"``, the set of attributes recorded as absent. ``meta``: the layer metadata
    (its format version says whether a ``_kinds`` column is the format's)."""
    version = int(meta.get(_FORMAT_KEY, "1"))
    sidecars = {_ABSENT, _KINDS} if version >= 2 else {_ABSENT}
    absent_col = _json_cells(df[_ABSENT].tolist()) if _ABSENT in df.columns else [None] * len(df)
    kinds_col = (_json_cells(df[_KINDS].tolist()) if _KINDS in sidecars and _KINDS in df.columns
                 else [None] * len(df))
    data = {c: df[c].tolist() for c in df.columns if c not in sidecars and c != "geometry"}
    ks = {c: _kind_of(kinds, c, df[c]) for c in data}
    out = []
    for i in range(len(df)):
        gone = set(absent_col[i] or ())
        d = _row_attrs(data, ks, i, gone, kinds_col[i] or {})
        d["__gone__"] = gone
        out.append(d)
    return out


def _require_columns(p: Path, ndf: Any, edf: Any) -> None:
    """Raise InputDataError where the node or edge layer lacks a required column."""
    for col in ("osmid",):
        if col not in ndf.columns:
            raise InputDataError(f"{p}: layer {NODE_LAYER!r} lacks the {col!r} column")
    for col in ("u", "v"):
        if col not in edf.columns:
            raise InputDataError(f"{p}: layer {EDGE_LAYER!r} lacks the {col!r} column")


def _graph_attrs(ndf: Any, nmeta: dict[str, str]) -> dict[str, Any]:
    """Graph attributes: those stored in the node layer's metadata, else the layer's CRS as ``crs``."""
    if _GRAPH_KEY in nmeta:
        gm = json.loads(nmeta[_GRAPH_KEY], object_hook=_json_object_hook)
        graph: dict[str, Any] = gm.get("graph", {})
        if gm.get("crs_kind") == "pyproj":
            from pyproj import CRS

            graph["crs"] = CRS.from_wkt(graph["crs"])
        return graph
    crs = ndf.crs
    return {"crs": crs.to_string()} if crs is not None else {}


def _add_edges(G: nx.MultiDiGraph, edf: Any, ekinds: dict[str, str], emeta: dict[str, str]) -> None:
    """Add the edge layer's rows to ``G`` (a single-part MultiLineString becomes a LineString; a
    missing length, not recorded as absent, is computed from the geometry)."""
    import shapely

    geoms = edf.geometry.values
    for i, d in enumerate(_rows(edf, ekinds, emeta)):
        gone = d.pop("__gone__")
        u, v, key = d.pop("u"), d.pop("v"), d.pop("key", None)
        if "geometry" not in gone and geoms[i] is not None:
            g = geoms[i]
            if g.geom_type == "MultiLineString" and len(g.geoms) == 1:
                g = g.geoms[0]
            d["geometry"] = g
        if "length" not in d and "length" not in gone and "geometry" in d:
            d["length"] = float(shapely.length(d["geometry"]))
        G.add_edge(u, v, key=key, **d)


def read_graph(path: str | os.PathLike[str]) -> nx.MultiDiGraph:
    """Read a road graph GeoPackage written by :func:`write_graph` (or any GeoPackage with
    ``road_nodes`` [osmid, x, y] and ``road_edges`` [u, v, key, geometry] layers).

    Parameters
    ----------
    path
        Road graph ``.gpkg``.

    Returns
    -------
    networkx.MultiDiGraph
        The graph with its node and edge attributes (``geometry`` as shapely LineStrings)
        and ``graph["crs"]`` set.

    Raises
    ------
    InputDataError
        If the file is missing or lacks a layer or a required column.
    """
    p = Path(path)
    if not p.exists():
        raise InputDataError(f"{p}: road graph file not found")
    ndf, nkinds, nmeta = _read_layer(p, NODE_LAYER)
    edf, ekinds, emeta = _read_layer(p, EDGE_LAYER)
    _require_columns(p, ndf, edf)

    G = nx.MultiDiGraph()
    G.graph.update(_graph_attrs(ndf, nmeta))

    for d in _rows(ndf, nkinds, nmeta):
        d.pop("__gone__")
        G.add_node(d.pop("osmid"), **d)

    _add_edges(G, edf, ekinds, emeta)
    log.info("read road graph (%d nodes, %d edges) from %s", G.number_of_nodes(), G.number_of_edges(), p)
    return G
