"""The catalog of a release's archives (``configs/catalog.toml``) and the local lock file.

The catalog names each archive, its size and sha256 when known, and one or more URLs
(mirrors, tried in order). A hash the catalog leaves empty is computed on first
download and kept in the lock file beside the data, so later fetches are verified
against it.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

from peac.atomic import write_json
from peac.config import load_config
from peac.dataset import SOURCES, DatasetInfo
from peac.errors import PeacError
from peac.names import plain_component
from peac.fetch.destination import lock_path

_HEX64 = re.compile(r"[0-9a-f]{64}")
ARCHIVE_SUFFIXES = (".tar.gz", ".tgz", ".tar.bz2", ".tbz2", ".tar.xz", ".txz", ".tar", ".zip")


@dataclass(frozen=True)
class RetryPolicy:
    """How hard to try one URL before moving to the next mirror."""

    retries: int = 5  # further attempts after the first, per URL
    backoff_s: float = 1.0  # wait before retry k is backoff_s * 2**k, capped below
    max_backoff_s: float = 60.0
    timeout_s: float = 60.0  # connect and read timeout of one request (a silent server)
    low_speed_bytes_per_s: float = 1024.0  # slower than this ...
    low_speed_s: float = 60.0  # ... for this long is a stall too (a server that drips)

    def wait(self, attempt: int) -> float:
        return min(self.max_backoff_s, self.backoff_s * 2**attempt)


@dataclass(frozen=True)
class Archive:
    name: str
    file: str  # file name under DEST/downloads
    urls: tuple[str, ...]
    size: int = 0  # bytes; 0 = not known
    sha256: str = ""  # "" = not published
    scenarios: tuple[int, ...] = ()  # which scenarios it holds, if known


@dataclass(frozen=True)
class Catalog:
    archives: tuple[Archive, ...]
    root: str  # folder under the destination that the archives unpack into
    name: str = "PEAC"
    version: str = ""
    page: str = ""
    dataset: DatasetInfo | None = None  # written as dataset.toml if the archives carry none
    policy: RetryPolicy = field(default_factory=RetryPolicy)
    source: str = "<catalog>"
    hash_source: str = "catalog"  # where non-empty hashes come from: "catalog", or "given" (--sha256)

    def select(self, names: list[str] | None) -> list[Archive]:
        if not names:
            return list(self.archives)
        known = {a.name: a for a in self.archives}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise PeacError(f"no archive named {', '.join(unknown)} (known: {', '.join(known)})", path=self.source)
        return [known[n] for n in names]


def file_name_of(url: str) -> str:
    name = unquote(Path(urlparse(url).path).name)  # decoded, "..%2Fx" is "../x": checked as a path
    if not name or name in (".", ".."):
        raise PeacError("the URL names no file", path=url)
    return plain_component(name, "the URL's file name", url)


def root_name_of(file: str) -> str:
    for suffix in ARCHIVE_SUFFIXES:
        if file.lower().endswith(suffix):
            return file[: -len(suffix)] or file
    return Path(file).stem or file


def _plain_name(value: str, what: str, source: str) -> str:
    return plain_component(value, what, source)


def _check_url(url: str, source: str) -> str:
    if urlparse(url).scheme not in ("http", "https"):
        raise PeacError(f"URL {url!r} is not http or https", path=source)
    return url


def check_sha256(value: str, source: str) -> str:
    value = (value or "").strip().lower()
    if value and not _HEX64.fullmatch(value):
        raise PeacError(f"sha256 {value!r} is not 64 hexadecimal digits", path=source)
    return value


def single_archive_catalog(url: str, sha256: str = "", root: str | None = None) -> Catalog:
    """A catalog of one archive, for ``peac fetch --url URL --sha256 HEX``."""
    _check_url(url, url)
    file = file_name_of(url)
    root = _plain_name(root or root_name_of(file), "the dataset folder name", url)
    return Catalog((Archive(name=root_name_of(file), file=file, urls=(url,), sha256=check_sha256(sha256, "--sha256")),), root=root, source=url, hash_source="given")


def load_catalog(path: str | Path | None = None) -> Catalog:
    """The shipped catalog, or the user's catalog file at ``path``."""
    cfg = load_config("catalog", path)
    source = str(path) if path is not None else "configs/catalog.toml"
    release = cfg.get("release", {})
    try:
        dl = cfg.get("download", {})
        d = RetryPolicy()
        policy = RetryPolicy(
            retries=int(dl.get("retries", d.retries)),
            backoff_s=float(dl.get("backoff_s", d.backoff_s)),
            max_backoff_s=float(dl.get("max_backoff_s", d.max_backoff_s)),
            timeout_s=float(dl.get("timeout_s", d.timeout_s)),
            low_speed_bytes_per_s=float(dl.get("low_speed_bytes_per_s", d.low_speed_bytes_per_s)),
            low_speed_s=float(dl.get("low_speed_s", d.low_speed_s)),
        )
        archives = []
        for k, a in enumerate(cfg.get("archives", [])):
            urls = a.get("urls", [])
            if isinstance(urls, str):
                urls = [urls]
            if not urls:
                raise PeacError(f"archive {a.get('name', k + 1)!r} lists no URL", path=source)
            name = str(a.get("name") or "")
            if not name:
                raise PeacError(f"archive number {k + 1} has no name", path=source)
            archives.append(Archive(
                name=name,
                file=_plain_name(str(a.get("file") or file_name_of(urls[0])), f"archive {name!r} file", source),
                urls=tuple(_check_url(str(u), source) for u in urls),
                size=int(a.get("size", 0)),
                sha256=check_sha256(str(a.get("sha256", "")), source),
                scenarios=tuple(int(s) for s in a.get("scenarios", [])),
            ))
    except (TypeError, ValueError) as exc:
        raise PeacError(f"bad value in catalog ({exc})", path=source) from None
    if not archives:
        raise PeacError("catalog lists no [[archives]]", path=source)
    for attr in ("name", "file"):
        values = [getattr(a, attr) for a in archives]
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            raise PeacError(f"archive {attr} {dup[0]!r} appears twice", path=source)
    dataset = None
    if "dataset" in cfg:
        ds = cfg["dataset"]
        if ds.get("source", "recorded") not in SOURCES:
            raise PeacError(f"dataset.source must be one of {SOURCES}", path=source)
        dataset = DatasetInfo(name=str(ds.get("name", "PEAC")), version=str(ds.get("version", "1.0")), source=ds.get("source", "recorded"))
    return Catalog(
        archives=tuple(archives),
        root=_plain_name(str(release.get("root", "PEAC")), "release.root", source),
        name=str(release.get("name", "PEAC")),
        version=str(release.get("version", "")),
        page=str(release.get("page", "")),
        dataset=dataset,
        policy=policy,
        source=source,
    )


class Lock:
    """``DEST/peac-fetch.lock.json``: hashes computed here, and what each root was unpacked from."""

    def __init__(self, path: Path, data: dict):
        self.path = path
        self.archives: dict[str, dict] = data.get("archives", {})
        self.roots: dict[str, dict[str, str]] = data.get("roots", {})

    @classmethod
    def load(cls, dest: Path) -> "Lock":
        path = lock_path(dest)
        if not path.is_file():
            return cls(path, {})
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError) as exc:
            raise PeacError(f"damaged lock file ({exc}); delete it to recompute hashes", path=path) from None
        return cls(path, data)

    def sha256(self, file: str) -> str:
        return self.archives.get(file, {}).get("sha256", "")

    def record(self, archive: Archive, sha256: str, size: int, hash_source: str) -> None:
        self.archives[archive.file] = {"sha256": sha256, "size": size, "urls": list(archive.urls), "hash_source": hash_source}

    def save(self) -> None:
        write_json(self.path, {"archives": self.archives, "roots": self.roots})
