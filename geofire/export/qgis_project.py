"""A QGIS project (``.qgz``) for a run folder, written without PyQGIS.

The ``.qgs`` XML follows what QGIS 3.22 LTR writes (and later versions read): a layer tree with
groups, one ``<maplayer>`` per layer with its style inlined (the same elements as the QML in
the GeoPackage's ``layer_styles``), data sources relative to the project file
(``./NAME.gpkg|layername=routes``, ``./rasters/fire_arrival.tif``; ``<Paths><Absolute>false``),
the processing CRS as project CRS, the initial view on the data, and the Temporal Controller's
range (``ProjectTimeSettings``). The ``.qgz`` is a zip holding that one ``.qgs``, as QGIS writes
it. ``tests/qgis/check_run.py`` opens it with ``QgsProject.read``.
"""

from __future__ import annotations

import hashlib
import logging
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire.export.styles import QGIS_VERSION, Style
from geofire.grid import atomic_output

__all__ = ["ProjectLayer", "layer_tree_element", "write_qgis_project", "srs_element"]

log = logging.getLogger(__name__)


@dataclass
class ProjectLayer:
    """One layer of the project. ``source`` is relative to the project file's folder."""

    name: str
    kind: str  # "vector" | "raster"
    source: str
    provider: str  # "ogr" | "gdal"
    style: Style
    crs: Any
    extent: tuple[float, float, float, float]
    group: str
    title: str = ""
    geometry: str = ""  # Point | Line | Polygon (vectors)
    wkb_type: str = ""
    visible: bool = True

    @property
    def layer_id(self) -> str:
        h = hashlib.sha1(f"{self.group}/{self.name}/{self.source}".encode()).hexdigest()[:12]
        return f"{self.name}_{h}"


def srs_element(crs: Any) -> ET.Element:
    """``<spatialrefsys>`` for a pyproj-readable CRS (WKT2 + authid + proj string)."""
    from pyproj import CRS

    c = CRS.from_user_input(crs)
    auth = c.to_authority()
    e = ET.Element("spatialrefsys", {"nativeFormat": "Wkt"})
    ET.SubElement(e, "wkt").text = c.to_wkt()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "you will likely lose information": it is informative only
        proj4 = c.to_proj4() or ""
    ET.SubElement(e, "proj4").text = proj4
    ET.SubElement(e, "srsid").text = "0"
    ET.SubElement(e, "srid").text = auth[1] if auth else "0"
    ET.SubElement(e, "authid").text = f"{auth[0]}:{auth[1]}" if auth else ""
    ET.SubElement(e, "description").text = c.name
    acr = next((t.split("=", 1)[1] for t in proj4.split() if t.startswith("+proj=")), "")
    ET.SubElement(e, "projectionacronym").text = acr
    ET.SubElement(e, "ellipsoidacronym").text = ""
    ET.SubElement(e, "geographicflag").text = "true" if c.is_geographic else "false"
    return e


def _extent(tag: str, ext: Sequence[float]) -> ET.Element:
    e = ET.Element(tag)
    for k, v in zip(("xmin", "ymin", "xmax", "ymax"), ext, strict=True):
        ET.SubElement(e, k).text = repr(float(v))
    return e


def _maplayer(lyr: ProjectLayer) -> ET.Element:
    attrs = {"type": lyr.kind, "styleCategories": "AllStyleCategories", "hasScaleBasedVisibilityFlag": "0",
             "minScale": "100000000", "maxScale": "0", "autoRefreshEnabled": "0", "autoRefreshTime": "0",
             "refreshOnNotifyEnabled": "0", "refreshOnNotifyMessage": ""}
    if lyr.kind == "vector":
        attrs.update({"geometry": lyr.geometry, "wkbType": lyr.wkb_type, "readOnly": "0",
                      "simplifyDrawingHints": "1", "simplifyLocal": "1", "simplifyAlgorithm": "0",
                      "simplifyDrawingTol": "1", "simplifyMaxScale": "1", "symbologyReferenceScale": "-1",
                      "labelsEnabled": "1" if lyr.style.label_field else "0"})
    m = ET.Element("maplayer", attrs)
    m.append(_extent("extent", lyr.extent))
    ET.SubElement(m, "id").text = lyr.layer_id
    ET.SubElement(m, "datasource").text = lyr.source
    ET.SubElement(ET.SubElement(m, "keywordList"), "value").text = ""
    ET.SubElement(m, "layername").text = lyr.title or lyr.name
    ET.SubElement(m, "srs").append(srs_element(lyr.crs))
    if lyr.kind == "vector":
        ET.SubElement(m, "provider", {"encoding": "UTF-8"}).text = lyr.provider
    else:
        ET.SubElement(m, "provider").text = lyr.provider
        nd = ET.SubElement(m, "noData")
        ET.SubElement(nd, "noDataList", {"bandNo": "1", "useSrcNoData": "1"})
    for child in lyr.style.body():
        m.append(child)
    return m


def layer_tree_element(layers: Sequence[ProjectLayer], groups: Sequence[str]) -> ET.Element:
    """The ``<layer-tree-group>`` of ``layers``: one group per name in ``groups`` that has
    layers (top first), each layer in its ``group`` in the order given.

    Parameters
    ----------
    layers : sequence of ProjectLayer
        The layers.
    groups : sequence of str
        Group names, top first.

    Returns
    -------
    xml.etree.ElementTree.Element
        The tree: the project's layer tree, or a print layout legend's own.
    """
    tree = ET.Element("layer-tree-group")
    ET.SubElement(tree, "customproperties")
    for g in groups:
        members = [lyr for lyr in layers if lyr.group == g]
        if not members:
            continue
        ge = ET.SubElement(tree, "layer-tree-group", {"name": g, "checked": "Qt::Checked", "expanded": "1"})
        ET.SubElement(ge, "customproperties")
        for lyr in members:
            le = ET.SubElement(ge, "layer-tree-layer", {
                "id": lyr.layer_id, "name": lyr.title or lyr.name, "source": lyr.source, "providerKey": lyr.provider,
                "checked": "Qt::Checked" if lyr.visible else "Qt::Unchecked", "expanded": "0",
                "legend_exp": "", "patch_size": "-1,-1", "legend_split_behavior": "0"})
            ET.SubElement(le, "customproperties")
    return tree


def write_qgis_project(path: str | Path, layers: Sequence[ProjectLayer], *, title: str, crs: Any,
                       extent: Sequence[float], groups: Sequence[str],
                       time_range: tuple[datetime, datetime] | None = None,
                       time_step_minutes: float = 30.0, layouts: ET.Element | None = None) -> Path:
    """Write a ``.qgz`` (or ``.qgs`` if the suffix says so) holding ``layers``.

    ``groups``: layer-tree group names, top first; each layer goes in its ``group`` in the
    order given (the first layer of a group is drawn on top). ``time_range``: the Temporal
    Controller's range (UTC), stepped every ``time_step_minutes``. ``layouts``: a
    ``<Layouts>`` element (print layouts, :func:`geofire.export.qgis_layout.layout_element`).
    """
    dst = Path(path)
    now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S")
    root = ET.Element("qgis", {"projectname": title, "version": QGIS_VERSION, "saveUser": "geofire",
                               "saveUserFull": "geofire", "saveDateTime": now})
    ET.SubElement(root, "homePath", {"path": ""})
    ET.SubElement(root, "title").text = title
    ET.SubElement(root, "transaction", {"mode": "Disabled"})
    ET.SubElement(root, "projectFlags", {"set": ""})
    ET.SubElement(root, "projectCrs").append(srs_element(crs))
    tree = layer_tree_element(layers, groups)
    root.append(tree)
    ET.SubElement(tree, "custom-order", {"enabled": "0"})
    ET.SubElement(root, "relations")
    canvas = ET.SubElement(root, "mapcanvas", {"name": "theMapCanvas", "annotationsVisible": "1"})
    ET.SubElement(canvas, "units").text = "meters"
    canvas.append(_extent("extent", extent))
    ET.SubElement(canvas, "rotation").text = "0"
    ET.SubElement(canvas, "destinationsrs").append(srs_element(crs))
    ET.SubElement(canvas, "rendermaptile").text = "0"
    ET.SubElement(canvas, "expressionContextScope")
    pl = ET.SubElement(root, "projectlayers")
    for lyr in layers:
        pl.append(_maplayer(lyr))
    props = ET.SubElement(root, "properties")
    paths = ET.SubElement(props, "Paths")
    ET.SubElement(paths, "Absolute", {"type": "bool"}).text = "false"
    meas = ET.SubElement(props, "Measurement")
    ET.SubElement(meas, "DistanceUnits", {"type": "QString"}).text = "meters"
    ET.SubElement(meas, "AreaUnits", {"type": "QString"}).text = "m2"
    srs = ET.SubElement(props, "SpatialRefSys")
    ET.SubElement(srs, "ProjectionsEnabled", {"type": "int"}).text = "1"
    view = ET.SubElement(root, "ProjectViewSettings", {"UseProjectScales": "0", "rotation": "0"})
    dve = ET.SubElement(view, "DefaultViewExtent", {k: repr(float(v)) for k, v in
                                                    zip(("xmin", "ymin", "xmax", "ymax"), extent, strict=True)})
    dve.append(srs_element(crs))
    if time_range is not None:
        ts = ET.SubElement(root, "ProjectTimeSettings", {"timeStep": f"{time_step_minutes:g}", "timeStepUnit": "min",
                                                         "frameRate": "1", "cumulativeTemporalRange": "0"})
        tr = ET.SubElement(ts, "TemporalRange")
        fmt = "%Y-%m-%dT%H:%M:%SZ"
        ET.SubElement(tr, "start").text = time_range[0].astimezone(UTC).strftime(fmt)
        ET.SubElement(tr, "end").text = time_range[1].astimezone(UTC).strftime(fmt)
    if layouts is not None:
        root.append(layouts)
    ET.indent(root, space=" ")
    xml = "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(root, encoding="unicode")
    with atomic_output(dst) as tmp:
        if dst.suffix.lower() == ".qgs":
            tmp.write_text(xml, encoding="utf-8")
        else:
            with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                info = zipfile.ZipInfo(dst.stem + ".qgs", date_time=(2020, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, xml.encode("utf-8"))
    log.info("wrote %s (%d layers)", dst, len(layers))
    return dst
