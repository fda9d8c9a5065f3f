"""Writing JSON files: strict JSON (no NaN), numpy values as plain numbers, atomic.

Summaries and manifests are read by other programs (jq, JavaScript, QGIS); Python's
``json`` writes ``NaN`` and ``Infinity``, which strict parsers reject, and refuses numpy
scalars. :func:`to_jsonable` turns both into what RFC 8259 allows: non-finite numbers become
``null``.
"""

from __future__ import annotations

import json
import math
import os
from datetime import date, datetime
from pathlib import Path, PurePath
from typing import Any

from geofire.grid import atomic_output

__all__ = ["to_jsonable", "write_json", "read_json_input"]


def to_jsonable(value: Any) -> Any:
    """A copy of ``value`` that :func:`json.dumps` writes as strict JSON.

    Parameters
    ----------
    value
        Nested dicts, lists and tuples of numbers (Python or numpy), strings, booleans,
        None, paths and datetimes; anything else is written as its ``str``.

    Returns
    -------
    object
        Dict keys as strings, tuples as lists, numpy scalars and arrays as Python numbers
        and lists, NaN and infinities as None, paths as strings, datetimes in ISO 8601.
    """
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int) and not _is_numpy(value):
        return value
    if isinstance(value, PurePath):
        return os.fspath(value)
    if isinstance(value, datetime | date):
        return value.isoformat()
    if _is_numpy(value):
        import numpy as np

        if isinstance(value, np.ndarray):
            return to_jsonable(value.tolist())
        if isinstance(value, np.bool_):
            return bool(value)
        if isinstance(value, np.integer):
            return int(value)
    if isinstance(value, float) or _is_numpy(value):
        try:
            f = float(value)
        except (TypeError, ValueError):
            return str(value)
        return f if math.isfinite(f) else None
    return str(value)


def _is_numpy(value: Any) -> bool:
    return type(value).__module__ == "numpy"


def write_json(path: str | os.PathLike[str], value: Any, *, indent: int | None = 2) -> Path:
    """Write ``value`` as strict JSON, atomically (temp file, then rename).

    Parameters
    ----------
    path
        The file to write; its folder must exist.
    value
        Anything :func:`to_jsonable` accepts.
    indent
        Indentation (None: one line).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    p = Path(path)
    text = json.dumps(to_jsonable(value), indent=indent, allow_nan=False)
    with atomic_output(p) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return p


def read_json_input(path: str | os.PathLike[str], what: str) -> Any:
    """Read a JSON file another step or the user wrote, with an error that says which.

    Parameters
    ----------
    path
        The file.
    what
        What it holds, for the message (e.g. ``"the satellite fire summary"``).

    Returns
    -------
    object
        The parsed JSON.

    Raises
    ------
    geofire.errors.InputDataError
        The file is unreadable or not JSON.
    """
    from geofire.errors import InputDataError

    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputDataError(f"{path}: cannot read {what} ({exc})") from exc
