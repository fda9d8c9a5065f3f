"""Exception hierarchy.

Every error geofire raises on purpose derives from :class:`GeofireError` *and* from the builtin
exception it means, so callers can catch either (``except ValueError`` keeps working).
The CLI maps ``GeofireError`` to exit code 2 (the user's input is wrong), and so an error of
the machine the user can fix (:func:`environment_error`: disk full, read-only, permission
denied); anything else to 1.
Messages say what is wrong, where (file, field, coordinate) and what to do.
"""

from __future__ import annotations

import errno
import os


class GeofireError(Exception):
    """Root of all errors geofire raises deliberately."""


class ConfigError(GeofireError, ValueError):
    """A workflow file or a parameter is invalid."""


class InputDataError(GeofireError, OSError):
    """An input file is missing, unreadable, or does not contain what is needed."""


class MissingBandsError(InputDataError):
    """A scene lacks bands an algorithm needs."""

    def __init__(self, needed: list[str] | set[str], found: list[str] | set[str], what: str = ""):
        self.needed = sorted(needed)
        self.found = sorted(found)
        missing = sorted(set(needed) - set(found))
        who = f" for {what}" if what else ""
        super().__init__(
            f"missing Sentinel-2 bands{who}: {', '.join(missing)} "
            f"(needs {', '.join(self.needed)}; the scene has {', '.join(self.found) or 'none'}). "
            "Provide a scene with these bands or choose an algorithm that needs only the bands present."
        )


class CRSError(GeofireError, ValueError):
    """A coordinate reference system is missing, unknown or unsuitable (e.g. not projected)."""


class RunLockedError(GeofireError, RuntimeError):
    """Another run of the same workflow holds the lock."""


class NoSafeRouteError(GeofireError, RuntimeError):
    """No shelter can be reached before the fire closes the way (callers usually get a result
    object saying so instead; this is raised only where a route is strictly required)."""


#: What to do when the machine stops a run, by errno (an OSError raised anywhere in the run).
ENVIRONMENT_ADVICE = {
    errno.ENOSPC: "the disk is full: free space (old run folders in the output folder can go) or give --out "
                  "a folder on another disk, then run again",
    errno.EDQUOT: "your disk quota is used up: free space (old run folders in the output folder can go) or "
                  "give --out a folder on another disk, then run again",
    errno.EROFS: "the file system is read-only: give --out a folder on a writable disk",
    errno.EACCES: "check the permissions (ls -l): the inputs must be readable and the output folder writable "
                  "by this user, or give --out a folder you own",
}


def environment_error(exc: BaseException) -> str | None:
    """The message for an error of the machine rather than of geofire or its input.

    A full or read-only disk, a used-up quota, a permission denied (``exc`` or an error it was
    raised from). Errors without an errno (GDAL's) are recognised by the system's message text.
    The CLI and the multi-workflow executors report them as the user's to fix (exit 2).

    Parameters
    ----------
    exc : BaseException
        The error that stopped a run.

    Returns
    -------
    str or None
        What failed, on which path, and what to do; None for any other error.
    """
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        if isinstance(cur, OSError):
            code = cur.errno if cur.errno in ENVIRONMENT_ADVICE else None
            if code is None and cur.errno is None:
                code = next((c for c in ENVIRONMENT_ADVICE if os.strerror(c) in str(cur)), None)
            if code is not None:
                where = " -> ".join(os.fspath(f) for f in (cur.filename, cur.filename2) if f is not None)
                what = f"{os.strerror(code)}: {where}" if where else str(cur)
                return f"{what}. {ENVIRONMENT_ADVICE[code]}"
        cur = cur.__cause__ or (None if cur.__suppress_context__ else cur.__context__)
    return None
