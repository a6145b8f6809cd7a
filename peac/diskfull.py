"""A full disk, a quota or a file-size limit: one PeacError naming the file being written.

``write()`` and ``fsync()`` fail with ``ENOSPC``, ``EDQUOT`` or ``EFBIG`` (``ulimit -f``,
with SIGXFSZ ignored) and name no file, so the OSError reaches the user as "No space left
on device" without saying where. The atomic writes (``peac.atomic``), the download and
the unpacking translate it where they know the target; the command line's last resort
(``full_disk_error`` with no path) finds the file in the frames the error passed through.
"""

from __future__ import annotations

import errno
import io
import os

from peac.errors import PeacError

FULL = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large (over the file-size limit, `ulimit -f`)",
}


def is_full(exc: BaseException) -> bool:
    """True for the OSError of a full disk, a quota or a file-size limit (pyarrow's included)."""
    return isinstance(exc, OSError) and _errno(exc) in FULL


def _errno(exc: OSError) -> int | None:
    if exc.errno is not None:
        return exc.errno
    # pyarrow raises a bare OSError whose text carries the errno: "... [errno 28] No space left on device"
    text = str(exc)
    for code in FULL:
        if f"[errno {code}]" in text.lower() or os.strerror(code) in text:
            return code
    return None


def reason(exc: OSError) -> str:
    """What ``exc`` (``is_full``) means, in words: "no space left on the device", ..."""
    return FULL[_errno(exc)]


def full_disk_error(exc: OSError, path: str | os.PathLike | None = None) -> PeacError:
    """The one-line PeacError (exit 2) for ``exc``, naming ``path``, else the file ``exc``
    names, else the file being written where it was raised (None found: no name)."""
    where = path if path is not None else (exc.filename or _file_written(exc))
    return PeacError(f"cannot write it: {reason(exc)}" if where else f"cannot write: {reason(exc)}", path=where)


def _file_written(exc: BaseException) -> str | None:
    """The name of the file open for writing in the innermost frame ``exc`` passed through."""
    tb, found = exc.__traceback__, None
    while tb is not None:
        for value in tb.tb_frame.f_locals.values():
            name = _written_name(value)
            if name:
                found = name  # keep the innermost
                break
        tb = tb.tb_next
    return found


def _written_name(value: object) -> str | None:
    if not isinstance(value, io.IOBase):
        return None
    try:  # a closed file keeps its name and mode
        name, mode = value.name, str(value.mode)
    except (AttributeError, ValueError):
        return None
    if isinstance(name, (str, bytes)) and any(c in mode for c in "wax+"):
        return os.fsdecode(name)
    return None
