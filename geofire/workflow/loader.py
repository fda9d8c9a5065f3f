"""Read a workflow YAML and report every problem at once, as ``FILE:LINE: field.path: message``:
the schema's, then the wiring's (a step that needs a product no earlier step produces)."""

from __future__ import annotations

import errno
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from geofire.config import file_kind as _file_kind
from geofire.config import validation_context
from geofire.errors import ConfigError
from geofire.workflow.schema import Workflow
from geofire.workflow.wiring import check_wiring

__all__ = ["WorkflowProblem", "load_workflow", "check_workflow"]


#: At most this many values (scalars, lists and mappings) in a workflow once every alias is
#: expanded: a few aliases nested a few levels deep otherwise expand to gigabytes.
MAX_VALUES = 100_000
#: At most this deep a nesting of lists and mappings.
MAX_DEPTH = 64
#: A workflow file larger than this is refused unread (bytes).
MAX_FILE_BYTES = 4 * 1024 * 1024

_MERGE_TAG = "tag:yaml.org,2002:merge"


class _Refused(yaml.YAMLError):
    """The document is valid YAML but refused (too large once expanded, too deep, self-referencing)."""

    def __init__(self, line: int, message: str):
        super().__init__(message)
        self.line = line
        self.message = message


class _Loader(yaml.SafeLoader):
    """SafeLoader that keeps timestamps as strings, so pydantic decides (and can insist on a
    timezone) instead of PyYAML silently producing naive datetimes.

    While composing it counts the values of the document as if every alias were expanded
    (each node's expanded size is computed once, by node identity) and refuses a document over
    :data:`MAX_VALUES`, nested deeper than :data:`MAX_DEPTH`, or with an alias inside its own
    anchor; while constructing it records duplicate keys.
    """

    def __init__(self, stream: str):
        super().__init__(stream)
        self._sizes: dict[int, int] = {}
        self._total = 0
        self._depth = 0
        #: (mapping node, key, line of the first, line of the repeated key), 1-based lines
        self.duplicates: list[tuple[yaml.MappingNode, Any, int, int]] = []

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = super().compose_node(parent, index)
            line = event.start_mark.line + 1
            size = self._sizes.get(id(node))
            if size is None:
                raise _Refused(line, f"alias *{event.anchor} refers to the list or mapping it is in "
                                     "(a recursive document); write the values out instead")
            self._count(size, line, f"alias *{event.anchor}")
            return node
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(self.peek_event().start_mark.line + 1,
                           f"lists and mappings nested more than {MAX_DEPTH} levels deep")
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, yaml.ScalarNode):
            self._sizes[id(node)] = 1
        elif isinstance(node, yaml.SequenceNode):
            self._sizes[id(node)] = 1 + sum(self._sizes[id(item)] for item in node.value)
        else:
            self._sizes[id(node)] = 1 + sum(self._sizes[id(k)] + self._sizes[id(v)] for k, v in node.value)
        self._count(1, node.start_mark.line + 1, "the document")
        return node

    def _count(self, size: int, line: int, what: str) -> None:
        self._total += size
        if self._total > MAX_VALUES:
            raise _Refused(line, f"{what} makes the workflow more than {MAX_VALUES:,} values once its aliases "
                                 "are expanded; a workflow needs far fewer: use fewer or smaller aliases")

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node)
                line = key_node.start_mark.line + 1
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable: the constructor says so
                    continue
                if first is None:
                    seen[key] = line
                else:
                    self.duplicates.append((node, key, first, line))
        return super().construct_mapping(node, deep=deep)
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
        return _one_line(f"{self.file}:{self.line}: {self.field}: {self.message}")


def _one_line(text: str) -> str:
    """Control characters (a key such as ``"\\r"``) escaped, so each problem prints as one line."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


def _child(node: yaml.Node, key: Any) -> yaml.Node | None:
    """The value node under ``key`` (a mapping key or a list index), None when there is none."""
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in reversed(node.value):
            if isinstance(key_node, yaml.ScalarNode) and key_node.value == str(key):
                return value_node
    elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and 0 <= key < len(node.value):
        return node.value[key]
    return None


def _key_line(node: yaml.Node, key: Any) -> int | None:
    if isinstance(node, yaml.MappingNode):
        for key_node, _ in reversed(node.value):
            if isinstance(key_node, yaml.ScalarNode) and key_node.value == str(key):
                return int(key_node.start_mark.line) + 1
    return None


def _line_for(loc: tuple[Any, ...], root: yaml.Node | None) -> int:
    """The 1-based line of the deepest part of ``loc`` found in the document.

    Follows ``loc`` down the composed YAML (nothing is expanded: an alias is the node it names);
    parts that are not in the document (pydantic's union-member names such as
    ``function-after[...]`` or a class name) are skipped.
    """
    if root is None:
        return 1
    node, line = root, int(root.start_mark.line) + 1
    for key in loc:
        child = _child(node, key)
        if child is None:
            continue
        key_line = _key_line(node, key)
        line = key_line if key_line is not None else int(child.start_mark.line) + 1
        node = child
    return line


def _path_of(target: yaml.Node, root: yaml.Node) -> tuple[Any, ...]:
    """The first path (keys and indices) at which ``target`` appears, each node visited once."""
    seen: set[int] = set()
    todo: list[tuple[yaml.Node, tuple[Any, ...]]] = [(root, ())]
    while todo:
        node, path = todo.pop()
        if node is target:
            return path
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            todo.extend((v, (*path, k.value)) for k, v in reversed(node.value) if isinstance(k, yaml.ScalarNode))
        elif isinstance(node, yaml.SequenceNode):
            todo.extend((v, (*path, i)) for i, v in reversed(list(enumerate(node.value))))
    return ()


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
    text = _read_text(p, shown)
    if isinstance(text, WorkflowProblem):
        return None, [text]
    loader: _Loader | None = None
    try:
        loader = _Loader(text)
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except _Refused as exc:
        return None, [WorkflowProblem(shown, exc.line, "(yaml)", exc.message)]
    except yaml.reader.ReaderError as exc:
        line = text[:exc.position].count("\n") + 1
        return None, [WorkflowProblem(shown, line, "(yaml)", f"not valid YAML: character {exc.character!r} "
                                      f"(offset {exc.position}): {exc.reason}; remove it")]
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else 1
        return None, [WorkflowProblem(shown, line, "(yaml)", f"not valid YAML: {getattr(exc, 'problem', exc)}")]
    finally:
        if loader is not None:
            loader.dispose()
    if not isinstance(data, dict):
        return None, [WorkflowProblem(shown, 1, "(file)", "a workflow must be a YAML mapping (key: value lines)")]
    assert node is not None
    duplicates = [WorkflowProblem(shown, line, ".".join(str(k) for k in (*_path_of(mapping, node), key)),
                                  f"duplicate key (first at line {first}); keep one of the two")
                  for mapping, key, first, line in loader.duplicates]
    try:
        wf = Workflow.model_validate(data, context=validation_context(p.resolve().parent, check_files=check_files))
    except OSError as exc:  # a path a validator could not even look at (e.g. a name too long)
        return None, [*duplicates, WorkflowProblem(shown, 1, "(paths)",
                                                    f"a path in the workflow cannot be used: {exc}")]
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
            problems.append(WorkflowProblem(shown, _line_for(loc, node), field, msg))
        problems = sorted(duplicates + problems, key=lambda pr: pr.line)
        return None, problems
    wiring = [WorkflowProblem(shown, _line_for(_section_of(w.step), node), _section_of(w.step)[0], w.message)
              for w in check_wiring(wf)]
    problems = sorted(duplicates + wiring, key=lambda pr: pr.line)
    return (None, problems) if problems else (wf, [])


def _read_text(p: Path, shown: str) -> str | WorkflowProblem:
    """The workflow file's text, or the problem that keeps it from being read."""
    def problem(message: str) -> WorkflowProblem:
        return WorkflowProblem(shown, 1, "(file)", message)

    try:
        st = p.stat()
    except FileNotFoundError:
        if p.is_symlink():
            return problem("workflow file is a broken symbolic link; point it at an existing YAML file")
        return problem("workflow file not found")
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return problem("workflow path is a symbolic link loop; point it at a real YAML file")
        return problem(f"cannot read the workflow file: {exc.strerror or exc}")
    except ValueError as exc:  # e.g. an embedded NUL character
        return problem(f"not a usable path: {exc}")
    if stat.S_ISDIR(st.st_mode):
        return problem("workflow path is a folder; name the workflow YAML file in it (e.g. FOLDER/workflow.yaml)")
    if not stat.S_ISREG(st.st_mode):
        return problem(f"workflow path is {_file_kind(st.st_mode)}, not a regular file; name a YAML file")
    if st.st_size > MAX_FILE_BYTES:
        return problem(f"workflow file is {st.st_size:,} bytes; a workflow is a short YAML file "
                       f"(at most {MAX_FILE_BYTES:,} bytes)")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        return problem(f"cannot read the workflow file: {exc.strerror or exc}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        return WorkflowProblem(shown, line, "(file)", f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
                               f"{exc.start}); save the workflow as UTF-8")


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
