"""One writer per feature cache: a lock file holding its owner's pid, host and start time.

The lock is an advisory ``flock`` on ``<folder>/.lock``. The kernel drops it when its
owner dies, however it dies (``kill -9`` included), so a lock file left behind by a
dead run is stale by construction and the next run takes it over. The file's content
only names the owner for the refusal message. Where ``flock`` is not supported (some
network file systems), the content decides instead: a lock whose pid no longer runs
on this host is stale; one from another host is respected.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import time
from pathlib import Path
from typing import Iterator

from peac.atomic import pid_alive, sibling
from peac.errors import PeacError

LOCK_NAME = ".lock"


def _owner() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}


def _describe(path: Path) -> str:
    try:
        owner = json.loads(path.read_text(encoding="utf-8"))
        return f"pid {int(owner['pid'])} on {owner['host']}, since {owner['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "owner unknown"


def _refuse(folder: Path, path: Path, what: str, option: str = "--cache") -> PeacError:
    return PeacError(
        f"another {what} is writing here ({_describe(path)}); wait for it to finish, or give it another {option}",
        path=folder,
    )


def _alive_here(owner: dict) -> bool:
    """Whether the owner recorded in a lock file may still run (unknown hosts count as alive)."""
    if owner.get("host") != socket.gethostname():
        return True
    try:
        return pid_alive(int(owner["pid"]))
    except (KeyError, TypeError, ValueError):
        return True


@contextlib.contextmanager
def exclusive(folder: str | Path, what: str = "`peac extract`", *, beside: bool = False,
              option: str = "--cache") -> Iterator[Path]:
    """Hold the lock of ``folder`` for the duration; refuse with one line if another run holds it.

    The lock file is ``folder/.lock``, or with ``beside`` ``.NAME.lock`` next to the folder: for
    a folder that is built anew and swapped in whole (a run), which its lock must outlive; that
    one is removed again when the run ends (a run that finds the file gone once it holds the
    lock locks the new one instead). ``option`` is the command-line option the refusal suggests.
    """
    folder = Path(folder)
    if beside:
        folder = Path(os.path.abspath(folder))
        folder.parent.mkdir(parents=True, exist_ok=True)
        path = folder.parent / sibling(folder, "lock")
    else:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            kernel = _flock(fd, path, folder, what, option)
            if not kernel:
                _claim_by_content(fd, path, folder, what, option)
        except BaseException:
            os.close(fd)
            raise
        if not (beside and kernel) or _same_file(fd, path):
            break
        os.close(fd)  # the run before removed the file as it ended: lock the one there now
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(_owner()).encode(), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)  # a finished run names no owner
            if beside and kernel:
                with contextlib.suppress(OSError):
                    os.unlink(path)  # while still held, so no one locks the file being removed
    finally:
        os.close(fd)  # releases the flock


def _same_file(fd: int, path: Path) -> bool:
    try:
        here = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (held.st_dev, held.st_ino) == (here.st_dev, here.st_ino)


def _flock(fd: int, path: Path, folder: Path, what: str, option: str) -> bool:
    """True when the kernel lock is taken; False when the file system does not support one."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _refuse(folder, path, what, option) from None
    except OSError as exc:
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
            return False
        raise
    return True


def _claim_by_content(fd: int, path: Path, folder: Path, what: str, option: str) -> None:
    try:
        owner = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except ValueError:
        owner = {}
    if owner and owner.get("pid") != os.getpid() and _alive_here(owner):
        raise _refuse(folder, path, what, option)
