"""The export's QGIS work in one PyQGIS child process: the SLD styles and the map sheet print.

Starting QGIS costs a second or two of its own, before any layer is read; the export needs it
twice (:func:`geofire.export.qgis_sld.export_sld`, :func:`geofire.export.qgis_render.export_layout`),
so :func:`styles_and_map` runs both parts in one child (:func:`geofire.export.qgis_render.run_child`)
and returns the two reports those functions return, with the same files written. The export
step calls it in a thread while it draws the quicklooks and the web map: the child is a separate
process, so it runs beside them.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from geofire.export import qgis_render, qgis_sld

__all__ = ["styles_and_map"]

log = logging.getLogger(__name__)


def styles_and_map(*, gpkg: str | os.PathLike[str] | None = None, layers: Sequence[str] = (),
                   styles_dir: str | os.PathLike[str] | None = None, rasters: Sequence[str | os.PathLike[str]] = (),
                   sld: bool = True, project: str | os.PathLike[str] | None = None,
                   pdf: str | os.PathLike[str] | None = None, png: str | os.PathLike[str] | None = None,
                   timeout_s: float = 900.0) -> dict[str, dict[str, Any]]:
    """Export the SLD styles and print the map sheet with one QGIS start.

    Parameters
    ----------
    gpkg, layers, styles_dir, rasters
        As :func:`geofire.export.qgis_sld.export_sld` takes them (``styles_dir`` is needed
        with ``sld``).
    sld : bool, optional
        Export the SLD styles.
    project, pdf, png : str, path-like or None, optional
        As :func:`geofire.export.qgis_render.export_layout` takes them; the map sheet is
        printed when ``project`` is given.
    timeout_s : float, optional
        Give up on the child process after this many seconds.

    Returns
    -------
    dict
        ``sld`` (with ``sld``) and ``map_sheet`` (with ``project``): the reports of
        :func:`~geofire.export.qgis_sld.export_sld` and
        :func:`~geofire.export.qgis_render.export_layout`. Nothing starts when neither is
        asked for (an empty dict).

    Raises
    ------
    ValueError
        When ``layers`` are given without a GeoPackage, or ``project`` without ``pdf`` and
        ``png``, or ``sld`` without ``styles_dir``.
    """
    if project is not None and (pdf is None or png is None):
        raise ValueError("a map sheet print needs the PDF and the PNG to write")
    if sld and styles_dir is None:
        raise ValueError("the SLD export needs the styles folder")
    out: dict[str, dict[str, Any]] = {}
    todo: dict[str, tuple[Path, Path]] = {}
    if sld:
        todo, nothing = qgis_sld.sld_todo(gpkg, layers, rasters)
        if nothing is not None:
            out["sld"] = nothing
    do_sld = sld and "sld" not in out
    if not do_sld and project is None:
        return out
    # no probe of the Python first (a start of its own): the child says when it has no PyQGIS
    py, why = qgis_render.qgis_python_unchecked()
    if py is None:
        return {**out, **_without_qgis(why, do_sld, project is not None)}
    with tempfile.TemporaryDirectory(prefix="geofire-qgis-") as rt:
        parts: list[str] = []
        spec: dict[str, Any] = {}
        env: dict[str, str] = {}
        if do_sld:  # first, as when each ran alone: the print reads the GeoPackage after it
            spec["sld"] = qgis_sld.sld_spec(gpkg, layers, todo, Path(rt))
            parts.append(qgis_sld.SLD_PART)
            env.update(qgis_sld.SLD_ENV)
        if project is not None:
            assert pdf is not None and png is not None  # checked above
            spec["map"] = qgis_render.print_spec(project, pdf, png)
            parts.append(qgis_render.PRINT_PART)
        run = qgis_render.run_child(py, parts, spec, Path(rt), timeout_s=timeout_s, env=env)
        if run.no_pyqgis():
            return {**out, **_without_qgis(run.no_pyqgis(), do_sld, project is not None)}
        if do_sld:
            assert styles_dir is not None  # checked above
            out["sld"] = qgis_sld.sld_report(run, layers, styles_dir, todo)
        if project is not None:
            out["map_sheet"] = qgis_render.print_report(run, spec["map"])
    return out


def _without_qgis(why: str, sld: bool, print_map: bool) -> dict[str, dict[str, Any]]:
    """The reports when no Python with PyQGIS can run the child (as the functions alone give)."""
    out: dict[str, dict[str, Any]] = {}
    if sld:
        log.info("SLD styles not written: %s", why)
        out["sld"] = {"written": False, "reason": why, "vectors": {}, "rasters": {}, "failed": {}}
    if print_map:
        log.info("map sheet not printed: %s", why)
        out["map_sheet"] = {"written": False, "reason": why}
    return out
