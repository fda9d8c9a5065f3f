"""The config core: the base of every workflow section and the path rules.

Every part of a workflow YAML is a :class:`Section` (pydantic v2, unknown keys are errors,
frozen). Paths in a workflow are relative to the workflow file's folder: :data:`InputPath`
must exist when the workflow is validated, :data:`OutputPath` need not.

This module imports nothing from geofire, so any package (the stages, ``geofire.scenes``, the
runner) can build its configuration on it without an import cycle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationInfo

__all__ = ["Section", "InputPath", "OutputPath", "resolve_path", "validation_context"]


class Section(BaseModel):
    """Base of every workflow section: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def validation_context(base_dir: str | Path | None, *, check_files: bool = True) -> dict[str, Any]:
    """The pydantic validation context the path rules read.

    Parameters
    ----------
    base_dir
        Folder relative paths are resolved from (the workflow file's folder); None keeps
        relative paths as they are.
    check_files
        Whether an :data:`InputPath` must exist (False: only resolve it).

    Returns
    -------
    dict
        Pass as ``context=`` to ``Model.model_validate``.
    """
    return {"base_dir": base_dir, "check_files": check_files}


def resolve_path(value: str | Path, base_dir: str | Path | None) -> Path:
    """Expand ``~`` and resolve a relative path from ``base_dir``.

    Parameters
    ----------
    value
        The path as written in the workflow.
    base_dir
        Folder relative paths are resolved from; None leaves them relative.

    Returns
    -------
    pathlib.Path
        Absolute when ``value`` is absolute or ``base_dir`` is given.
    """
    p = Path(value).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = (Path(base_dir) / p).resolve()
    return p


def _context(info: ValidationInfo) -> dict[str, Any]:
    return info.context or {}


def _resolve_input(value: Path, info: ValidationInfo) -> Path:
    """Resolve relative to the workflow file's folder and require that it exists."""
    ctx = _context(info)
    p = resolve_path(value, ctx.get("base_dir"))
    if ctx.get("check_files", True) and not p.exists():
        raise ValueError(f"file not found: {p} (relative paths are resolved from the workflow file's folder)")
    return p


def _resolve_output(value: Path, info: ValidationInfo) -> Path:
    return resolve_path(value, _context(info).get("base_dir"))


#: A path to an existing input, relative to the workflow file.
InputPath = Annotated[Path, AfterValidator(_resolve_input)]
#: A path that need not exist yet, relative to the workflow file.
OutputPath = Annotated[Path, AfterValidator(_resolve_output)]
