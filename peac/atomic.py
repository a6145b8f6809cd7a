"""Atomic writes: a file with its final name is always complete.

Every stage writes to a temporary file in the target's folder and renames it into
place, so an interrupted run (even ``kill -9``) never leaves a half-written file.
A folder of files that belong together (a report, a dataset root) is built beside the
old one and swapped in whole (``staged_folder``, ``swap_folder``).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO, Callable, Iterator

from peac.diskfull import full_disk_error, is_full
from peac.errors import PeacError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):  # a file where a folder of the path belongs
        raise PeacError("cannot write it: a file stands where one of its folders belongs", path=target) from None
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        fsync(tmp_path)
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_path, 0o666 & ~_UMASK)
        os.replace(tmp_path, target)
    except OSError as exc:
        if is_full(exc):  # raised by write() or fsync(), which name no file
            raise full_disk_error(exc, target) from None
        raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; rename it into place on success."""
    if "w" not in mode:
        raise ValueError("atomic_open writes only")
    if "b" not in mode:
        kwargs.setdefault("encoding", "utf-8")
        kwargs.setdefault("newline", "\n")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path, "w") as fh:
        fh.write(text)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_json(path: str | os.PathLike, obj) -> None:
    """JSON with sorted keys and a final newline, so equal content gives equal bytes."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike, missing: str, where: str | os.PathLike | None = None):
    """Read a JSON file this toolkit wrote; a missing or damaged file is a one-line PeacError.

    ``missing`` says what the absence means; it is reported against ``where`` (the
    folder a user named, say), or the file itself.
    """
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PeacError(missing, path=where if where is not None else p) from None
    except (IsADirectoryError, NotADirectoryError):
        raise PeacError("is a folder (or lies under a file), not a JSON file", path=p) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PeacError(f"not valid JSON ({exc})", path=p) from None


@contextlib.contextmanager
def staged_folder(target: str | os.PathLike, owned: Callable[[str], bool]) -> Iterator[Path]:
    """Yield a new folder beside ``target`` to build its next version in; swap it in whole on success.

    ``owned(relative_posix_path)`` says which files of ``target`` the writer owns. The new
    folder starts with every file of the old one that it does not own (a user's notes,
    another stage's results), hard-linked where possible; the writer's own files from
    before are left out, so stale ones disappear with the swap. On any exception, Ctrl-C
    included, the new folder is removed and ``target`` is as it was.
    """
    target = Path(target)
    if target.is_symlink():  # swap the folder it points to, and keep the link
        target = Path(os.path.realpath(target))
    if target.exists() and not target.is_dir():
        raise PeacError("exists and is not a folder", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=target.parent))
    try:
        os.chmod(stage, (target.stat().st_mode & 0o7777) if target.is_dir() else 0o777 & ~_UMASK)
        if target.is_dir():
            _carry_over(target, stage, owned)
        yield stage
        swap_folder(stage, target)
    except PeacError as exc:
        text = str(exc)
        if not text.startswith(str(stage)):
            raise
        # name the file by where it was going, not by the hidden folder it was built in
        raise PeacError(str(target) + text[len(str(stage)):], exit_code=exc.exit_code) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _carry_over(old: Path, new: Path, owned: Callable[[str], bool]) -> None:
    for folder, dirs, files in os.walk(old):
        here = Path(folder)
        rel = here.relative_to(old)
        for name in sorted(dirs + files):
            src, dst = here / name, new / rel / name
            key = (rel / name).as_posix()
            if src.is_symlink():
                if not owned(key):
                    if src.is_dir() and not _inside(os.path.realpath(src), os.path.realpath(old)):
                        # the writer would write through it, outside the folder it was given
                        raise PeacError(f"is a link to a folder outside {old.name} ({os.readlink(src)}); nothing is "
                                        "written through it: remove it or make it a folder", path=src)
                    os.symlink(os.readlink(src), dst)
            elif src.is_dir():
                if owned(key):  # the writer's file name, held by a folder that may hold a user's files
                    raise PeacError("is a folder where a file of this output belongs; move it away and rerun", path=src)
                dst.mkdir()
                shutil.copystat(src, dst)
            elif not owned(key):
                try:
                    os.link(src, dst)  # the writer replaces files by rename, never in place
                except OSError:
                    shutil.copy2(src, dst)
        dirs[:] = [d for d in dirs if not (here / d).is_symlink()]


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def swap_folder(new: str | os.PathLike, target: str | os.PathLike) -> None:
    """Rename the folder ``new`` to ``target``, replacing a previous ``target`` only once ``new`` is in place."""
    new, target = Path(new), Path(target)
    if not target.exists():
        os.rename(new, target)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    os.rmdir(old)
    os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        os.rename(old, target)
        raise
    with contextlib.suppress(OSError):
        shutil.rmtree(old)


def fsync(path: str | os.PathLike) -> None:
    """Flush a file's content to disk before it is renamed into place."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(folder: str | os.PathLike) -> None:
    """Flush every file under ``folder`` before a rename publishes the folder (one pass, not per write)."""
    for dirpath, _, files in os.walk(folder):
        for name in files:
            fsync(os.path.join(dirpath, name))


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Read once: os.umask can only be read by setting it, which is not thread-safe.
_UMASK = _read_umask()
