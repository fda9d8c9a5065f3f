"""The command table and :func:`main`.

Exit codes: 0 done; 2 the user's input is wrong (GeofireError: the message says what and
where) or the machine stopped the run (disk full, read-only, permission denied: the message
names the path); 1 anything else; 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from geofire import __version__
from geofire.cli.roads import COMMANDS as ROADS_COMMANDS
from geofire.cli.table import Command
from geofire.cli.watch import COMMANDS as WATCH_COMMANDS
from geofire.errors import GeofireError
from geofire.errors import environment_error as _environment_error

__all__ = ["COMMANDS", "build_parser", "main"]

log = logging.getLogger("geofire")


def _console(stderr: bool = False) -> Any:
    from rich.console import Console

    # piped or redirected: whole lines (a path is never split), so the output can be grepped
    tty = (sys.stderr if stderr else sys.stdout).isatty()
    return Console(stderr=stderr, highlight=False, soft_wrap=not tty, width=None if tty else 10_000)


def _setup_logging(verbosity: int) -> None:
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    from rich.logging import RichHandler

    terminal = RichHandler(console=_console(stderr=True), show_path=False)
    terminal.setLevel(level)
    logging.basicConfig(level=level, format="%(name)s: %(message)s", datefmt="[%X]", handlers=[terminal])
    # geofire's own messages reach the run folder's run.log from INFO up, whatever the terminal shows
    logging.getLogger("geofire").setLevel(min(level, logging.INFO))


# ---- run ---------------------------------------------------------------------------------------


class _StepDisplay:
    """Rich progress: one line per step with a spinner, elapsed time and what it is doing."""

    def __init__(self, quiet: bool):
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.quiet = quiet
        self.progress = Progress(SpinnerColumn(), TextColumn("[bold]{task.fields[step]:<14}"),
                                 TimeElapsedColumn(), TextColumn("{task.description}"),
                                 console=_console(stderr=True), transient=False, disable=quiet)
        self.tasks: dict[str, Any] = {}

    def __enter__(self) -> _StepDisplay:
        self.progress.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.progress.__exit__(*exc)

    def __call__(self, event: str, step: str, message: str) -> None:
        if step not in self.tasks:
            self.tasks[step] = self.progress.add_task(message, step=step, total=1)
        task = self.tasks[step]
        if event == "done":
            colour = {"ran": "green", "skipped": "cyan", "failed": "red"}.get(message, "white")
            self.progress.update(task, completed=1, description=f"[{colour}]{message}")
            self.progress.stop_task(task)
        else:
            self.progress.update(task, description=message)


def _summary_table(result: Any) -> Any:
    from rich.table import Table

    table = Table(title=f"{result.name} - run {result.run_id}: {result.status}")
    table.add_column("step")
    table.add_column("status")
    table.add_column("seconds", justify="right")
    table.add_column("main outputs")
    for rec in result.steps:
        outs = ", ".join(sorted(set(rec.outputs.values()))[:4])
        if len(set(rec.outputs.values())) > 4:
            outs += f", ... ({len(set(rec.outputs.values()))} files)"
        table.add_row(rec.name, rec.status, f"{rec.seconds:.2f}", outs)
    return table


def cmd_run(args: argparse.Namespace) -> int:
    from geofire.workflow.runner import run_workflow

    if args.out is not None and len(args.workflows) > 1:
        raise _usage_error("--out names one output folder; give one workflow with it")
    con = _console()
    if args.executor == "dask" or len(args.workflows) > 1:
        # many AOIs: one failing workflow does not stop the others; a line per workflow
        from geofire.workflow.executors import run_many

        summaries = run_many(args.workflows, executor=args.executor, scheduler=args.scheduler,
                             out_root=args.out, force=args.force, from_step=args.from_step)
        for summary in summaries:
            con.print(str(summary))
        kinds = {s.error_kind for s in summaries if not s.ok}
        return 0 if not kinds else (2 if kinds <= {"input", "environment"} else 1)  # as for a single run
    with _StepDisplay(args.quiet or args.json) as display:
        result = run_workflow(args.workflows[0], out_root=args.out, force=args.force,
                              from_step=args.from_step, progress=display)
    if not (args.quiet or args.json):
        con.print(_summary_table(result))
    if not args.json:
        con.print(f"outputs: {result.run_dir}")
    trapped = _say_notices(result.notices)
    code = EXIT_TRAPPED if trapped and args.fail_on_trapped else 0
    if args.json:
        print(json.dumps(_run_summary(result, trapped, code), indent=2))
    return code


def _run_summary(result: Any, trapped: int, code: int) -> dict[str, Any]:
    """``geofire run --json``: what a script needs to act on a run, in one object on stdout."""
    return {"name": result.name, "run_id": result.run_id, "run_dir": str(result.run_dir),
            "status": result.status, "exit_code": code, "manifest": str(result.manifest_path),
            "log": str(result.run_dir / "run.log"),
            "steps": [{"name": r.name, "status": r.status, "seconds": r.seconds, "outputs": r.outputs}
                      for r in result.steps],
            "notices": [{"step": s, "kind": k, "message": m} for s, k, m in result.notices],
            "groups_without_safe_route": trapped}


#: Exit code of ``geofire run --fail-on-trapped`` when a group has no safe route.
EXIT_TRAPPED = 3


def _say_notices(notices: list[tuple[str, str, str]]) -> int:
    """Every partial result on stderr (also with -q: they are results, not log lines); returns
    how many groups are trapped."""
    if not notices:
        return 0
    err = _console(stderr=True)
    trapped = sum(1 for _, kind, _ in notices if kind == "trapped")
    head = f"{len(notices)} partial result(s)" + (f", {trapped} group(s) WITHOUT A SAFE ROUTE" if trapped else "")
    err.print(f"[bold {'red' if trapped else 'yellow'}]{head}:[/]")
    for step, kind, message in notices:
        err.print(f"  [{'red' if kind == 'trapped' else 'yellow'}]{step}[/]: ", end="")
        err.print(message, markup=False, highlight=False, soft_wrap=True)  # whole lines: grep-able
    return trapped


def _usage_error(msg: str) -> GeofireError:
    from geofire.errors import ConfigError

    return ConfigError(msg)


# ---- validate / schema / info ------------------------------------------------------------------


def cmd_validate(args: argparse.Namespace) -> int:
    from geofire.workflow.loader import check_workflow

    bad = 0
    for path in args.workflows:
        wf, problems = check_workflow(path)
        if problems:
            bad += 1
            for pr in problems:
                print(str(pr), file=sys.stderr)
        else:
            assert wf is not None
            from geofire.workflow.resources import check_resources
            from geofire.workflow.wiring import enabled_steps

            notes: list[str] = []
            resources = check_resources(wf, notices=notes)  # memory and disk, as `run` checks them
            for note in notes:  # e.g. the grid clipped to the satellite scene
                print(f"{path}: note: {note}", file=sys.stderr)
            if resources:
                bad += 1
                for message in resources:
                    print(f"{path}: resources: {message}", file=sys.stderr)
                continue
            print(f"{path}: OK ({wf.name}: steps {', '.join(s.name for s in enabled_steps(wf)) or 'none'})")
    return 2 if bad else 0


def cmd_schema(args: argparse.Namespace) -> int:
    from geofire.workflow.schema import Workflow

    schema = Workflow.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "geofire workflow"
    text = json.dumps(schema, indent=2)
    if args.output:
        Path(args.output).write_text(text + "\n")
    else:
        print(text)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from geofire.stages import ALL_STEPS
    from geofire.workflow.runner import versions

    info = versions()
    try:
        import torch

        info["torch_threads"] = str(torch.get_num_threads())
        info["cuda"] = "available" if torch.cuda.is_available() else "not available"
    except ImportError:
        pass
    info["steps"] = ", ".join(s.name for s in ALL_STEPS)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for k, v in info.items():
            print(f"{k:>10}: {v}")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    from geofire.synth.demo import generate_demo

    paths = generate_demo(Path(args.out), seed=args.seed, force=args.force)
    for k, v in paths.items():
        print(f"{k:>16}: {v}")
    return 0


# ---- the command table -------------------------------------------------------------------------


def _add_run_args(p: argparse.ArgumentParser) -> None:
    from geofire.stages import ALL_STEPS

    p.add_argument("workflows", nargs="+", metavar="WORKFLOW.yaml")
    p.add_argument("--out", type=Path, default=None, help="output folder (replaces outputs/NAME)")
    p.add_argument("--force", action="store_true", help="rerun every step, ignoring the cache")
    p.add_argument("--from", dest="from_step", metavar="STEP",
                   help="rerun this step and every later one; the steps, in order: "
                        + ", ".join(s.name for s in ALL_STEPS))
    p.add_argument("--json", action="store_true",
                   help="print a summary of the run as JSON on stdout (run folder, steps, notices, exit code)")
    p.add_argument("--executor", choices=["serial", "dask"], default="serial",
                   help="serial (default) or dask: one task per AOI")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="Dask scheduler address (default: a LocalCluster)")
    p.add_argument("--fail-on-trapped", action="store_true",
                   help="exit 3 when a group has no safe route (the run folder is still written)")


def _add_workflows_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("workflows", nargs="+", metavar="WORKFLOW.yaml")


def _add_schema_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", help="write to this file instead of stdout")


def _add_info_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true")


def _add_synth_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=["demo"])
    p.add_argument("--out", default="data/demo", help="folder (default data/demo)")
    p.add_argument("--seed", type=int, default=20220824)
    p.add_argument("--force", action="store_true")


#: Every subcommand, in the order ``geofire --help`` lists them.
COMMANDS: tuple[Command, ...] = (
    Command("run", "run workflow(s): outputs/NAME/<run id>/", _add_run_args, cmd_run, (
        "geofire run workflows/demo.yaml                      # -> outputs/demo/<run id>/, outputs/demo/latest",
        "geofire run workflows/demo.yaml --from fire_spread   # rerun this step and all later ones",
        "geofire run workflows/demo.yaml --json -q > run.json # the run's summary for a script",
        "geofire run workflows/demo.yaml --fail-on-trapped    # exit 3 when a group has no safe route",
        "geofire run workflows/*.yaml --executor dask         # many AOIs, one Dask task each")),
    Command("validate", "check workflow file(s) and their wiring; every problem as FILE:LINE: field: message",
            _add_workflows_arg, cmd_validate, ("geofire validate workflows/*.yaml",)),
    Command("schema", "print the workflow JSON Schema (for editors)", _add_schema_args, cmd_schema,
            ("geofire schema -o workflow.schema.json   # point your editor's YAML support at it",)),
    Command("info", "versions of geofire, GDAL, PROJ, torch", _add_info_args, cmd_info, ("geofire info --json",)),
    Command("synth", "generate the synthetic demo inputs", _add_synth_args, cmd_synth,
            ("geofire synth demo --out data/demo",)),
    *ROADS_COMMANDS,
    *WATCH_COMMANDS,
)


def _verbosity_args(p: argparse.ArgumentParser, *, top: bool) -> None:
    # accepted before and after the subcommand; below it they only override when given
    kw: dict[str, Any] = {} if top else {"default": argparse.SUPPRESS}
    p.add_argument("-v", "--verbose", action="count", help="more log output (-vv: debug)",
                   **({"default": 0} if top else kw))
    p.add_argument("-q", "--quiet", action="store_true", help="only errors", **({"default": False} if top else kw))


def build_parser() -> argparse.ArgumentParser:
    """The ``geofire`` argument parser, one subparser per entry of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="geofire", description="geofire: wildfire detection, fire spread and escape routes in map coordinates")
    parser.add_argument("--version", action="version", version=f"geofire {__version__}")
    _verbosity_args(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        epilog = ("examples:\n" + "\n".join(f"  {e}" for e in command.examples)) if command.examples else None
        p = sub.add_parser(command.name, help=command.help, description=command.help, epilog=epilog,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        _verbosity_args(p, top=False)
        command.add_arguments(p)
        p.set_defaults(func=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:  # shell completion (a no-op unless the shell asks): eval "$(register-python-argcomplete geofire)"
        import argcomplete

        argcomplete.autocomplete(parser)
    except ImportError:
        pass
    args = parser.parse_args(argv)
    _setup_logging(-1 if args.quiet else args.verbose)
    try:
        return int(args.func(args) or 0)
    except GeofireError as exc:
        print(f"error: {exc}", file=sys.stderr)
        for note in getattr(exc, "__notes__", []):
            print(note, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # unexpected: keep the traceback in the log, a short line for the user
        environment = _environment_error(exc)
        if environment is not None:  # disk full, read-only, permission denied: the user can fix it
            log.debug("environment error", exc_info=True)
            print(f"error: {environment}", file=sys.stderr)
            for note in getattr(exc, "__notes__", []):
                print(note, file=sys.stderr)
            return 2
        log.debug("unexpected error", exc_info=True)
        print(f"error (unexpected, please report): {type(exc).__name__}: {exc}", file=sys.stderr)
        for note in getattr(exc, "__notes__", []):
            print(note, file=sys.stderr)
        if args.verbose:
            import traceback

            traceback.print_exc()
        return 1

