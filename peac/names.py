"""Names read from files or URLs that become paths: each must be one plain path component.

A method name in ``run.json``, an archive's file name in a registry or URL, a report or
instance folder name: joined to a folder, a name holding ``/``, ``\\`` or ``..`` would reach
outside it. Every such name passes through ``plain_component`` before it is joined.
"""

from __future__ import annotations

from peac.errors import PeacError

# The longest file name most file systems take (ext4, XFS, APFS, NTFS: 255 bytes or characters).
MAX_NAME_BYTES = 255


def plain_component(name: object, what: str, file: object = None) -> str:
    """``name`` if it is one plain path component; else a one-line PeacError naming ``file``."""
    if not isinstance(name, str) or not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise PeacError(f"{what} must be a plain file or folder name (no '/', '\\' or '..'), not {name!r}", path=file)
    if len(name.encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES:
        raise PeacError(f"{what} is too long for a file name ({len(name.encode('utf-8', 'surrogateescape'))} bytes, "
                        f"at most {MAX_NAME_BYTES}): {name[:40]!r}...", path=file)
    return name
