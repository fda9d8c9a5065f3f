"""Print the QGIS project's map sheet with a real QGIS: ``map.pdf`` and ``map.png``.

PyQGIS lives in the system Python (Debian/Ubuntu ``python3-qgis``), not in geofire's
environment, so the printing runs in a subprocess: that Python, ``QT_QPA_PLATFORM=offscreen``,
a private runtime folder, and a short PyQGIS part (:data:`PRINT_PART`) that reads the project,
finds the layout and exports it with ``QgsLayoutExporter``. :class:`QgisChild` runs such parts,
several in one child when they can share one QGIS start, which it makes before the parts are
known (the export starts it first and gives it the SLD export and the print once the files are
written, :mod:`geofire.export.qgis_child`). The Python is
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
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from geofire.export.qgis_layout import LAYOUT_NAME

__all__ = ["CHILD_SCRIPT", "PRINT_PART", "ChildRun", "QgisChild", "export_layout", "no_pyqgis", "print_report",
           "print_spec", "qgis_python", "qgis_python_unchecked", "without_qgis"]

log = logging.getLogger(__name__)

#: Every PyQGIS child: QGIS started first, then one job read from stdin (a JSON line: ``parts``,
#: Python code run one after the other, and the ``spec`` they read), so that QGIS starts while
#: the parent still writes what the job reads. Each part runs in its own namespace: one that
#: fails leaves its traceback on stderr and the next one runs. No job (stdin closed): it quits.
CHILD_SCRIPT = r"""
import json, os, sys, traceback
from qgis.core import Qgis, QgsApplication
app = QgsApplication([], False)
app.initQgis()
line = sys.stdin.readline()
job = json.loads(line) if line.strip() else None
for code in (job or {}).get("parts", []):
    try:
        exec(code, {"spec": job["spec"], "Qgis": Qgis, "json": json, "os": os, "sys": sys})
    except Exception:
        traceback.print_exc()
    sys.stdout.flush()
app.exitQgis()
"""

#: The print: reads ``spec["map"]`` (project, layout, pdf, png, dpi), prints ``GEOFIRE_MAP`` and
#: its report as one JSON line.
PRINT_PART = r"""
from qgis.core import QgsLayoutExporter, QgsProject
m = spec["map"]
prj = QgsProject.instance()
out = {"qgis_version": Qgis.QGIS_VERSION, "read": bool(prj.read(m["project"]))}
lay = prj.layoutManager().layoutByName(m["layout"])
out["layout"] = lay is not None
if lay is not None:
    out["items"] = sorted([type(i).__name__, i.id()] for i in lay.items() if hasattr(i, "id") and i.id())
    ex = QgsLayoutExporter(lay)
    ps = QgsLayoutExporter.PdfExportSettings()
    ps.dpi = 300
    ps.rasterizeWholeImage = False
    out["pdf"] = int(ex.exportToPdf(m["pdf"], ps))
    im = QgsLayoutExporter.ImageExportSettings()
    im.dpi = float(m["dpi"])
    out["png"] = int(ex.exportToImage(m["png"], im))
print("GEOFIRE_MAP " + json.dumps(out))
"""


@dataclass(frozen=True)
class ChildRun:
    """What one PyQGIS child process left: exit status (None: killed at the timeout), output
    and wall seconds."""

    returncode: int | None
    stdout: str
    stderr: str
    seconds: float
    timeout_s: float
    python: str = ""
    error: str = ""  # the child could not be started: why

    def result(self, marker: str) -> dict[str, Any] | None:
        """The JSON report a part printed after ``marker`` (``GEOFIRE_MAP``, ...), or None."""
        line = next((ln for ln in self.stdout.splitlines() if ln.startswith(marker + " ")), None)
        return None if line is None else dict(json.loads(line.removeprefix(marker + " ")))

    def no_pyqgis(self) -> str:
        """Why nothing ran when the child's Python could not run it (it cannot be started or
        has no PyQGIS, as :func:`qgis_python` words it), else an empty string."""
        if self.error:
            return f"cannot run {self.python}: {self.error}"
        if self.returncode not in (0, None) and "No module named 'qgis" in self.stderr:
            return no_pyqgis(self.python)
        return ""

    def why_not(self) -> str:
        """Why a part reported nothing: no PyQGIS, the timeout, or the exit status and the end
        of stderr."""
        if self.no_pyqgis():
            return self.no_pyqgis()
        if self.returncode is None:
            return f"QGIS did not finish within {self.timeout_s:g} s"
        return f"QGIS exited with {self.returncode}: {self.stderr.strip()[-500:]}"


class QgisChild:
    """A PyQGIS child process started ahead of its job (:data:`CHILD_SCRIPT`): QGIS starts (a
    second or two) while the caller writes the files the job reads; :meth:`send` sends the job,
    on which the child then works while the caller goes on, and :meth:`wait` waits for it
    (:meth:`run`: both). Use it as a context manager: :meth:`close` stops a child that was given no job
    and removes its private folder.

    Parameters
    ----------
    py : str
        The Python with PyQGIS (:func:`qgis_python`).
    env : dict of str to str or None, optional
        Extra environment variables.
    """

    def __init__(self, py: str, *, env: dict[str, str] | None = None) -> None:
        self.python = py
        self._tmp = tempfile.TemporaryDirectory(prefix="geofire-qgis-")
        #: A private folder: the child's runtime folder; parts may write there.
        self.workdir = Path(self._tmp.name)
        # files, not pipes: a child that prints a lot never blocks on a full pipe
        self._out = open(self.workdir / "stdout.txt", "w+", encoding="utf-8")  # noqa: SIM115 (closed by close)
        self._err = open(self.workdir / "stderr.txt", "w+", encoding="utf-8")  # noqa: SIM115
        self.error = ""
        self._sent: float | None = None  # when the job was sent (perf_counter)
        self.proc: subprocess.Popen[str] | None = None
        try:
            self.proc = subprocess.Popen([py, "-c", CHILD_SCRIPT], stdin=subprocess.PIPE, stdout=self._out,
                                         stderr=self._err, text=True,
                                         env={**_clean_env(os.fspath(self.workdir)), **(env or {})})
        except OSError as exc:
            self.error = str(exc)

    def send(self, parts: Sequence[str], spec: dict[str, Any]) -> None:
        """Send the job (once); the child works on it from now on (:meth:`wait` for it).

        Parameters
        ----------
        parts : sequence of str
            Python code run one after the other in the started QGIS (:data:`PRINT_PART`, ...),
            each with ``spec`` in its namespace.
        spec : dict
            What the parts read (JSON-serialisable).
        """
        if self._sent is not None:
            raise ValueError("the QGIS child was sent its job already")
        self._sent = time.perf_counter()
        if self.proc is None:
            return
        assert self.proc.stdin is not None  # opened with stdin=PIPE
        try:
            self.proc.stdin.write(json.dumps({"parts": list(parts), "spec": spec}) + "\n")
            self.proc.stdin.close()
        except OSError:  # it has ended already (no PyQGIS, ...): its exit status and stderr say why
            pass

    def wait(self, *, timeout_s: float) -> ChildRun:
        """Wait for the child to end after :meth:`send`.

        Parameters
        ----------
        timeout_s : float
            Kill the child when it has not ended this many seconds after the job was sent.

        Returns
        -------
        ChildRun
            Its ``seconds`` count from the job's sending.
        """
        if self._sent is None:
            raise ValueError("the QGIS child was sent no job (QgisChild.send)")
        if self.proc is None:
            return ChildRun(None, "", "", 0.0, timeout_s, self.python, self.error)
        try:
            rc: int | None = self.proc.wait(timeout=max(0.0, self._sent + timeout_s - time.perf_counter()))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            rc = None
        seconds = round(time.perf_counter() - self._sent, 2)
        out, err = (self._read(f) for f in (self._out, self._err))
        return ChildRun(rc, out, err, seconds, timeout_s, self.python)

    def run(self, parts: Sequence[str], spec: dict[str, Any], *, timeout_s: float) -> ChildRun:
        """:meth:`send` the job and :meth:`wait` for the child."""
        self.send(parts, spec)
        return self.wait(timeout_s=timeout_s)

    @staticmethod
    def _read(f: Any) -> str:
        f.flush()
        f.seek(0)
        return str(f.read())

    def close(self) -> None:
        """Stop the child if it still runs (it was given no job) and remove its folder."""
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            if self.proc.stdin is not None and not self.proc.stdin.closed:
                try:
                    self.proc.stdin.close()
                except OSError:  # the pipe is broken: the child has gone
                    pass
        self._out.close()
        self._err.close()
        self._tmp.cleanup()

    def __enter__(self) -> QgisChild:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _clean_env(runtime: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "QT_"))}
    env.update(QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=runtime, PATH="/usr/bin:/bin")
    return env


def no_pyqgis(py: str) -> str:
    """The reason given when ``py`` has no PyQGIS."""
    return f"{py} has no PyQGIS (Debian/Ubuntu: apt-get install python3-qgis qgis-providers)"


def qgis_python_unchecked() -> tuple[str | None, str]:
    """The Python meant to have PyQGIS, checked only to exist (no child process): for a child
    that reports itself when it has no PyQGIS (:meth:`ChildRun.no_pyqgis`), which saves
    :func:`qgis_python`'s start of a Python importing QGIS (a second or more).

    Returns
    -------
    tuple of (str or None, str)
        As :func:`qgis_python`.
    """
    py = os.environ.get("GEOFIRE_QGIS_PYTHON", "/usr/bin/python3")
    if not Path(py).exists():
        return None, f"{py} not found"
    return py, ""


@functools.cache
def qgis_python() -> tuple[str | None, str]:
    """The Python that has PyQGIS, and why not when none does.

    Returns
    -------
    tuple of (str or None, str)
        The interpreter (``$GEOFIRE_QGIS_PYTHON`` or ``/usr/bin/python3``) or None, and the
        reason when None (empty otherwise).
    """
    py, why = qgis_python_unchecked()
    if py is None:
        return None, why
    with tempfile.TemporaryDirectory(prefix="geofire-qgis-") as rt:
        try:
            r = subprocess.run([py, "-c", "import qgis.core"], capture_output=True, timeout=120, env=_clean_env(rt))
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"cannot run {py}: {exc}"
    if r.returncode != 0:
        return None, no_pyqgis(py)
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
        return without_qgis(why)
    spec = print_spec(project, pdf, png, layout=layout, dpi=dpi)
    with QgisChild(py) as child:
        run = child.run([PRINT_PART], {"map": spec}, timeout_s=timeout_s)
    return print_report(run, spec)


def print_spec(project: str | os.PathLike[str], pdf: str | os.PathLike[str], png: str | os.PathLike[str], *,
               layout: str = LAYOUT_NAME, dpi: float = 150.0) -> dict[str, Any]:
    """What :data:`PRINT_PART` reads (``spec["map"]``): the project, the layout, the temporary
    PDF and PNG (beside the final ones, renamed by :func:`print_report`) and the PNG's dpi."""
    pdf, png = Path(pdf), Path(png)
    return {"project": os.fspath(project), "layout": layout, "dpi": float(dpi),
            "pdf": os.fspath(pdf.with_name(f".{pdf.name}.tmp.pdf")),
            "png": os.fspath(png.with_name(f".{png.name}.tmp.png")),
            "final_pdf": os.fspath(pdf), "final_png": os.fspath(png)}


def print_report(run: ChildRun, spec: dict[str, Any]) -> dict[str, Any]:
    """Check what the print part of a child did, move the PDF and PNG into place and return the
    report of :func:`export_layout`.

    Parameters
    ----------
    run : ChildRun
        The child that ran :data:`PRINT_PART`.
    spec : dict
        Its :func:`print_spec`.

    Returns
    -------
    dict
        As :func:`export_layout` returns.
    """
    tmp_pdf, tmp_png = Path(spec["pdf"]), Path(spec["png"])
    rep = run.result("GEOFIRE_MAP")
    if rep is None:
        return _failed(run.why_not(), tmp_pdf, tmp_png)
    if not rep.get("layout"):
        return {**_failed(f"no layout {spec['layout']!r} in {spec['project']}", tmp_pdf, tmp_png), **rep}
    if rep.get("pdf") != 0 or rep.get("png") != 0 or not tmp_pdf.exists() or not tmp_png.exists():
        return {**_failed("QGIS could not export the layout", tmp_pdf, tmp_png), **rep}
    if run.returncode != 0:  # after the report: the files are written, QGIS failed on the way out
        log.info("the map print's QGIS exited with %d after its work: %s", run.returncode, run.stderr.strip()[-300:])
    rep["png_ink"] = _ink(tmp_png)
    os.replace(tmp_pdf, spec["final_pdf"])
    os.replace(tmp_png, spec["final_png"])
    rep["written"] = True
    return rep


def without_qgis(why: str) -> dict[str, Any]:
    """The report of :func:`export_layout` when no Python with PyQGIS can print."""
    log.info("map sheet not printed: %s", why)
    return {"written": False, "reason": why}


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
