"""Content digests of the cache files: each file's sha256 in ``instance_NN.sha256`` beside it.

The digest is written before the file gets its final name, so a run killed in between
leaves a digest that does not match: the instance is rebuilt, never trusted. A file whose
bytes do not match (a flipped byte, a truncation, a file copied over it) is refused.
"""

from __future__ import annotations

from pathlib import Path

from peac.atomic import write_text
from peac.errors import PeacError
from peac.hashing import file_sha256


def digest_path(path: str | Path) -> Path:
    """``instance_NN.sha256`` beside ``instance_NN.parquet``, in ``sha256sum`` format."""
    return Path(path).with_suffix(".sha256")


def write_digest(target: str | Path, written: str | Path) -> None:
    """Record the sha256 of ``written`` (the finished temporary file) as ``target``'s."""
    write_text(digest_path(target), f"{file_sha256(written)}  {Path(target).name}\n")


def verify_digest(path: str | Path) -> None:
    """Refuse a cache file whose bytes are not the ones its writer recorded."""
    recorded = digest_path(path)
    try:
        expected = recorded.read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        raise PeacError(f"no readable checksum file {recorded.name} beside it; rerun `peac extract` to rebuild it", path=path) from None
    try:
        actual = file_sha256(path)
    except OSError as exc:
        raise PeacError(f"cannot be read ({exc.strerror or exc})", path=path) from None
    if actual != expected:
        raise PeacError(f"damaged feature cache file (its sha256 does not match {recorded.name}); rerun `peac extract` to rebuild it", path=path)
