"""The run's GeoPackage: every vector product as a named layer, each with its default style.

Layers come from the stages' GeoPackages (``work/fire.gpkg``, ``work/road_graph.gpkg``,
``work/fire_spread.gpkg``, ``work/routing.gpkg``); whatever exists is copied, under the layer
names of docs/architecture.md. A few fields are added so the styles and QGIS's Temporal
Controller work on any stage output: ``observed_at`` on ``active_fire`` (from
``fire_summary.json``), ``minutes`` on ``fire_isochrones`` (from ``valid_at``), ``eta_label`` on
``routes``. ISO 8601 text columns of times become real DateTime fields.

Styles go into the ``layer_styles`` table exactly as QGIS itself writes it (OGR GeoPackage
provider, ``QgsOgrProviderUtils::saveStyle``): one row per layer with ``f_table_name``,
``f_geometry_column``, ``styleQML`` and ``useAsDefault = 1``; the table is registered in
``gpkg_contents`` as ``attributes``. QGIS applies such a style when the layer is opened.
``styleSLD`` is filled afterwards with the SLD that QGIS itself exports from that style
(:func:`set_layer_sld`, :mod:`geofire.export.qgis_sld`); it stays empty where QGIS is missing.
"""

from __future__ import annotations

import json
import logging
import re
import sqlite3
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire import layers as L
from geofire.errors import InputDataError
from geofire.grid import atomic_output

__all__ = ["LAYER_SOURCES", "LAYER_ORDER", "collect_vectors", "prepare_layers", "write_styled_gpkg",
           "read_layer_styles", "set_layer_sld"]

log = logging.getLogger(__name__)

#: layer -> (logical input name, default path in the run folder).
LAYER_SOURCES: dict[str, tuple[str, str]] = {
    "active_fire": ("fire_vectors", "work/fire.gpkg"),
    "burned_area": ("fire_vectors", "work/fire.gpkg"),
    L.BURN_SEVERITY: ("fire_vectors", "work/fire.gpkg"),
    "smoke": ("fire_vectors", "work/fire.gpkg"),
    "fire_source": ("fire_vectors", "work/fire.gpkg"),
    "plume": ("fire_vectors", "work/fire.gpkg"),
    L.FIRE_ISOCHRONES: ("fire_spread_vectors", "work/fire_spread.gpkg"),
    L.ROAD_EDGES: ("road_graph", "work/road_graph.gpkg"),
    L.ROAD_NODES: ("road_graph", "work/road_graph.gpkg"),
    L.ROUTES: ("routing_vectors", "work/routing.gpkg"),
    L.SHELTERS: ("routing_vectors", "work/routing.gpkg"),
    L.TRIGGER_POINTS: ("routing_vectors", "work/routing.gpkg"),
    L.EVACUEES: ("routing_vectors", "work/routing.gpkg"),
    L.EVACUATION_ZONES: ("evacuation_vectors", "work/evacuation.gpkg"),
    L.ROAD_LOAD: ("evacuation_vectors", "work/evacuation.gpkg"),
}
#: Drawing order in a map, bottom first.
LAYER_ORDER = [L.SMOKE, L.BURNED_AREA, L.BURN_SEVERITY, L.EVACUATION_ZONES, L.FIRE_ISOCHRONES, L.ACTIVE_FIRE, L.PLUME,
               L.ROAD_EDGES, L.ROAD_LOAD, L.ROAD_NODES, L.FIRE_SOURCE, L.ROUTES, L.TRIGGER_POINTS, L.EVACUEES,
               L.SHELTERS]
#: Column names holding times.
TIME_FIELDS = ("observed_at", "valid_at", "depart_at", "depart", "eta", "arrive_at", "arrival_at", "leave_by",
               "closes_at", "sensing_time", "latest_departure", "latest_safe_departure")
_ISO_RE = re.compile(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:?\d{2})?$")


def collect_vectors(run_dir: str | Path, inputs: Mapping[str, Path] | None = None) -> dict[str, Any]:
    """Read every product layer that exists: ``{layer name: GeoDataFrame}`` in DESIGN order."""
    import pyogrio

    run = Path(run_dir)
    inputs = inputs or {}
    out: dict[str, Any] = {}
    listed: dict[Path, set[str]] = {}
    for layer, (logical, default) in LAYER_SOURCES.items():
        path = Path(inputs.get(logical) or run / default)
        if path.suffix.lower() != ".gpkg":
            path = run / default
        if not path.exists():
            continue
        if path not in listed:
            try:
                listed[path] = {str(n) for n, _ in pyogrio.list_layers(path)}
            except Exception as exc:  # a corrupt file is the producing stage's bug; say which
                raise InputDataError(
                    f"{path}: cannot read as GeoPackage ({exc}); rerun the step that wrote it") from exc
        if layer not in listed[path]:
            continue
        import geopandas as gpd

        gdf = gpd.read_file(path, layer=layer)
        if gdf.crs is None:
            raise InputDataError(f"{path} layer {layer!r} has no CRS; the stage must write one")
        out[layer] = _plain_fields(gdf, pyogrio.read_info(path, layer=layer))
    return out


#: Columns of the road graph GeoPackage format that only ``read_graph`` needs (which attributes
#: an element lacks, which values have another kind than their column); not map attributes.
_GRAPH_FORMAT_COLUMNS = ("_absent", "_kinds")


def _plain_fields(gdf: Any, info: Mapping[str, Any]) -> Any:
    """``gdf`` with its integer and boolean fields as they are in the file.

    Parameters
    ----------
    gdf : geopandas.GeoDataFrame
        A layer as read (an INTEGER or BOOLEAN field with NULLs comes back as float64).
    info : mapping
        ``pyogrio.read_info`` of the layer (field names and dtypes).

    Returns
    -------
    geopandas.GeoDataFrame
        Nullable ``Int64`` / ``boolean`` columns where the file's field is an integer or a boolean,
        so the layer is written back with the same field types; the road graph format's own
        columns (``_absent``, ``_kinds``) left out.
    """
    import pandas as pd

    if (info.get("layer_metadata") or {}).get("GEOFIRE_FORMAT"):
        gdf = gdf.drop(columns=[c for c in _GRAPH_FORMAT_COLUMNS if c in gdf.columns])
    for name, dtype in zip(info["fields"], info["dtypes"], strict=True):
        if name not in gdf.columns or gdf[name].dtype.kind != "f":
            continue
        if dtype == "bool":
            gdf[name] = pd.array([None if pd.isna(v) else bool(v) for v in gdf[name]], dtype="boolean")
        elif str(dtype).startswith(("int", "uint")):
            gdf[name] = pd.array([None if pd.isna(v) else int(v) for v in gdf[name]], dtype="Int64")
    return gdf


def _to_datetime(series: Any) -> Any:
    import pandas as pd

    if isinstance(series.dtype, pd.DatetimeTZDtype):
        return series.dt.tz_convert("UTC")
    if pd.api.types.is_datetime64_any_dtype(series):
        return series.dt.tz_localize("UTC")
    vals = series.dropna()
    if len(vals) and all(isinstance(v, str) and _ISO_RE.match(v) for v in vals):
        return pd.to_datetime(series, utc=True, format="ISO8601")
    return series


def _minutes_label(seconds: float) -> str:
    return f"{seconds / 60.0:.1f} min"


def _eta_labels(gdf: Any, reference_time: datetime | None) -> list[str | None]:
    import pandas as pd

    cols = set(gdf.columns)
    labels: list[str | None] = []
    for _, row in gdf.iterrows():
        eta = row["eta"] if "eta" in cols else None
        dur = None
        for c in ("travel_time_s", "duration_s"):
            if c in cols and pd.notna(row[c]):
                dur = float(row[c])
                break
        if (eta is None or pd.isna(eta)) and reference_time is not None:
            for c in ("eta_s", "arrival_s", "arrive_s"):
                if c in cols and pd.notna(row[c]):
                    eta = pd.Timestamp(reference_time) + pd.Timedelta(seconds=float(row[c]))
                    break
        if (eta is None or pd.isna(eta)) and dur is not None:
            dcol = "depart_at" if "depart_at" in cols else "depart"
            dep = row[dcol] if dcol in cols and pd.notna(row[dcol]) else reference_time
            if dep is not None:
                eta = pd.Timestamp(dep) + pd.Timedelta(seconds=dur)
        if eta is None or pd.isna(eta):
            labels.append(f"ETA +{_minutes_label(dur)}" if dur is not None else None)
            continue
        ts = pd.Timestamp(eta)
        ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
        text = f"ETA {ts:%d %b %H:%M} UTC"
        if dur is not None:
            text += f" ({_minutes_label(dur)})"
        labels.append(text)
    return labels


def prepare_layers(layers: Mapping[str, Any], *, reference_time: datetime | None = None,
                   observed_at: datetime | None = None) -> dict[str, Any]:
    """Copies of the layers with the fields styles and temporal settings need (see module doc),
    in :data:`LAYER_ORDER`."""
    import pandas as pd

    from geofire.export.styles import ETA_LABEL_FIELD

    out: dict[str, Any] = {}
    order = [n for n in LAYER_ORDER if n in layers] + [n for n in layers if n not in LAYER_ORDER]
    for name in order:
        gdf = layers[name].copy()
        for c in gdf.columns:
            if c == gdf.geometry.name:
                continue
            if c in TIME_FIELDS or c.endswith("_at") or gdf[c].dtype == object or str(gdf[c].dtype).startswith("str"):
                gdf[c] = _to_datetime(gdf[c])
        if name == "active_fire" and "observed_at" not in gdf.columns:
            when = observed_at or reference_time
            if when is not None:
                gdf["observed_at"] = pd.Series([pd.Timestamp(when)] * len(gdf), index=gdf.index,
                                               dtype="datetime64[ms, UTC]")
        if name == L.FIRE_ISOCHRONES and "minutes" not in gdf.columns:
            if "valid_at" in gdf.columns and reference_time is not None:
                gdf["minutes"] = (gdf["valid_at"] - pd.Timestamp(reference_time)).dt.total_seconds() / 60.0
            elif "arrival_min" in gdf.columns:
                gdf["minutes"] = gdf["arrival_min"].astype(float)
        if name == L.ROUTES and len(gdf) and ETA_LABEL_FIELD not in gdf.columns:
            gdf[ETA_LABEL_FIELD] = _eta_labels(gdf, reference_time)
        out[name] = gdf
    return out


_STYLE_TABLE_SQL = """
CREATE TABLE IF NOT EXISTS layer_styles (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  f_table_catalog TEXT(256),
  f_table_schema TEXT(256),
  f_table_name TEXT(256),
  f_geometry_column TEXT(256),
  styleName TEXT(30),
  styleQML TEXT,
  styleSLD TEXT,
  useAsDefault BOOLEAN,
  description TEXT,
  owner TEXT(30),
  ui TEXT(30),
  update_time DATETIME DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now'))
)"""


def _add_styles(path: Path, styles: Mapping[str, Any]) -> None:
    now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.000Z")
    con = sqlite3.connect(path)
    try:
        geom_cols = dict(con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns"))
        con.execute(_STYLE_TABLE_SQL)
        for layer, style in styles.items():
            if layer not in geom_cols:
                continue
            con.execute("DELETE FROM layer_styles WHERE f_table_name = ?", (layer,))
            con.execute(
                "INSERT INTO layer_styles (f_table_catalog, f_table_schema, f_table_name, f_geometry_column, "
                "styleName, styleQML, styleSLD, useAsDefault, description, owner, ui, update_time) "
                "VALUES ('', '', ?, ?, ?, ?, '', 1, ?, 'geofire', NULL, ?)",
                (layer, geom_cols[layer], f"geofire {layer}", style.qml, style.description, now))
        con.execute("DELETE FROM gpkg_contents WHERE table_name = 'layer_styles'")
        con.execute("INSERT INTO gpkg_contents (table_name, data_type, identifier, description, last_change) "
                    "VALUES ('layer_styles', 'attributes', 'layer_styles', 'QGIS layer styles (geofire defaults)', ?)",
                    (now,))
        has_ogr = con.execute("SELECT count(*) FROM sqlite_master WHERE name = 'gpkg_ogr_contents'").fetchone()[0]
        if has_ogr:
            n = con.execute("SELECT count(*) FROM layer_styles").fetchone()[0]
            con.execute("DELETE FROM gpkg_ogr_contents WHERE table_name = 'layer_styles'")
            con.execute("INSERT INTO gpkg_ogr_contents (table_name, feature_count) VALUES ('layer_styles', ?)", (n,))
        con.commit()
    finally:
        con.close()


def write_styled_gpkg(path: str | Path, layers: Mapping[str, Any], styles: Mapping[str, Any], *,
                      metadata: Mapping[str, Any] | None = None) -> Path:
    """Write ``layers`` (name -> GeoDataFrame) to one GeoPackage, atomically, with each
    ``styles[name]`` (a :class:`geofire.export.styles.Style`) as the layer's default style.
    ``metadata`` goes into each layer's GDAL metadata (``GEOFIRE`` item, JSON)."""
    dst = Path(path)
    if not layers:
        raise InputDataError("nothing to export: no vector layer was found in the run folder "
                             "(did the fire, roads, fire_spread or routing steps run?)")
    meta = {"GEOFIRE": json.dumps(dict(metadata or {}), default=str)} if metadata else None
    with atomic_output(dst) as tmp:
        for i, (name, gdf) in enumerate(layers.items()):
            if len(gdf) == 0 and gdf.geometry.geom_type.dropna().empty:
                geometry_type = {L.ROUTES: "LineString", L.ROAD_EDGES: "LineString", L.PLUME: "LineString",
                                 L.SHELTERS: "Point", L.TRIGGER_POINTS: "Point", L.ROAD_NODES: "Point",
                                 L.EVACUEES: "Point", "fire_source": "Point"}.get(name, "MultiPolygon")
            else:
                geometry_type = None
            kw: dict[str, Any] = {"layer": name, "driver": "GPKG", "engine": "pyogrio"}
            if geometry_type:
                kw["geometry_type"] = geometry_type
            if meta:
                kw["layer_metadata"] = meta
            if i == 0:  # GeoPackage 1.2: read without warnings by the GDAL of QGIS 3.22 LTR (GDAL 3.6)
                kw["dataset_options"] = {"VERSION": "1.2"}
            gdf.to_file(tmp, **kw)
        _add_styles(tmp, styles)
    log.info("wrote %s (%d layers)", dst, len(layers))
    return dst


def read_layer_styles(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{f_table_name: row}`` of the default styles in a GeoPackage's ``layer_styles``."""
    con = sqlite3.connect(f"file:{Path(path)}?mode=ro", uri=True)
    try:
        con.row_factory = sqlite3.Row
        rows = con.execute("SELECT * FROM layer_styles WHERE useAsDefault = 1").fetchall()
        return {r["f_table_name"]: dict(r) for r in rows}
    finally:
        con.close()


def set_layer_sld(path: str | Path, sld: Mapping[str, str]) -> int:
    """Fill the ``styleSLD`` column of layers' default styles in a complete GeoPackage.

    One SQLite transaction: every row is updated or none is, and the file stays a valid
    GeoPackage throughout (nothing else in it changes).

    Parameters
    ----------
    path : str or Path
        A GeoPackage written by :func:`write_styled_gpkg`.
    sld : mapping of str to str
        Layer name (``f_table_name``) -> SLD document.

    Returns
    -------
    int
        The number of style rows updated (layers without a default style row are skipped).
    """
    con = sqlite3.connect(Path(path))
    try:
        with con:  # commits, or rolls back on an error
            n = 0
            for layer, text in sld.items():
                n += con.execute("UPDATE layer_styles SET styleSLD = ? WHERE f_table_name = ? AND useAsDefault = 1",
                                 (text, layer)).rowcount
        return n
    finally:
        con.close()
