"""QGIS styles (QML) for geofire's layers, in the colours of the paper.

Liu & Szirányi (2023, Sec. II.B and IV.B, Figs. 1, 7-10): "the green road represents the road
in good condition, the white road represents the road in poor condition, the blue circle
represents the user's starting location, the yellow circle represents the user's destination,
the red area represents the spread of the fire over time, and the red line is the result of the
final dynamic best path planning". The styles follow that: roads categorised by ``condition``
(good = green, poor = white with a grey casing so it shows on a white canvas), fire polygons
red, isochrones graded by time (dark red = soon, pale yellow = later; ColorBrewer YlOrRd,
Harrower & Brewer 2003), routes a red line starting in a blue circle and labelled with the ETA,
shelters yellow circles.

The QML is written by hand (no PyQGIS needed) in the QGIS 3 format: symbol-layer properties are
written both as ``<Option type="Map">`` (QGIS >= 3.26 reads these) and as ``<prop k v>``
(what QGIS 3.22 reads), so the same style opens in QGIS 3.22 LTR and later. Time layers carry a
``<temporal>`` element (QgsVectorLayerTemporalProperties) so the Temporal Controller animates
them. ``tests/qgis/check_run.py`` loads every style in a real QGIS.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from geofire import layers as L

__all__ = [
    "PALETTE",
    "Style",
    "vector_style",
    "raster_style",
    "qml_document",
    "ETA_LABEL_FIELD",
]

QGIS_VERSION = "3.22.16-Białowieża"
ETA_LABEL_FIELD = "eta_label"
#: Trigger points are labelled only on maps of 1:50 000 or larger: on an overview, hundreds of
#: "leave by" times hide the map (the points and their popups / attributes stay).
TRIGGER_LABEL_SCALE = 50_000.0

#: Colours (R, G, B, A) after the paper's figures.
PALETTE: dict[str, tuple[int, int, int, int]] = {
    "road_good": (26, 170, 50, 255),      # green road: good condition
    "road_poor": (255, 255, 255, 255),    # white road: poor condition
    "road_casing": (110, 110, 110, 255),  # grey casing around white roads
    "road_other": (150, 150, 150, 255),
    "fire": (230, 20, 20, 210),           # red area: fire
    "fire_outline": (140, 0, 0, 255),
    "burned": (90, 30, 20, 150),
    "smoke": (150, 150, 160, 110),
    "route": (0, 60, 220, 255),           # blue line: the route (apart from the fire's reds and yellows)
    "route_static": (110, 160, 255, 255), # the route planned without fire (dashed)
    "start": (20, 90, 255, 255),          # blue circle: start
    "shelter": (255, 215, 0, 255),        # yellow circle: destination / shelter
    "trigger": (255, 140, 0, 255),
    "node": (60, 60, 60, 255),
    "plume": (90, 90, 90, 255),
}

#: YlOrRd (ColorBrewer, 7 classes), dark red first (= earliest arrival).
YLORRD = [(128, 0, 38), (189, 0, 38), (227, 26, 28), (252, 78, 42), (253, 141, 60), (254, 178, 76), (254, 217, 118)]
RDYLGN = [(215, 25, 28), (253, 174, 97), (255, 255, 191), (166, 217, 106), (26, 150, 65)]


def _c(rgba: Sequence[int]) -> str:
    r, g, b, *a = rgba
    return f"{int(r)},{int(g)},{int(b)},{int(a[0]) if a else 255}"


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in rgb[:3]))


# ---- symbols --------------------------------------------------------------------------------


@dataclass
class SymbolLayer:
    """One QGIS symbol layer (``QgsSymbolLayer``): its class and properties.

    The first field, ``cls`` (str), is the symbol-layer class: ``SimpleFill``, ``SimpleLine``,
    ``SimpleMarker`` or ``MarkerLine``.

    Parameters
    ----------
    props : dict of str to str
        Its properties, as QGIS writes them.
    sub : Symbol or None, optional
        The sub-symbol (the markers of a ``MarkerLine``).
    """

    cls: str
    props: dict[str, str]
    sub: Symbol | None = None


@dataclass
class Symbol:
    """A QGIS symbol: symbol layers drawn bottom to top.

    Parameters
    ----------
    kind : str
        ``fill``, ``line`` or ``marker``.
    layers : list of SymbolLayer
        The symbol layers, bottom first.
    alpha : float, optional
        Opacity, 0 (transparent) to 1.
    """

    kind: str  # fill | line | marker
    layers: list[SymbolLayer]
    alpha: float = 1.0

    def xml(self, name: str) -> ET.Element:
        """The ``<symbol>`` element.

        Parameters
        ----------
        name : str
            The symbol's name (its key in the renderer: ``0``, ``1``, ...).

        Returns
        -------
        xml.etree.ElementTree.Element
            The element, sub-symbols included.
        """
        s = ET.Element("symbol", {"type": self.kind, "name": name, "alpha": f"{self.alpha:g}",
                                  "clip_to_extent": "1", "force_rhr": "0", "frame_rate": "10",
                                  "is_animated": "0"})
        s.append(_dd_props("data_defined_properties"))
        for i, lay in enumerate(self.layers):
            e = ET.SubElement(s, "layer", {"class": lay.cls, "enabled": "1", "pass": "0", "locked": "0"})
            opt = ET.SubElement(e, "Option", {"type": "Map"})
            for k, v in lay.props.items():
                ET.SubElement(opt, "Option", {"type": "QString", "name": k, "value": str(v)})
            for k, v in lay.props.items():
                ET.SubElement(e, "prop", {"k": k, "v": str(v)})
            e.append(_dd_props("data_defined_properties"))
            if lay.sub is not None:
                e.append(lay.sub.xml(f"@{name}@{i}"))
        return s


def _dd_props(tag: str) -> ET.Element:
    e = ET.Element(tag)
    o = ET.SubElement(e, "Option", {"type": "Map"})
    ET.SubElement(o, "Option", {"type": "QString", "name": "name", "value": ""})
    ET.SubElement(o, "Option", {"name": "properties"})
    ET.SubElement(o, "Option", {"type": "QString", "name": "type", "value": "collection"})
    return e


def simple_fill(color: Sequence[int], outline: Sequence[int], width: float = 0.3, style: str = "solid") -> SymbolLayer:
    """A ``SimpleFill`` symbol layer.

    Parameters
    ----------
    color, outline : sequence of int
        Fill and outline colour, (R, G, B[, A]) 0-255.
    width : float, optional
        Outline width (mm).
    style : str, optional
        Fill style (``solid``, ``no``, ``b_diagonal``, ...).

    Returns
    -------
    SymbolLayer
        The symbol layer.
    """
    return SymbolLayer("SimpleFill", {
        "border_width_map_unit_scale": "3x:0,0,0,0,0,0", "color": _c(color), "joinstyle": "bevel",
        "offset": "0,0", "offset_map_unit_scale": "3x:0,0,0,0,0,0", "offset_unit": "MM",
        "outline_color": _c(outline), "outline_style": "solid", "outline_width": f"{width:g}",
        "outline_width_unit": "MM", "style": style})


def simple_line(color: Sequence[int], width: float, penstyle: str = "solid") -> SymbolLayer:
    """A ``SimpleLine`` symbol layer with round caps and joins.

    Parameters
    ----------
    color : sequence of int
        Line colour, (R, G, B[, A]) 0-255.
    width : float
        Line width (mm).
    penstyle : str, optional
        ``solid``, ``dash``, ``dot``, ...

    Returns
    -------
    SymbolLayer
        The symbol layer.
    """
    return SymbolLayer("SimpleLine", {
        "capstyle": "round", "joinstyle": "round", "line_color": _c(color), "line_style": penstyle,
        "line_width": f"{width:g}", "line_width_unit": "MM", "offset": "0", "offset_unit": "MM",
        "use_custom_dash": "0", "customdash": "5;2", "customdash_unit": "MM",
        "draw_inside_polygon": "0", "ring_filter": "0", "width_map_unit_scale": "3x:0,0,0,0,0,0"})


def simple_marker(color: Sequence[int], size: float, shape: str = "circle",
                  outline: Sequence[int] = (35, 35, 35, 255), outline_width: float = 0.4,
                  angle: float = 0.0) -> SymbolLayer:
    """A ``SimpleMarker`` symbol layer.

    Parameters
    ----------
    color : sequence of int
        Fill colour, (R, G, B[, A]) 0-255.
    size : float
        Diameter (mm).
    shape : str, optional
        QGIS marker shape (``circle``, ``star``, ``triangle``, ``cross2``, ``filled_arrowhead``, ...).
    outline : sequence of int, optional
        Outline colour, (R, G, B[, A]) 0-255.
    outline_width : float, optional
        Outline width (mm).
    angle : float, optional
        Rotation (degrees clockwise).

    Returns
    -------
    SymbolLayer
        The symbol layer.
    """
    return SymbolLayer("SimpleMarker", {
        "angle": f"{angle:g}", "color": _c(color), "horizontal_anchor_point": "1", "joinstyle": "bevel",
        "name": shape, "offset": "0,0", "offset_unit": "MM", "outline_color": _c(outline),
        "outline_style": "solid", "outline_width": f"{outline_width:g}", "outline_width_unit": "MM",
        "scale_method": "diameter", "size": f"{size:g}", "size_unit": "MM", "vertical_anchor_point": "1"})


def marker_line(marker: Symbol, placement: str) -> SymbolLayer:
    """Markers on a line (a ``MarkerLine`` symbol layer, markers rotated with the line).

    Parameters
    ----------
    marker : Symbol
        The marker symbol.
    placement : str
        ``firstvertex``, ``lastvertex``, ``interval`` (every 12 mm) or ``centralpoint``.

    Returns
    -------
    SymbolLayer
        The symbol layer.

    Raises
    ------
    KeyError
        An unknown ``placement``.
    """
    new = {"firstvertex": "FirstVertex", "lastvertex": "LastVertex", "interval": "Interval",
           "centralpoint": "CentralPoint"}[placement]
    return SymbolLayer("MarkerLine", {
        "average_angle_length": "4", "average_angle_unit": "MM", "interval": "12", "interval_unit": "MM",
        "offset": "0", "offset_along_line": "0", "offset_along_line_unit": "MM", "offset_unit": "MM",
        "placement": placement, "placements": new, "ring_filter": "0", "rotate": "1"}, sub=marker)


def fill_symbol(color: Sequence[int], outline: Sequence[int], width: float = 0.3) -> Symbol:
    """A fill symbol of one :func:`simple_fill` layer (solid fill).

    Parameters
    ----------
    color, outline, width : sequence of int, sequence of int, float
        Fill colour, outline colour (R, G, B[, A] 0-255) and outline width (mm), as for
        :func:`simple_fill`.

    Returns
    -------
    Symbol
        The symbol.
    """
    return Symbol("fill", [simple_fill(color, outline, width)])


def marker_symbol(color: Sequence[int], size: float, shape: str = "circle", **kw: Any) -> Symbol:
    """A marker symbol of one :func:`simple_marker` layer.

    Parameters
    ----------
    color, size, shape : sequence of int, float, str
        Fill colour (R, G, B[, A] 0-255), diameter (mm) and QGIS marker shape, as for
        :func:`simple_marker`.
    **kw : Any
        ``outline``, ``outline_width`` and ``angle`` of :func:`simple_marker`.

    Returns
    -------
    Symbol
        The symbol.
    """
    return Symbol("marker", [simple_marker(color, size, shape, **kw)])


# ---- renderers ------------------------------------------------------------------------------


def _renderer_base(kind: str, **attrs: str) -> ET.Element:
    return ET.Element("renderer-v2", {"type": kind, "forceraster": "0", "symbollevels": "0",
                                      "enableorderby": attrs.pop("enableorderby", "0"),
                                      "referencescale": "-1", **attrs})


def single_symbol(sym: Symbol) -> ET.Element:
    """A single-symbol renderer.

    Parameters
    ----------
    sym : Symbol
        The symbol every feature gets.

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<renderer-v2 type="singleSymbol">`` element.
    """
    r = _renderer_base("singleSymbol")
    ET.SubElement(r, "symbols").append(sym.xml("0"))
    ET.SubElement(r, "rotation")
    ET.SubElement(r, "sizescale")
    return r


def categorized(attr: str, cats: Sequence[tuple[Any, str, Symbol]], source: Symbol) -> ET.Element:
    """A categorised renderer: one symbol per value of a field.

    Parameters
    ----------
    attr : str
        The field.
    cats : sequence of (value, str, Symbol)
        Per category: the value (bool, int, float or str), its legend label and its symbol.
    source : Symbol
        The renderer's source symbol (what QGIS starts new categories from).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<renderer-v2 type="categorizedSymbol">`` element.
    """
    r = _renderer_base("categorizedSymbol", attr=attr)
    ce = ET.SubElement(r, "categories")
    se = ET.SubElement(r, "symbols")
    for i, (value, label, sym) in enumerate(cats):
        ET.SubElement(ce, "category", {"render": "true", "symbol": str(i), "value": _cat_value(value),
                                       "label": label, "type": _cat_type(value)})
        se.append(sym.xml(str(i)))
    ET.SubElement(r, "source-symbol").append(source.xml("0"))
    ET.SubElement(r, "rotation")
    ET.SubElement(r, "sizescale")
    return r


def _cat_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def _cat_type(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "double"
    return "string"


def graduated(attr: str, ranges: Sequence[tuple[float, float, str, Symbol]], source: Symbol,
              order_desc: bool = False) -> ET.Element:
    """A graduated renderer: one symbol per value range of a numeric field.

    Parameters
    ----------
    attr : str
        The numeric field.
    ranges : sequence of (float, float, str, Symbol)
        Per class: lower and upper bound (in the field's unit), legend label and symbol.
    source : Symbol
        The renderer's source symbol.
    order_desc : bool, optional
        Draw features in descending order of ``attr`` (so the lowest values end up on top).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<renderer-v2 type="graduatedSymbol">`` element.
    """
    r = _renderer_base("graduatedSymbol", attr=attr, graduatedMethod="GraduatedColor",
                       enableorderby="1" if order_desc else "0")
    re_ = ET.SubElement(r, "ranges")
    se = ET.SubElement(r, "symbols")
    for i, (lo, hi, label, sym) in enumerate(ranges):
        ET.SubElement(re_, "range", {"render": "true", "symbol": str(i), "lower": f"{lo:.6f}",
                                     "upper": f"{hi:.6f}", "label": label})
        se.append(sym.xml(str(i)))
    ET.SubElement(r, "source-symbol").append(source.xml("0"))
    ET.SubElement(r, "mode", {"name": "equal"})
    cm = ET.SubElement(r, "classificationMethod", {"id": "EqualInterval"})
    ET.SubElement(cm, "symmetricMode", {"enabled": "0", "symmetrypoint": "0", "astride": "0"})
    ET.SubElement(cm, "labelFormat", {"format": "%1 - %2", "labelprecision": "0", "trimtrailingzeroes": "1"})
    ET.SubElement(r, "rotation")
    ET.SubElement(r, "sizescale")
    if order_desc:
        ob = ET.SubElement(r, "orderby")
        ET.SubElement(ob, "orderByClause", {"asc": "0", "nullsFirst": "0"}).text = f'"{attr}"'
    return r


def simple_labeling(field_or_expr: str, *, is_expression: bool = False, placement: int = 0,
                    color: Sequence[int] = (0, 0, 0, 255), size: float = 9.0, bold: bool = False,
                    dist_mm: float = 1.5, show_all: bool = False, priority: int = 5,
                    hide_beyond: float = 0.0) -> ET.Element:
    """Simple labelling (``QgsPalLayerSettings``) as XML: DejaVu Sans with a white buffer.

    Parameters
    ----------
    field_or_expr : str
        The field to label with, or a QGIS expression.
    is_expression : bool, optional
        ``field_or_expr`` is an expression.
    placement : int, optional
        QGIS placement mode: 0 around the point, 2 along the line (parallel).
    color : sequence of int, optional
        Text colour, (R, G, B[, A]) 0-255.
    size : float, optional
        Font size (points).
    bold : bool, optional
        Bold text.
    dist_mm : float, optional
        Distance of the label from the feature (mm).
    show_all : bool, optional
        Draw even labels that collide (else QGIS drops colliding ones).
    priority : int, optional
        Label priority, 0 (low) to 10 (high).
    hide_beyond : float, optional
        Scale denominator: no labels on maps smaller in scale than 1:``hide_beyond`` (0:
        labels at every scale).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<labeling type="simple">`` element.
    """
    lab = ET.Element("labeling", {"type": "simple"})
    st = ET.SubElement(lab, "settings", {"calloutType": "simple"})
    st.append(_text_style(field_or_expr, is_expression, color, size, bold))
    ET.SubElement(st, "text-format", {"wrapChar": "", "autoWrapLength": "0", "useMaxLineLengthForAutoWrap": "1",
                                      "multilineAlign": "0", "addDirectionSymbol": "0", "formatNumbers": "0",
                                      "decimals": "3", "plussign": "0", "reverseDirectionSymbol": "0",
                                      "placeDirectionSymbol": "0", "leftDirectionSymbol": "<",
                                      "rightDirectionSymbol": ">"})
    st.append(_label_placement(placement, dist_mm, priority))
    ET.SubElement(st, "rendering", {
        "drawLabels": "1", "obstacle": "1", "obstacleFactor": "1", "obstacleType": "1",
        # the names are QGIS 2's (scaleMax = the most zoomed-out scale denominator with labels)
        "scaleVisibility": "1" if hide_beyond > 0 else "0", "scaleMin": "0", "scaleMax": f"{hide_beyond:g}",
        "fontLimitPixelSize": "0", "fontMinPixelSize": "3",
        "fontMaxPixelSize": "10000",
        "upsidedownLabels": "0", "limitNumLabels": "0", "maxNumLabels": "2000", "mergeLines": "0",
        "minFeatureSize": "0", "displayAll": "1" if show_all else "0", "labelPerPart": "0", "zIndex": "0",
        "unplacedVisibility": "0"})
    st.append(_dd_props("dd_properties"))
    return lab


def _text_style(field_or_expr: str, is_expression: bool, color: Sequence[int], size: float,
                bold: bool) -> ET.Element:
    """The ``<text-style>`` of a label: the text, its font and a white buffer."""
    ts = ET.Element("text-style", {
        "fieldName": field_or_expr, "isExpression": "1" if is_expression else "0",
        "fontFamily": "DejaVu Sans", "fontSize": f"{size:g}", "fontSizeUnit": "Point",
        "fontWeight": "75" if bold else "50", "fontItalic": "0", "fontUnderline": "0", "fontStrikeout": "0",
        "namedStyle": "Bold" if bold else "Book", "textColor": _c(color), "textOpacity": "1",
        "blendMode": "0", "multilineHeight": "1", "previewBkgrdColor": "255,255,255,255",
        "allowHtml": "0", "capitalization": "0", "fontLetterSpacing": "0", "fontWordSpacing": "0",
        "fontKerning": "1", "useSubstitutions": "0", "fontSizeMapUnitScale": "3x:0,0,0,0,0,0",
        "legendString": "Aa", "textOrientation": "horizontal"})
    ET.SubElement(ts, "families")
    ET.SubElement(ts, "text-buffer", {
        "bufferDraw": "1", "bufferSize": "0.8", "bufferSizeUnits": "MM", "bufferColor": "255,255,255,255",
        "bufferOpacity": "0.9", "bufferJoinStyle": "128", "bufferNoFill": "1", "bufferBlendMode": "0",
        "bufferSizeMapUnitScale": "3x:0,0,0,0,0,0"})
    ET.SubElement(ts, "background", {"shapeDraw": "0"})
    ET.SubElement(ts, "shadow", {"shadowDraw": "0"})
    ET.SubElement(ts, "dd_properties")
    ET.SubElement(ts, "substitutions")
    return ts


def _label_placement(placement: int, dist_mm: float, priority: int) -> ET.Element:
    """The ``<placement>`` of a label: mode, distance from the feature (mm) and priority."""
    return ET.Element("placement", {
        "placement": str(placement), "placementFlags": "10", "dist": f"{dist_mm:g}", "distUnits": "MM",
        "offsetType": "0", "quadOffset": "4", "priority": str(priority), "repeatDistance": "0",
        "repeatDistanceUnits": "MM",
        "maxCurvedCharAngleIn": "25", "maxCurvedCharAngleOut": "-25", "centroidWhole": "0", "centroidInside": "0",
        "fitInPolygonOnly": "0", "overrunDistance": "0", "overrunDistanceUnit": "MM", "lineAnchorPercent": "0.5",
        "lineAnchorType": "0", "geometryGenerator": "", "geometryGeneratorEnabled": "0",
        "geometryGeneratorType": "PointGeometry",
        "layerType": "LineGeometry" if placement in (2, 3) else "PointGeometry", "xOffset": "0", "yOffset": "0",
        "offsetUnits": "MM", "rotationAngle": "0", "preserveRotation": "1",
        "predefinedPositionOrder": "TR,TL,BR,BL,R,L,TSR,BSR"})


def temporal_element(start_field: str | None, *, end_field: str | None = None, accumulate: bool = True) -> ET.Element:
    """Temporal properties of a vector layer (``QgsVectorLayerTemporalProperties``).

    Mode 1 is an instant from one field, mode 2 start and end fields; without a start field the
    element is disabled (mode 0).

    Parameters
    ----------
    start_field : str or None
        The (start) time field; None disables the temporal properties.
    end_field : str or None, optional
        The end time field (mode 2).
    accumulate : bool, optional
        A feature stays visible from its time on.

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<temporal>`` element.
    """
    enabled = start_field is not None
    mode = "2" if end_field else "1"
    t = ET.Element("temporal", {
        "enabled": "1" if enabled else "0", "mode": mode if enabled else "0",
        "startField": start_field or "", "endField": end_field or "", "startExpression": "", "endExpression": "",
        "durationField": "", "durationUnit": "min", "fixedDuration": "0",
        "accumulate": "1" if accumulate else "0", "limitMode": "0"})
    fr = ET.SubElement(t, "fixedRange")
    ET.SubElement(fr, "start")
    ET.SubElement(fr, "end")
    return t


# ---- documents ------------------------------------------------------------------------------


@dataclass
class Style:
    """A layer style: the QML text plus what it promises (for checks and the project file).

    Parameters
    ----------
    qml : str
        The QML document.
    renderer : str
        The renderer type (``singleSymbol``, ``categorizedSymbol``, ``paletted``, ...).
    description : str
        A one-line description (the layer title in the project).
    temporal_field : str or None, optional
        The time field the Temporal Controller animates.
    label_field : str or None, optional
        The field the labels show.
    extras : dict, optional
        What the renderer drew: ``classes`` and ``colours`` (graduated), ``categories``
        (value -> label).
    """

    qml: str
    renderer: str
    description: str
    temporal_field: str | None = None
    label_field: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def body(self) -> list[ET.Element]:
        """The elements inside ``<qgis>``, for embedding in a ``<maplayer>`` of a project.

        Returns
        -------
        list of xml.etree.ElementTree.Element
            The children of the QML's root element.
        """
        root = ET.fromstring(self.qml.split("\n", 1)[1] if self.qml.startswith("<!DOCTYPE") else self.qml)
        return list(root)


def qml_document(children: Iterable[ET.Element], *, labels: bool = False) -> str:
    """A QML document (QGIS 3 style file) of the given elements.

    Parameters
    ----------
    children : iterable of xml.etree.ElementTree.Element
        The elements inside ``<qgis>`` (renderer, labelling, ...).
    labels : bool, optional
        Labels are enabled.

    Returns
    -------
    str
        The indented document with its DOCTYPE line.
    """
    root = ET.Element("qgis", {"version": QGIS_VERSION, "styleCategories": "AllStyleCategories",
                               "labelsEnabled": "1" if labels else "0"})
    for ch in children:
        root.append(ch)
    ET.indent(root, space=" ")
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(root, encoding="unicode")


def _simple(tag: str, text: str) -> ET.Element:
    e = ET.Element(tag)
    e.text = text
    return e


_GEOM_CODE = {"Point": "0", "MultiPoint": "0", "LineString": "1", "MultiLineString": "1",
              "Polygon": "2", "MultiPolygon": "2"}


def _geometry_kind(gdf: Any) -> str:
    types = {t for t in gdf.geometry.geom_type.dropna().unique()}
    for t in ("Polygon", "MultiPolygon"):
        if t in types:
            return "fill"
    for t in ("LineString", "MultiLineString"):
        if t in types:
            return "line"
    return "marker"


def _generic_symbol(kind: str, color: Sequence[int]) -> Symbol:
    if kind == "fill":
        return fill_symbol(color, tuple(max(0, c - 80) for c in color[:3]) + (255,))
    if kind == "line":
        return Symbol("line", [simple_line(color, 0.6)])
    return marker_symbol(color, 2.5)


def _condition_colour(value: Any) -> tuple[str, Symbol]:
    s = str(value).lower()
    if "good" in s:
        return "good road", Symbol("line", [simple_line(PALETTE["road_good"], 0.9)])
    if "poor" in s or "bad" in s:
        return "poor road", Symbol("line", [simple_line(PALETTE["road_casing"], 1.1),
                                            simple_line(PALETTE["road_poor"], 0.7)])
    if "closed" in s or "burn" in s or "fire" in s:
        return f"{value} road", Symbol("line", [simple_line(PALETTE["fire_outline"], 0.9, "dash")])
    return f"{value}", Symbol("line", [simple_line(PALETTE["road_other"], 0.7)])


def _time_classes(values: Sequence[float], unit: str = "min") -> list[tuple[float, float, str]]:
    vals = sorted({float(v) for v in values if v is not None and math.isfinite(float(v))})
    if not vals:
        return []
    if len(vals) <= len(YLORRD):
        out, lo = [], min(0.0, vals[0])
        for v in vals:
            out.append((lo, v, f"by {v:g} {unit}"))
            lo = v
        return out
    lo, hi = vals[0], vals[-1]
    n = len(YLORRD)
    edges = [lo + (hi - lo) * i / n for i in range(n + 1)]
    return [(edges[i], edges[i + 1], f"{edges[i]:.0f} - {edges[i + 1]:.0f} {unit}") for i in range(n)]


@dataclass
class _LayerLook:
    """What a layer's builder decides: renderer, description, optional labels and time field."""

    renderer: ET.Element
    description: str
    temporal_field: str | None = None
    temporal_end_field: str | None = None  # set: a feature shows from its start to its end time only
    labeling: ET.Element | None = None
    label_field: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)


def _active_fire_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    return _LayerLook(single_symbol(fill_symbol(PALETTE["fire"], PALETTE["fire_outline"], 0.4)), "Active fire (red)",
                      temporal_field="observed_at" if "observed_at" in cols else None)


def _burned_area_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    return _LayerLook(single_symbol(Symbol("fill", [simple_fill(PALETTE["burned"], (60, 20, 10, 255), 0.3)])),
                      "Burned area")


#: USGS dNBR severity classes 3..6 (low .. high): the usual green-yellow-orange-red of burn
#: severity maps (MTBS), so a map reader knows them at a glance
SEVERITY_COLOURS: dict[int, tuple[tuple[int, int, int, int], str]] = {
    0: ((26, 152, 80, 255), "enhanced regrowth, high"), 1: ((145, 207, 96, 255), "enhanced regrowth, low"),
    2: ((217, 217, 217, 0), "unburned"), 3: ((255, 255, 178, 220), "low severity"),
    4: ((254, 204, 92, 220), "moderate-low severity"), 5: ((253, 141, 60, 220), "moderate-high severity"),
    6: ((189, 0, 38, 230), "high severity")}


def _burn_severity_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    cats = [(c, label, Symbol("fill", [simple_fill(col, (60, 20, 10, 255), 0.2)]))
            for c, (col, label) in SEVERITY_COLOURS.items() if c >= 3]
    return _LayerLook(categorized("severity_class", cats, cats[-1][2]), "Burn severity (USGS dNBR classes)")


def _smoke_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    return _LayerLook(single_symbol(Symbol("fill", [simple_fill(PALETTE["smoke"], (110, 110, 120, 180), 0.2)])),
                      "Smoke")


def _fire_source_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    star = marker_symbol(PALETTE["fire"][:3] + (255,), 5.0, "star", outline=(255, 230, 0, 255))
    return _LayerLook(single_symbol(star), "Fire source (red star)")


def _plume_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    if kind == "line":
        head = marker_symbol(PALETTE["plume"], 3.0, "filled_arrowhead", outline=PALETTE["plume"])
        sym = Symbol("line", [simple_line(PALETTE["plume"], 0.6, "dash"), marker_line(head, "lastvertex")])
    else:
        sym = Symbol("fill", [simple_fill((120, 120, 130, 80), PALETTE["plume"], 0.3)])
    return _LayerLook(single_symbol(sym), "Smoke plume direction")


def _isochrones_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Graded by arrival time (YlOrRd, dark red = soon) when a minutes column has values."""
    attr = "minutes" if "minutes" in cols else next((c for c in cols if c.endswith("_min")), None)
    classes = _time_classes(list(gdf[attr]) if attr else [])
    look = _LayerLook(single_symbol(fill_symbol(PALETTE["fire"], PALETTE["fire_outline"])),
                      "Fire isochrones (graded by arrival time)",
                      temporal_field="valid_at" if "valid_at" in cols else None)
    if attr and classes:
        colours = [YLORRD[min(i * len(YLORRD) // len(classes), len(YLORRD) - 1)] for i in range(len(classes))]
        ranges = [(lo, hi, label, fill_symbol(col + (120,), (120, 0, 0, 255), 0.25))
                  for (lo, hi, label), col in zip(classes, colours, strict=True)]
        look.renderer = graduated(attr, ranges, fill_symbol(YLORRD[0] + (170,), (120, 0, 0, 255)), order_desc=True)
        look.extras = {"classes": [(lo, hi) for lo, hi, _ in classes], "colours": [_hex(c) for c in colours]}
    return look


def _road_edges_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Categorised by ``condition`` (green good, white poor) when the layer has it."""
    look = _LayerLook(single_symbol(Symbol("line", [simple_line(PALETTE["road_good"], 0.8)])),
                      "Road edges (green good, white poor)")
    if "condition" in cols and len(gdf):
        values = sorted({v for v in gdf["condition"].dropna().unique()}, key=str)
        values = [v.item() if hasattr(v, "item") else v for v in values]
        cats = [(v, *_condition_colour(v)) for v in values]
        look.renderer = categorized("condition", cats, Symbol("line", [simple_line(PALETTE["road_other"], 0.7)]))
        look.extras = {"categories": {str(v): label for v, label, _ in cats}}
    return look


def _road_nodes_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    return _LayerLook(single_symbol(marker_symbol(PALETTE["node"], 1.2, outline=PALETTE["node"], outline_width=0.1)),
                      "Road nodes")


def _route_symbol(color: Sequence[int], pen: str) -> Symbol:
    """A route: a white halo, the line, and a blue circle at its start."""
    start = marker_symbol(PALETTE["start"], 4.0, outline=(255, 255, 255, 255), outline_width=0.5)
    return Symbol("line", [simple_line((255, 255, 255, 200), 1.9), simple_line(color, 1.2, pen),
                           marker_line(start, "firstvertex")])


def _routes_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Red routes; categorised by ``fire_aware`` or ``rank`` when they vary; ETA labels."""
    best = _route_symbol(PALETTE["route"], "solid")
    if "fire_aware" in cols and gdf["fire_aware"].dropna().nunique() > 1:
        renderer = categorized("fire_aware", [
            (True, "route avoiding the fire", _route_symbol(PALETTE["route"], "solid")),
            (False, "route ignoring the fire", _route_symbol(PALETTE["route_static"], "dash"))], best)
    elif "rank" in cols and gdf["rank"].dropna().nunique() > 1:
        ranks = sorted(int(v) for v in gdf["rank"].dropna().unique())
        cats = [(r, "best route" if r == ranks[0] else f"alternative {r}",
                 _route_symbol(PALETTE["route"], "solid") if r == ranks[0] else
                 Symbol("line", [simple_line(PALETTE["route_static"], 0.7, "dash")])) for r in ranks]
        renderer = categorized("rank", cats, best)
    else:
        renderer = single_symbol(best)
    look = _LayerLook(renderer, "Escape routes (blue, labelled with ETA)")
    if ETA_LABEL_FIELD in cols:  # labels that collide are left out, not drawn over each other
        look.labeling = simple_labeling(ETA_LABEL_FIELD, placement=2, color=(0, 40, 140, 255), size=9, bold=True,
                                        priority=9)
        look.label_field = ETA_LABEL_FIELD
    return look


def _shelters_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    look = _LayerLook(single_symbol(marker_symbol(PALETTE["shelter"], 4.5, outline=(40, 40, 40, 255),
                                                  outline_width=0.5)), "Shelters (yellow)")
    name_col = next((c for c in ("name", "shelter_name", "shelter_id") if c in cols), None)
    if name_col:
        look.labeling = simple_labeling(name_col, placement=0, color=(60, 50, 0, 255), size=8, priority=8)
        look.label_field = name_col
    return look


def _trigger_categories(gdf: Any, tri: Symbol) -> list[tuple[Any, str, Symbol]]:
    """One category per ``status`` value; the known ones in their own symbols."""
    look = {"leave before": ("leave before (trigger)", tri),
            "cut off by fire": ("cut off by fire", marker_symbol((150, 0, 0, 255), 3.0, "cross2",
                                                                outline=(150, 0, 0, 255), outline_width=0.6)),
            "not connected to a shelter": ("not connected to a shelter (road network)",
                                           marker_symbol((90, 90, 140, 200), 2.2, "cross2",
                                                         outline=(90, 90, 140, 200), outline_width=0.4)),
            # run folders written before the two reasons were told apart
            "no safe departure": ("no safe departure", marker_symbol((150, 0, 0, 255), 3.0, "cross2",
                                                                    outline=(150, 0, 0, 255), outline_width=0.6)),
            "not threatened": ("not threatened", marker_symbol((170, 170, 170, 160), 1.2, outline=(120, 120, 120, 160),
                                                              outline_width=0.1))}
    values = sorted({str(v) for v in gdf["status"].dropna().unique()})
    return [(v, *look.get(v, (v, marker_symbol((200, 80, 200, 255), 2.0)))) for v in values]


def _trigger_points_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Orange triangles, categorised by ``status`` when present, labelled with the leave-by time."""
    tcol = next((c for c in ("leave_by", "latest_departure", "latest_safe_departure") if c in cols), None)
    tri = marker_symbol(PALETTE["trigger"], 3.5, "triangle", outline=(60, 30, 0, 255))
    by_status = "status" in cols and len(gdf) > 0
    renderer = categorized("status", _trigger_categories(gdf, tri), tri) if by_status else single_symbol(tri)
    look = _LayerLook(renderer, "Trigger points (leave by)")
    if tcol and by_status:
        look.labeling = simple_labeling(
            f"CASE WHEN \"status\" = 'leave before' THEN 'leave by ' || format_date(\"{tcol}\", 'dd MMM HH:mm') "
            "|| ' UTC' END",
            is_expression=True, placement=0, color=(120, 60, 0, 255), size=7, priority=2,
            hide_beyond=TRIGGER_LABEL_SCALE)
    elif tcol:
        look.labeling = simple_labeling(f"'leave by ' || format_date(\"{tcol}\", 'dd MMM HH:mm') || ' UTC'",
                                        is_expression=True, placement=0, color=(120, 60, 0, 255), size=8,
                                        hide_beyond=TRIGGER_LABEL_SCALE)
    look.label_field = tcol
    return look


def _evacuees_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    look = _LayerLook(single_symbol(marker_symbol(PALETTE["start"], 4.0, outline=(255, 255, 255, 255),
                                                  outline_width=0.5)), "People to evacuate (start points, blue)")
    name_col = next((c for c in ("name", "start_id") if c in cols), None)
    if name_col:
        # the status in words, never the raw code (ok, no_safe_route)
        expr = f'"{name_col}"' + (" || CASE WHEN \"status\" = 'ok' THEN '' WHEN \"status\" = 'no_safe_route' "
                                  "THEN ': NO SAFE ROUTE' ELSE ': ' || replace(\"status\", '_', ' ') END"
                                  if "status" in cols else "")
        look.labeling = simple_labeling(expr, is_expression=True, placement=0, color=(10, 50, 160, 255), size=8)
        look.label_field = name_col
    return look


#: Warning order of the evacuation zones: the first zones told to leave darkest (YlOrRd).
_ZONE_ORDER_CLASSES = ((0.5, 1.5, "told to leave 1st"), (1.5, 2.5, "2nd"), (2.5, 4.5, "3rd - 4th"),
                       (4.5, 8.5, "5th - 8th"), (8.5, 1e9, "later"))
#: Road load: mean halted vehicles per road and interval (jam = dark red, free = thin green).
_QUEUE_CLASSES = ((-0.5, 0.5, "free flow (< 0.5 halted)", (26, 150, 65), 0.5),
                  (0.5, 2.0, "0.5 - 2 vehicles halted", (254, 217, 118), 0.9),
                  (2.0, 5.0, "2 - 5 halted", (253, 141, 60), 1.3),
                  (5.0, 20.0, "5 - 20 halted", (227, 26, 28), 1.8),
                  (20.0, 1e9, "jam: > 20 halted", (128, 0, 38), 2.4))


def _evacuation_zones_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Zones graded by their warning order in the recommended plan, labelled with the order and
    the warning time (UTC)."""
    ranges = [(lo, hi, label, fill_symbol(YLORRD[min(2 * i, len(YLORRD) - 1)] + (90,), (90, 0, 30, 255), 0.5))
              for i, (lo, hi, label) in enumerate(_ZONE_ORDER_CLASSES)]
    look = _LayerLook(graduated("order", ranges, ranges[-1][3]) if "order" in cols else
                      single_symbol(fill_symbol((253, 141, 60, 90), (90, 0, 30, 255), 0.5)),
                      "Evacuation zones (warning order of the recommended plan)",
                      temporal_field="warn_at" if "warn_at" in cols else None)
    if "order" in cols:
        expr = "'#' || \"order\"" + (" || CASE WHEN \"warn_at\" IS NULL THEN '' ELSE ' leave ' || "
                                      "format_date(\"warn_at\", 'HH:mm') || ' UTC' END" if "warn_at" in cols else "")
        look.labeling = simple_labeling(expr, is_expression=True, placement=0, color=(90, 0, 30, 255), size=9,
                                        bold=True)
        look.label_field = "order"
    return look


def _road_load_look(gdf: Any, cols: set[str], kind: str) -> _LayerLook:
    """Roads graded by their queue (mean halted vehicles) per interval; shown from ``t_start``
    to ``t_end`` on the Temporal Controller."""
    ranges = [(lo, hi, label, Symbol("line", [simple_line(col + (255,), width)]))
              for lo, hi, label, col, width in _QUEUE_CLASSES]
    timed = "t_start" in cols
    return _LayerLook(graduated("queue", ranges, ranges[0][3]) if "queue" in cols else
                      single_symbol(Symbol("line", [simple_line((227, 26, 28, 255), 1.0)])),
                      "Evacuation traffic (queue per road and interval)",
                      temporal_field="t_start" if timed else None,
                      temporal_end_field="t_end" if timed and "t_end" in cols else None,
                      extras={"classes": [(lo, hi) for lo, hi, *_ in _QUEUE_CLASSES]})


@dataclass(frozen=True)
class _LayerSpec:
    """A geofire layer's style: the geometry kind it has when empty, and its builder."""

    empty_kind: str  # fill | line | marker
    build: Callable[[Any, set[str], str], _LayerLook]  # (gdf, its columns, geometry kind) -> look


_LAYER_STYLES: dict[str, _LayerSpec] = {
    "active_fire": _LayerSpec("fill", _active_fire_look),
    "burned_area": _LayerSpec("fill", _burned_area_look),
    L.BURN_SEVERITY: _LayerSpec("fill", _burn_severity_look),
    "smoke": _LayerSpec("fill", _smoke_look),
    "fire_source": _LayerSpec("marker", _fire_source_look),
    "plume": _LayerSpec("line", _plume_look),
    L.FIRE_ISOCHRONES: _LayerSpec("fill", _isochrones_look),
    L.ROAD_EDGES: _LayerSpec("line", _road_edges_look),
    L.ROAD_NODES: _LayerSpec("marker", _road_nodes_look),
    L.ROUTES: _LayerSpec("line", _routes_look),
    L.SHELTERS: _LayerSpec("marker", _shelters_look),
    L.TRIGGER_POINTS: _LayerSpec("marker", _trigger_points_look),
    L.EVACUEES: _LayerSpec("marker", _evacuees_look),
    L.EVACUATION_ZONES: _LayerSpec("fill", _evacuation_zones_look),
    L.ROAD_LOAD: _LayerSpec("line", _road_load_look),
}


def vector_style(layer: str, gdf: Any) -> Style:
    """The default style of a geofire vector layer.

    Field names, values and geometry type decide categories, classes, labels and temporal
    fields; layers geofire does not know get a plain magenta symbol.

    Parameters
    ----------
    layer : str
        The layer name (``active_fire``, ``road_edges``, ``routes``, ...).
    gdf : GeoDataFrame
        The layer's features (may be empty).

    Returns
    -------
    Style
        The QML document and what it promises (renderer type, description, temporal and
        label fields, and the classes or categories it drew).
    """
    spec = _LAYER_STYLES.get(layer)
    kind = _geometry_kind(gdf) if len(gdf) else (spec.empty_kind if spec else "fill")
    if spec is None:
        look = _LayerLook(single_symbol(_generic_symbol(kind, (200, 80, 200, 200))), layer)
    else:
        look = spec.build(gdf, set(gdf.columns), kind)
    children: list[ET.Element] = []
    if look.temporal_field is not None:
        children.append(temporal_element(look.temporal_field, end_field=look.temporal_end_field,
                                         accumulate=look.temporal_end_field is None))
    children.append(look.renderer)
    if look.labeling is not None:
        children.append(look.labeling)
    children += [_simple("blendMode", "0"), _simple("featureBlendMode", "0"), _simple("layerOpacity", "1"),
                 _simple("layerGeometryType", {"fill": "2", "line": "1", "marker": "0"}[kind])]
    return Style(qml_document(children, labels=look.labeling is not None), look.renderer.get("type", ""),
                 look.description, look.temporal_field, look.label_field, look.extras)


# ---- rasters --------------------------------------------------------------------------------


def _min_max_origin() -> ET.Element:
    m = ET.Element("minMaxOrigin")
    for tag, text in (("limits", "None"), ("extent", "WholeRaster"), ("statAccuracy", "Estimated"),
                      ("cumulativeCutLower", "0.02"), ("cumulativeCutUpper", "0.98"), ("stdDevFactor", "2")):
        ET.SubElement(m, tag).text = text
    return m


def _pipe(renderer: ET.Element) -> ET.Element:
    pipe = ET.Element("pipe")
    pipe.append(renderer)
    ET.SubElement(pipe, "brightnesscontrast", {"brightness": "0", "contrast": "0", "gamma": "1"})
    ET.SubElement(pipe, "huesaturation", {"saturation": "0", "grayscaleMode": "0", "colorizeOn": "0",
                                          "colorizeRed": "255", "colorizeGreen": "128", "colorizeBlue": "128",
                                          "colorizeStrength": "100", "invertColors": "0"})
    ET.SubElement(pipe, "rasterresampler", {"maxOversampling": "2"})
    ET.SubElement(pipe, "resamplingStage").text = "resamplingFilter"
    return pipe


def pseudocolor(stops: Sequence[tuple[float, Sequence[int], str]], *, band: int = 1, opacity: float = 1.0,
                discrete: bool = False) -> ET.Element:
    """A single-band pseudocolour raster renderer.

    Parameters
    ----------
    stops : sequence of (float, sequence of int, str)
        Colour-ramp stops, ascending: value (in the raster's unit), colour (R, G, B[, A])
        0-255 and legend label.
    band : int, optional
        The band (1-based).
    opacity : float, optional
        Layer opacity, 0 to 1.
    discrete : bool, optional
        A discrete ramp (else interpolated).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<rasterrenderer type="singlebandpseudocolor">`` element.
    """
    lo, hi = stops[0][0], stops[-1][0]
    r = ET.Element("rasterrenderer", {"type": "singlebandpseudocolor", "band": str(band), "opacity": f"{opacity:g}",
                                      "alphaBand": "-1", "classificationMin": f"{lo:g}", "classificationMax": f"{hi:g}",
                                      "nodataColor": ""})
    ET.SubElement(r, "rasterTransparency")
    r.append(_min_max_origin())
    sh = ET.SubElement(ET.SubElement(r, "rastershader"), "colorrampshader", {
        "colorRampType": "DISCRETE" if discrete else "INTERPOLATED", "classificationMode": "1", "clip": "0",
        "minimumValue": f"{lo:g}", "maximumValue": f"{hi:g}", "labelPrecision": "2"})
    for v, col, label in stops:
        ET.SubElement(sh, "item", {"value": f"{v:g}", "color": _hex(col), "alpha": str(col[3] if len(col) > 3 else 255),
                                   "label": label})
    return r


def paletted(entries: Sequence[tuple[int, Sequence[int], str]], *, band: int = 1) -> ET.Element:
    """A paletted (unique values) raster renderer.

    Parameters
    ----------
    entries : sequence of (int, sequence of int, str)
        Per class: pixel value, colour (R, G, B[, A]) 0-255 and legend label.
    band : int, optional
        The band (1-based).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<rasterrenderer type="paletted">`` element.
    """
    r = ET.Element("rasterrenderer", {"type": "paletted", "band": str(band), "opacity": "1", "alphaBand": "-1",
                                      "nodataColor": ""})
    ET.SubElement(r, "rasterTransparency")
    r.append(_min_max_origin())
    pal = ET.SubElement(r, "colorPalette")
    for v, col, label in entries:
        ET.SubElement(pal, "paletteEntry", {"value": str(v), "color": _hex(col),
                                            "alpha": str(col[3] if len(col) > 3 else 255), "label": label})
    return r


def multiband(red: int, green: int, blue: int, lo: float, hi: float) -> ET.Element:
    """A multiband colour raster renderer, every band stretched from ``lo`` to ``hi``.

    Parameters
    ----------
    red, green, blue : int
        The bands (1-based) shown in red, green and blue.
    lo, hi : float
        The stretch (in the bands' unit, e.g. reflectance).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``<rasterrenderer type="multibandcolor">`` element.
    """
    r = ET.Element("rasterrenderer", {"type": "multibandcolor", "redBand": str(red), "greenBand": str(green),
                                      "blueBand": str(blue), "opacity": "1", "alphaBand": "-1", "nodataColor": ""})
    ET.SubElement(r, "rasterTransparency")
    r.append(_min_max_origin())
    for tag in ("redContrastEnhancement", "greenContrastEnhancement", "blueContrastEnhancement"):
        ce = ET.SubElement(r, tag)
        ET.SubElement(ce, "minValue").text = f"{lo:g}"
        ET.SubElement(ce, "maxValue").text = f"{hi:g}"
        ET.SubElement(ce, "algorithm").text = "StretchToMinimumMaximum"
    return r


_MASKS = {
    "active_fire": ((230, 20, 20, 255), "active fire"),
    "burned_area": ((90, 30, 20, 200), "burned"),
    "smoke": ((150, 150, 160, 160), "smoke"),
    "road_mask": ((255, 255, 255, 255), "road"),
    "cloud_mask": ((220, 220, 255, 200), "cloud"),
}


def _true_colour(names: list[str]) -> tuple[ET.Element, str]:
    rend = multiband(names.index("B04") + 1, names.index("B03") + 1, names.index("B02") + 1, 0.0, 0.3)
    return rend, "Sentinel-2 true colour (B04, B03, B02)"


def _arrival_ramp(hi: float) -> tuple[ET.Element, str]:
    top = max(hi, 1.0)
    stops = [(top * i / (len(YLORRD) - 1), YLORRD[i], f"{top * i / (len(YLORRD) - 1):.0f} min")
             for i in range(len(YLORRD))]
    return pseudocolor(stops, opacity=0.8), "Fire arrival (minutes since reference time)"


def _agreement_ramp(hi: float) -> tuple[ET.Element, str]:
    top = max(int(round(hi)), 1)
    n = len(YLORRD)
    votes: list[tuple[float, Sequence[int], str]] = [
        (float(v), YLORRD[min(n - 1, (top - v) * (n - 1) // max(top - 1, 1))] + ((0,) if v == 0 else (255,)),
         f"{v} detector{'s' if v != 1 else ''}") for v in range(0, top + 1)]
    return pseudocolor(votes, discrete=False), "Active fire: detectors agreeing"


def _index_ramp(stem: str) -> tuple[ET.Element, str]:
    stops = [(-1.0 + 2.0 * i / (len(RDYLGN) - 1), RDYLGN[i], f"{-1.0 + 2.0 * i / (len(RDYLGN) - 1):.1f}")
             for i in range(len(RDYLGN))]
    return pseudocolor(stops), stem.upper()


def _mask_palette(stem: str) -> tuple[ET.Element, str]:
    base = next((k for k in _MASKS if stem.startswith(k)), stem)
    col, label = _MASKS.get(base, ((200, 80, 200, 255), stem))
    suffix = stem[len(base):].strip("_")
    desc = f"{label.capitalize()} mask" + (f" ({suffix})" if suffix else "")
    return paletted([(0, (0, 0, 0, 0), "none"), (1, col, label)]), desc


def _viridis_ramp(stem: str, lo: float, hi: float) -> tuple[ET.Element, str]:
    viridis = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]
    stops = [(lo + (hi - lo) * i / 4, viridis[i], f"{lo + (hi - lo) * i / 4:.3g}") for i in range(5)]
    return pseudocolor(stops), stem.upper() if len(stem) <= 6 else stem


def _gray(stem: str, lo: float, hi: float) -> tuple[ET.Element, str]:
    rend = ET.Element("rasterrenderer", {"type": "singlebandgray", "grayBand": "1", "opacity": "1",
                                         "alphaBand": "-1", "gradient": "BlackToWhite", "nodataColor": ""})
    ET.SubElement(rend, "rasterTransparency")
    rend.append(_min_max_origin())
    ce = ET.SubElement(rend, "contrastEnhancement")
    ET.SubElement(ce, "minValue").text = f"{lo:g}"
    ET.SubElement(ce, "maxValue").text = f"{hi:g}"
    ET.SubElement(ce, "algorithm").text = "StretchToMinimumMaximum"
    return rend, stem


def raster_style(stem: str, *, dtype: str, vmin: float | None, vmax: float | None,
                 band_names: Sequence[str] = (), count: int = 1) -> Style:
    """The default QML of a raster product.

    Parameters
    ----------
    stem : str
        The product's file stem in ``rasters/`` (``fire_arrival``, ``ndvi``, ``active_fire``, ...).
    dtype : str
        The raster's data type (numpy name, e.g. ``uint8``, ``float32``).
    vmin, vmax : float or None
        The data range (ramps of unknown products span it); None or non-finite: 0 and 1.
    band_names : sequence of str, optional
        Band descriptions; B04, B03 and B02 among three or more bands make a true-colour style.
    count : int, optional
        Number of bands.

    Returns
    -------
    Style
        The QML document, the renderer type and a description.
    """
    lo = 0.0 if vmin is None or not math.isfinite(vmin) else float(vmin)
    hi = 1.0 if vmax is None or not math.isfinite(vmax) or vmax <= lo else float(vmax)
    names = [n.upper() for n in band_names]
    if count >= 3 and all(b in names for b in ("B04", "B03", "B02")):
        rend, desc = _true_colour(names)
    elif stem.startswith("fire_arrival"):
        rend, desc = _arrival_ramp(hi)
    elif stem.startswith("burn_probability"):
        rend = pseudocolor([(0.0, (255, 255, 178, 0), "0"), (0.5, (253, 141, 60, 200), "0.5"),
                            (1.0, (189, 0, 38, 255), "1")], opacity=0.85)
        desc = "Burn probability"
    elif stem == "active_fire_agreement":
        rend, desc = _agreement_ramp(hi)
    elif stem == "burn_severity":
        rend = paletted([(c, col, label) for c, (col, label) in SEVERITY_COLOURS.items()])
        desc = "Burn severity (USGS dNBR classes)"
    elif stem == "pre_fire_date":
        rend, desc = _gray(stem, lo, hi)
        desc = "Date of each pixel's pre-fire view (YYYYMMDD)"
    elif stem in ("ndvi", "uav_ndvi", "nbr", "nbr2", "dnbr", "dnbr2", "rbr") or stem.endswith("ndvi"):
        rend, desc = _index_ramp(stem)
    elif stem == "road_probability":
        rend = pseudocolor([(0.0, (0, 0, 0, 0), "0"), (0.5, (120, 200, 120, 160), "0.5"),
                            (1.0, (26, 170, 50, 255), "1")])
        desc = "Road probability"
    elif stem in _MASKS or (dtype == "uint8" and hi <= 1):
        rend, desc = _mask_palette(stem)
    elif dtype.startswith("float"):
        rend, desc = _viridis_ramp(stem, lo, hi)
    else:
        rend, desc = _gray(stem, lo, hi)
    qml = qml_document([_pipe(rend), _simple("blendMode", "0")])
    return Style(qml, rend.get("type", ""), desc)
