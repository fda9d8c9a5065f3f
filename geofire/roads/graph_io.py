"""Road graph <-> GeoPackage (layers ``road_nodes`` and ``road_edges``).

The graph follows osmnx conventions (``nx.MultiDiGraph``, ``G.graph["crs"]``, node ``x``/``y``,
edge ``geometry``/``length``); this module stores it losslessly:

* ``road_nodes``: one row per node, in graph order: ``osmid`` (the node id), ``x``, ``y``,
  every other node attribute, Point geometry.
* ``road_edges``: one row per edge, in graph order: ``u``, ``v``, ``key``, ``length``, every other
  edge attribute, LineString geometry (a straight ``u``->``v`` line when the edge has none).

Values that a GeoPackage column cannot hold exactly (lists, dicts, mixed types, NaN versus
"attribute absent") are encoded: a layer-metadata item ``GEOFIRE_SCHEMA`` (JSON) records the
kind of every column, non-scalar values are JSON text, and a ``_absent`` column lists the
attributes an element does not have. Graph attributes go to ``GEOFIRE_GRAPH`` (JSON), the CRS
to both the layer CRS and that JSON, so ``read_graph(write_graph(G))`` gives back the same
nodes, edges, keys, attribute values and order.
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

from geofire.errors import InputDataError

__all__ = ["write_graph", "read_graph", "NODE_LAYER", "EDGE_LAYER"]

log = logging.getLogger(__name__)

NODE_LAYER = "road_nodes"
EDGE_LAYER = "road_edges"
_SCHEMA_KEY = "GEOFIRE_SCHEMA"
_GRAPH_KEY = "GEOFIRE_GRAPH"
_ABSENT = "_absent"
_FORMAT_VERSION = 1

_NODE_RESERVED = {"osmid", "x", "y", "geometry", _ABSENT, "fid"}
_EDGE_RESERVED = {"u", "v", "key", "geometry", _ABSENT, "fid"}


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


def _column_kind(values: list[Any]) -> str:
    kinds = {_scalar_kind(v) for v in values}
    if len(kinds) == 1:
        return kinds.pop()
    return "json"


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


def _encode(kind: str, value: Any) -> Any:
    if kind == "bool":
        return bool(value)
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "str":
        return value
    if isinstance(value, tuple):
        return json.dumps({"__tuple__": list(value)}, default=_json_default)
    return json.dumps(value, default=_json_default)


def _decode(kind: str, value: Any) -> Any:
    if kind == "bool":
        return bool(value)
    if kind == "int":
        return int(value)
    if kind == "float":
        return float("nan") if value is None else float(value)
    if kind == "str":
        return str(value)
    out = json.loads(value, object_hook=_json_object_hook)
    if isinstance(out, dict) and set(out) == {"__tuple__"}:
        return tuple(out["__tuple__"])
    return out


def _table(items: list[dict[str, Any]], reserved: set[str], what: str) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """Columns (lists, None where absent) and their kinds, plus the ``_absent`` column."""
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
    cols: dict[str, list[Any]] = {}
    kinds: dict[str, str] = {}
    absent: list[list[str]] = [[] for _ in items]
    for k in names:
        present = [d[k] for d in items if k in d]
        kind = _column_kind(present)
        if kind in ("int", "bool") and len(present) < len(items):
            kind = "json"  # a nullable int column would come back as float64 (precision loss)
        kinds[k] = kind
        col: list[Any] = []
        for i, d in enumerate(items):
            if k in d:
                col.append(_encode(kind, d[k]))
            else:
                col.append(None)
                absent[i].append(k)
        cols[k] = col
    if any(absent):
        cols[_ABSENT] = [json.dumps(a) if a else None for a in absent]
        kinds[_ABSENT] = "absent"
    return cols, kinds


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
    id_kind = _column_kind(node_ids) if node_ids else "int"
    if id_kind not in ("int", "str"):
        id_kind = "json"
    node_cols, node_kinds = _table(node_dicts, _NODE_RESERVED, "node")
    node_kinds["osmid"] = id_kind
    # x / y kinds: a node may store ints; keep them exact
    xk = _column_kind([d["x"] for d in node_dicts]) if node_dicts else "float"
    yk = _column_kind([d["y"] for d in node_dicts]) if node_dicts else "float"
    node_kinds["x"], node_kinds["y"] = xk, yk
    ndata: dict[str, Any] = {
        "osmid": [_encode(id_kind, n) for n in node_ids],
        "x": [_encode(xk, d["x"]) for d in node_dicts],
        "y": [_encode(yk, d["y"]) for d in node_dicts],
    }
    ndata.update(node_cols)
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
    edge_cols, edge_kinds = _table(edge_dicts, _EDGE_RESERVED, "edge")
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
    ukind = _column_kind([e[0] for e in edges]) if edges else id_kind
    kkind = _column_kind([e[2] for e in edges]) if edges else "int"
    ukind = ukind if ukind in ("int", "str") else "json"
    kkind = kkind if kkind in ("int", "str") else "json"
    edge_kinds.update(u=ukind, v=ukind, key=kkind)
    edata: dict[str, Any] = {
        "u": [_encode(ukind, e[0]) for e in edges],
        "v": [_encode(ukind, e[1]) for e in edges],
        "key": [_encode(kkind, e[2]) for e in edges],
    }
    edata.update(edge_cols)
    edges_df = gpd.GeoDataFrame(edata, geometry=gpd.GeoSeries(geoms) if geoms else gpd.GeoSeries([]),
                                crs=layer_crs)

    with atomic_output(dst, suffix=".gpkg") as tmp:
        pyogrio.write_dataframe(
            nodes, tmp, layer=NODE_LAYER, driver="GPKG", geometry_type="Point",
            layer_metadata={_SCHEMA_KEY: json.dumps(node_kinds), _GRAPH_KEY: graph_json},
        )
        pyogrio.write_dataframe(
            edges_df, tmp, layer=EDGE_LAYER, driver="GPKG", geometry_type="LineString", append=False,
            layer_metadata={_SCHEMA_KEY: json.dumps(edge_kinds)},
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


def _row_attrs(data: dict[str, list[Any]], ks: dict[str, str], i: int, gone: set[str]) -> dict[str, Any]:
    """Decoded attributes of row ``i``: columns in ``gone`` and missing values are left out, except a
    missing float, which is NaN."""
    d: dict[str, Any] = {}
    for c, vals in data.items():
        if c in gone:
            continue
        val = vals[i]
        if val is None or (isinstance(val, float) and math.isnan(val) and ks[c] != "float"):
            if ks[c] == "float":
                d[c] = float("nan")
            continue
        d[c] = _decode(ks[c], val)
    return d


def _rows(df: Any, kinds: dict[str, str], skip: set[str]) -> list[dict[str, Any]]:
    """Attribute dicts of the layer's rows (columns in ``skip`` and the geometry left out); each has
    ``"__gone__"``, the set of attributes recorded as absent."""
    cols = [c for c in df.columns if c not in skip and c != "geometry"]
    absent_col = df[_ABSENT].tolist() if _ABSENT in df.columns else [None] * len(df)
    data = {c: df[c].tolist() for c in cols if c != _ABSENT}
    ks = {c: _kind_of(kinds, c, df[c]) for c in data}
    out = []
    for i in range(len(df)):
        a = absent_col[i]
        gone = set(json.loads(a)) if isinstance(a, str) and a else set()
        d = _row_attrs(data, ks, i, gone)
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


def _add_edges(G: nx.MultiDiGraph, edf: Any, ekinds: dict[str, str]) -> None:
    """Add the edge layer's rows to ``G`` (a single-part MultiLineString becomes a LineString; a
    missing length, not recorded as absent, is computed from the geometry)."""
    import shapely

    uk = _kind_of(ekinds, "u", edf["u"])
    kk = _kind_of(ekinds, "key", edf["key"]) if "key" in edf.columns else "int"
    us = edf["u"].tolist()
    vs = edf["v"].tolist()
    keys = edf["key"].tolist() if "key" in edf.columns else [None] * len(edf)
    geoms = edf.geometry.values
    for i, d in enumerate(_rows(edf, ekinds, {"u", "v", "key"})):
        gone = d.pop("__gone__")
        if "geometry" not in gone and geoms[i] is not None:
            g = geoms[i]
            if g.geom_type == "MultiLineString" and len(g.geoms) == 1:
                g = g.geoms[0]
            d["geometry"] = g
        if "length" not in d and "length" not in gone and "geometry" in d:
            d["length"] = float(shapely.length(d["geometry"]))
        u, v = _decode(uk, us[i]), _decode(uk, vs[i])
        key = _decode(kk, keys[i]) if keys[i] is not None else None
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
    edf, ekinds, _ = _read_layer(p, EDGE_LAYER)
    _require_columns(p, ndf, edf)

    G = nx.MultiDiGraph()
    G.graph.update(_graph_attrs(ndf, nmeta))

    idk = _kind_of(nkinds, "osmid", ndf["osmid"])
    for osmid, d in zip(ndf["osmid"].tolist(), _rows(ndf, nkinds, {"osmid"}), strict=True):
        d.pop("__gone__")
        G.add_node(_decode(idk, osmid), **d)

    _add_edges(G, edf, ekinds)
    log.info("read road graph (%d nodes, %d edges) from %s", G.number_of_nodes(), G.number_of_edges(), p)
    return G
