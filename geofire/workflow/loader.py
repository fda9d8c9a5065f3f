"""Read a workflow YAML and report every problem at once, as ``FILE:LINE: field.path: message``:
the schema's, then the wiring's (a step that needs a product no earlier step produces)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from geofire.config import validation_context
from geofire.errors import ConfigError
from geofire.workflow.schema import Workflow
from geofire.workflow.wiring import check_wiring

__all__ = ["WorkflowProblem", "load_workflow", "check_workflow"]


class _Loader(yaml.SafeLoader):
    """SafeLoader that keeps timestamps as strings, so pydantic decides (and can insist on a
    timezone) instead of PyYAML silently producing naive datetimes."""


_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:timestamp"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


@dataclass(frozen=True)
class WorkflowProblem:
    file: str
    line: int
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.field}: {self.message}"


def _line_map(node: yaml.Node, path: tuple[Any, ...], out: dict[tuple[Any, ...], int]) -> None:
    """Record the 1-based line of every key (mappings) and item (sequences)."""
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            out[(*path, key)] = key_node.start_mark.line + 1
            _line_map(value_node, (*path, key), out)
            out[(*path, key)] = key_node.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _line_map(item, (*path, i), out)


def _line_for(loc: tuple[Any, ...], lines: dict[tuple[Any, ...], int]) -> int:
    # pydantic may insert union-member names into loc; walk back to the deepest known path
    keys = tuple(k for k in loc)
    while keys:
        if keys in lines:
            return lines[keys]
        # drop model-name components such as 'function-after[...]' or a class name
        stripped = tuple(k for k in keys if not (isinstance(k, str) and ("[" in k or k[:1].isupper())))
        if stripped != keys and stripped in lines:
            return lines[stripped]
        keys = keys[:-1]
    return lines.get((), 1)


_HINTS = {
    "extra_forbidden": "unknown key; check its spelling (`geofire schema` lists the allowed keys)",
    "missing": "required field is missing",
    "timezone_aware": "add a timezone, e.g. 2022-08-24T06:00:00Z",
}


def check_workflow(path: str | os.PathLike[str], *,
                   check_files: bool = True) -> tuple[Workflow | None, list[WorkflowProblem]]:
    """Validate a workflow file: the schema, then the wiring of its steps.

    Parameters
    ----------
    path
        The workflow YAML file.
    check_files
        Require that input files named in it exist.

    Returns
    -------
    workflow : Workflow or None
        The validated model, None when there are problems.
    problems : list of WorkflowProblem
        Every problem found, each with its file and line.
    """
    p = Path(path)
    shown = os.fspath(path)
    if not p.exists():
        return None, [WorkflowProblem(shown, 1, "(file)", "workflow file not found")]
    text = p.read_text(encoding="utf-8")
    try:
        node = yaml.compose(text, Loader=_Loader)
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else 1
        return None, [WorkflowProblem(shown, line, "(yaml)", f"not valid YAML: {getattr(exc, 'problem', exc)}")]
    if not isinstance(data, dict):
        return None, [WorkflowProblem(shown, 1, "(file)", "a workflow must be a YAML mapping (key: value lines)")]
    lines: dict[tuple[Any, ...], int] = {}
    if node is not None:
        _line_map(node, (), lines)
    try:
        wf = Workflow.model_validate(data, context=validation_context(p.resolve().parent, check_files=check_files))
    except ValidationError as exc:
        problems = []
        for err in exc.errors(include_url=False):
            loc = tuple(err["loc"])
            field = ".".join(str(k) for k in loc) or "(top level)"
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            hint = _HINTS.get(err["type"])
            if hint and hint not in msg:
                msg = f"{msg} ({hint})"
            elif err["type"] not in _HINTS and "input" in err and not isinstance(err["input"], (dict, list)):
                msg = f"{msg} (got {err['input']!r})"
            problems.append(WorkflowProblem(shown, _line_for(loc, lines), field, msg))
        problems.sort(key=lambda pr: pr.line)
        return None, problems
    wiring = [WorkflowProblem(shown, _line_for(_section_of(w.step), lines), _section_of(w.step)[0], w.message)
              for w in check_wiring(wf)]
    return (None, wiring) if wiring else (wf, [])


def _section_of(step: str) -> tuple[str, ...]:
    from geofire.stages import ALL_STEPS

    section = next((s.section for s in ALL_STEPS if s.name == step), None)
    return (section,) if section else ("(wiring)",)


def load_workflow(path: str | os.PathLike[str], *, check_files: bool = True) -> Workflow:
    """Load and validate a workflow file.

    Parameters
    ----------
    path
        The workflow YAML file.
    check_files
        Require that input files named in it exist.

    Returns
    -------
    Workflow
        The validated model.

    Raises
    ------
    geofire.errors.ConfigError
        Listing every problem, one ``FILE:LINE: field: message`` per line.
    """
    wf, problems = check_workflow(path, check_files=check_files)
    if problems:
        err = ConfigError("\n".join(str(pr) for pr in problems))
        err.problems = problems  # type: ignore[attr-defined]
        raise err
    assert wf is not None
    return wf
