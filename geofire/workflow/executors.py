"""Run many workflows (one per AOI): serially, or as Dask tasks on a cluster.

``run_many(paths, executor="dask")`` submits one task per AOI. A task takes plain values (the
workflow file path, the output root, flags, worker settings) and returns a plain dict; it
loads the workflow and runs :func:`geofire.workflow.runner.run_workflow` *on the worker*, so
nothing but paths and small dicts crosses the wire and rasters are opened inside the worker
process. Without a scheduler address a :class:`distributed.LocalCluster` is started: worker
processes (``spawn`` start method -- GDAL, numba and torch do not survive ``fork``), one thread
each, and per-worker limits on GDAL's block cache and on the thread pools of GDAL, torch
(OpenMP/MKL) and numba, so ``n_workers`` AOIs side by side do not oversubscribe the CPUs.

No file is written by two processes: every AOI writes only into its own run folder (its own
GeoPackage included); two workflows that would share an output folder are refused before
anything is submitted. One failing AOI is reported in its summary and never stops the others.
A full or read-only disk or a permission denied, on a worker or here, is reported as the CLI
reports it for one run (the path and what to do; ``error_kind`` ``"environment"``, exit 2),
never as a crash.

Inside one AOI task the steps fan their own parts out to the same cluster with
:func:`geofire.parallel.iter_tasks` / :func:`~geofire.parallel.map_tasks` (re-exported here):
the road inference sends one task per strip of tiles.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import socket
import time
import traceback
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from geofire.errors import ConfigError, GeofireError, environment_error

# fan-out inside one AOI: lives beside the core so that domain code can use it too
from geofire.parallel import iter_tasks, map_tasks

__all__ = ["RunSummary", "WorkerSettings", "run_many", "local_cluster", "apply_worker_settings", "map_tasks",
           "iter_tasks", "WORKER_DASK_CONFIG"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorkerSettings:
    """Per-worker resource limits (applied as environment variables before the heavy libraries
    are imported, and again inside every task)."""

    #: GDAL raster block cache per worker, MB (GDAL's default is 5 % of RAM *per process*).
    gdal_cachemax_mb: int = 256
    #: threads GDAL may use for (de)compression and warping inside one task.
    gdal_threads: int = 1
    #: intra-op threads of torch / OpenMP / MKL / OpenBLAS and numba's pool.
    compute_threads: int = 1

    def env(self) -> dict[str, str]:
        t = str(self.compute_threads)
        return {
            "GDAL_CACHEMAX": str(self.gdal_cachemax_mb),
            "GDAL_NUM_THREADS": str(self.gdal_threads),
            "OMP_NUM_THREADS": t, "MKL_NUM_THREADS": t, "OPENBLAS_NUM_THREADS": t,
            "NUMBA_NUM_THREADS": t,
        }


def apply_worker_settings(settings: dict[str, Any] | WorkerSettings) -> dict[str, str]:
    """Apply settings in this process: environment, GDAL config, torch threads if loaded."""
    s = settings if isinstance(settings, WorkerSettings) else WorkerSettings(**settings)
    env = s.env()
    os.environ.update(env)
    import sys

    torch = sys.modules.get("torch")
    if torch is not None:  # already imported: OMP_NUM_THREADS is read only at import
        torch.set_num_threads(s.compute_threads)
    return env


@dataclass
class RunSummary:
    """What happened to one workflow (plain data: it travels back from a worker)."""

    workflow: str
    name: str | None = None
    status: str = "failed"  # succeeded | failed
    run_id: str | None = None
    run_dir: str | None = None
    steps: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    error: str | None = None
    #: "input" for a GeofireError (the user's data/config), "environment" for a full or read-only
    #: disk or a permission denied (:func:`geofire.errors.environment_error`), "crash" for anything else
    error_kind: str | None = None
    worker: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "succeeded"

    def __str__(self) -> str:
        who = self.name or Path(self.workflow).stem
        if self.ok:
            ran = sum(1 for v in self.steps.values() if v == "ran")
            skipped = sum(1 for v in self.steps.values() if v == "skipped")
            return (f"{who}: succeeded in {self.seconds:.1f} s ({ran} step(s) ran, {skipped} reused) "
                    f"-> {self.run_dir}")
        first = (self.error or "").splitlines()[0] if self.error else "unknown error"
        return f"{who}: FAILED after {self.seconds:.1f} s: {first}"


def _run_task(spec: dict[str, Any]) -> dict[str, Any]:
    """One AOI, on a worker (or in-process for the serial executor). Never raises."""
    import rasterio

    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import run_workflow

    t0 = time.perf_counter()
    summary = RunSummary(workflow=spec["workflow"], name=spec.get("name"),
                         worker=f"{socket.gethostname()}:{os.getpid()}")
    try:
        settings = spec.get("settings")
        gdal_opts: dict[str, Any] = {}
        if settings is not None:
            env = apply_worker_settings(settings)
            gdal_opts = {"GDAL_CACHEMAX": int(env["GDAL_CACHEMAX"]), "GDAL_NUM_THREADS": env["GDAL_NUM_THREADS"]}
        with rasterio.Env(**gdal_opts):
            wf = load_workflow(spec["workflow"])
            summary.name = wf.name
            result = run_workflow(wf, workflow_path=spec["workflow"], out_root=spec["out_root"],
                                  force=spec.get("force", False), from_step=spec.get("from_step"))
        summary.status = result.status
        summary.run_id = result.run_id
        summary.run_dir = os.fspath(result.run_dir)
        summary.steps = {r.name: r.status for r in result.steps}
    except GeofireError as exc:
        summary.error, summary.error_kind = str(exc), "input"
        summary.error += "".join(f"\n{n}" for n in getattr(exc, "__notes__", []))
    except Exception as exc:
        _failed(summary, exc, traceback.format_exc())
    summary.seconds = round(time.perf_counter() - t0, 3)
    return asdict(summary)


def _failed(summary: RunSummary, exc: BaseException, trace: str = "") -> None:
    """Record an error that is not a :class:`GeofireError` in ``summary``: the machine's (disk
    full, read-only, permission denied: the path and what to do, kind ``"environment"``) or a
    crash (type, message and ``trace``)."""
    environment = environment_error(exc)
    if environment is not None:
        summary.error, summary.error_kind = environment, "environment"
        summary.error += "".join(f"\n{n}" for n in getattr(exc, "__notes__", []))
    else:
        summary.error, summary.error_kind = f"{type(exc).__name__}: {exc}" + (f"\n{trace}" if trace else ""), "crash"


#: Dask settings for geofire's worker processes (dotted keys, as ``dask.config.set`` takes them).
#: Dask's nanny puts ``MALLOC_TRIM_THRESHOLD_=65536`` into every worker it starts, so that freed
#: memory goes back to the system at once; but any explicit glibc malloc setting also turns off
#: glibc's adaptive mmap threshold, and every large torch / numpy buffer is then mapped and
#: page-faulted afresh: road inference measured 1.3x slower per strip. ``None`` leaves it unset.
WORKER_DASK_CONFIG: dict[str, Any] = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def local_cluster(n_workers: int = 2, settings: WorkerSettings | None = None, **kwargs: Any) -> Any:
    """A :class:`distributed.LocalCluster` set up for geofire: spawned worker processes with
    one thread each, the per-worker limits of ``settings`` in their environment from the start,
    listening on localhost only."""
    import dask
    from distributed import LocalCluster

    s = settings or WorkerSettings()
    dask.config.set({"distributed.worker.multiprocessing-method": "spawn", **WORKER_DASK_CONFIG})
    # the scheduler's HTTP endpoint on a free localhost port: no fixed 8787 to collide with
    opts: dict[str, Any] = dict(n_workers=n_workers, threads_per_worker=1, processes=True,
                                dashboard_address="127.0.0.1:0", silence_logs=logging.WARNING, env=s.env())
    opts.update(kwargs)
    return LocalCluster(**opts)


def _specs(workflow_paths: Sequence[str | os.PathLike[str]], out_root: str | os.PathLike[str] | None,
           force: bool, from_step: str | None, settings: WorkerSettings | None
           ) -> tuple[list[dict[str, Any] | None], list[RunSummary | None]]:
    """Validate on the client (cheap, and a bad file fails here with its own message), resolve
    every path to an absolute one (a worker's working directory may differ), and refuse two
    workflows that would write the same output folder."""
    from geofire.workflow.loader import load_workflow

    if out_root is not None and len(workflow_paths) > 1:
        raise ConfigError("out_root names one output folder; give one workflow with it "
                          "(several workflows go to outputs/NAME each)")
    specs: list[dict[str, Any] | None] = []
    early: list[RunSummary | None] = []
    roots: dict[str, str] = {}
    for p in workflow_paths:
        path = os.fspath(Path(p).resolve())
        try:
            wf = load_workflow(path)
            root = Path(out_root).resolve() if out_root is not None else Path.cwd().resolve() / "outputs" / wf.name
            if os.fspath(root) in roots:
                raise ConfigError(
                    f"{p}: writes to {root}, as {roots[os.fspath(root)]} does (same name {wf.name!r}); two "
                    "processes must never write one run folder or GeoPackage, so give the workflows "
                    "different names")
            roots[os.fspath(root)] = os.fspath(p)
        except GeofireError as exc:
            specs.append(None)
            early.append(RunSummary(workflow=path, error=str(exc), error_kind="input"))
            continue
        specs.append({"workflow": path, "name": wf.name, "out_root": os.fspath(root), "force": force,
                      "from_step": from_step, "settings": asdict(settings) if settings else None})
        early.append(None)
    return specs, early


def run_many(workflow_paths: Sequence[str | os.PathLike[str]], *, executor: str = "serial",
             scheduler: str | None = None, n_workers: int = 2, out_root: str | os.PathLike[str] | None = None,
             force: bool = False, from_step: str | None = None, settings: WorkerSettings | None = None,
             client: Any = None) -> list[RunSummary]:
    """Run every workflow; returns one :class:`RunSummary` per workflow, in the given order.

    ``executor``: ``"serial"`` (in this process, one after the other) or ``"dask"`` (one task
    per AOI on ``client``, else on the scheduler at ``scheduler``, else on a fresh
    :func:`local_cluster` with ``n_workers`` workers). ``settings``: per-worker limits
    (default :class:`WorkerSettings` for Dask; the serial executor changes nothing in this
    process unless given). Failures are in the summaries, never raised, except a usage error
    (unknown executor, ``out_root`` with several workflows).
    """
    if executor not in ("serial", "dask"):
        raise ConfigError(f"executor {executor!r}: use 'serial' or 'dask'")
    if n_workers < 1:
        raise ConfigError(f"n_workers must be at least 1, got {n_workers}")
    if executor == "dask" and settings is None:
        settings = WorkerSettings()
    specs, results = _specs(workflow_paths, out_root, force, from_step, settings)
    for r in results:
        if r is not None:
            log.error("%s", r)
    todo = [(i, s) for i, s in enumerate(specs) if s is not None]
    if executor == "serial":
        for i, spec in todo:
            results[i] = RunSummary(**_run_task(spec))
            log.info("%s", results[i])
        return [r for r in results if r is not None]

    if importlib.util.find_spec("distributed") is None:  # pragma: no cover - a declared dependency
        raise ConfigError("the dask executor needs dask[distributed]: pip install 'dask[distributed]'")
    _run_on_dask(todo, specs, results, client=client, scheduler=scheduler, n_workers=n_workers, settings=settings)
    return [r for r in results if r is not None]


def _run_on_dask(todo: list[tuple[int, dict[str, Any]]], specs: list[dict[str, Any] | None],
                 results: list[RunSummary | None], *, client: Any, scheduler: str | None, n_workers: int,
                 settings: WorkerSettings | None) -> None:
    """One Dask task per workflow; fills ``results`` in place (a dead worker fails its AOI only)."""
    import distributed

    own_cluster = None
    own_client = None
    dlog = logging.getLogger("distributed")
    dlog_level = dlog.level
    if not log.isEnabledFor(logging.INFO):  # Dask's chatter only when the user asked for -v
        dlog.setLevel(logging.WARNING)
    try:
        if client is None:
            own_cluster, own_client = _dask_client(scheduler, n_workers, settings)
            client = own_client
        futures = {}
        for i, spec in todo:
            fut = client.submit(_run_task, spec, key=f"geofire-{spec['name']}-{os.getpid()}-{time.time_ns()}",
                                pure=False)
            futures[fut] = i
        for fut in distributed.as_completed(list(futures)):
            i = futures[fut]
            try:
                results[i] = RunSummary(**fut.result())
            except Exception as exc:  # the worker died (e.g. killed for memory): only this AOI fails
                spec = specs[i] or {}
                lost = RunSummary(workflow=spec.get("workflow", ""), name=spec.get("name"))
                _failed(lost, exc)
                results[i] = lost
            log.info("%s", results[i])
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
        dlog.setLevel(dlog_level)


def _dask_client(scheduler: str | None, n_workers: int, settings: WorkerSettings | None) -> tuple[Any, Any]:
    """(own cluster or None, client): a fresh local cluster, or the scheduler at ``scheduler``."""
    import distributed

    if scheduler is None:
        cluster = local_cluster(n_workers, settings)
        return cluster, distributed.Client(cluster)
    try:
        return None, distributed.Client(scheduler, timeout="30s")
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"cannot reach the Dask scheduler at {scheduler} ({exc}); start one "
                          "(`dask scheduler`) or leave --scheduler out for a local cluster") from exc
