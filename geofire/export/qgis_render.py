"""Print the QGIS project's map sheet with a real QGIS: ``map.pdf`` and ``map.png``.

PyQGIS lives in the system Python (Debian/Ubuntu ``python3-qgis``), not in geofire's
environment, so the printing runs in a subprocess: that Python, ``QT_QPA_PLATFORM=offscreen``,
a private runtime folder, and a short PyQGIS script (:data:`_SCRIPT`) that reads the project,
finds the layout and exports it with ``QgsLayoutExporter``. The Python is
``$GEOFIRE_QGIS_PYTHON`` or ``/usr/bin/python3``; where it has no PyQGIS nothing is printed
and the report says why (the layout is in the project all the same: Project > Layouts).
"""

from __future__ import annotations

import functools
import json
import logging
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from geofire.export.qgis_layout import LAYOUT_NAME

__all__ = ["qgis_python", "export_layout"]

log = logging.getLogger(__name__)

_SCRIPT = r"""
import json, sys
from qgis.core import Qgis, QgsApplication, QgsLayoutExporter, QgsProject
project, layout_name, pdf, png, dpi = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5])
app = QgsApplication([], False)
app.initQgis()
prj = QgsProject.instance()
out = {"qgis_version": Qgis.QGIS_VERSION, "read": bool(prj.read(project))}
lay = prj.layoutManager().layoutByName(layout_name)
out["layout"] = lay is not None
if lay is not None:
    out["items"] = sorted([type(i).__name__, i.id()] for i in lay.items() if hasattr(i, "id") and i.id())
    ex = QgsLayoutExporter(lay)
    ps = QgsLayoutExporter.PdfExportSettings()
    ps.dpi = 300
    ps.rasterizeWholeImage = False
    out["pdf"] = int(ex.exportToPdf(pdf, ps))
    im = QgsLayoutExporter.ImageExportSettings()
    im.dpi = dpi
    out["png"] = int(ex.exportToImage(png, im))
print("GEOFIRE_RESULT " + json.dumps(out))
app.exitQgis()
"""


def _clean_env(runtime: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "QT_"))}
    env.update(QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=runtime, PATH="/usr/bin:/bin")
    return env


@functools.cache
def qgis_python() -> tuple[str | None, str]:
    """The Python that has PyQGIS, and why not when none does.

    Returns
    -------
    tuple of (str or None, str)
        The interpreter (``$GEOFIRE_QGIS_PYTHON`` or ``/usr/bin/python3``) or None, and the
        reason when None (empty otherwise).
    """
    py = os.environ.get("GEOFIRE_QGIS_PYTHON", "/usr/bin/python3")
    if not Path(py).exists():
        return None, f"{py} not found"
    with tempfile.TemporaryDirectory(prefix="geofire-qgis-") as rt:
        try:
            r = subprocess.run([py, "-c", "import qgis.core"], capture_output=True, timeout=120, env=_clean_env(rt))
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"cannot run {py}: {exc}"
    if r.returncode != 0:
        return None, f"{py} has no PyQGIS (Debian/Ubuntu: apt-get install python3-qgis qgis-providers)"
    return py, ""


def export_layout(project: str | os.PathLike[str], pdf: str | os.PathLike[str], png: str | os.PathLike[str], *,
                  layout: str = LAYOUT_NAME, dpi: float = 150.0, timeout_s: float = 600.0) -> dict[str, Any]:
    """Print a project's layout to a PDF and a PNG with QGIS (see the module doc).

    Parameters
    ----------
    project : str or path-like
        The ``.qgz``/``.qgs`` project.
    pdf, png : str or path-like
        The files to write (replaced atomically: written beside, then renamed).
    layout : str, optional
        The layout's name.
    dpi : float, optional
        Resolution of the PNG (dots per inch; the PDF keeps vectors, rasters at 300 dpi).
    timeout_s : float, optional
        Give up after this many seconds.

    Returns
    -------
    dict
        ``written`` (bool), ``reason`` when not written, else what QGIS reported: its
        version, the layout's items (class, id), the exporter's result codes (0 = success)
        and ``png_ink`` (fraction of PNG pixels that are not white).
    """
    py, why = qgis_python()
    if py is None:
        log.info("map sheet not printed: %s", why)
        return {"written": False, "reason": why}
    pdf, png = Path(pdf), Path(png)
    tmp_pdf, tmp_png = pdf.with_name(f".{pdf.name}.tmp.pdf"), png.with_name(f".{png.name}.tmp.png")
    with tempfile.TemporaryDirectory(prefix="geofire-qgis-") as rt:
        try:
            r = subprocess.run([py, "-c", _SCRIPT, os.fspath(project), layout, os.fspath(tmp_pdf), os.fspath(tmp_png),
                                f"{dpi:g}"], capture_output=True, text=True, timeout=timeout_s, env=_clean_env(rt))
        except subprocess.TimeoutExpired:
            return _failed(f"QGIS did not finish within {timeout_s:g} s", tmp_pdf, tmp_png)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("GEOFIRE_RESULT ")), None)
    if r.returncode != 0 or line is None:
        return _failed(f"QGIS exited with {r.returncode}: {r.stderr.strip()[-500:]}", tmp_pdf, tmp_png)
    rep: dict[str, Any] = json.loads(line.removeprefix("GEOFIRE_RESULT "))
    if not rep.get("layout"):
        return {**_failed(f"no layout {layout!r} in {project}", tmp_pdf, tmp_png), **rep}
    if rep.get("pdf") != 0 or rep.get("png") != 0 or not tmp_pdf.exists() or not tmp_png.exists():
        return {**_failed("QGIS could not export the layout", tmp_pdf, tmp_png), **rep}
    rep["png_ink"] = _ink(tmp_png)
    os.replace(tmp_pdf, pdf)
    os.replace(tmp_png, png)
    rep["written"] = True
    return rep


def _failed(reason: str, *tmp: Path) -> dict[str, Any]:
    log.warning("map sheet not printed: %s", reason)
    for t in tmp:
        t.unlink(missing_ok=True)
    return {"written": False, "reason": reason}


def _ink(png: Path) -> float:
    """Fraction of pixels that are not (near) white."""
    import numpy as np
    from PIL import Image

    with Image.open(png) as im:
        a = np.asarray(im.convert("RGB"), dtype=np.int16)
    return round(float((a.min(axis=2) < 245).mean()), 4)
