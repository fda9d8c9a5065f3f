"""Commands ``geofire watch`` and ``geofire schedule``."""

from __future__ import annotations

import argparse
import logging
import re
import shlex
import shutil
import sys
import unicodedata
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from geofire.cli.table import Command
from geofire.errors import ConfigError

__all__ = ["COMMANDS", "cron_line", "systemd_units", "schedule_text"]

log = logging.getLogger(__name__)


# ---- watch -------------------------------------------------------------------------------------


def _add_watch_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("workflows", nargs="+", metavar="WORKFLOW.yaml")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--once", action="store_true", help="one round, then exit (for cron / systemd timers)")
    mode.add_argument("--interval", type=float, default=900.0, metavar="S",
                      help="seconds between rounds when running continuously (default 900)")
    p.add_argument("--state", type=Path, default=None, metavar="FILE",
                   help="SQLite state file (default outputs/watch.sqlite)")
    p.add_argument("--outputs", type=Path, default=None, metavar="DIR",
                   help="runs go to DIR/NAME/<run id> (default outputs/NAME)")
    p.add_argument("--inbox", type=Path, action="append", default=[], metavar="DIR",
                   help="inbox folder for workflows without a 'watch' section (repeatable)")
    p.add_argument("--stac-catalog", type=Path, action="append", default=[], metavar="FILE",
                   help="static STAC catalog for workflows without a 'watch' section (repeatable)")
    p.add_argument("--settle", type=float, default=30.0, metavar="S",
                   help="with --inbox/--stac-catalog: seconds a file must be unchanged (default 30)")
    p.add_argument("--max-cloud", type=float, default=None, metavar="PCT",
                   help="with --inbox/--stac-catalog: skip scenes with more cloud cover")


@contextmanager
def _event_logging(quiet: bool) -> Iterator[None]:
    """Event lines (INFO) are the point of `watch`: show them unless -q; plain lines off a TTY
    (cron mail, journald) instead of the rich console format. Restored afterwards."""
    wlog = logging.getLogger("geofire.workflow.watch")
    level, propagate = wlog.level, wlog.propagate
    handler = None
    if not quiet:
        if wlog.getEffectiveLevel() > logging.INFO:
            wlog.setLevel(logging.INFO)
        if not sys.stderr.isatty():
            handler = logging.StreamHandler(sys.stderr)
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s", "%Y-%m-%dT%H:%M:%S%z"))
            wlog.addHandler(handler)
            wlog.propagate = False
    try:
        yield
    finally:
        if handler is not None:
            wlog.removeHandler(handler)
        wlog.setLevel(level)
        wlog.propagate = propagate


def cmd_watch(args: argparse.Namespace) -> int:
    from geofire.scenes import WatchConfig
    from geofire.workflow.watch import Watcher

    for wf in args.workflows:
        if not Path(wf).exists():
            raise ConfigError(f"{wf}: workflow file not found")
    defaults = None
    if args.inbox or args.stac_catalog:
        missing = [p for p in [*args.inbox, *args.stac_catalog] if not p.exists()]
        if missing:
            raise ConfigError(f"{missing[0]}: not found (--inbox / --stac-catalog must exist)")
        defaults = WatchConfig(inbox=[p.resolve() for p in args.inbox],
                               stac_catalog=[p.resolve() for p in args.stac_catalog],
                               settle_s=args.settle, max_cloud_cover=args.max_cloud)
    if args.interval <= 0:
        raise ConfigError(f"--interval must be positive, got {args.interval}")
    watcher = Watcher(args.workflows, state_path=args.state, outputs_root=args.outputs, defaults=defaults)
    with _event_logging(args.quiet):
        if not args.once:
            try:
                watcher.watch(args.interval)
            except KeyboardInterrupt:
                log.info("watch stopped")
            return 0
        report = watcher.run_once()
    if not args.quiet:
        print(f"watch: {len(report.new)} new scene(s), {len(report.succeeded)} run(s) succeeded, "
              f"{len(report.failed) + len(report.gave_up)} failed, {len(report.waiting)} waiting, "
              f"{len(report.workflow_errors)} workflow error(s)"
              + (f", {len(report.unreadable)} unreadable file(s)" if report.unreadable else ""))
    if report.workflow_errors:
        return 2
    return 1 if report.failed or report.gave_up else 0


# ---- schedule ----------------------------------------------------------------------------------


def _geofire_command() -> list[str]:
    """How a unit calls geofire: the ``geofire`` script on PATH, else this interpreter's
    ``python -m geofire`` (the same command table either way)."""
    exe = shutil.which("geofire")
    if exe:
        return [str(Path(exe).absolute())]
    return [sys.executable, "-m", "geofire"]


def _cron_spec(every_min: int) -> str:
    if every_min < 60 and 60 % every_min == 0:
        return f"*/{every_min} * * * *" if every_min > 1 else "* * * * *"
    if every_min % 60 == 0 and 1440 % every_min == 0:
        h = every_min // 60
        return f"0 */{h} * * *" if h > 1 else "0 * * * *"
    raise ConfigError(f"--every {every_min}: use a divisor of 60 minutes (5, 10, 15, 30...) or a whole number "
                      "of hours dividing a day (60, 120, 180, 240, 360, 480, 720, 1440)")


def _on_calendar(every_min: int) -> str:
    _cron_spec(every_min)  # same validation
    if every_min < 60:
        return f"*-*-* *:00/{every_min}:00"
    return f"*-*-* 00/{every_min // 60}:00:00"


def _watch_argv(workflows: list[Path], state: Path | None, outputs: Path | None, extra: list[str]) -> list[str]:
    argv = [*_geofire_command(), "watch", "--once"]
    if state is not None:
        argv += ["--state", str(state)]
    if outputs is not None:
        argv += ["--outputs", str(outputs)]
    argv += extra + [str(w) for w in workflows]
    for arg in argv:
        _check_writable(arg)
    return argv


#: Characters no cron line or systemd unit can carry: control characters (newline, NUL, tab...),
#: line/paragraph separators, and lone surrogates (bytes of a non-UTF-8 file name).
_UNWRITABLE = frozenset({"Cc", "Cs", "Zl", "Zp"})


def _check_writable(arg: str) -> str:
    """``arg`` unchanged, or ConfigError naming it if a cron line / systemd unit cannot carry it.

    Parameters
    ----------
    arg : str
        One command-line argument or path of the unit.

    Returns
    -------
    str
        ``arg``.
    """
    bad = next((c for c in arg if unicodedata.category(c) in _UNWRITABLE), None)
    if bad is not None:
        raise ConfigError(f"{arg!r}: contains {unicodedata.name(bad, repr(bad))} ({bad!r}), which a cron line or "
                          "a systemd unit cannot carry; rename or move it")
    return arg


def _cron_quote(arg: str) -> str:
    """``arg`` quoted for the shell that runs a crontab command.

    crontab(5): an unescaped ``%`` ends the command (the rest becomes its standard input) and
    ``\\%`` stands for ``%``. Each ``%`` is therefore written ``\\%`` *outside* the shell quotes
    (cron drops the backslash, the shell sees a plain ``%``), so no backslash of the argument
    itself ever sits right before it.

    Parameters
    ----------
    arg : str
        One argument or path.

    Returns
    -------
    str
        The crontab text that cron and ``/bin/sh`` turn back into exactly ``arg``.
    """
    if not arg:
        return "''"
    return "\\%".join(shlex.quote(piece) if piece else "" for piece in _check_writable(arg).split("%"))


_SYSTEMD_BARE = re.compile(r"[\w@+=:,./-]+", re.ASCII)


def _systemd_quote(arg: str) -> str:
    """``arg`` as one word of a systemd ``ExecStart=`` line.

    systemd.service(5) "Command lines": words are unquoted per systemd.syntax(7) (double quotes,
    C escapes), then ``%`` specifiers are expanded (``%%`` is ``%``) and ``$VAR`` / ``${VAR}``
    substituted (``$$`` is ``$``). Plain words stay bare; others are double-quoted with ``\\``
    and ``"`` backslash-escaped.

    Parameters
    ----------
    arg : str
        One word of the command, the program's own path included.

    Returns
    -------
    str
        The word systemd turns back into exactly ``arg``.
    """
    if _SYSTEMD_BARE.fullmatch(_check_writable(arg)):
        return arg
    s = arg.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%").replace("$", "$$")
    return f'"{s}"'


def _systemd_path(path: Path) -> str:
    """``path`` as the value of a systemd path setting (``WorkingDirectory=``): specifiers
    expanded (``%`` written ``%%``), no quoting; a trailing backslash would continue the line
    and trailing blanks are stripped, so such paths are refused.

    Parameters
    ----------
    path : Path
        An absolute path.

    Returns
    -------
    str
        The setting's value.
    """
    text = _check_writable(str(path))
    if text != text.rstrip() or text.endswith("\\"):
        raise ConfigError(f"{text!r}: a systemd unit cannot carry a path ending in a blank or a backslash; "
                          "rename or move it")
    return text.replace("%", "%%")


def cron_line(workflows: list[Path], *, every_min: int, workdir: Path, state: Path | None = None,
              outputs: Path | None = None, logfile: Path | None = None, extra: list[str] | None = None) -> str:
    cmd = " ".join(_cron_quote(a) for a in _watch_argv(workflows, state, outputs, extra or []))
    log_to = logfile or (workdir / "outputs" / "watch.log")
    return (f"{_cron_spec(every_min)} cd {_cron_quote(str(workdir))} && mkdir -p {_cron_quote(str(log_to.parent))} "
            f"&& {cmd} >> {_cron_quote(str(log_to))} 2>&1")


def systemd_units(workflows: list[Path], *, every_min: int, workdir: Path, name: str = "geofire-watch",
                  state: Path | None = None, outputs: Path | None = None,
                  extra: list[str] | None = None) -> tuple[str, str]:
    """(service, timer) unit texts. ``Persistent=true``: a run missed while the machine was off
    happens at the next boot (systemd.timer(5))."""
    exec_start = " ".join(_systemd_quote(a) for a in _watch_argv(workflows, state, outputs, extra or []))
    working_dir = _systemd_path(workdir)
    service = f"""[Unit]
Description=geofire: process new satellite passes ({len(workflows)} workflow(s))
Wants=network-online.target
After=network-online.target

[Service]
Type=oneshot
WorkingDirectory={working_dir}
ExecStart={exec_start}
# exit 1 = a run failed (logged, retried with backoff), 2 = a workflow file is wrong
Nice=10
"""
    timer = f"""[Unit]
Description=geofire: look for new satellite passes every {every_min} min

[Timer]
OnCalendar={_on_calendar(every_min)}
Persistent=true
RandomizedDelaySec=60
Unit={name}.service

[Install]
WantedBy=timers.target
"""
    return service, timer


def schedule_text(workflows: list[Path], *, every_min: int, workdir: Path, name: str = "geofire-watch",
                  state: Path | None = None, outputs: Path | None = None, extra: list[str] | None = None) -> str:
    service, timer = systemd_units(workflows, every_min=every_min, workdir=workdir, name=name, state=state,
                                   outputs=outputs, extra=extra)
    cron = cron_line(workflows, every_min=every_min, workdir=workdir, state=state, outputs=outputs, extra=extra)
    return (
        "# ---- cron: add with `crontab -e` -------------------------------------------\n"
        f"{cron}\n\n"
        f"# ---- systemd: ~/.config/systemd/user/{name}.service ---------------------------\n"
        f"{service}\n"
        f"# ---- systemd: ~/.config/systemd/user/{name}.timer -----------------------------\n"
        f"{timer}\n"
        f"# enable:  systemctl --user daemon-reload && systemctl --user enable --now {name}.timer\n"
        f"# logs:    journalctl --user -u {name}.service\n"
        "# (system-wide: put both units in /etc/systemd/system/, add User= to the service, drop --user)\n"
    )


def _add_schedule_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("workflows", nargs="+", metavar="WORKFLOW.yaml")
    p.add_argument("--every", type=int, default=30, metavar="MIN", help="minutes between rounds (default 30)")
    p.add_argument("--name", default="geofire-watch", help="systemd unit name (default geofire-watch)")
    p.add_argument("--state", type=Path, default=None, metavar="FILE", help="passed to geofire watch")
    p.add_argument("--outputs", type=Path, default=None, metavar="DIR", help="passed to geofire watch")
    p.add_argument("--inbox", type=Path, action="append", default=[], metavar="DIR", help="passed to geofire watch")
    p.add_argument("--write", type=Path, default=None, metavar="DIR",
                   help="also write NAME.service and NAME.timer into DIR")


def cmd_schedule(args: argparse.Namespace) -> int:
    workflows = []
    for wf in args.workflows:
        p = Path(wf)
        if not p.exists():
            raise ConfigError(f"{wf}: workflow file not found")
        workflows.append(p.resolve())
    if not args.name.replace("-", "").replace("_", "").replace(".", "").isalnum():
        raise ConfigError(f"--name {args.name!r}: use letters, digits, '-', '_' and '.' only")
    extra: list[str] = []
    for inbox in args.inbox:
        extra += ["--inbox", str(inbox.resolve())]
    workdir = Path.cwd().resolve()
    state = args.state.resolve() if args.state else None
    outputs = args.outputs.resolve() if args.outputs else None
    print(schedule_text(workflows, every_min=args.every, workdir=workdir, name=args.name, state=state,
                        outputs=outputs, extra=extra), end="")
    if args.write is not None:
        from geofire.grid import atomic_output

        service, timer = systemd_units(workflows, every_min=args.every, workdir=workdir, name=args.name,
                                       state=state, outputs=outputs, extra=extra)
        for suffix, text in ((".service", service), (".timer", timer)):
            with atomic_output(args.write / f"{args.name}{suffix}") as tmp:
                tmp.write_text(text)
        print(f"# wrote {args.write / (args.name + '.service')} and {args.write / (args.name + '.timer')}",
              file=sys.stderr)
    return 0


COMMANDS = (
    Command("watch", "rerun workflows when new satellite passes arrive (inbox / STAC)", _add_watch_args, cmd_watch,
            ("geofire watch --once --inbox /data/s2-inbox workflows/demo.yaml   # one round, then exit",
             "geofire watch --interval 600 workflows/*.yaml                   # every 10 minutes, until stopped")),
    Command("schedule", "print cron and systemd timer units that run `geofire watch --once`",
            _add_schedule_args, cmd_schedule,
            ("geofire schedule --every 15 --inbox /data/s2-inbox workflows/demo.yaml",
             "geofire schedule --write ~/.config/systemd/user workflows/demo.yaml")),
)
