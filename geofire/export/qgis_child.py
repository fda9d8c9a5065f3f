"""The export's QGIS work in one PyQGIS child process: the SLD styles and the map sheet print.

Starting QGIS costs a second or two of its own, before any layer is read; the export needs it
twice (:func:`geofire.export.qgis_sld.export_sld`, :func:`geofire.export.qgis_render.export_layout`).
:class:`QgisWork` starts one child (:class:`geofire.export.qgis_render.QgisChild`) when the
export begins, so QGIS starts while the GeoPackage, the rasters' styles and the project are
written; :meth:`QgisWork.send` gives it both parts once they are, and :meth:`QgisWork.collect`
waits for it after the quicklooks and the web map, which the export draws meanwhile, and returns
the two reports those functions return, with the same files written.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from geofire.export import qgis_render, qgis_sld

__all__ = ["QgisWork", "styles_and_map"]


class QgisWork:
    """The SLD export and the map print in one QGIS child, started now (see the module doc).

    Use it as a context manager, or call :meth:`close`: a child that was sent nothing is
    stopped there. No child starts when the Python meant to have PyQGIS is not there (the
    reports then say so).

    Parameters
    ----------
    timeout_s : float, optional
        Give up on the child this many seconds after :meth:`send`.
    """

    def __init__(self, *, timeout_s: float = 900.0) -> None:
        self.timeout_s = timeout_s
        # no probe of the Python first (a start of its own): the child says when it has no PyQGIS
        py, self._why = qgis_render.qgis_python_unchecked()
        self._child = qgis_render.QgisChild(py, env=qgis_sld.SLD_ENV) if py is not None else None
        self._job: dict[str, Any] | None = None
        self._out: dict[str, dict[str, Any]] = {}

    def send(self, *, gpkg: str | os.PathLike[str] | None = None, layers: Sequence[str] = (),
             styles_dir: str | os.PathLike[str] | None = None, rasters: Sequence[str | os.PathLike[str]] = (),
             sld: bool = True, project: str | os.PathLike[str] | None = None,
             pdf: str | os.PathLike[str] | None = None, png: str | os.PathLike[str] | None = None) -> None:
        """Give the child its work (once): the SLD export and/or the map print.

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

        Raises
        ------
        ValueError
            When ``layers`` are given without a GeoPackage, ``project`` without ``pdf`` and
            ``png``, or ``sld`` without ``styles_dir``; or when work was sent already.
        """
        if self._job is not None:
            raise ValueError("the QGIS child was given its work already")
        if project is not None and (pdf is None or png is None):
            raise ValueError("a map sheet print needs the PDF and the PNG to write")
        if sld and styles_dir is None:
            raise ValueError("the SLD export needs the styles folder")
        todo: dict[str, tuple[Path, Path]] = {}
        if sld:
            todo, nothing = qgis_sld.sld_todo(gpkg, layers, rasters)
            if nothing is not None:
                self._out["sld"] = nothing
        do_sld = sld and "sld" not in self._out
        self._job = {"sld": do_sld, "print": project is not None, "layers": list(layers), "styles_dir": styles_dir,
                     "todo": todo}
        if not do_sld and project is None:
            return
        if self._child is None:
            self._out.update(_without_qgis(self._why, do_sld, project is not None))
            self._job.update(sld=False, print=False)
            return
        parts: list[str] = []
        spec: dict[str, Any] = {}
        if do_sld:  # first, as when each ran alone: the print reads the GeoPackage after it
            spec["sld"] = qgis_sld.sld_spec(gpkg, layers, todo, self._child.workdir)
            parts.append(qgis_sld.SLD_PART)
        if project is not None:
            assert pdf is not None and png is not None  # checked above
            spec["map"] = qgis_render.print_spec(project, pdf, png)
            parts.append(qgis_render.PRINT_PART)
        self._job["spec"] = spec
        self._child.send(parts, spec)  # it works from now on, beside whatever the caller does next

    def collect(self) -> dict[str, dict[str, Any]]:
        """Wait for the child and check, place and report what it wrote.

        Returns
        -------
        dict
            ``sld`` (when the SLD export was asked for) and ``map_sheet`` (when the print was):
            the reports of :func:`~geofire.export.qgis_sld.export_sld` and
            :func:`~geofire.export.qgis_render.export_layout`.
        """
        job = self._job
        if job is None:
            raise ValueError("the QGIS child was given no work (QgisWork.send)")
        out = dict(self._out)
        if not (job["sld"] or job["print"]):
            return out
        assert self._child is not None  # send() sent the parts only to a child
        run = self._child.wait(timeout_s=self.timeout_s)
        if run.no_pyqgis():
            return {**out, **_without_qgis(run.no_pyqgis(), job["sld"], job["print"])}
        if job["sld"]:  # while the child's folder, where it wrote the SLDs, is still there
            out["sld"] = qgis_sld.sld_report(run, job["layers"], job["styles_dir"], job["todo"])
        if job["print"]:
            out["map_sheet"] = qgis_render.print_report(run, job["spec"]["map"])
        return out

    def close(self) -> None:
        """Stop the child if it still runs and remove its folder."""
        if self._child is not None:
            self._child.close()

    def __enter__(self) -> QgisWork:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def styles_and_map(*, timeout_s: float = 900.0, **work: Any) -> dict[str, dict[str, Any]]:
    """Export the SLD styles and print the map sheet with one QGIS start, and wait for it.

    Parameters
    ----------
    timeout_s : float, optional
        Give up on the child process after this many seconds.
    **work
        What :meth:`QgisWork.send` takes.

    Returns
    -------
    dict
        As :meth:`QgisWork.collect` returns (an empty dict, and no child, when neither part is
        asked for).
    """
    if not work.get("sld", True) and work.get("project") is None:
        return {}
    with QgisWork(timeout_s=timeout_s) as w:
        w.send(**work)
        return w.collect()


def _without_qgis(why: str, sld: bool, print_map: bool) -> dict[str, dict[str, Any]]:
    """The reports when no Python with PyQGIS can run the child (as the functions alone give)."""
    out: dict[str, dict[str, Any]] = {}
    if sld:
        out["sld"] = qgis_sld.without_qgis(why)
    if print_map:
        out["map_sheet"] = qgis_render.without_qgis(why)
    return out
