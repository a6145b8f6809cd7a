"""``fetch_release``: download the selected archives, verify, unpack into place, check."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import requests

from peac.check import CheckReport, check_dataset
from peac.errors import PeacError
from peac.names import plain_component
from peac.fetch.destination import data_dir, downloads_dir, lock_path
from peac.fetch.download import download, rejected_path, sha256_of
from peac.fetch.catalog import Archive, Lock, Catalog, RetryPolicy, load_catalog
from peac.fetch.unpack import remove_stale_unpacks, unpack_into_place
from peac.layout import Layout


@dataclass(frozen=True)
class ArchiveStatus:
    archive: Archive
    path: Path
    sha256: str
    downloaded: bool  # False: it was already there and verified
    verified_by: str  # "catalog", "given", "lock", or "computed" (nothing to verify against)


@dataclass
class FetchResult:
    root: Path
    archives: list[ArchiveStatus]
    unpacked: bool  # False: the root was already unpacked from exactly these archives
    report: CheckReport | None
    warnings: list[str] = field(default_factory=list)


def fetch_release(
    catalog: Catalog,
    dest: Path,
    names: list[str] | None = None,
    *,
    layout: Layout | None = None,
    policy: RetryPolicy | None = None,
    progress: bool = False,
    warn: Callable[[str], None] | None = None,
    check: bool = True,
    full_check: bool = False,
) -> FetchResult:
    """Bring ``dest/<catalog.root>`` up to date with the selected archives.

    ``progress``: a bar per download (bytes, rate, time left) on stderr, and one while
    checking (``peac.progress``: on a terminal only). ``warn`` receives each warning as
    one line. Raises PeacError (one line) when an archive cannot be downloaded, verified
    or safely unpacked; a problem in the unpacked data is reported in ``result.report``
    instead.
    """
    dest = Path(dest)
    layout = layout or Layout.load()
    policy = policy or catalog.policy
    warnings: list[str] = []

    def say(text: str) -> None:
        warnings.append(text)
        if warn is not None:
            warn(text)

    selected = catalog.select(names)
    dest.mkdir(parents=True, exist_ok=True)
    lock = Lock.load(dest)
    root = dest / catalog.root
    remove_stale_unpacks(root)  # what killed fetches left here
    if root.exists() and catalog.root not in lock.roots:
        raise PeacError(f"exists but was not unpacked by peac fetch (no record in {lock.path.name}); "
                        "move it away or fetch into another destination", path=root)
    session = requests.Session()
    statuses = [_obtain(a, dest, lock, policy, session, progress, say, catalog.hash_source) for a in selected]

    built_from = dict(lock.roots.get(catalog.root, {}))
    wanted = _previous_still_valid(built_from, {s.archive.file for s in statuses}, dest, say)
    wanted.update({s.archive.file: s.sha256 for s in statuses})
    unpacked = not (root.is_dir() and built_from == wanted)
    if unpacked:
        unpack_into_place([downloads_dir(dest) / f for f in sorted(wanted)], root, layout, catalog.dataset)
        lock.roots[catalog.root] = wanted
        lock.save()
    report = None
    if check:
        scen = sorted({s for st in statuses for s in st.archive.scenarios})
        scenarios = scen if scen and all(st.archive.scenarios for st in statuses) and names else None
        report = check_dataset(root, layout, full=full_check, scenarios=scenarios, progress=progress)
    return FetchResult(root, statuses, unpacked, report, warnings)


def _obtain(archive: Archive, dest: Path, lock: Lock, policy, session, progress, say, hash_source) -> ArchiveStatus:
    target = downloads_dir(dest) / archive.file
    expected, source = archive.sha256, hash_source
    if not expected and lock.sha256(archive.file):
        expected, source = lock.sha256(archive.file), "lock"
    if target.is_file():
        digest = sha256_of(target)
        if expected and digest == expected and (not archive.size or target.stat().st_size == archive.size):
            return ArchiveStatus(archive, target, digest, False, source)
        if not expected:
            return _computed(archive, target, digest, lock, say, downloaded=False)
        os.replace(target, rejected_path(target))
        say(f"{target}: no longer matches its sha256 {expected}; moved aside to {rejected_path(target).name} and downloading again")
    got = download(archive.urls, target, size=archive.size, sha256=expected, policy=policy, session=session, progress=progress)
    if not expected:
        return _computed(archive, target, got.sha256, lock, say, downloaded=True)
    if source == "given":
        lock.record(archive, got.sha256, got.size, "given")
        lock.save()
    return ArchiveStatus(archive, target, got.sha256, True, source)


def _computed(archive, target, digest, lock, say, downloaded) -> ArchiveStatus:
    lock.record(archive, digest, target.stat().st_size, "computed")
    lock.save()
    say(
        f"{target}: NOT verified, no published sha256; computed {digest} and recorded it in "
        f"{lock.path} so later fetches are verified against it"
    )
    return ArchiveStatus(archive, target, digest, downloaded, "computed")


def _previous_still_valid(built_from: dict[str, str], fetching: set[str], dest: Path, say) -> dict[str, str]:
    """Archives an earlier fetch unpacked into the same root stay in it if still on disk and intact."""
    keep = {}
    for file, digest in built_from.items():
        if file in fetching:
            continue
        path = downloads_dir(dest) / plain_component(file, "an archive's file name in the lock file", lock_path(dest))
        if path.is_file() and sha256_of(path) == digest:
            keep[file] = digest
        else:
            say(f"{path}: unpacked earlier but missing or changed; leaving it out of the dataset")
    return keep


def default_root(dest: Path | None = None, catalog: Catalog | None = None) -> Path:
    """Where ``peac fetch`` puts the release's dataset root (``DEST/PEAC`` with the shipped catalog)."""
    return data_dir(dest) / (catalog or load_catalog()).root


def fetch_error_if_unusable(result: FetchResult) -> None:
    if result.report is not None and not result.report.ok:
        raise PeacError(
            f"downloaded and verified, but peac check found {len(result.report.problems)} problem(s) in the data",
            path=result.root,
        )
