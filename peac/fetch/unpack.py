"""Safe unpacking of tar (gz, bz2, xz) and zip archives into place.

Every member is checked before anything is written: no absolute path, no ``..``, no
link pointing out of the tree, no device or other special file. Then each is checked
again where it lands (``_Writer``): nothing is written through a link the archive made,
and every link must resolve inside the tree through the links made before it. Archives are unpacked
into a temporary folder beside the dataset root, which is renamed into place only
when all of them unpacked, so a half-unpacked dataset never has the root's name and
a previous good root survives any failure.
"""

from __future__ import annotations

import errno
import lzma
import os
import posixpath
import shutil
import stat
import tarfile
import tempfile
import zipfile
import zlib
from pathlib import Path

from peac.atomic import clean_stale, remove_stale, remove_tree, sibling, swap_folder
from peac.dataset import DatasetInfo, write_dataset_info
from peac.diskfull import is_full, reason
from peac.errors import PeacError
from peac.layout import Layout

_MAGIC = (
    (b"\x1f\x8b", "tar"),  # gzip
    (b"BZh", "tar"),
    (b"\xfd7zXZ\x00", "tar"),
    (b"PK\x03\x04", "zip"),
    (b"PK\x05\x06", "zip"),  # empty zip
)
# Archive-bomb caps, relative to the archive's size (which is the size the catalog
# declares, when it declares one: the download is verified against it). Recordings are
# PNG and CSV, already compressed or nearly: they unpack to about 1-3 times the archive.
MAX_RATIO = 100  # unpacked bytes per archive byte
MIN_CAP_BYTES = 64 * 2**20  # a small archive may still unpack to this much
BYTES_PER_MEMBER = 1024  # at most one member per KiB of archive (a frame's PNG is tens of KiB)
MIN_CAP_MEMBERS = 10_000
_DAMAGED = (tarfile.TarError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, lzma.LZMAError)
# The zip compression methods Python's zipfile reads; others (Deflate64 = 9, PPMd = 98, ...) it cannot.
_ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "Deflate", zipfile.ZIP_BZIP2: "bzip2",
                zipfile.ZIP_LZMA: "LZMA"}
_OTHER_ZIP_METHODS = {9: "Deflate64", 10: "PKWARE DCL Implode", 93: "Zstandard", 95: "XZ", 98: "PPMd",
                      99: "AES encryption"}


def archive_kind(path: Path) -> str:
    """"tar" or "zip", from the file's first bytes (not its name)."""
    with open(path, "rb") as fh:
        head = fh.read(512)
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if head[257:262] == b"ustar":
        return "tar"
    if head.lstrip()[:16].lower().startswith((b"<!doctype html", b"<html", b"<head")):
        raise PeacError("is an HTML page, not an archive", path=path)
    if not head:
        raise PeacError("is empty, not an archive", path=path)
    raise PeacError("is not a tar (gz, bz2, xz) or zip archive", path=path)


def _check_name(name: str, archive: Path) -> str:
    if name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
        raise PeacError(f"unsafe archive: member {name!r} has an absolute path", path=archive)
    norm = posixpath.normpath(name.replace("\\", "/"))
    if norm == ".." or norm.startswith("../"):
        raise PeacError(f"unsafe archive: member {name!r} would land outside the destination", path=archive)
    if ".." in name.replace("\\", "/").split("/"):
        # inside after all, but through a ".." that a symlinked folder could redirect
        raise PeacError(f"unsafe archive: member {name!r} has '..' in its path", path=archive)
    return norm


def _check_link(name: str, target: str, archive: Path, hard: bool = False) -> None:
    if target.startswith("/") or (len(target) > 1 and target[1] == ":"):
        raise PeacError(f"unsafe archive: link {name!r} points to an absolute path {target!r}", path=archive)
    base = "" if hard else posixpath.dirname(posixpath.normpath(name))
    resolved = posixpath.normpath(posixpath.join(base, target))
    if resolved == ".." or resolved.startswith("../"):
        raise PeacError(f"unsafe archive: link {name!r} points outside the tree ({target!r})", path=archive)


def _tar_members(tf: tarfile.TarFile, archive: Path) -> int:
    total = 0
    for m in tf.getmembers():
        _check_name(m.name, archive)
        if m.ischr() or m.isblk():
            raise PeacError(f"unsafe archive: member {m.name!r} is a device file", path=archive)
        if m.isfifo() or not (m.isfile() or m.isdir() or m.issym() or m.islnk()):
            raise PeacError(f"unsafe archive: member {m.name!r} is a special file", path=archive)
        if m.issym() or m.islnk():
            _check_link(m.name, m.linkname, archive, hard=m.islnk())
        total += m.size if m.isfile() else 0
    return total


def _zip_members(zf: zipfile.ZipFile, archive: Path) -> int:
    total = 0
    for info in zf.infolist():
        _check_name(info.filename, archive)
        if info.flag_bits & 0x1:
            raise PeacError(f"member {info.filename!r} is encrypted (password-protected); "
                            "unpack it yourself and give peac the folder", path=archive)
        if info.compress_type not in _ZIP_METHODS:
            method = _OTHER_ZIP_METHODS.get(info.compress_type, f"method {info.compress_type}")
            raise PeacError(f"member {info.filename!r} is compressed with {method}, which peac cannot unpack "
                            f"(it reads {', '.join(_ZIP_METHODS.values())}); repack it as tar.gz or a Deflate zip",
                            path=archive)
        mode = info.external_attr >> 16
        if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
            raise PeacError(f"unsafe archive: member {info.filename!r} is a device file", path=archive)
        if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
            raise PeacError(f"unsafe archive: member {info.filename!r} is a special file", path=archive)
        if stat.S_ISLNK(mode):
            _check_link(info.filename, zf.read(info).decode("utf-8", "replace"), archive)
        total += info.file_size
    return total


class _Writer:
    """Writes members under ``into`` without ever following a link the archive made.

    Names were checked on paper before; here each one is checked where it lands: every
    folder on the way must be a real folder (never a link, so a chain of links such as
    ``l1 -> .``, ``l2 -> l1/..`` cannot carry a write out), nothing is written over a
    link, and each new link must resolve, through the links already made, inside the tree.
    """

    def __init__(self, into: Path, archive: Path):
        self.root = Path(os.path.realpath(into))
        self.archive = archive
        self.cap = MIN_CAP_BYTES  # bytes this archive may write (set from its size), counted as written
        self.written = 0

    def _refuse(self, what: str) -> PeacError:
        return PeacError(f"unsafe archive: {what}", path=self.archive)

    def _place(self, name: str) -> Path | None:
        """The path of member ``name``, its folders made; None for the tree itself."""
        parts = [p for p in _check_name(name, self.archive).split("/") if p not in ("", ".")]
        if not parts:
            return None
        here = self.root
        for k, part in enumerate(parts[:-1]):
            here = here / part
            try:
                st = os.lstat(here)
            except FileNotFoundError:
                os.mkdir(here)
                continue
            if stat.S_ISLNK(st.st_mode):
                raise self._refuse(f"member {name!r} would be written through the link {'/'.join(parts[: k + 1])!r}")
            if not stat.S_ISDIR(st.st_mode):
                raise self._refuse(f"member {name!r} is under {'/'.join(parts[: k + 1])!r}, which is not a folder")
        out = here / parts[-1]
        if os.path.islink(out):
            raise self._refuse(f"member {name!r} would be written over a link")
        return out

    def folder(self, name: str) -> None:
        out = self._place(name)
        if out is not None and not out.is_dir():
            os.mkdir(out)

    def file(self, name: str, src, mtime: float | None = None) -> None:
        out = self._place(name)
        if out is None:
            raise self._refuse(f"member {name!r} names the destination itself")
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
        with open(os.open(out, flags, 0o666), "wb") as dst:
            while chunk := src.read(1 << 20):
                self.written += len(chunk)
                if self.written > self.cap:  # headers that understate the sizes
                    raise PeacError(f"refused: unpacks to more than {self.cap} bytes, more than its headers say "
                                    "(an archive bomb?)", path=self.archive)
                dst.write(chunk)
        if mtime is not None:
            os.utime(out, (mtime, mtime), follow_symlinks=False)

    def symlink(self, name: str, target: str) -> None:
        out = self._place(name)
        if out is None or out.exists():
            raise self._refuse(f"link {name!r} would replace a folder or file of the archive")
        _check_link(name, target, self.archive)
        if not _inside(os.path.realpath(out.parent / target), self.root):
            raise self._refuse(f"link {name!r} points outside the tree ({target!r}, through the links before it)")
        os.symlink(target, out)

    def hardlink(self, name: str, target: str) -> None:
        _check_link(name, target, self.archive, hard=True)
        src = self._place(target)
        if src is None or not os.path.isfile(src) or os.path.islink(src):
            raise self._refuse(f"hard link {name!r} does not point to a file of the archive ({target!r})")
        out = self._place(name)
        if out is None or out.exists():
            raise self._refuse(f"hard link {name!r} would replace a folder or file of the archive")
        os.link(src, out, follow_symlinks=False)


def _inside(path: str | Path, root: Path) -> bool:
    path, root = str(path), str(root)
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def _extract_zip(zf: zipfile.ZipFile, writer: _Writer) -> None:
    for info in zf.infolist():
        mode = info.external_attr >> 16
        if info.is_dir():
            writer.folder(info.filename)
        elif stat.S_ISLNK(mode):
            writer.symlink(info.filename, zf.read(info).decode("utf-8"))
        else:
            with zf.open(info) as src:  # the CRC is checked on read
                writer.file(info.filename, src)


def _extract_tar(tf: tarfile.TarFile, writer: _Writer) -> None:
    for m in tf:
        if m.isdir():
            writer.folder(m.name)
        elif m.issym():
            writer.symlink(m.name, m.linkname)
        elif m.islnk():
            writer.hardlink(m.name, m.linkname)
        else:
            src = tf.extractfile(m)
            if src is None:  # _tar_members let only files, folders and links through
                raise writer._refuse(f"member {m.name!r} is a special file")
            with src:
                writer.file(m.name, src, m.mtime)


def unpack_archive(archive: Path, into: Path) -> None:
    """Check every member of ``archive``, then unpack it into the folder ``into``."""
    archive, into = Path(archive), Path(into)
    kind = archive_kind(archive)
    writer = _Writer(into, archive)
    try:
        if kind == "tar":
            with tarfile.open(archive, "r:*") as tf:
                total = _tar_members(tf, archive)
                writer.cap = _within_caps(total, len(tf.getmembers()), archive)
                _ensure_space(total, into, archive)
                _extract_tar(tf, writer)
        else:
            with zipfile.ZipFile(archive) as zf:
                total = _zip_members(zf, archive)
                writer.cap = _within_caps(total, len(zf.infolist()), archive)
                _ensure_space(total, into, archive)
                _extract_zip(zf, writer)
    except PeacError:
        raise
    except _DAMAGED as exc:
        raise PeacError(f"truncated or damaged archive ({type(exc).__name__}: {exc})", path=archive) from None
    except UnicodeDecodeError:
        raise PeacError("damaged archive: a link target is not valid UTF-8", path=archive) from None
    except OSError as exc:
        if is_full(exc):
            raise PeacError(f"{reason(exc)} while unpacking", path=archive) from None
        if exc.errno is None:  # gzip.BadGzipFile and kin: damaged data, not a failing disk
            raise PeacError(f"truncated or damaged archive ({type(exc).__name__}: {exc})", path=archive) from None
        if exc.errno in (errno.ELOOP, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
            raise PeacError(f"unsafe archive: {exc.strerror} at {exc.filename}", path=archive) from None
        raise


def _links_stay_inside(root: Path, archives: list[Path]) -> None:
    """Every link of the finished tree resolves inside ``root`` (the folder that becomes the dataset root)."""
    real = Path(os.path.realpath(root))
    for folder, dirs, files in os.walk(root):
        for entry in dirs + files:
            path = Path(folder) / entry
            if path.is_symlink() and not _inside(os.path.realpath(path), real):
                name = path.relative_to(root).as_posix()
                raise PeacError(f"unsafe archive: link {name!r} points outside the dataset root ({os.readlink(path)!r})",
                                path=archives[0] if len(archives) == 1 else ", ".join(map(str, archives)))


def _within_caps(total: int, members: int, archive: Path) -> int:
    """Refuse an archive bomb from its headers; return the byte cap the writer enforces as it writes."""
    size = archive.stat().st_size
    cap = max(MAX_RATIO * size, MIN_CAP_BYTES)
    if total > cap:
        raise PeacError(f"refused: would unpack to {total} bytes, more than {MAX_RATIO} times the archive's {size} bytes "
                        f"(the cap is {cap} bytes; an archive bomb?)", path=archive)
    max_members = max(size // BYTES_PER_MEMBER, MIN_CAP_MEMBERS)
    if members > max_members:
        raise PeacError(f"refused: has {members} members, more than one per KiB of its {size} bytes "
                        f"(the cap is {max_members} members; an archive bomb?)", path=archive)
    return cap


def _ensure_space(needed: int, into: Path, archive: Path) -> None:
    free = shutil.disk_usage(into).free
    if needed > free:
        raise PeacError(f"not enough free space to unpack: needs {needed} bytes, {free} free", path=archive)


def _content_root(folder: Path, layout: Layout) -> Path:
    """Step into a single wrapping folder (``PEAC/...``) unless it is already the dataset root."""
    for _ in range(3):
        if (folder / "dataset.toml").exists() or layout.scenarios(folder):
            return folder
        entries = list(folder.iterdir())
        if len(entries) != 1 or not entries[0].is_dir() or entries[0].is_symlink():
            return folder
        folder = entries[0]
    return folder


def unpack_into_place(
    archives: list[Path], root: Path, layout: Layout | None = None, dataset: DatasetInfo | None = None
) -> Path:
    """Unpack ``archives`` together as the dataset ``root``, replacing a previous root only on success."""
    root = Path(root)
    layout = layout or Layout()
    root.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=sibling(root, f"unpack-{os.getpid()}."), dir=root.parent))
    try:
        for archive in archives:
            unpack_archive(archive, work)
        content = _content_root(work, layout)
        _links_stay_inside(content, archives)
        if dataset is not None and not (content / "dataset.toml").exists():
            write_dataset_info(content, dataset)
        swap_folder(content, root)
    finally:
        remove_tree(work)
    return root


def remove_stale_unpacks(root: Path) -> None:
    """What fetches that died left beside ``root``: unpack folders, a previous root a swap had moved aside."""
    remove_stale(Path(root).parent, sibling(root, "unpack-"))
    clean_stale(root)
