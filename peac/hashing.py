"""Content digests of files: the one place a file's SHA-256 is computed.

The feature cache's digests, the downloads' checks and the pretrained detectors' weights
all use it, so a hash written by one is compared with a hash read by another."""

from __future__ import annotations

import hashlib
from pathlib import Path


def file_sha256(path: str | Path) -> str:
    """The hex SHA-256 of the file's bytes, read in blocks (a model file is never held whole)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def bytes_sha256(data: bytes) -> str:
    """The hex SHA-256 of bytes already read (checked before they are parsed)."""
    return hashlib.sha256(data).hexdigest()
