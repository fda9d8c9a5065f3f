"""The config core: the base of every workflow section and the path rules.

Every part of a workflow YAML is a :class:`Section` (pydantic v2, unknown keys are errors,
frozen). Paths in a workflow are relative to the workflow file's folder: :data:`InputPath`
must exist when the workflow is validated and be a regular file or a folder (not a device, FIFO
or socket), :data:`OutputPath` need not exist.

This module imports nothing from geofire, so any package (the stages, ``geofire.scenes``, the
runner) can build its configuration on it without an import cycle.
"""

from __future__ import annotations

import errno
import stat
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, AllowInfNan, BaseModel, ConfigDict, Strict, StrictBool, StrictInt, ValidationInfo

__all__ = ["Section", "Int", "Float", "Bool", "InputPath", "OutputPath", "resolve_path", "validation_context",
           "file_kind"]


class Section(BaseModel):
    """Base of every workflow section: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# Numbers must be numbers: YAML 1.1 reads ``yes``/``no``/``on``/``off`` as booleans and a quoted
# "10" is a string, and pydantic's lax mode would turn them into 1, 0 and 10. The number and
# switch fields of every section use these strict types instead (an int is still a valid Float).
#: An integer: refuses booleans, strings and floats (even 2.0).
Int = StrictInt
#: A finite real number (ints accepted): refuses booleans, strings, .inf and .nan.
Float = Annotated[float, Strict(), AllowInfNan(False)]  # a finite number: .inf / .nan are typos here
#: true or false: refuses numbers and strings such as "yes".
Bool = StrictBool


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

    Raises
    ------
    ValueError
        ``~user`` names an unknown user, or resolving meets a symbolic link loop.
    """
    try:
        p = Path(value).expanduser()
    except RuntimeError as exc:  # ~user of an unknown user
        raise ValueError(f"cannot expand {str(value)!r}: {exc}") from None
    if not p.is_absolute() and base_dir is not None:
        try:
            p = (Path(base_dir) / p).resolve()
        except (RuntimeError, OSError) as exc:  # a symbolic link loop
            raise ValueError(f"cannot resolve {str(value)!r}: {exc}") from None
    return p


def file_kind(mode: int) -> str:
    """Say what kind of file an ``st_mode`` is, for messages.

    Parameters
    ----------
    mode
        ``os.stat_result.st_mode``.

    Returns
    -------
    str
        E.g. ``'a FIFO (named pipe)'``.
    """
    kinds = ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISLNK, "a symbolic link"))
    return next((name for test, name in kinds if test(mode)), "a special file")


def _context(info: ValidationInfo) -> dict[str, Any]:
    return info.context or {}


def _resolve_input(value: Path, info: ValidationInfo) -> Path:
    """Resolve relative to the workflow file's folder and require that it exists."""
    ctx = _context(info)
    p = resolve_path(value, ctx.get("base_dir"))
    if not ctx.get("check_files", True):
        return p
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise ValueError(f"file not found: {p} (relative paths are resolved from the workflow file's folder)") from None
    except (OSError, ValueError) as exc:
        if getattr(exc, "errno", None) == errno.ELOOP:
            raise ValueError(f"{p} is a symbolic link loop; name a real file or folder") from None
        raise ValueError(f"cannot use {p}: {getattr(exc, 'strerror', None) or exc}") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise ValueError(f"{p} is {file_kind(mode)}; an input must be a regular file or a folder")
    return p


def _resolve_output(value: Path, info: ValidationInfo) -> Path:
    return resolve_path(value, _context(info).get("base_dir"))


#: A path to an existing input, relative to the workflow file.
InputPath = Annotated[Path, AfterValidator(_resolve_input)]
#: A path that need not exist yet, relative to the workflow file.
OutputPath = Annotated[Path, AfterValidator(_resolve_output)]
