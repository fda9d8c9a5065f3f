"""Run a workflow: ordered, cached steps writing one run folder.

``outputs/NAME/<UTC run id>/`` holds everything one run produced plus ``manifest.json``;
``outputs/NAME/latest`` points at the newest *successful* run. A step is skipped (its files
copied from the previous run: a reflink clone where the filesystem supports it, so run folders
never share a file) when its cache key -- config sections, the fingerprints of the external
files it reads and of the upstream files it consumes, and the geofire version -- equals the one
recorded in the previous successful run and those files still exist.

An output folder is geofire's when it holds the marker file ``.geofire`` (written on first use),
or -- folders from before the marker -- run folders with a geofire ``manifest.json``; a run
refuses any other non-empty folder before writing anything. SIGTERM
stops a run like Ctrl-C (manifest ``interrupted``, ``latest`` unchanged); the next run of the
workflow removes the staging files that killed runs left behind.
"""

from __future__ import annotations

import errno
import fcntl
import functools
import hashlib
import json
import logging
import os
import platform
import re
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from geofire import __version__
from geofire.aoi import load_aoi
from geofire.errors import ConfigError, GeofireError, InputDataError
from geofire.grid import atomic_output
from geofire.processing_grid import workflow_grid
from geofire.stages import ALL_STEPS as _STAGE_STEPS
from geofire.stages import STAGES
from geofire.stages.contract import RunSettings, Step, StepContext
from geofire.workflow.fingerprint import FingerprintCache, hash_json
from geofire.workflow.loader import load_workflow
from geofire.workflow.locks import exclusive_lock
from geofire.workflow.resources import check_resources
from geofire.workflow.schema import Workflow
from geofire.workflow.wiring import check_wiring

__all__ = ["ALL_STEPS", "RunResult", "StepRecord", "enabled_steps", "make_context", "run_workflow", "versions"]

log = logging.getLogger(__name__)

#: Every known step in data-flow order (tests replace it with stand-ins).
ALL_STEPS: list[Step] = list(_STAGE_STEPS)

#: Top-level fields every step depends on.
_SHARED_FIELDS = ("name", "synthetic", "aoi", "crs", "reference_time", "resolution_m", "margin_m")

#: Files of the run itself, never of one step (a reused step must not bring the old run's).
_RUN_FILES = frozenset({"manifest.json", "run.log"})

ProgressFn = Callable[[str, str, str], None]  # (event, step, message); event: start|message|done


@dataclass
class StepRecord:
    name: str
    status: str  # ran | skipped | failed
    seconds: float = 0.0
    outputs: dict[str, str] = field(default_factory=dict)  # logical name -> path relative to run dir
    cache_key: str = ""
    message: str = ""
    used_inputs: list[str] = field(default_factory=list)  # upstream logical names the step read
    output_fingerprints: dict[str, str] = field(default_factory=dict)  # content hashes when written
    notices: list[dict[str, str]] = field(default_factory=list)  # partial results: {kind, message}
    # every other file the step wrote (quicklook frames, style sidecars) -> content hash, so a
    # reused step brings them too and a cached run folder is as complete as a fresh one
    files: dict[str, str] = field(default_factory=dict)


@dataclass
class RunResult:
    name: str
    run_id: str
    run_dir: Path
    status: str  # succeeded | failed
    steps: list[StepRecord]
    manifest_path: Path

    @property
    def outputs(self) -> dict[str, Path]:
        """Every file of the run by product name."""
        return {k: self.run_dir / v for r in self.steps for k, v in r.outputs.items()}

    @property
    def notices(self) -> list[tuple[str, str, str]]:
        """Partial results of the run, ``(step, kind, message)``, in step order (reused steps
        included: their results are still partial)."""
        return [(r.name, n["kind"], n["message"]) for r in self.steps for n in r.notices]


def versions() -> dict[str, str]:
    """Versions that go into every manifest (torch read from metadata: importing it is slow)."""
    import numpy
    import pyproj
    import rasterio

    def dist(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    return {
        "geofire": __version__,
        "python": platform.python_version(),
        "gdal": rasterio.__gdal_version__,
        "proj": pyproj.proj_version_str,
        "rasterio": rasterio.__version__,
        "numpy": numpy.__version__,
        "torch": dist("torch"),
        "shapely": dist("shapely"),
        "geopandas": dist("geopandas"),
        "networkx": dist("networkx"),
    }


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 of geofire's own code and bundled files: a step reruns when the code that made
    its outputs changed, not only when the version number does (matters for development
    installs; a release install hashes the same every time)."""
    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    bundled = (".py", ".pt", ".json", ".qml", ".js", ".css", ".html")  # code, weights, styles, the web map's page
    for f in sorted(p for p in pkg.rglob("*") if p.is_file() and p.suffix in bundled):
        if "__pycache__" in f.parts:
            continue
        h.update(f.relative_to(pkg).as_posix().encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def enabled_steps(wf: Workflow) -> list[Step]:
    """The steps ``wf`` asks for, in run order."""
    return [s for s in ALL_STEPS if s.is_enabled(wf)]


def make_context(wf: Workflow, step: Step | str, *, run_dir: str | os.PathLike[str], aoi: Any = None,
                 inputs: dict[str, Path] | None = None,
                 progress: Callable[[str], None] | None = None) -> StepContext[Any]:
    """The context the runner gives ``step`` of ``wf``: for running one step from Python.

    Parameters
    ----------
    wf
        The workflow.
    step
        The step, or its name (one of :data:`ALL_STEPS`).
    run_dir
        The folder its outputs go into.
    aoi
        The loaded AOI (default: loaded from ``wf.aoi`` in ``wf.crs``).
    inputs
        Files of earlier steps by product name.
    progress
        Called with one-line status messages.

    Returns
    -------
    geofire.stages.contract.StepContext
        With the run's grid as a run would decide it (:func:`geofire.processing_grid.workflow_grid`).
    """
    if isinstance(step, str):
        by_name = {s.name: s for s in ALL_STEPS}
        if step not in by_name:
            raise ConfigError(f"no step {step!r}; the steps are: {', '.join(by_name)}")
        step = by_name[step]
    if aoi is None:
        aoi = load_aoi(wf.aoi, crs=wf.crs, name=wf.name)
    settings = RunSettings.of(wf, grid_window=workflow_grid(wf, aoi).window)
    return StepContext(config=step.config_of(wf), settings=settings, aoi=aoi,
                       run_dir=Path(run_dir), inputs=inputs if inputs is not None else {},
                       progress=progress or (lambda msg: None))


def _shared_key(wf: Workflow, wf_json: dict[str, Any], fps: FingerprintCache,
                grid_window: tuple[int, int, int, int] | None) -> dict[str, Any]:
    """The part of every step's cache key: the top-level fields, the AOI file's fingerprint and,
    when the grid is clipped to the satellite scene, its window (decided by the scene's extent,
    so a new scene that changes the grid reruns every step that works on it)."""
    shared = {k: wf_json.get(k) for k in _SHARED_FIELDS}
    shared["aoi_fingerprint"] = fps.path(wf.aoi)
    if grid_window is not None:
        shared["grid_window"] = list(grid_window)
    return shared


def _step_names() -> list[str]:
    return [s.name for s in ALL_STEPS]


def _run_lock(root: Path, name: str) -> AbstractContextManager[None]:
    lock_path = root / ".lock"
    return exclusive_lock(lock_path, lambda holder: (
        f"another run of workflow {name!r} is in progress ({holder}; lock file {lock_path}). Wait for it "
        "to finish; the lock is released automatically when that process ends."))


#: A run folder's name (:func:`_new_run_dir`): the UTC start time, ``-N`` when several share a second.
_RUN_ID = re.compile(r"\d{8}T\d{6}Z(-\d+)?")
#: The file that marks a folder as a geofire output folder (written by the first run into it).
MARKER = ".geofire"
#: What only geofire puts into an output folder: a folder holding nothing else is geofire's.
_OWN_NAMES = frozenset({MARKER, ".lock", ".fingerprints.json"})
#: Staging names of geofire's atomic writers, left behind only when their process is killed:
#: ``atomic_output`` (geofire.grid) writes ``.<stem>.<8 random chars><suffix>`` next to its target,
#: plus side files GDAL (``.aux.xml``) or SQLite (``-journal``, ``-wal``) add to that name;
#: ``_point_latest`` stages ``.latest.<pid>``.
_STAGING_FILE = re.compile(r"\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?(\.[A-Za-z0-9.]+|-journal|-wal|-shm)?"
                           r"|\.latest\.\d+")
#: Staging folders: ``BlockWriter``'s ``.blk-<8 random chars>`` and the ``tmp<8 random chars>`` that
#: ``write_raster`` and the road-mask writers stage COGs in (``tempfile`` names).
_STAGING_DIR = re.compile(r"\.blk-[a-z0-9_]{8}|tmp[a-z0-9_]{8}")


def _read_manifest(path: Path) -> dict[str, Any] | None:
    """A geofire manifest at ``path``, or None when there is none (or it is not geofire's)."""
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) and "geofire_manifest" in manifest else None


def _is_output_folder(root: Path, entries: list[Path]) -> bool:
    """Whether the non-empty folder ``root`` is one geofire wrote (see the module docstring)."""
    if (root / MARKER).is_file():
        return True
    if all(e.name in _OWN_NAMES or _STAGING_FILE.fullmatch(e.name) for e in entries):
        return True  # a first run killed before it wrote anything else
    runs = [e for e in entries if _RUN_ID.fullmatch(e.name) and e.is_dir() and not e.is_symlink()]
    return any(_read_manifest(d / "manifest.json") is not None for d in runs)


def _check_out_root(root: Path, name: str) -> None:
    """Refuse an output folder geofire would damage, before anything is written to it.

    Parameters
    ----------
    root : Path
        The output folder (``--out`` or ``outputs/NAME``).
    name : str
        The workflow's name (for the suggested folder).

    Raises
    ------
    geofire.errors.ConfigError
        ``root`` is a file; or holds a ``latest`` that is not a symlink; or is a non-empty folder
        that geofire did not write.
    """
    if root.exists() and not root.is_dir():
        raise ConfigError(f"output folder {root} is a file, not a folder: give --out the path of a new folder, "
                          "an empty one, or one geofire wrote before")
    if not root.is_dir():
        return
    latest = root / "latest"
    if latest.exists() and not latest.is_symlink():
        what = "folder" if latest.is_dir() else "file"
        raise ConfigError(f"output folder {root}: {latest} is a {what}, not a symlink. geofire points 'latest' "
                          f"at the newest successful run with a symlink and would have to replace this {what}; "
                          "move it elsewhere, or choose another output folder with --out")
    entries = list(root.iterdir())
    if entries and not _is_output_folder(root, entries):
        shown = ", ".join(sorted(e.name for e in entries)[:5]) + (", ..." if len(entries) > 5 else "")
        raise ConfigError(f"output folder {root} is not empty and geofire did not write it (it holds {shown}). "
                          "A run writes run folders, 'latest' and catalog.json there and would overwrite files "
                          f"of the same names: give --out a new or empty folder, e.g. --out {root / name}")


def _mark_out_root(root: Path) -> None:
    """Create ``root`` and its marker file (a folder checked by :func:`_check_out_root`)."""
    root.mkdir(parents=True, exist_ok=True)
    marker = root / MARKER
    if not marker.is_file():
        marker.write_text("geofire output folder: run folders, 'latest' and catalog.json are written here\n")


def _remove_debris(root: Path) -> list[Path]:
    """Remove the staging files and folders of killed runs; called under the workflow's lock.

    Looks at the top level of ``root`` and, recursively, at every run folder whose manifest does
    not say ``succeeded`` (a run that finished cleans up after itself).

    Parameters
    ----------
    root : Path
        The output folder.

    Returns
    -------
    list of Path
        What was removed.
    """
    removed: list[Path] = []

    def drop(path: Path, is_dir: bool) -> None:
        try:
            if is_dir:
                shutil.rmtree(path)
            else:
                path.unlink()
        except FileNotFoundError:
            return
        removed.append(path)

    for entry in root.iterdir():
        if entry.is_symlink() or entry.is_file():
            if _STAGING_FILE.fullmatch(entry.name):
                drop(entry, False)
        elif entry.is_dir() and _RUN_ID.fullmatch(entry.name):
            manifest = _read_manifest(entry / "manifest.json")
            if manifest is not None and manifest.get("status") == "succeeded":
                continue
            for folder, dirs, files in os.walk(entry):
                here = Path(folder)
                for d in [d for d in dirs if _STAGING_DIR.fullmatch(d) and not (here / d).is_symlink()]:
                    dirs.remove(d)
                    drop(here / d, True)
                for f in files:
                    if _STAGING_FILE.fullmatch(f):
                        drop(here / f, False)
    if removed:
        log.info("removed %d staging file(s) of interrupted runs: %s", len(removed),
                 ", ".join(os.fspath(p.relative_to(root)) for p in removed))
    return removed


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block, SIGTERM (``systemctl stop``, ``kill``) raises KeyboardInterrupt like
    Ctrl-C does, once (a second SIGTERM while the run winds down is ignored). Only in the main
    thread and only where SIGTERM has its default action (a handler of the embedding program wins)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return
    fired = False

    def on_sigterm(signum: int, frame: Any) -> None:
        nonlocal fired
        if not fired:
            fired = True
            raise KeyboardInterrupt("SIGTERM")

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _new_run_dir(root: Path) -> tuple[str, Path]:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    run_id, n = stamp, 1
    while (root / run_id).exists():
        n += 1
        run_id = f"{stamp}-{n}"
    run_dir = root / run_id
    run_dir.mkdir(parents=True)
    return run_id, run_dir


def _previous_manifest(root: Path) -> tuple[Path | None, dict[str, Any] | None]:
    latest = root / "latest"
    mf = latest / "manifest.json"
    if not mf.exists():
        return None, None
    try:
        return latest.resolve(), json.loads(mf.read_text())
    except (OSError, ValueError):
        log.warning("previous manifest %s is unreadable; every step will run", mf)
        return None, None


def _point_latest(root: Path, run_id: str) -> None:
    tmp = root / f".latest.{os.getpid()}"
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    os.symlink(run_id, tmp)
    os.replace(tmp, root / "latest")  # atomic: readers see the old or the new run, never none


def _copy_output(src: Path, dst: Path) -> None:
    """Copy a reused output (file or folder) into the new run folder, file by file with
    :func:`_clone_file`."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst, copy_function=_clone_file, dirs_exist_ok=True)
    else:
        _clone_file(src, dst)


#: ``FICLONE`` from linux/fs.h (``_IOW(0x94, 9, int)``): make a file share another's blocks.
_FICLONE = 0x40049409
#: errno values of a filesystem (or kernel) that cannot clone: fall back to a copy.
_NO_CLONE = frozenset({errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EINVAL, errno.ENOTTY,
                       errno.ENOSYS, errno.EBADF, errno.EPERM})


def _clone_file(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    """Copy ``src`` to ``dst`` as an independent file: a reflink clone (shared blocks until
    either is written: instant, no extra space) on Linux filesystems that support it (Btrfs,
    XFS, bcachefs, ZFS 2.2+), a plain copy elsewhere. Mode and times are kept (like
    :func:`shutil.copy2`)."""
    if os.path.lexists(dst):  # a file inside a folder output already copied: this run's, never the source's
        os.unlink(dst)
    if sys.platform.startswith("linux"):
        try:
            with open(src, "rb") as fin, open(dst, "wb") as fout:
                fcntl.ioctl(fout.fileno(), _FICLONE, fin.fileno())
        except OSError as exc:
            if exc.errno not in _NO_CLONE:
                raise
        else:
            shutil.copystat(src, dst)
            return
    shutil.copy2(src, dst)


def _finish_manifest(path: Path, manifest: dict[str, Any], status: str, fps: FingerprintCache) -> None:
    """Record the run's final status. A run that did not succeed keeps the error that stopped it
    when this write fails too (a full disk): the failure is logged, not raised."""
    manifest["status"] = status
    manifest["finished_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    try:
        fps.save()
        _write_manifest(path, manifest)
    except OSError as exc:
        if status == "succeeded":
            raise
        log.warning("could not record status %r in %s: %s", status, path, exc)


def _write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=False, default=str) + "\n")


def run_workflow(
    workflow: str | os.PathLike[str] | Workflow,
    *,
    out_root: str | os.PathLike[str] | None = None,
    force: bool = False,
    from_step: str | None = None,
    progress: ProgressFn | None = None,
    workflow_path: str | os.PathLike[str] | None = None,
) -> RunResult:
    """Run every enabled step of a workflow into a new run folder.

    The wiring is checked first (:func:`geofire.workflow.wiring.check_wiring`); a step whose
    cache key matches the previous successful run is skipped and its files copied in.

    Parameters
    ----------
    workflow
        The workflow YAML file, or a validated :class:`~geofire.workflow.schema.Workflow`.
    out_root
        Replaces ``outputs/NAME`` (default: ``./outputs/NAME``).
    force
        Rerun every step, ignoring the cache.
    from_step
        Rerun this step and every later one.
    progress
        Called as ``progress(event, step, message)``, event ``start``, ``message`` or ``done``.
    workflow_path
        The file ``workflow`` came from when it is a model (recorded in the manifest).

    Returns
    -------
    RunResult
        The run folder, its status and one record per step.

    Raises
    ------
    geofire.errors.ConfigError
        The workflow is invalid or its wiring incomplete (nothing is written).
    geofire.errors.GeofireError
        A step failed on its input; re-raised after the manifest records the failure, with
        ``latest`` left on the previous good run.
    """
    if isinstance(workflow, Workflow):
        wf, wf_path = workflow, Path(workflow_path) if workflow_path else None
    else:
        wf_path = Path(workflow)
        wf = load_workflow(wf_path)
    notify: ProgressFn = progress or (lambda event, step, message: None)

    steps = enabled_steps(wf)
    names = [s.name for s in steps]
    if from_step is not None and from_step not in names:
        raise ConfigError(
            f"--from {from_step!r}: no such step in this workflow; its steps are: {', '.join(names) or 'none'} "
            f"(all known steps: {', '.join(_step_names())})"
        )
    rerun_from = names.index(from_step) if from_step is not None else len(names)
    wiring = check_wiring(wf, ALL_STEPS)
    if wiring:
        raise ConfigError("\n".join(p.message for p in wiring))

    root = Path(out_root) if out_root is not None else Path.cwd() / "outputs" / wf.name
    aoi = load_aoi(wf.aoi, crs=wf.crs, name=wf.name)
    # the grid of the run, the same in every step: the AOI grid clipped to the satellite scene
    # (an InputDataError naming both bounds when they do not overlap, before anything is written)
    grid = workflow_grid(wf, aoi)
    settings = RunSettings.of(wf, grid_window=grid.window)
    # memory and disk, before anything is allocated or written
    resources = check_resources(wf, out_root=root, aoi=aoi, grid=grid)
    if resources:
        raise ConfigError("\n".join(resources))

    _check_out_root(root, wf.name)
    _mark_out_root(root)

    with _sigterm_as_interrupt(), _run_lock(root, wf.name):
        _remove_debris(root)
        prev_dir, prev = _previous_manifest(root)
        prev_steps = {s["name"]: s for s in (prev or {}).get("steps", [])}
        run_id, run_dir = _new_run_dir(root)
        fps = FingerprintCache(root / ".fingerprints.json")
        wf_json = wf.to_json()
        shared = _shared_key(wf, wf_json, fps, grid.window)
        code = code_fingerprint()
        manifest: dict[str, Any] = {
            "geofire_manifest": 1,
            "name": wf.name,
            "run_id": run_id,
            "status": "running",
            "synthetic": wf.synthetic,
            "started_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "finished_at": None,
            "workflow_file": os.fspath(wf_path.resolve()) if wf_path else None,
            "versions": versions(),
            "code_fingerprint": code,
            "processing_crs": aoi.crs.to_string(),
            "config": wf_json,
            "inputs": {os.fspath(wf.aoi): shared["aoi_fingerprint"]},
            "steps": [],
            "not_enabled": [s.name for s in ALL_STEPS if s not in steps],
        }
        manifest_path = run_dir / "manifest.json"
        _write_manifest(manifest_path, manifest)
        records: list[StepRecord] = []
        produced: dict[str, Path] = {}
        produced_fps: dict[str, str] = {}  # fingerprints taken when each file was produced
        status = "failed"
        run_log = _attach_run_log(run_dir / "run.log")
        try:
            for i, step in enumerate(steps):
                needs = step.needs_for(wf)
                missing = [n for n in needs if n not in produced]
                if missing:  # declared by an earlier step, but it did not write it for this data
                    raise InputDataError(
                        f"step {step.name!r} needs {', '.join(missing)}, which the earlier steps did not write "
                        f"for this input (steps here: {', '.join(names)}); see their messages above")
                external = {os.fspath(p): fps.path(Path(p)) for p in step.files_for(wf)}
                manifest["inputs"].update(external)

                def key_for(used: list[str], step: Step = step, external: dict[str, str] = external) -> str:
                    return hash_json({
                        "step": step.name, "version": __version__, "code": code, "shared": shared,
                        "sections": {s: wf_json.get(s) for s in step.cache_sections()},
                        "external": external,
                        "upstream": {n: produced_fps.get(n, "absent") for n in sorted(set(used))},
                    })

                old = prev_steps.get(step.name) or {}
                # the inputs this step read last time (a step that did not read s2_stack does not
                # rerun because a new pass changed it); first run: everything it declares
                guess = [*needs, *old.get("used_inputs", step.optional)]
                record = _try_reuse(step, key_for(guess), guess, prev_dir, old, run_dir, fps,
                                    force or i >= rerun_from)
                if record is None:
                    record = _run_step(step, wf, settings, aoi, run_dir, produced, notify)
                    if record.status == "ran":
                        record.used_inputs = sorted(set(needs) | set(record.used_inputs))
                        record.output_fingerprints = {k: fps.path(run_dir / v) for k, v in record.outputs.items()}
                        record.files = {rel: fps.file(run_dir / rel) for rel in record.files}
                    record.cache_key = key_for(record.used_inputs)
                else:
                    notify("start", step.name, "unchanged: reusing previous outputs")
                records.append(record)
                manifest["steps"].append(asdict(record))
                _write_manifest(manifest_path, manifest)
                notify("done", step.name, record.status)
                if record.status == "failed":
                    break
                produced.update({k: run_dir / v for k, v in record.outputs.items()})
                produced_fps.update(record.output_fingerprints)
            else:
                status = "succeeded"
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (see _sigterm_as_interrupt)
            status = "interrupted"
            raise
        finally:
            _finish_manifest(manifest_path, manifest, status, fps)
            _detach_run_log(run_log, status)
        result = RunResult(wf.name, run_id, run_dir, status, records, manifest_path)
        if status == "succeeded":
            _point_latest(root, run_id)
            for stage in STAGES:
                for hook in stage.on_success:
                    hook(run_dir, settings, getattr(wf, stage.section, None), aoi)
        else:
            _raise_step_error(records, run_dir, prev_dir)
        return result


def _attach_run_log(path: Path) -> logging.Handler:
    """The run's geofire messages into the run folder's ``run.log``: timestamped (UTC), one line
    each, at the level the ``geofire`` logger lets through (the CLI lets INFO through whatever
    the terminal shows)."""
    handler = logging.FileHandler(path, encoding="utf-8")
    formatter = logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s", datefmt="%Y-%m-%dT%H:%M:%SZ")
    formatter.converter = time.gmtime
    handler.setFormatter(formatter)
    logging.getLogger("geofire").addHandler(handler)
    log.info("run folder %s", path.parent)
    return handler


def _detach_run_log(handler: logging.Handler, status: str) -> None:
    log.info("run %s", status)
    logging.getLogger("geofire").removeHandler(handler)
    handler.close()


def _raise_step_error(records: list[StepRecord], run_dir: Path, prev_dir: Path | None) -> None:
    """Raise the error of the failed last step (if it kept one), noting where the run folder and
    ``latest`` stand."""
    failed = records[-1] if records else None
    exc = failed.__dict__.get("_exc") if failed is not None else None
    if exc is not None:
        kept = (f"'latest' still points at the previous good run {prev_dir.name}" if prev_dir
                else "no run of this workflow has succeeded yet, so there is no 'latest'")
        exc.add_note(f"run folder {run_dir} keeps its manifest; {kept}")
        raise exc


def _try_reuse(step: Step, key: str, used: list[str], prev_dir: Path | None, old: dict[str, Any], run_dir: Path,
               fps: FingerprintCache, must_run: bool) -> StepRecord | None:
    if must_run or prev_dir is None or not old:
        return None
    if old.get("cache_key") != key or old.get("status") not in ("ran", "skipped"):
        return None
    outputs: dict[str, str] = old.get("outputs", {})
    recorded: dict[str, str] = old.get("output_fingerprints", {})
    files: dict[str, str] = old.get("files", {})
    for rel, want in [*((rel, recorded.get(name)) for name, rel in outputs.items()), *files.items()]:
        src = prev_dir / rel
        if not src.exists():
            return None
        if want != fps.path(src):
            log.warning("%s: %s changed after step %s wrote it; rerunning the step", prev_dir.name, rel, step.name)
            return None
    t0 = time.perf_counter()
    for rel in sorted({*outputs.values(), *files}):
        _copy_output(prev_dir / rel, run_dir / rel)
    return StepRecord(step.name, "skipped", round(time.perf_counter() - t0, 3), dict(outputs), key,
                      f"unchanged since run {prev_dir.name}", used_inputs=sorted(set(used)),
                      output_fingerprints=dict(recorded), notices=list(old.get("notices", [])), files=dict(files))


class _TrackingInputs(dict[str, Path]):
    """The upstream files a step gets; remembers which names it asked for (present or not),
    so the cache key covers exactly what the step read."""

    def __init__(self, data: dict[str, Path]):
        super().__init__(data)
        self.used: set[str] = set()

    def __getitem__(self, key: str) -> Path:
        self.used.add(key)
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return super().get(key, default)

    def __contains__(self, key: object) -> bool:
        if isinstance(key, str):
            self.used.add(key)
        return super().__contains__(key)

    def _all(self) -> None:
        self.used.update(super().keys())

    def keys(self):
        self._all()
        return super().keys()

    def items(self):
        self._all()
        return super().items()

    def values(self):
        self._all()
        return super().values()

    def __iter__(self):
        self._all()
        return super().__iter__()

    def copy(self) -> dict[str, Path]:
        self._all()
        return dict(super().items())


def _run_step(step: Step, wf: Workflow, settings: RunSettings, aoi: Any, run_dir: Path, produced: dict[str, Path],
              notify: ProgressFn) -> StepRecord:
    notify("start", step.name, step.description or "running")
    inputs = _TrackingInputs(produced)
    ctx = StepContext(config=step.config_of(wf), settings=settings, aoi=aoi, run_dir=run_dir,
                      inputs=inputs, progress=lambda msg: notify("message", step.name, msg))
    before = _file_stamps(run_dir)
    t0 = time.perf_counter()
    try:
        out = step.func(ctx)
    except GeofireError as exc:
        log.info("step %s failed: %s", step.name, exc)  # the caller reports it (the CLI prints it once)
        rec = StepRecord(step.name, "failed", round(time.perf_counter() - t0, 3), {}, "", str(exc))
        return _reraise_later(rec, exc)
    except Exception as exc:
        log.debug("step %s crashed:\n%s", step.name, traceback.format_exc())  # -vv shows it
        rec = StepRecord(step.name, "failed", round(time.perf_counter() - t0, 3), {}, "",
                         f"{type(exc).__name__}: {exc}")
        return _reraise_later(rec, exc)
    _check_declared(step, wf, out or {})
    rel: dict[str, str] = {}
    for name, path in (out or {}).items():
        p = Path(path).resolve()
        try:
            rel[name] = p.relative_to(run_dir.resolve()).as_posix()
        except ValueError as exc:
            raise RuntimeError(f"step {step.name} returned {p}, which is outside the run folder {run_dir}") from exc
        if not p.exists():
            raise RuntimeError(f"step {step.name} reported output {name} = {p}, but it was not written")
    return StepRecord(step.name, "ran", round(time.perf_counter() - t0, 3), rel, "",
                      used_inputs=sorted(inputs.used),
                      notices=[{"kind": n.kind, "message": n.message} for n in ctx.notices],
                      files=dict.fromkeys(_written_besides(run_dir, before, rel.values()), ""))


def _file_stamps(run_dir: Path) -> dict[str, tuple[int, int, int]]:
    """Size, mtime and inode of every file in the run folder (the run's own manifest and log
    aside), by path relative to it."""
    stamps = {}
    for p in run_dir.rglob("*"):
        rel = p.relative_to(run_dir).as_posix()
        if p.is_file() and not p.is_symlink() and rel not in _RUN_FILES:
            st = p.stat()
            stamps[rel] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return stamps


def _written_besides(run_dir: Path, before: dict[str, tuple[int, int, int]], outputs: Iterable[str]) -> list[str]:
    """The files a step created or rewrote in the run folder other than its declared outputs
    (and the files inside output folders)."""
    declared = set(outputs)
    return sorted(rel for rel, stamp in _file_stamps(run_dir).items()
                  if before.get(rel) != stamp and rel not in declared
                  and not any(rel.startswith(f"{d}/") for d in declared))


def _check_declared(step: Step, wf: Workflow, out: dict[str, Path]) -> None:
    """A step writes what it declares: every product it always makes, nothing undeclared
    (a mismatch is a bug in the step, caught here rather than by a later step)."""
    missing = [n for n in step.produces_for(wf) if n not in out]
    extra = [n for n in out if not step.may_write(n, wf)]
    if missing or extra:
        raise RuntimeError(f"step {step.name} does not keep its declaration: "
                           + "; ".join(x for x in (f"did not return {', '.join(missing)}" if missing else "",
                                                   f"returned undeclared {', '.join(sorted(extra))}" if extra else "")
                                       if x))


def _reraise_later(record: StepRecord, exc: BaseException) -> StepRecord:
    """Keep the exception on the record; run_workflow raises it after writing the manifest."""
    record.__dict__["_exc"] = exc
    return record
