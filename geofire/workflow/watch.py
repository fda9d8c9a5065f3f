"""``geofire watch``: rerun workflows when new satellite passes arrive.

One round (:meth:`Watcher.run_once`) does, for every workflow:

1. scan its scene sources (``watch`` section, or the defaults given on the command line), keep
   the scenes over its AOI / in its time range / under its cloud limit;
2. record new scene keys (product ID + processing baseline or STAC ``updated``) in the state;
3. run the workflow once per due scene, oldest pass first, with the satellite scene replaced
   (:func:`scene_variant`); the runner's cache reruns only the satellite-dependent steps and
   copies the rest (the road graph) from the previous run; every run is a normal run
   folder with its manifest;
4. failures are retried with exponential backoff up to ``max_attempts``; one failing scene
   or workflow never stops the others.

State lives in one SQLite file per project (default ``outputs/watch.sqlite``), written in
short transactions (WAL journal, ``synchronous=FULL``). A scene is marked ``running`` -- and
its attempt counted -- in one committed transaction before its run starts, and marked
``done``/``retry``/``gave_up`` in another after it ends. A watcher killed with SIGKILL in
between leaves a ``running`` row; the next round (which holds the state lock, so no other
watcher can be running) marks that run ``interrupted`` and queues the scene again. Running a
round twice processes nothing new.

A settled source entry that cannot be opened as a scene (a ``.zip`` of random bytes, a zip
without Sentinel-2 metadata) is reported once -- an ``unreadable`` event -- and recorded with
its file stamp in the ``unreadable`` table; it is neither waited on nor reported again until
its bytes change.

Every event is one log line, ``event=NAME key=value ...`` (logfmt), on the logger
``geofire.workflow.watch``.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from geofire.errors import ConfigError, GeofireError, RunLockedError
from geofire.scenes import Scene, WatchConfig, discover, filter_scenes, verify_scene
from geofire.scenes.local import UnreadableScene
from geofire.workflow.locks import exclusive_lock
from geofire.workflow.schema import Workflow

__all__ = ["Watcher", "WatchState", "RoundReport", "scene_variant", "default_state_path"]

log = logging.getLogger(__name__)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS scenes (
    workflow      TEXT NOT NULL,
    scene_key     TEXT NOT NULL,
    product_id    TEXT NOT NULL,
    version       TEXT NOT NULL,
    kind          TEXT NOT NULL,
    path          TEXT NOT NULL,
    source        TEXT NOT NULL,
    sensing_time  TEXT,
    stamp         TEXT NOT NULL DEFAULT '',
    status        TEXT NOT NULL,            -- new | running | retry | done | gave_up
    attempts      INTEGER NOT NULL DEFAULT 0,
    next_attempt  REAL NOT NULL DEFAULT 0,  -- unix time
    last_error    TEXT,
    run_id        TEXT,
    run_dir       TEXT,
    first_seen    TEXT NOT NULL,
    updated_at    TEXT NOT NULL,
    PRIMARY KEY (workflow, scene_key)
);
CREATE TABLE IF NOT EXISTS runs (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    workflow      TEXT NOT NULL,
    workflow_file TEXT NOT NULL,
    scene_key     TEXT NOT NULL,
    attempt       INTEGER NOT NULL,
    status        TEXT NOT NULL,            -- running | succeeded | failed | interrupted
    pid           INTEGER,
    host          TEXT,
    started_at    TEXT NOT NULL,
    finished_at   TEXT,
    seconds       REAL,
    run_id        TEXT,
    run_dir       TEXT,
    steps         TEXT,                     -- JSON {step: ran|skipped|failed}
    outputs       TEXT,                     -- JSON {logical name: path}
    error         TEXT
);
CREATE INDEX IF NOT EXISTS runs_by_scene ON runs (workflow, scene_key);
CREATE TABLE IF NOT EXISTS unreadable (
    workflow      TEXT NOT NULL,
    path          TEXT NOT NULL,
    stamp         TEXT NOT NULL,            -- file stamp when reported: new bytes are tried again
    reason        TEXT NOT NULL,
    source        TEXT NOT NULL,
    reported_at   TEXT NOT NULL,
    PRIMARY KEY (workflow, path)
);
"""


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _fmt(value: Any) -> str:
    s = str(value)
    if not s or any(c in s for c in ' "=\n\t'):
        s = json.dumps(s.replace("\n", " | "))
    return s


def _event(level: int, event: str, **fields: Any) -> None:
    """One log line per event: ``event=NAME k=v ...`` (values with spaces JSON-quoted)."""
    parts = [f"event={event}"] + [f"{k}={_fmt(v)}" for k, v in fields.items() if v is not None]
    log.log(level, " ".join(parts))


def _error_text(exc: BaseException) -> str:
    """A user error's own message; anything else (a crash) prefixed with its type."""
    return str(exc) if isinstance(exc, GeofireError) else f"{type(exc).__name__}: {exc}"


def default_state_path() -> Path:
    return Path.cwd() / "outputs" / "watch.sqlite"


class WatchState:
    """The SQLite state of one project: scenes seen per workflow and every run attempt."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self.db.row_factory = sqlite3.Row
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.executescript(_SCHEMA)
            self.db.execute("PRAGMA user_version=1")
        except sqlite3.DatabaseError as exc:
            raise ConfigError(f"watch state {self.path} is not a usable SQLite database ({exc}); "
                              "move it away to start afresh (every scene will be processed again)") from exc

    def close(self) -> None:
        self.db.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield self.db
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        else:
            self.db.execute("COMMIT")

    # -- queries used by callers and tests --
    def scenes(self, workflow: str | None = None) -> list[dict[str, Any]]:
        q, args = "SELECT * FROM scenes", ()  # type: tuple[str, tuple[str, ...]]
        if workflow is not None:
            q, args = q + " WHERE workflow = ?", (workflow,)
        return [dict(r) for r in self.db.execute(q + " ORDER BY sensing_time, scene_key", args)]

    def runs(self, workflow: str | None = None) -> list[dict[str, Any]]:
        q, args = "SELECT * FROM runs", ()  # type: tuple[str, tuple[str, ...]]
        if workflow is not None:
            q, args = q + " WHERE workflow = ?", (workflow,)
        return [dict(r) for r in self.db.execute(q + " ORDER BY id", args)]

    def unreadable(self, workflow: str | None = None) -> list[dict[str, Any]]:
        """Entries reported as unreadable (one row per workflow and path)."""
        q, args = "SELECT * FROM unreadable", ()  # type: tuple[str, tuple[str, ...]]
        if workflow is not None:
            q, args = q + " WHERE workflow = ?", (workflow,)
        return [dict(r) for r in self.db.execute(q + " ORDER BY workflow, path", args)]

    def scene(self, workflow: str, key: str) -> dict[str, Any] | None:
        row = self.db.execute("SELECT * FROM scenes WHERE workflow = ? AND scene_key = ?", (workflow, key)).fetchone()
        return dict(row) if row else None


def _state_lock(state_path: Path) -> AbstractContextManager[None]:
    return exclusive_lock(state_path.with_name(state_path.name + ".lock"), lambda holder: (
        f"another geofire watch is working on {state_path} ({holder}); this one exits. "
        "The lock is released when that process ends."))


def scene_variant(wf: Workflow, scene: Scene) -> Workflow:
    """The workflow with its satellite ``scene`` replaced by ``scene.path`` (and ``item_id``
    cleared: the new scene is one product / one STAC item, there is no item to pick)."""
    sat = wf.satellite
    if sat is None:
        raise ConfigError(f"workflow {wf.name!r} has no 'satellite' section; geofire watch reruns a workflow "
                          "with each new scene in place of its satellite scene, so add one")
    new_sat = sat.model_copy(update={"scene": scene.path, "item_id": None})
    return wf.model_copy(update={"satellite": new_sat})


@dataclass
class RoundReport:
    """What one round did (also returned to the CLI and to tests)."""

    new: list[tuple[str, str]] = field(default_factory=list)        # (workflow, scene key)
    succeeded: list[tuple[str, str]] = field(default_factory=list)
    failed: list[tuple[str, str, str]] = field(default_factory=list)  # (workflow, key, error)
    gave_up: list[tuple[str, str]] = field(default_factory=list)
    waiting: list[tuple[str, str, str]] = field(default_factory=list)  # (workflow, path, reason)
    unreadable: list[tuple[str, str, str]] = field(default_factory=list)  # reported this round: (wf, path, reason)
    recovered: list[tuple[str, str]] = field(default_factory=list)
    workflow_errors: list[tuple[str, str]] = field(default_factory=list)  # (file, error)
    busy: list[str] = field(default_factory=list)

    @property
    def runs(self) -> list[tuple[str, str]]:
        """Every run attempted this round (succeeded, failed, or failed for the last time)."""
        return self.succeeded + [(w, k) for w, k, _ in self.failed] + self.gave_up


RunFn = Callable[..., Any]


class Watcher:
    """Watch workflows for new scenes; see the module docstring.

    ``defaults`` is used for workflows without a ``watch`` section. ``outputs_root``: each
    workflow's runs go to ``outputs_root/NAME`` (default: the runner's ``./outputs/NAME``).
    ``loader``, ``make_variant`` and ``run`` are the workflow loader, the scene substitution and
    the runner (replaceable for tests and embedding).
    """

    def __init__(self, workflow_paths: Sequence[str | os.PathLike[str]], *,
                 state_path: str | os.PathLike[str] | None = None,
                 outputs_root: str | os.PathLike[str] | None = None,
                 defaults: WatchConfig | None = None,
                 loader: Callable[[Path], Workflow] | None = None,
                 make_variant: Callable[[Workflow, Scene], Workflow] | None = None,
                 run: RunFn | None = None,
                 clock: Callable[[], float] = time.time):
        from geofire.workflow.loader import load_workflow

        self.workflow_paths = [Path(p) for p in workflow_paths]
        self.state_path = Path(state_path) if state_path is not None else default_state_path()
        self.outputs_root = Path(outputs_root) if outputs_root is not None else None
        self.defaults = defaults
        self.loader = loader or load_workflow
        self.make_variant = make_variant
        self._run = run
        self.clock = clock
        self._told_waiting: dict[tuple[str, str], str] = {}

    # ------------------------------------------------------------------------------------------
    def run_once(self) -> RoundReport:
        """One round over every workflow. Raises RunLockedError if another watcher holds the state."""
        report = RoundReport()
        with _state_lock(self.state_path):
            state = WatchState(self.state_path)
            try:
                self._recover(state, report)
                names: dict[str, Path] = {}
                for wf_path in self.workflow_paths:
                    try:
                        self._one_workflow(state, wf_path, names, report)
                    except Exception as exc:  # one broken workflow never stops the others
                        msg = _error_text(exc)
                        report.workflow_errors.append((os.fspath(wf_path), msg))
                        _event(logging.ERROR, "workflow_error", workflow_file=wf_path, error=msg)
                        if not isinstance(exc, GeofireError):
                            log.debug("workflow %s crashed", wf_path, exc_info=True)
            finally:
                state.close()
        return report

    def watch(self, interval_s: float, *, max_rounds: int | None = None,
              sleep: Callable[[float], None] = time.sleep) -> None:
        """Rounds every ``interval_s`` seconds until interrupted (or ``max_rounds``)."""
        rounds = 0
        _event(logging.INFO, "watch_start", workflows=len(self.workflow_paths), interval_s=interval_s,
               state=self.state_path)
        while True:
            t0 = self.clock()
            try:
                self.run_once()
            except RunLockedError as exc:
                _event(logging.WARNING, "busy", error=str(exc))
            rounds += 1
            if max_rounds is not None and rounds >= max_rounds:
                return
            sleep(max(0.0, interval_s - (self.clock() - t0)))

    # ------------------------------------------------------------------------------------------
    def _recover(self, state: WatchState, report: RoundReport) -> None:
        """Rows left 'running' by a killed watcher (we hold the lock: nobody else is running)."""
        now = self.clock()
        with state.transaction() as db:
            dead = db.execute("SELECT id, workflow, scene_key, pid, host FROM runs WHERE status = 'running'").fetchall()
            for r in dead:
                db.execute("UPDATE runs SET status = 'interrupted', finished_at = ?, error = ? WHERE id = ?",
                           (_now_iso(), f"watcher (pid {r['pid']} on {r['host']}) ended during the run", r["id"]))
            rows = db.execute("SELECT workflow, scene_key, attempts FROM scenes WHERE status = 'running'").fetchall()
            for r in rows:
                db.execute("UPDATE scenes SET status = 'retry', next_attempt = ?, last_error = ?, updated_at = ? "
                           "WHERE workflow = ? AND scene_key = ?",
                           (now, "interrupted: the watcher ended during the run (killed?)", _now_iso(),
                            r["workflow"], r["scene_key"]))
        for r in rows:
            report.recovered.append((r["workflow"], r["scene_key"]))
            _event(logging.WARNING, "recovered", workflow=r["workflow"], scene=r["scene_key"],
                   attempts=r["attempts"], note="previous run was interrupted; queued again")

    def _watch_config(self, wf: Workflow) -> WatchConfig | None:
        cfg = getattr(wf, "watch", None)
        return cfg if cfg is not None else self.defaults

    def _out_root(self, wf: Workflow) -> Path | None:
        return self.outputs_root / wf.name if self.outputs_root is not None else None

    def _one_workflow(self, state: WatchState, wf_path: Path, names: dict[str, Path],
                      report: RoundReport) -> None:
        from geofire.aoi import load_aoi

        wf = self.loader(wf_path)
        if wf.name in names and names[wf.name].resolve() != wf_path.resolve():
            raise ConfigError(f"{wf_path}: workflow name {wf.name!r} is also used by {names[wf.name]}; "
                              "names identify the state and the output folder, so make them unique")
        names[wf.name] = wf_path
        if getattr(wf, "satellite", None) is None:
            raise ConfigError(f"{wf_path}: no 'satellite' section; geofire watch reruns a workflow with each "
                              "new scene in place of satellite.scene, so add one")
        cfg = self._watch_config(wf)
        if cfg is None or not cfg.has_sources():
            raise ConfigError(f"{wf_path}: no scene sources: add a 'watch' section (inbox, stac_catalog, "
                              "stac_api) or give --inbox / --stac-catalog on the command line")
        aoi_ll = load_aoi(wf.aoi, crs=wf.crs, name=wf.name).lonlat()
        found = discover(cfg, aoi_lonlat=aoi_ll, cache_dir=self.state_path.parent / "stac-items" / wf.name,
                         now=self.clock())
        for src, msg in found.errors:
            _event(logging.ERROR, "source_error", workflow=wf.name, source=src, error=msg)
        for p in found.pending:
            if isinstance(p, UnreadableScene):
                self._unreadable(state, report, wf.name, p)
            else:
                self._waiting(report, wf.name, os.fspath(p.path), p.reason)
        unique: dict[str, Scene] = {}
        for sc in found.scenes:
            unique.setdefault(sc.key, sc)
        kept, rejected = filter_scenes(list(unique.values()), cfg, aoi_ll)
        for sc, why in rejected:
            log.debug("event=filtered workflow=%s scene=%s reason=%s", wf.name, sc.key, _fmt(why))
        self._record(state, wf.name, kept, report)

        now = self.clock()
        due = []
        for sc in kept:
            row = state.scene(wf.name, sc.key)
            if row and row["status"] in ("new", "retry") and row["next_attempt"] <= now:
                due.append(sc)
        for sc in due:
            incomplete = verify_scene(sc)
            if incomplete:
                self._waiting(report, wf.name, os.fspath(sc.path), incomplete)
                continue
            if not self._run_scene(state, wf, wf_path, sc, cfg, report):
                break  # the workflow is locked by another run: try its other scenes next round

    def _waiting(self, report: RoundReport, wf: str, path: str, reason: str) -> None:
        report.waiting.append((wf, path, reason))
        if (wf, path) not in self._told_waiting:  # once per file per process, not every round
            _event(logging.INFO, "waiting", workflow=wf, path=path, reason=reason)
        self._told_waiting[(wf, path)] = reason

    def _unreadable(self, state: WatchState, report: RoundReport, wf: str, item: UnreadableScene) -> None:
        """Report ``item`` once per file stamp (recorded in the state, so across processes too)."""
        path = os.fspath(item.path)
        self._told_waiting.pop((wf, path), None)
        with state.transaction() as db:
            row = db.execute("SELECT stamp FROM unreadable WHERE workflow = ? AND path = ?", (wf, path)).fetchone()
            if row is not None and row["stamp"] == item.stamp:
                return
            db.execute("INSERT OR REPLACE INTO unreadable (workflow, path, stamp, reason, source, reported_at) "
                       "VALUES (?,?,?,?,?,?)", (wf, path, item.stamp, item.reason, item.source, _now_iso()))
        report.unreadable.append((wf, path, item.reason))
        _event(logging.ERROR, "unreadable", workflow=wf, path=path, reason=item.reason,
               note="not a usable scene; ignored until the file changes")

    def _record(self, state: WatchState, wf_name: str, kept: list[Scene], report: RoundReport) -> None:
        with state.transaction() as db:
            for sc in kept:
                self._told_waiting.pop((wf_name, os.fspath(sc.path)), None)
                db.execute("DELETE FROM unreadable WHERE workflow = ? AND path = ?", (wf_name, os.fspath(sc.path)))
                row = db.execute("SELECT status, stamp FROM scenes WHERE workflow = ? AND scene_key = ?",
                                 (wf_name, sc.key)).fetchone()
                t = sc.sensing_time.isoformat() if sc.sensing_time else None
                if row is None:
                    db.execute(
                        "INSERT INTO scenes (workflow, scene_key, product_id, version, kind, path, source, "
                        "sensing_time, stamp, status, first_seen, updated_at) VALUES (?,?,?,?,?,?,?,?,?,'new',?,?)",
                        (wf_name, sc.key, sc.product_id, sc.version, sc.kind, os.fspath(sc.path), sc.source, t,
                         sc.stamp, _now_iso(), _now_iso()))
                    report.new.append((wf_name, sc.key))
                    _event(logging.INFO, "new_scene", workflow=wf_name, scene=sc.key, kind=sc.kind,
                           sensed=t, path=sc.path)
                elif row["status"] in ("retry", "gave_up") and sc.stamp and row["stamp"] != sc.stamp:
                    # same product, new bytes (re-downloaded after a failure): start afresh
                    db.execute("UPDATE scenes SET status = 'new', attempts = 0, next_attempt = 0, stamp = ?, "
                               "path = ?, updated_at = ? WHERE workflow = ? AND scene_key = ?",
                               (sc.stamp, os.fspath(sc.path), _now_iso(), wf_name, sc.key))
                    _event(logging.INFO, "scene_replaced", workflow=wf_name, scene=sc.key, path=sc.path,
                           note="files changed since the last failure; attempts reset")

    def _run_scene(self, state: WatchState, wf: Workflow, wf_path: Path, sc: Scene, cfg: WatchConfig,
                   report: RoundReport) -> bool:
        from geofire.workflow.runner import run_workflow

        with state.transaction() as db:
            row = db.execute("SELECT attempts FROM scenes WHERE workflow = ? AND scene_key = ?",
                             (wf.name, sc.key)).fetchone()
            attempt = int(row["attempts"]) + 1
            db.execute("UPDATE scenes SET status = 'running', attempts = ?, path = ?, stamp = ?, updated_at = ? "
                       "WHERE workflow = ? AND scene_key = ?",
                       (attempt, os.fspath(sc.path), sc.stamp, _now_iso(), wf.name, sc.key))
            cur = db.execute(
                "INSERT INTO runs (workflow, workflow_file, scene_key, attempt, status, pid, host, started_at) "
                "VALUES (?,?,?,?, 'running', ?,?,?)",
                (wf.name, os.fspath(wf_path.resolve()), sc.key, attempt, os.getpid(), socket.gethostname(), _now_iso()))
            run_row = cur.lastrowid
        _event(logging.INFO, "run_start", workflow=wf.name, scene=sc.key, attempt=attempt)
        t0 = time.perf_counter()
        run = self._run or run_workflow
        try:
            variant = (self.make_variant or scene_variant)(wf, sc)
            result = run(variant, workflow_path=wf_path, out_root=self._out_root(wf))
            if getattr(result, "status", "succeeded") != "succeeded":
                raise RuntimeError(f"run {getattr(result, 'run_id', '?')} ended with status {result.status}")
        except RunLockedError as exc:
            with state.transaction() as db:
                db.execute("UPDATE runs SET status = 'failed', finished_at = ?, error = ? WHERE id = ?",
                           (_now_iso(), str(exc), run_row))
                db.execute("UPDATE scenes SET status = 'retry', attempts = attempts - 1, updated_at = ? "
                           "WHERE workflow = ? AND scene_key = ?", (_now_iso(), wf.name, sc.key))
            report.busy.append(wf.name)
            _event(logging.WARNING, "busy", workflow=wf.name, scene=sc.key, error=str(exc),
                   note="not counted as an attempt; retried next round")
            return False
        except Exception as exc:
            secs = round(time.perf_counter() - t0, 2)
            msg = _error_text(exc)
            first_line = msg.splitlines()[0] if msg else type(exc).__name__
            gave_up = attempt >= cfg.max_attempts
            delay = min(cfg.retry_backoff_s * 2 ** (attempt - 1), cfg.retry_backoff_max_s)
            with state.transaction() as db:
                db.execute("UPDATE runs SET status = 'failed', finished_at = ?, seconds = ?, error = ? WHERE id = ?",
                           (_now_iso(), secs, msg, run_row))
                db.execute("UPDATE scenes SET status = ?, next_attempt = ?, last_error = ?, updated_at = ? "
                           "WHERE workflow = ? AND scene_key = ?",
                           ("gave_up" if gave_up else "retry", self.clock() + delay, msg, _now_iso(),
                            wf.name, sc.key))
            if not isinstance(exc, GeofireError):
                log.debug("run of %s with %s crashed", wf.name, sc.key, exc_info=True)
            if gave_up:
                report.gave_up.append((wf.name, sc.key))
                _event(logging.ERROR, "gave_up", workflow=wf.name, scene=sc.key, attempts=attempt,
                       error=first_line, path=sc.path)
            else:
                report.failed.append((wf.name, sc.key, first_line))
                _event(logging.ERROR, "run_failed", workflow=wf.name, scene=sc.key, attempt=attempt,
                       retry_in_s=round(delay), error=first_line, path=sc.path)
            return True
        secs = round(time.perf_counter() - t0, 2)
        steps = {r.name: r.status for r in getattr(result, "steps", [])}
        outputs = {k: os.fspath(v) for k, v in getattr(result, "outputs", {}).items()}
        run_dir = os.fspath(getattr(result, "run_dir", ""))
        run_id = getattr(result, "run_id", "")
        with state.transaction() as db:
            db.execute("UPDATE runs SET status = 'succeeded', finished_at = ?, seconds = ?, run_id = ?, run_dir = ?, "
                       "steps = ?, outputs = ? WHERE id = ?",
                       (_now_iso(), secs, run_id, run_dir, json.dumps(steps), json.dumps(outputs), run_row))
            db.execute("UPDATE scenes SET status = 'done', last_error = NULL, run_id = ?, run_dir = ?, updated_at = ? "
                       "WHERE workflow = ? AND scene_key = ?", (run_id, run_dir, _now_iso(), wf.name, sc.key))
        report.succeeded.append((wf.name, sc.key))
        ran = sorted(k for k, v in steps.items() if v == "ran")
        skipped = sorted(k for k, v in steps.items() if v == "skipped")
        _event(logging.INFO, "run_done", workflow=wf.name, scene=sc.key, run=run_id, seconds=secs,
               ran=",".join(ran) or "-", reused=",".join(skipped) or "-", run_dir=run_dir)
        return True
