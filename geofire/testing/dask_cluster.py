"""A real Dask cluster on this machine, for tests and benchmarks: a scheduler and workers
started as separate processes with distributed's own command line (``dask scheduler``,
``dask worker``), as an operator starts them, and always torn down.

    with dask_cluster(folder, n_workers=2) as cluster:
        client = distributed.Client(cluster.address)

Unlike a :class:`distributed.LocalCluster` it shares nothing with the calling process: the
workers import geofire, torch and GDAL themselves and see only what they read from files.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geofire.workflow.executors import WORKER_DASK_CONFIG

__all__ = ["DaskCluster", "dask_cluster"]


@dataclass
class DaskCluster:
    """A running cluster: the scheduler's address and file, the processes, their log files."""

    address: str
    scheduler_file: Path
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)
    logs: list[Path] = field(default_factory=list)

    def log_tail(self, chars: int = 3000) -> str:
        """The end of every process's log, for an assertion message."""
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-chars:]}" for p in self.logs if p.exists())


def _dask_cli() -> str:
    exe = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    if exe is None:
        raise FileNotFoundError("the `dask` command (distributed's command line) is not installed next to "
                                f"{sys.executable}; pip install 'dask[distributed]'")
    return exe


def _stop(procs: list[subprocess.Popen[bytes]], grace_s: float) -> None:
    """SIGTERM each process group (a worker's nanny and its worker process), workers first,
    then SIGKILL whatever is still alive after ``grace_s``."""
    for p in reversed(procs):
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=grace_s)


def _read_scheduler_file(cluster: DaskCluster, timeout_s: float) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cluster.processes[0].poll() is not None:
            raise RuntimeError(f"dask scheduler exited early:\n{cluster.log_tail()}")
        try:
            return str(json.loads(cluster.scheduler_file.read_text())["address"])
        except (FileNotFoundError, json.JSONDecodeError, KeyError):  # not written yet, or half written
            time.sleep(0.2)
    raise TimeoutError(f"no scheduler file after {timeout_s} s:\n{cluster.log_tail()}")


def _nested(dotted: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b.c": 1}`` -> ``{"a": {"b": {"c": 1}}}`` (a Dask config file's shape)."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        *path, last = key.split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    return out


@contextlib.contextmanager
def dask_cluster(folder: str | os.PathLike[str], n_workers: int = 2, *, env: Mapping[str, str] | None = None,
                 config: Mapping[str, Any] | None = None, timeout_s: float = 90.0,
                 grace_s: float = 15.0) -> Iterator[DaskCluster]:
    """Start ``dask scheduler`` and ``n_workers`` ``dask worker`` processes (one thread each),
    wait until every worker has joined, yield the cluster, then stop them all.

    Parameters
    ----------
    folder
        Where the scheduler file, the logs and the workers' scratch folders go (created).
    n_workers
        Worker processes, each ``--nworkers 1 --nthreads 1``.
    env
        Extra environment of the processes (e.g. thread limits); the rest is this process's.
    config
        Dask settings of the processes, dotted keys (default
        :data:`geofire.workflow.executors.WORKER_DASK_CONFIG`), written to a config file that
        ``DASK_CONFIG`` names, as an operator would.
    timeout_s
        Most seconds to wait for the scheduler file and for the workers to join.
    grace_s
        Seconds between SIGTERM and SIGKILL at teardown.

    Yields
    ------
    DaskCluster
        The running cluster; it listens on 127.0.0.1 only, without dashboards.

    Raises
    ------
    ValueError
        If ``n_workers`` is less than 1.
    TimeoutError
        If the scheduler or the workers do not come up within ``timeout_s``.
    """
    from distributed import Client

    if n_workers < 1:
        raise ValueError(f"n_workers must be at least 1, got {n_workers}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    cluster = DaskCluster(address="", scheduler_file=root / "scheduler.json")
    cluster.scheduler_file.unlink(missing_ok=True)
    dask = _dask_cli()
    config_file = root / "dask-config.yaml"
    config_file.write_text(json.dumps(_nested(WORKER_DASK_CONFIG if config is None else config)))  # JSON is YAML
    penv = {**os.environ, **(env or {}), "DASK_CONFIG": os.fspath(config_file)}

    def start(args: list[str], name: str) -> None:
        log = root / f"{name}.log"
        cluster.logs.append(log)
        with open(log, "wb") as fh:
            # its own session and process group: killpg reaches the nanny's worker process too
            cluster.processes.append(subprocess.Popen([dask, *args], stdout=fh, stderr=subprocess.STDOUT,
                                                      cwd=root, env=penv, start_new_session=True))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(cluster.scheduler_file)], "scheduler")
        cluster.address = _read_scheduler_file(cluster, timeout_s)
        for i in range(n_workers):
            start(["worker", "--scheduler-file", str(cluster.scheduler_file), "--nworkers", "1", "--nthreads", "1",
                   "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(root / f"worker{i}")],
                  f"worker{i}")
        with Client(cluster.address, timeout=f"{timeout_s}s") as client:
            try:
                client.wait_for_workers(n_workers, timeout=timeout_s)
            except TimeoutError as exc:
                raise TimeoutError(f"{n_workers} worker(s) did not join in {timeout_s} s:\n{cluster.log_tail()}") \
                    from exc
        yield cluster
    finally:
        _stop(cluster.processes, grace_s)
