"""The print layout of the QGIS project: one A3 landscape map sheet, written without PyQGIS.

The ``<Layout>`` element follows what QGIS 3.22 writes (``QgsPrintLayout.writeXml``), with only
the attributes geofire sets; QGIS fills in its defaults for the rest when it reads the project.
The sheet (420 x 297 mm, Layout > Layout Manager > "Map" in QGIS):

* title (the place) and a subtitle with the forecast's valid time range and the observation;
* the main map (every visible layer of the project, at the data extent) with a north arrow
  and a scale bar inside its frame, and the SYNTHETIC stamp over it when the inputs are;
* on the right: the legend (filtered by what the map shows, so it matches the map), an inset
  (the main map's frame on a view three times as wide) and the credits.

:func:`geofire.export.qgis_render.export_layout` prints it to ``map.pdf`` and ``map.png``
with a real QGIS where one is installed.
"""

from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

__all__ = ["LAYOUT_NAME", "PAGE_MM", "MapSheet", "default_credits", "fit_extent", "layout_element"]

#: The layout's name in the project (and the one ``export_layout`` prints).
LAYOUT_NAME = "Map"
#: A3 landscape, millimetres.
PAGE_MM = (420.0, 297.0)

# QgsLayoutItemRegistry type ids (QGIS 3.x)
_PAGE, _MAP, _PICTURE, _LABEL, _LEGEND, _SCALEBAR = 65638, 65639, 65640, 65641, 65642, 65646

_MAIN = (10.0, 30.0, 300.0, 251.0)  # x, y, width, height (mm)
_SIDE_X, _SIDE_W = 316.0, 94.0
_FONT = "DejaVu Sans"


@dataclass(frozen=True)
class MapSheet:
    """What the map sheet says.

    Parameters
    ----------
    place : str
        The place, the title of the sheet.
    valid_from, valid_to : datetime
        The forecast's valid time range (UTC), in the subtitle.
    observed_at : datetime or None
        The satellite observation (UTC), in the subtitle when known.
    synthetic : bool
        The inputs are synthetic: the sheet carries the SYNTHETIC stamp.
    credits : str
        The credits line (sources, software, CRS).
    """

    place: str
    valid_from: datetime
    valid_to: datetime
    observed_at: datetime | None
    synthetic: bool
    credits: str

    def subtitle(self) -> str:
        """The subtitle: valid time range (UTC, with the date) and the observation time.

        Returns
        -------
        str
            E.g. ``Fire spread and escape routes, valid 2022-08-24 03:35 to 09:35 UTC``.
        """
        a, b = self.valid_from.astimezone(UTC), self.valid_to.astimezone(UTC)
        end = b.strftime("%H:%M") if b.date() == a.date() else b.strftime("%Y-%m-%d %H:%M")
        text = f"Fire spread and escape routes, valid {a:%Y-%m-%d %H:%M} to {end} UTC"
        if self.observed_at is not None:
            text += f"  ·  satellite observation {self.observed_at.astimezone(UTC):%Y-%m-%d %H:%M} UTC"
        return text


def fit_extent(extent: Sequence[float], width_mm: float, height_mm: float,
               margin: float = 0.04) -> tuple[float, float, float, float]:
    """``extent`` grown to the frame's aspect ratio (and by ``margin`` on each side).

    Parameters
    ----------
    extent : sequence of float
        ``xmin, ymin, xmax, ymax`` in map units.
    width_mm, height_mm : float
        The map frame (mm).
    margin : float, optional
        Fraction of the extent added on each side.

    Returns
    -------
    tuple of float
        The extent, centred on the input, with the frame's aspect ratio.
    """
    x0, y0, x1, y1 = (float(v) for v in extent)
    w, h = max(x1 - x0, 1e-9) * (1 + 2 * margin), max(y1 - y0, 1e-9) * (1 + 2 * margin)
    aspect = width_mm / height_mm
    if w / h < aspect:
        w = h * aspect
    else:
        h = w / aspect
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def _uuid(name: str) -> str:
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"geofire-layout/{name}")) + "}"


def _item(kind: int, item_id: str, x: float, y: float, w: float, h: float, z: int, **attrs: str) -> ET.Element:
    e = ET.Element("LayoutItem", {
        "type": str(kind), "id": item_id, "uuid": _uuid(item_id), "templateUuid": _uuid(item_id),
        "position": f"{x:g},{y:g},mm", "positionOnPage": f"{x:g},{y:g},mm", "size": f"{w:g},{h:g},mm",
        "zValue": str(z), "frame": "false", "background": "false", "visibility": "1", "opacity": "1",
        "referencePoint": "0", "itemRotation": "0", "positionLock": "false", "excludeFromExports": "0",
        **attrs})
    return e


def _colour(tag: str, rgba: tuple[int, int, int, int]) -> ET.Element:
    return ET.Element(tag, {"red": str(rgba[0]), "green": str(rgba[1]), "blue": str(rgba[2]), "alpha": str(rgba[3])})


def _font(size: float, bold: bool = False) -> str:
    return f"{_FONT},{size:g},-1,5,{75 if bold else 50},0,0,0,0,0"


def _label(item_id: str, text: str, x: float, y: float, w: float, h: float, z: int, *, size: float,
           bold: bool = False, colour: tuple[int, int, int, int] = (0, 0, 0, 255), halign: int = 1,
           frame: tuple[int, int, int, int] | None = None) -> ET.Element:
    attrs = {"labelText": text, "htmlState": "0", "halign": str(halign), "valign": "128", "marginX": "1.5",
             "marginY": "1"}
    e = _item(_LABEL, item_id, x, y, w, h, z, **attrs)
    if frame is not None:
        e.set("frame", "true")
        e.set("background", "true")
        e.set("outlineWidthM", "0.8,mm")
        e.append(_colour("FrameColor", frame))
        e.append(_colour("BackgroundColor", (255, 255, 255, 215)))
    ET.SubElement(e, "LabelFont", {"description": _font(size, bold), "style": "Bold" if bold else ""})
    e.append(_colour("FontColor", colour))
    return e


def _map(item_id: str, box: tuple[float, float, float, float], extent: Sequence[float], crs: ET.Element,
         z: int, layer_ids: Sequence[str] = ()) -> ET.Element:
    x, y, w, h = box
    e = _item(_MAP, item_id, x, y, w, h, z, background="true", frame="true", outlineWidthM="0.3,mm",
              mapRotation="0", drawCanvasItems="true", keepLayerSet="true" if layer_ids else "false",
              followPreset="false",
              followPresetName="", isTemporal="0", mapFlags="0", labelMargin="0,mm")
    e.append(_colour("FrameColor", (60, 60, 60, 255)))
    e.append(_colour("BackgroundColor", (255, 255, 255, 255)))
    ET.SubElement(e, "Extent", {k: repr(float(v)) for k, v in zip(("xmin", "ymin", "xmax", "ymax"), extent,
                                                                   strict=True)})
    ET.SubElement(e, "crs").append(crs)
    layer_set = ET.SubElement(e, "LayerSet")
    for lid in layer_ids:
        ET.SubElement(layer_set, "Layer").text = lid
    ET.SubElement(e, "AtlasMap", {"atlasDriven": "0", "margin": "0.1", "scalingMode": "2"})
    return e


def layout_element(sheet: MapSheet, *, extent: Sequence[float], crs: ET.Element, inset_crs: ET.Element,
                   inset_layers: Sequence[str] = (), legend_tree: ET.Element | None = None,
                   version: str = "") -> ET.Element:
    """The project's ``<Layouts>`` element with the one map sheet.

    Parameters
    ----------
    sheet : MapSheet
        Title, times, stamp and credits.
    extent : sequence of float
        The data extent in the project CRS (the main map shows it, fitted to its frame).
    crs, inset_crs : xml.etree.ElementTree.Element
        ``<spatialrefsys>`` of the project CRS, one copy per map item.
    inset_layers : sequence of str, optional
        Ids of the project layers the inset shows, top first (default: the visible layers).
    legend_tree : xml.etree.ElementTree.Element or None, optional
        The legend's own ``<layer-tree-group>`` (the layers it lists); default: the project's
        layer tree.
    version : str, optional
        Written into the credits line when given (``geofire <version>``).

    Returns
    -------
    xml.etree.ElementTree.Element
        ``<Layouts>``, to append to the project's ``<qgis>`` root.
    """
    layouts = ET.Element("Layouts")
    lay = ET.SubElement(layouts, "Layout", {"name": LAYOUT_NAME, "units": "mm", "printResolution": "300",
                                            "worldFileMap": _uuid("main map")})
    pages = ET.SubElement(lay, "PageCollection")
    page = _item(_PAGE, "", 0, 0, *PAGE_MM, 0, background="true")
    page.set("uuid", _uuid("page"))
    page.set("templateUuid", _uuid("page"))
    page.append(_colour("BackgroundColor", (255, 255, 255, 255)))
    pages.append(page)
    ET.SubElement(pages, "GuideCollection", {"visible": "0"})

    x, y, w, h = _MAIN
    main_extent = fit_extent(extent, w, h)
    lay.append(_map("main map", _MAIN, main_extent, crs, 1))
    ex0, ey0, ex1, ey1 = main_extent
    cx, cy, iw, ih = (ex0 + ex1) / 2, (ey0 + ey1) / 2, ex1 - ex0, ey1 - ey0
    inset_box = (_SIDE_X, 213.0, _SIDE_W, 68.0)
    inset = _map("inset", inset_box, fit_extent((cx - iw, cy - ih, cx + iw, cy + ih), *inset_box[2:], 0.0),
                 inset_crs, 2, inset_layers)
    ET.SubElement(inset, "ComposerMapOverview", {
        "name": "Main map frame", "uuid": _uuid("inset overview"), "frameMap": _uuid("main map"), "show": "1",
        "centered": "0", "inverted": "0", "position": "3", "blendMode": "0"})
    lay.append(inset)

    lay.append(_label("title", sheet.place, 10, 6, 400, 13, 10, size=24, bold=True))
    lay.append(_label("subtitle", sheet.subtitle(), 10, 19, 400, 9, 10, size=13, colour=(60, 60, 60, 255)))
    lay.append(_label("credits", sheet.credits + (f"  ·  geofire {version}" if version else ""), 10, 283, 400, 12,
                      10, size=7.5, colour=(80, 80, 80, 255)))
    lay.append(_label("inset title", "Where the main map lies (red box)", _SIDE_X, 206, _SIDE_W, 7, 10, size=9,
                      colour=(60, 60, 60, 255)))
    if sheet.synthetic:
        lay.append(_label("synthetic stamp", "SYNTHETIC DATA: NOT A REAL FIRE", x + 4, y + 4, 118, 11, 20,
                          size=14, bold=True, colour=(200, 0, 0, 255), halign=4, frame=(200, 0, 0, 255)))

    legend = _item(_LEGEND, "legend", _SIDE_X, _MAIN[1], _SIDE_W, 172, 5, title="Legend", map_uuid=_uuid("main map"),
                   resizeToContents="0", legendFilterByMap="1", columnCount="1", symbolWidth="7",
                   symbolHeight="4", wrapChar="", lineSpacing="1", boxSpace="2", columnSpace="2",
                   titleAlignment="1", symbolAlignment="1", splitLayer="0", equalColumnWidth="0",
                   fontColor="#000000", background="true", frame="true", outlineWidthM="0.2,mm")
    legend.append(_colour("FrameColor", (120, 120, 120, 255)))
    legend.append(_colour("BackgroundColor", (255, 255, 255, 255)))
    if legend_tree is not None:
        legend.append(legend_tree)
    styles = ET.SubElement(legend, "styles")
    for name, size, bold in (("title", 12, True), ("group", 9, True), ("subgroup", 8, False), ("symbol", 7.5, False),
                             ("symbolLabel", 7.5, False)):
        st = ET.SubElement(styles, "style", {"name": name, "alignment": "1", "marginTop": "1"})
        ET.SubElement(st, "styleFont", {"description": _font(size, bold), "style": "Bold" if bold else ""})
    lay.append(legend)

    lay.append(_item(_PICTURE, "north arrow", x + w - 17, y + 4, 13, 13, 15, file="arrows/NorthArrow_02.svg",
                     mode="2", resizeMode="0", anchorPoint="0", northMode="0", northOffset="0",
                     mapUuid=_uuid("main map"), pictureRotation="0", svgFillColor="0,0,0,255",
                     svgBorderColor="255,255,255,255", svgBorderWidth="0.2"))
    bar = _item(_SCALEBAR, "scale bar", x + 4, y + h - 14, 80, 10, 15, mapUuid=_uuid("main map"),
                style="Single Box", unitType="km", unitLabel="km", numMapUnitsPerScaleBarUnit="1",
                numSegments="2", numSegmentsLeft="0", segmentSizeMode="1", minBarWidth="30", maxBarWidth="70",
                numUnitsPerSegment="1", height="2.5", labelBarSpace="2", boxContentSpace="1.5", alignment="0",
                background="true", outlineWidth="0.3", lineJoinStyle="miter", lineCapStyle="square")
    bar.append(_colour("BackgroundColor", (255, 255, 255, 200)))
    lay.append(bar)
    return layouts


def default_credits(*, crs_authid: str, synthetic: bool, sources: Sequence[str] = (),
                    made: datetime | None = None) -> str:
    """The credits line of the sheet.

    Parameters
    ----------
    crs_authid : str
        The map's CRS (``EPSG:32648``).
    synthetic : bool
        The inputs are synthetic (said first).
    sources : sequence of str, optional
        The data sources, in words.
    made : datetime or None, optional
        When the map was made (UTC); default now.

    Returns
    -------
    str
        One line.
    """
    parts = ["Synthetic inputs, not an observation of a real fire"] if synthetic else []
    if sources:
        parts.append("Data: " + "; ".join(sources))
    parts.append("Fire spread and routes are model forecasts: check them against the situation on the ground")
    parts.append(f"CRS {crs_authid}")
    parts.append(f"made {(made or datetime.now(UTC)).astimezone(UTC):%Y-%m-%d %H:%M} UTC")
    return "  ·  ".join(parts)
