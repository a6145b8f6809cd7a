"""Atomic writes: a file with its final name is always complete.

Every stage writes to a temporary file in the target's folder and renames it into
place, so an interrupted run (even ``kill -9``) never leaves a half-written file.
A folder of files that belong together (a report, a dataset root) is built beside the
old one and swapped in whole (``staged_folder``, ``swap_folder``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path
from typing import IO, Callable, Iterator

from peac.diskfull import full_disk_error, is_full
from peac.errors import PeacError
from peac.names import plain_component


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
    included, the new folder is removed and ``target`` is as it was. A folder on another
    file system inside ``target`` (a mount point) is refused, never copied, moved or
    removed; so is a ``target`` that holds the current folder (``.``, ``..``).
    """
    target = swappable(target)
    if target.exists() and not target.is_dir():
        raise PeacError("exists and is not a folder", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target)
    stage = Path(tempfile.mkdtemp(prefix=sibling(target, f"new-{os.getpid()}."), dir=target.parent))
    held = _hold(stage)  # so no one takes it for a dead run's, whatever pid it sees (containers)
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
        remove_tree(stage)
        if held is not None:
            os.close(held)


def swappable(target: str | os.PathLike) -> Path:
    """``target`` as the absolute path of a folder that can be swapped whole (a symlink: the
    folder it points to); a PeacError for one that holds the current folder or the root."""
    given = Path(target)
    if given.name:
        plain_component(given.name, "the folder's name", given)  # a name too long fails here, in one line
    path = Path(os.path.realpath(given)) if given.is_symlink() else Path(os.path.abspath(given))
    here, real = Path(os.path.realpath(os.getcwd())), Path(os.path.realpath(path))
    if real == here or real in here.parents:
        raise PeacError("holds the current folder; a folder written whole is built beside it and swapped in, "
                        "so name a folder of its own (e.g. reports/NAME)", path=given if str(given) not in ("", ".") else ".")
    plain_component(path.name, "the folder's name", path)
    return path


def _carry_over(old: Path, new: Path, owned: Callable[[str], bool]) -> None:
    device = _device(old)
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
                continue
            if _device(src) != device:
                raise PeacError("is on another file system (a mount point?), which is never copied, moved or deleted; "
                                "move it out of the folder, or write to another one", path=src)
            if src.is_dir():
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
    """Rename the folder ``new`` to ``target``, replacing a previous ``target`` only once ``new`` is in place.

    The previous version waits under ``.NAME.old-PID.*`` until the new one is in place: a run
    killed between the two renames leaves it there, and the next one puts it back (``clean_stale``).
    """
    new, target = Path(new), Path(target)
    if not os.path.lexists(target):
        os.rename(new, target)
        return
    old = Path(tempfile.mkdtemp(prefix=sibling(target, f"old-{os.getpid()}."), dir=target.parent))
    os.rmdir(old)
    try:
        os.rename(target, old)
        os.rename(new, target)
    except BaseException:
        if os.path.lexists(old) and not os.path.lexists(target):
            os.rename(old, target)
        raise
    remove_tree(old)


# --- staging names, and what dead runs left --------------------------------------------------
_NAME_BYTES = 200  # of a name inside a sibling's name: with ".", ".new-PID." and mkdtemp's 8, under 255
_PID = re.compile(r"(\d+)(?:[.-]|$)")


def sibling(target: str | os.PathLike, tag: str) -> str:
    """The hidden name ``.NAME.TAG`` of something beside ``target`` (a staging folder, a lock);
    a long NAME is cut, with a hash of the whole, so the sibling's name still fits."""
    name = Path(target).name
    raw = name.encode("utf-8", "surrogateescape")
    if len(raw) > _NAME_BYTES:
        name = raw[:_NAME_BYTES - 11].decode("utf-8", "surrogateescape") + "~" + hashlib.sha1(raw).hexdigest()[:10]
    return f".{name}.{tag}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (someone else's counts)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, someone else's
        return True
    except (OverflowError, ValueError):
        return False
    return True


def remove_stale(folder: str | os.PathLike, prefix: str, wildcard: bool = False) -> list[Path]:
    """Remove the entries of ``folder`` named ``PREFIX<pid>...`` whose pid no longer runs (what a
    killed run left: a staging folder, a half-written instance); the live ones are left. With
    ``wildcard``, a ``*`` in ``prefix`` stands for any characters. Returns what was removed."""
    folder = Path(folder)
    removed = []
    try:
        names = sorted(os.listdir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for name in names:
        pid = _owner_pid(name, prefix, wildcard)
        if pid is not None and not pid_alive(pid) and not _held_by_another(folder / name):
            remove_tree(folder / name)
            removed.append(folder / name)
    return removed


def clean_stale(target: str | os.PathLike) -> None:
    """What runs that died left beside the folder ``target``: a previous version a swap had moved
    aside is put back when ``target`` is missing (else removed); half-built new versions are removed."""
    target = Path(target)
    old_prefix = sibling(target, "old-")
    try:
        names = sorted(os.listdir(target.parent))
    except (FileNotFoundError, NotADirectoryError):
        return
    for name in names:
        pid = _owner_pid(name, old_prefix)
        if pid is not None and not pid_alive(pid):
            if not os.path.lexists(target):
                os.rename(target.parent / name, target)
            else:
                remove_tree(target.parent / name)
    remove_stale(target.parent, sibling(target, "new-"))


def _hold(folder: Path) -> int | None:
    """An open, ``flock``ed descriptor of ``folder`` while its writer works (None where unsupported)."""
    try:
        import fcntl

        fd = os.open(folder, os.O_RDONLY)
    except (ImportError, OSError):
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _held_by_another(path: Path) -> bool:
    """Whether a live writer holds ``path`` (``_hold``): a pid from another PID namespace looks dead."""
    if path.is_symlink() or not path.is_dir():
        return False
    try:
        import fcntl

        fd = os.open(path, os.O_RDONLY)
    except (ImportError, OSError):
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)
    return False


def _owner_pid(name: str, prefix: str, wildcard: bool = False) -> int | None:
    """The pid in ``name`` right after ``prefix`` (None when ``name`` is not such an entry)."""
    if wildcard:
        m = re.match(re.escape(prefix).replace(r"\*", ".*?") + _PID.pattern, name)
        return int(m.group(1)) if m else None
    if not name.startswith(prefix):
        return None
    m = _PID.match(name[len(prefix):])
    return int(m.group(1)) if m else None


def remove_tree(path: str | os.PathLike) -> None:
    """``shutil.rmtree`` that never crosses into another file system (a mount point inside, and
    the folders holding it, are left) nor follows a link; best effort, errors ignored."""
    path = Path(path)
    try:
        if not stat.S_ISDIR(os.lstat(path).st_mode):
            path.unlink()
            return
        device = _device(path)
    except OSError:
        return
    _remove_below(path, device)


def _remove_below(folder: Path, device: int) -> None:
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        with contextlib.suppress(OSError):
            if entry.is_dir(follow_symlinks=False):
                if _device(entry.path) == device:
                    _remove_below(Path(entry.path), device)
            else:
                os.unlink(entry.path)
    with contextlib.suppress(OSError):
        os.rmdir(folder)


def _device(path: str | os.PathLike) -> int:
    """The file system ``path`` (not what a link points to) lies on."""
    return os.lstat(path).st_dev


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
