#!/usr/bin/python3
"""Open a geofire run folder in a real QGIS (PyQGIS) and report what QGIS sees, as JSON.

Run with the system Python that has Debian's ``python3-qgis`` (not the venv)::

    QT_QPA_PLATFORM=offscreen /usr/bin/python3 tests/qgis/check_run.py RUN_DIR NAME --out result.json --png map.png

For every layer of ``NAME.gpkg``: valid?, feature count, CRS, renderer type and colours,
labels, temporal properties (as opened, and after ``loadDefaultStyle()``). For every raster
in ``rasters/``: valid?, CRS, size, renderer type (from the sidecar ``.qml``). Then it reads
``NAME.qgz`` with ``QgsProject.read`` and lists its layers (valid?, source, renderer,
temporal), and renders the project's visible layers to ``--png`` with
``QgsMapRendererParallelJob``, counting non-background, red, green, blue and yellow pixels.
The pytest side (``tests/test_export_qgis.py``) asserts on the JSON. Uses only the standard
library and PyQGIS.
"""

import argparse
import json
import os
import sys
import zipfile


def colour_of(sym):
    """Hex colours of every symbol layer of a symbol (and of marker-line sub-symbols)."""
    out = []
    for i in range(sym.symbolLayerCount()):
        sl = sym.symbolLayer(i)
        entry = {"class": sl.layerType(), "color": sl.color().name()}
        sub = sl.subSymbol()
        if sub is not None:
            entry["sub"] = colour_of(sub)
            if hasattr(sl, "placements"):
                try:
                    entry["placement"] = int(sl.placements())
                except Exception:  # noqa: BLE001 - older API
                    entry["placement"] = int(sl.placement())
            elif hasattr(sl, "placement"):
                entry["placement"] = int(sl.placement())
        out.append(entry)
    return out


def renderer_facts(lyr):
    r = lyr.renderer()
    facts = {"type": r.type() if r else None}
    if r is None:
        return facts
    t = r.type()
    if t == "singleSymbol":
        facts["symbol"] = colour_of(r.symbol())
    elif t == "categorizedSymbol":
        facts["attr"] = r.classAttribute()
        facts["categories"] = {str(c.value()): {"label": c.label(), "symbol": colour_of(c.symbol())}
                               for c in r.categories()}
    elif t == "graduatedSymbol":
        facts["attr"] = r.classAttribute()
        facts["ranges"] = [{"lower": g.lowerValue(), "upper": g.upperValue(), "label": g.label(),
                            "symbol": colour_of(g.symbol())} for g in r.ranges()]
        facts["order_by"] = r.orderBy().dump() if r.orderByEnabled() else None
    return facts


def temporal_facts(lyr):
    tp = lyr.temporalProperties()
    if tp is None:
        return None
    facts = {"active": bool(tp.isActive())}
    if hasattr(tp, "startField"):
        facts.update(mode=int(tp.mode()), start_field=tp.startField(), accumulate=bool(tp.accumulateFeatures()))
    return facts


def label_facts(lyr):
    if not lyr.labelsEnabled() or lyr.labeling() is None:
        return None
    try:
        s = lyr.labeling().settings()
        return {"field": s.fieldName, "is_expression": bool(s.isExpression)}
    except Exception:  # noqa: BLE001
        return {"field": None}


def layout_facts(proj):
    """Every print layout: page size (mm) and its items by id (class, size, what they show)."""
    out = {}
    for lay in proj.layoutManager().printLayouts():
        page = lay.pageCollection().page(0)
        items = {}
        for it in lay.items():
            if not hasattr(it, "id") or not it.id():
                continue
            e = {"class": type(it).__name__, "size": [round(it.sizeWithUnits().width(), 1),
                                                     round(it.sizeWithUnits().height(), 1)]}
            if hasattr(it, "currentText"):
                e["text"] = it.currentText()
            if hasattr(it, "linkedMap") and it.linkedMap() is not None:
                e["linked_map"] = it.linkedMap().id()
            if type(it).__name__ == "QgsLayoutItemLegend":
                e["filter_by_map"] = bool(it.legendFilterByMapEnabled())
            if type(it).__name__ == "QgsLayoutItemMap":
                e["keep_layers"] = [lyr.name() for lyr in it.layers()]
                e["overviews"] = [o.linkedMap().id() for o in it.overviews().asList() if o.linkedMap()]
                e["scale"] = round(it.scale())
            items[it.id()] = e
        out[lay.name()] = {"page_mm": [round(page.pageSize().width(), 1), round(page.pageSize().height(), 1)],
                           "items": items}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("name")
    ap.add_argument("--out", required=True)
    ap.add_argument("--png", required=True)
    ap.add_argument("--size", type=int, default=800)
    a = ap.parse_args()
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

    from qgis.core import (
        Qgis,
        QgsApplication,
        QgsMapRendererParallelJob,
        QgsMapSettings,
        QgsProject,
        QgsRasterLayer,
        QgsRectangle,
        QgsVectorLayer,
    )
    from qgis.PyQt.QtCore import QSize
    from qgis.PyQt.QtGui import QColor

    app = QgsApplication([], False)
    app.initQgis()
    res = {"qgis_version": Qgis.version(), "vectors": {}, "rasters": {}, "project": {}, "render": {}}
    run = os.path.abspath(a.run_dir)
    gpkg = os.path.join(run, a.name + ".gpkg")

    # ---- GeoPackage layers, opened one by one ----------------------------------------------
    if os.path.exists(gpkg):
        probe = QgsVectorLayer(gpkg, "probe", "ogr")
        names = [s.split("!!::!!")[1] for s in probe.dataProvider().subLayers()] if probe.isValid() else []
        res["gpkg_sublayers"] = names
        for n in names:
            if n == "layer_styles":
                continue
            lyr = QgsVectorLayer(f"{gpkg}|layername={n}", n, "ogr")
            facts = {"valid": lyr.isValid(), "features": lyr.featureCount(), "crs": lyr.crs().authid(),
                     "geometry": lyr.geometryType(), "renderer": renderer_facts(lyr),
                     "labels": label_facts(lyr), "temporal_on_open": temporal_facts(lyr),
                     "fields": [f.name() for f in lyr.fields()],
                     "field_types": {f.name(): f.typeName() for f in lyr.fields()}}
            msg, ok = lyr.loadDefaultStyle()
            facts["default_style"] = {"loaded": bool(ok), "message": msg}
            facts["temporal"] = temporal_facts(lyr)
            facts["renderer_after_default"] = renderer_facts(lyr)["type"]
            res["vectors"][n] = facts

    # ---- rasters -------------------------------------------------------------------------
    rdir = os.path.join(run, "rasters")
    for f in sorted(os.listdir(rdir)) if os.path.isdir(rdir) else []:
        if not f.endswith(".tif"):
            continue
        lyr = QgsRasterLayer(os.path.join(rdir, f), f[:-4], "gdal")
        res["rasters"][f] = {"valid": lyr.isValid(), "crs": lyr.crs().authid(), "width": lyr.width(),
                             "height": lyr.height(), "bands": lyr.bandCount(),
                             "renderer": lyr.renderer().type() if lyr.renderer() else None}

    # ---- project -------------------------------------------------------------------------
    qgz = os.path.join(run, a.name + ".qgz")
    proj = QgsProject.instance()
    if os.path.exists(qgz):
        ok = proj.read(qgz)
        with zipfile.ZipFile(qgz) as zf:
            qgs_names = [n for n in zf.namelist() if n.endswith(".qgs")]
        res["project"] = {"read": bool(ok), "error": proj.error() if hasattr(proj, "error") else "",
                          "crs": proj.crs().authid(), "qgs_in_zip": qgs_names, "layers": {},
                          "absolute_paths": proj.readBoolEntry("Paths", "/Absolute", True)[0]}
        for lid, lyr in proj.mapLayers().items():
            entry = {"name": lyr.name(), "valid": lyr.isValid(), "source": lyr.source(),
                     "type": "vector" if isinstance(lyr, QgsVectorLayer) else "raster",
                     "crs": lyr.crs().authid()}
            if isinstance(lyr, QgsVectorLayer):
                entry.update(renderer=renderer_facts(lyr)["type"], features=lyr.featureCount(),
                             temporal=temporal_facts(lyr), labels=label_facts(lyr))
            else:
                entry.update(renderer=lyr.renderer().type() if lyr.renderer() else None)
            res["project"]["layers"][lid] = entry
        tset = proj.timeSettings()
        rng = tset.temporalRange()
        res["project"]["time_range"] = [rng.begin().toString("yyyy-MM-ddTHH:mm:ss"),
                                        rng.end().toString("yyyy-MM-ddTHH:mm:ss")]
        res["project"]["layouts"] = layout_facts(proj)

        # ---- render the visible layers --------------------------------------------------
        layers = proj.layerTreeRoot().checkedLayers()
        ms = QgsMapSettings()
        ms.setLayers(layers)
        ms.setDestinationCrs(proj.crs())
        ext = QgsRectangle()
        for lyr in layers:
            e = lyr.extent()
            if lyr.crs() != proj.crs():
                from qgis.core import QgsCoordinateTransform
                e = QgsCoordinateTransform(lyr.crs(), proj.crs(), proj).transformBoundingBox(e)
            ext.combineExtentWith(e)
        ms.setExtent(ext)
        ms.setOutputSize(QSize(a.size, a.size))
        ms.setBackgroundColor(QColor(255, 255, 255))
        import time

        job = QgsMapRendererParallelJob(ms)
        t0 = time.perf_counter()
        job.start()
        job.waitForFinished()
        render_s = time.perf_counter() - t0
        img = job.renderedImage()
        img.save(a.png, "PNG")
        counts = {"total": 0, "non_background": 0, "red": 0, "green": 0, "blue": 0, "yellow": 0}
        colours = set()
        step = 2
        for y in range(0, img.height(), step):
            for x in range(0, img.width(), step):
                c = QColor(img.pixel(x, y))
                r, g, b = c.red(), c.green(), c.blue()
                counts["total"] += 1
                colours.add((r >> 3, g >> 3, b >> 3))
                if (r, g, b) != (255, 255, 255):
                    counts["non_background"] += 1
                if r > 170 and g < 90 and b < 90:
                    counts["red"] += 1
                if g > 130 and r < 90 and b < 110:
                    counts["green"] += 1
                if b > 170 and r < 90 and g < 140:
                    counts["blue"] += 1
                if r > 220 and g > 180 and b < 80:
                    counts["yellow"] += 1
        counts["distinct_colours"] = len(colours)
        res["render"] = {"layers": [lyr.name() for lyr in layers], "width": img.width(), "height": img.height(),
                         "errors": [e.message for e in job.errors()], "seconds": round(render_s, 3),
                         **counts}
    with open(a.out, "w") as fh:
        json.dump(res, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # QgsApplication.exitQgis() with Python-owned layers still alive segfaults in some PyQGIS
    # builds (3.22 included); the results are written, so leave without tearing Qt down.
    os._exit(rc)
