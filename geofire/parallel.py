"""Fan the parts of one step (image strips, tiles) out to a Dask cluster, or run them here.

:func:`iter_tasks` is ``(func(x) for x in items)``: the same results, in the same order,
whether the parts run in this process or as Dask tasks. They go to the cluster when one is
active:

* inside a Dask task (an AOI task of ``geofire run --executor dask``): through
  :func:`distributed.worker_client`, so the calling task leaves its worker thread while it
  waits and a 1-thread worker can run the parts;
* in a process that holds a Dask client (``distributed.Client(...)`` made by the caller):
  through that client;
* or through the client given as ``client``.

At most ``in_flight`` parts are submitted at a time and their results are taken one at a
time, in order, so a caller that writes each result as it arrives keeps constant memory
however many parts there are. Parts take and return plain values (paths, windows, arrays):
each reads its own input from a file the workers can see; the caller is the one writer.

This module sits beside the core layers (it imports no geofire layer), so the domain code
(``geofire.roads``) can fan out without importing the workflow runner.
"""

from __future__ import annotations

import contextlib
import itertools
import time
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator
from typing import Any

__all__ = ["cluster_active", "iter_tasks", "map_tasks"]


def _in_dask_task() -> bool:
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def _default_client() -> Any:
    try:
        from distributed import default_client

        return default_client()
    except (ImportError, ValueError):  # no distributed, or no client in this process
        return None


def cluster_active(client: Any = None) -> bool:
    """Whether :func:`iter_tasks` with this ``client`` argument would use a Dask cluster."""
    if client is False:
        return False
    return client is not None or _in_dask_task() or _default_client() is not None


@contextlib.contextmanager
def _cluster(client: Any) -> Iterator[Any]:
    """The client to submit to (None: run here). Inside a Dask task it is a
    :func:`~distributed.worker_client` (the task secedes from its thread while inside)."""
    if client is False:
        yield None
    elif client is not None:
        yield client
    elif _in_dask_task():
        from distributed import worker_client

        with worker_client() as wc:
            yield wc
    else:
        yield _default_client()


def iter_tasks(func: Callable[[Any], Any], items: Iterable[Any], *, client: Any = None,
               in_flight: int | None = None, name: str = "geofire-part") -> Generator[Any, None, None]:
    """Yield ``func(x)`` for each of ``items``, in order, as Dask tasks when a cluster is active.

    Parameters
    ----------
    func
        A module-level function (workers import it by name) taking and returning plain values.
    items
        The parts' arguments; read lazily, ``in_flight`` ahead of the one being yielded.
    client
        ``None``: the active cluster if any (see the module docstring), else here;
        a ``distributed.Client``: that one; ``False``: always here, one after the other.
    in_flight
        Most parts submitted and not yet yielded (default: twice the cluster's worker
        threads, so every worker has the next part queued while the caller takes one).
    name
        Prefix of the Dask task keys (``NAME-INDEX-STAMP``), as the dashboard shows them.

    Yields
    ------
    Any
        ``func(item)``, in the order of ``items``.

    Raises
    ------
    ValueError
        If ``in_flight`` is less than 1.
    Exception
        Whatever ``func`` raised, for the first part that failed; the parts still pending are
        cancelled.
    """
    if in_flight is not None and in_flight < 1:
        raise ValueError(f"in_flight must be at least 1, got {in_flight}")
    with _cluster(client) as c:
        if c is None:
            for x in items:
                yield func(x)
            return
        limit = in_flight or max(2, 2 * sum(c.nthreads().values()))
        stamp = time.time_ns()
        todo = enumerate(items)
        pending: deque[Any] = deque()

        def submit(batch: Iterable[tuple[int, Any]]) -> None:
            for i, x in batch:
                pending.append(c.submit(func, x, key=f"{name}-{i}-{stamp}", pure=False))

        try:
            submit(itertools.islice(todo, limit))
            while pending:
                fut = pending.popleft()
                result = fut.result()
                fut.release()  # the worker may drop its copy now
                submit(itertools.islice(todo, 1))
                yield result
        finally:
            for fut in pending:  # the caller stopped early or a part failed
                fut.cancel()


def map_tasks(func: Callable[[Any], Any], items: Iterable[Any], *, client: Any = None,
              name: str = "geofire-part") -> list[Any]:
    """``[func(x) for x in items]``, as Dask tasks when a cluster is active (see :func:`iter_tasks`).

    Parameters
    ----------
    func
        A module-level function taking and returning plain values; each part should write its
        own file and return its path, and the calling step merge them as the one writer.
    items
        The parts' arguments.
    client
        As for :func:`iter_tasks`.
    name
        Prefix of the Dask task keys.

    Returns
    -------
    list
        ``func(item)`` for each item, in order.
    """
    items = list(items)
    return list(iter_tasks(func, items, client=client, in_flight=max(1, len(items)), name=name))
