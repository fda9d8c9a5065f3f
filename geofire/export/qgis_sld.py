"""SLD styles written by a real QGIS: ``styles/<layer>.sld`` and ``rasters/<name>.sld``.

GeoServer, MapServer and other GIS read OGC Styled Layer Descriptors, not QML. Rather than
translating the QML by hand, geofire asks QGIS: one PyQGIS child process (the same Python and
environment as the map print, :func:`geofire.export.qgis_render.qgis_python`; the export runs
both in one child, :mod:`geofire.export.qgis_child`) opens every
vector layer of the GeoPackage with its default style (the ``layer_styles`` row) and every
raster with its ``.qml`` sidecar, and exports each with ``QgsMapLayer.exportSldStyle``. QGIS
writes SLD 1.1 / Symbology Encoding for vector layers (renderer rules, filters and labels as
``se:TextSymbolizer``) and SLD 1.0 ``RasterSymbolizer`` / ``ColorMap`` for rasters.

The child writes into a private folder; each document is checked (well-formed XML, a
``StyledLayerDescriptor`` root with a ``UserStyle``) and then moved into place atomically.
Where no Python has PyQGIS nothing is written and the report says why. What QGIS cannot
express in SLD (temporal settings, blending, some marker placements) is left out by QGIS
itself: the QML stays the complete style.
"""

from __future__ import annotations

import logging
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from geofire.export.qgis_render import ChildRun, QgisChild, qgis_python
from geofire.grid import atomic_output

__all__ = ["SLD_ENV", "SLD_NS", "SLD_PART", "check_sld", "export_sld", "sld_report", "sld_spec", "sld_todo",
           "without_qgis"]

log = logging.getLogger(__name__)

#: Namespace of the SLD root element (``StyledLayerDescriptor``), SLD 1.0 and 1.1 alike.
SLD_NS = "http://www.opengis.net/sld"

#: The SLD export, a part for :class:`geofire.export.qgis_render.QgisChild`: reads ``spec["sld"]``
#: (gpkg, vectors, rasters, out), writes one file per layer into ``out``, prints ``GEOFIRE_SLD``
#: and its report as one JSON line.
SLD_PART = r"""
from qgis.core import QgsRasterLayer, QgsVectorLayer
from qgis.PyQt.QtXml import QDomDocument
job = spec["sld"]
out = {"qgis_version": Qgis.QGIS_VERSION, "vectors": {}, "rasters": {}}


def export(lyr, style, dst):
    if not lyr.isValid():
        return {"error": "QGIS cannot open the layer"}
    msg, ok = style()
    if not ok:
        return {"error": "style not loaded: " + str(msg)}
    doc = QDomDocument()
    lyr.exportSldStyle(doc, "")
    text = doc.toString(2)
    if not doc.documentElement().tagName():
        return {"error": "QGIS exported no SLD"}
    with open(dst, "w", encoding="utf-8") as f:
        f.write(text)
    return {"file": dst}


for name in job["vectors"]:
    lyr = QgsVectorLayer(job["gpkg"] + "|layername=" + name, name, "ogr",
                         QgsVectorLayer.LayerOptions(loadDefaultStyle=False))
    out["vectors"][name] = export(lyr, lyr.loadDefaultStyle, os.path.join(job["out"], "v_" + name + ".sld"))
    del lyr
for key, (tif, qml) in job["rasters"].items():
    lyr = QgsRasterLayer(tif, key, "gdal", QgsRasterLayer.LayerOptions(loadDefaultStyle=False))
    out["rasters"][key] = export(lyr, lambda: lyr.loadNamedStyle(qml), os.path.join(job["out"], "r_" + key + ".sld"))
    del lyr
print("GEOFIRE_SLD " + json.dumps(out))
"""

#: The child's environment for the SLD part: no ``.aux.xml`` beside the rasters.
SLD_ENV = {"GDAL_PAM_ENABLED": "NO"}


def check_sld(text: str) -> str:
    """Why an SLD document is not usable, or an empty string when it is.

    Parameters
    ----------
    text : str
        The document.

    Returns
    -------
    str
        Empty when ``text`` is well-formed XML with a ``StyledLayerDescriptor`` root (SLD
        namespace) holding at least one ``UserStyle``; else the reason.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        return f"not well-formed XML: {exc}"
    if root.tag != f"{{{SLD_NS}}}StyledLayerDescriptor":
        return f"root element is {root.tag}, not StyledLayerDescriptor"
    if not any(el.tag.endswith("}UserStyle") for el in root.iter()):
        return "no UserStyle in the document"
    return ""


def export_sld(gpkg: str | os.PathLike[str] | None, layers: Sequence[str], styles_dir: str | os.PathLike[str],
               rasters: Sequence[str | os.PathLike[str]] = (), *, timeout_s: float = 300.0) -> dict[str, Any]:
    """Export the default styles of GeoPackage layers and styled rasters as SLD, with QGIS.

    One PyQGIS child process does every layer (see the module doc).

    Parameters
    ----------
    gpkg : str, path-like or None
        The GeoPackage whose layers carry their default style in ``layer_styles``; None when
        there is none (then ``layers`` must be empty).
    layers : sequence of str
        The GeoPackage layers to export: ``styles_dir/<layer>.sld`` each.
    styles_dir : str or path-like
        Where the vector layers' SLDs go (created when one is written).
    rasters : sequence of str or path-like, optional
        GeoTIFFs, each with its ``.qml`` sidecar beside it (``name.tif`` + ``name.qml``):
        ``name.sld`` is written beside them. Rasters without a sidecar are skipped.
    timeout_s : float, optional
        Give up on the child process after this many seconds.

    Returns
    -------
    dict
        ``written`` (bool: at least one SLD written), ``reason`` when nothing was written,
        ``qgis_version``, ``seconds`` (the child's wall time), ``vectors`` (layer -> SLD
        path), ``rasters`` (raster stem -> SLD path) and ``failed`` (layer or raster stem ->
        why it has no SLD).
    """
    todo, nothing = sld_todo(gpkg, layers, rasters)
    if nothing is not None:
        return nothing
    py, why = qgis_python()
    if py is None:
        return without_qgis(why)
    with QgisChild(py, env=SLD_ENV) as child:
        spec = sld_spec(gpkg, layers, todo, child.workdir)
        run = child.run([SLD_PART], {"sld": spec}, timeout_s=timeout_s)
        return sld_report(run, layers, styles_dir, todo)


def sld_todo(gpkg: str | os.PathLike[str] | None, layers: Sequence[str], rasters: Sequence[str | os.PathLike[str]]
             ) -> tuple[dict[str, tuple[Path, Path]], dict[str, Any] | None]:
    """The rasters to export (stem -> GeoTIFF, ``.qml``; those without a sidecar left out), and
    the report of :func:`export_sld` when there is nothing to export (else None).

    Raises
    ------
    ValueError
        When ``layers`` are given without a GeoPackage.
    """
    if gpkg is None and layers:
        raise ValueError("layers given without a GeoPackage")
    todo_r = {Path(r).stem: (Path(r), Path(r).with_suffix(".qml")) for r in rasters}
    todo_r = {k: v for k, v in todo_r.items() if v[1].exists()}
    if not layers and not todo_r:
        return todo_r, {"written": False, "reason": "no styled layer to export", "vectors": {}, "rasters": {},
                        "failed": {}}
    return todo_r, None


def sld_spec(gpkg: str | os.PathLike[str] | None, layers: Sequence[str], todo: dict[str, tuple[Path, Path]],
             workdir: Path) -> dict[str, Any]:
    """What :data:`SLD_PART` reads (``spec["sld"]``); the child writes into ``workdir/sld``."""
    out_dir = workdir / "sld"
    out_dir.mkdir()
    return {"gpkg": os.fspath(Path(gpkg).resolve()) if gpkg is not None else "", "vectors": list(layers),
            "rasters": {k: [os.fspath(t.resolve()), os.fspath(q.resolve())] for k, (t, q) in todo.items()},
            "out": os.fspath(out_dir)}


def sld_report(run: ChildRun, layers: Sequence[str], styles_dir: str | os.PathLike[str],
               todo: dict[str, tuple[Path, Path]]) -> dict[str, Any]:
    """Check the SLDs the child wrote (while its folder exists), move the good ones into place
    and return the report of :func:`export_sld`.

    Parameters
    ----------
    run : ChildRun
        The child that ran :data:`SLD_PART`.
    layers : sequence of str
        The GeoPackage layers asked for.
    styles_dir : str or path-like
        Where the vector layers' SLDs go.
    todo : dict
        :func:`sld_todo`'s rasters.

    Returns
    -------
    dict
        As :func:`export_sld` returns.
    """
    rep = run.result("GEOFIRE_SLD")
    if rep is None:
        return _nothing(run.why_not())
    if run.returncode != 0:  # after the result: the SLDs are written, QGIS failed on the way out
        log.info("the SLD export's QGIS exited with %d after its work: %s", run.returncode, run.stderr.strip()[-300:])
    failed: dict[str, str] = {}
    vectors = {n: Path(styles_dir) / f"{n}.sld" for n in layers}
    written_v = _place(rep.get("vectors", {}), vectors, failed)
    written_r = _place(rep.get("rasters", {}), {k: t.with_suffix(".sld") for k, (t, _q) in todo.items()}, failed)
    for name, reason in failed.items():
        log.warning("no SLD for %s: %s", name, reason)
    out: dict[str, Any] = {"written": bool(written_v or written_r), "qgis_version": rep.get("qgis_version", ""),
                           "seconds": run.seconds, "vectors": written_v, "rasters": written_r, "failed": failed}
    if not out["written"]:
        out["reason"] = "QGIS exported no usable SLD"
    return out


def _place(results: dict[str, Any], dst: dict[str, Path], failed: dict[str, str]) -> dict[str, Path]:
    """Check what the child wrote and move each good SLD to ``dst[name]``; note the rest in
    ``failed``."""
    placed: dict[str, Path] = {}
    for name, target in dst.items():
        res = results.get(name) or {"error": "not reported by QGIS"}
        if "file" not in res:
            failed[name] = str(res.get("error", "unknown error"))
            continue
        text = Path(res["file"]).read_text(encoding="utf-8")
        bad = check_sld(text)
        if bad:
            failed[name] = bad
            continue
        with atomic_output(target) as tmp:
            tmp.write_text(text, encoding="utf-8")
        placed[name] = target
    return placed


def without_qgis(why: str) -> dict[str, Any]:
    """The report of :func:`export_sld` when no Python with PyQGIS can run the export."""
    log.info("SLD styles not written: %s", why)
    return {"written": False, "reason": why, "vectors": {}, "rasters": {}, "failed": {}}


def _nothing(reason: str) -> dict[str, Any]:
    log.warning("SLD styles not written: %s", reason)
    return {"written": False, "reason": reason, "vectors": {}, "rasters": {}, "failed": {}}
