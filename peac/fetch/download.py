"""Resumable, verified HTTP download: what requests lacks (Range resume, retry with
backoff, mirrors, size and hash checks before the file gets its final name)."""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import requests
import urllib3

from peac.atomic import fsync
from peac.diskfull import is_full, reason
from peac.errors import PeacError
from peac.fetch.catalog import RetryPolicy
from peac.hashing import file_sha256 as sha256_of
from peac.progress import BYTES, progress_bar

# Small enough that a connection dropped mid-file loses at most this much of what arrived.
CHUNK = 1 << 16
_CONTENT_RANGE = re.compile(r"bytes (\d+)-(\d+)/(\d+|\*)")
_HTML_STARTS = (b"<!doctype html", b"<html", b"<head", b"<?xml")


class _Retry(Exception):
    """Worth another try at the same URL (connection error, 5xx, early end)."""


class _GiveUp(Exception):
    """This URL will not serve the file (404, an HTML page): try the next mirror."""


@dataclass(frozen=True)
class Downloaded:
    path: Path
    sha256: str
    size: int
    url: str


def part_path(target: Path) -> Path:
    return target.with_name(f".{target.name}.part")


def rejected_path(target: Path) -> Path:
    return target.with_name(f"{target.name}.rejected")


def download(
    urls: list[str] | tuple[str, ...],
    target: Path,
    *,
    size: int = 0,
    sha256: str = "",
    policy: RetryPolicy = RetryPolicy(),
    session: requests.Session | None = None,
    progress: bool = False,
) -> Downloaded:
    """Fetch ``target`` from the first of ``urls`` that serves it; verify; rename into place.

    The bytes go to ``.<name>.part`` beside the target and are resumed from there by
    the next call (so unlike ``peac.atomic``, the temporary file outlives a failure on
    purpose); only a verified file is renamed to the final name. A hash mismatch moves the file to ``<name>.rejected`` and raises.
    ``progress``: a bar of bytes, rate and time left (``peac.progress``: on a terminal only).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    part = part_path(target)
    session = session or requests.Session()
    resumed_stale = part.exists() and part.stat().st_size > 0
    for fresh_try in (False, True):
        url = _fetch_from_mirrors(urls, part, target.name, size, policy, session, progress)
        got = part.stat().st_size
        digest = sha256_of(part)
        if (size and got != size) or (sha256 and digest != sha256):
            if resumed_stale and not fresh_try:
                # The old partial file may belong to another version: start over once.
                part.unlink()
                continue
            os.replace(part, rejected_path(target))
            if size and got != size:
                raise PeacError(f"size mismatch: expected {size} bytes, got {got} (file kept aside, not unpacked)", path=rejected_path(target))
            raise PeacError(f"sha256 mismatch: expected {sha256}, got {digest} (file kept aside, not unpacked)", path=rejected_path(target))
        fsync(part)
        os.replace(part, target)  # a file with the final name is whole and verified
        return Downloaded(target, digest, got, url)
    raise AssertionError("unreachable")



def _fetch_from_mirrors(urls, part, label, size, policy, session, progress) -> str:
    failures = []
    for url in urls:
        for attempt in range(policy.retries + 1):
            try:
                _get(url, part, label, size, policy, session, progress)
                return url
            except _GiveUp as exc:
                failures.append(f"{url}: {exc}")
                break
            except _Retry as exc:
                if attempt == policy.retries:
                    failures.append(f"{url}: {exc} (after {attempt + 1} tries)")
                else:
                    time.sleep(policy.wait(attempt))
    raise PeacError(f"could not download {label}: " + "; ".join(failures))


_HEAD = 64


def _refuse_html(head: bytes) -> None:
    if head.lstrip()[:16].lower().startswith(_HTML_STARTS):
        raise _GiveUp("the server answered with an HTML page, not an archive")


def _chunks(raw, policy: RetryPolicy):
    """The body's bytes as they arrive, raw as stored (a server that labels a .tar.gz
    "Content-Encoding: gzip" must not have it unpacked on the way, or the hash cannot match).

    A transfer slower than ``policy.low_speed_bytes_per_s`` over ``policy.low_speed_s``
    seconds is a stall (``_Retry``, which resumes): a server dripping a byte a second never
    trips the per-read timeout, which only a silent connection does."""
    read1 = getattr(raw, "read1", None)  # urllib3 2: whatever has arrived, without waiting for a full chunk
    since, got = time.monotonic(), 0
    while True:
        chunk = read1(CHUNK, decode_content=False) if read1 else raw.read(CHUNK, decode_content=False)
        if not chunk:
            return
        yield chunk
        got += len(chunk)
        elapsed = time.monotonic() - since
        if elapsed >= policy.low_speed_s:
            if got < policy.low_speed_bytes_per_s * elapsed:
                raise _Retry(f"too slow: {got} bytes in {elapsed:.0f} s, under {policy.low_speed_bytes_per_s} bytes/s")
            since, got = time.monotonic(), 0


def _get(url, part: Path, label, size, policy, session, progress) -> None:
    have = part.stat().st_size if part.exists() else 0
    if size and have == size:
        return  # complete already; the caller verifies
    headers = {"Accept-Encoding": "identity"}  # the bytes as stored, so sizes and hashes match
    if have:
        headers["Range"] = f"bytes={have}-"
    try:
        with session.get(url, stream=True, headers=headers, timeout=policy.timeout_s) as resp:
            code = resp.status_code
            if code == 416 and have:
                m = re.fullmatch(r"bytes \*/(\d+)", resp.headers.get("Content-Range", ""))
                if m and int(m.group(1)) == have:
                    return
                part.unlink()
                raise _Retry("server refused to resume; starting over")
            if code >= 500 or code in (408, 429):
                raise _Retry(f"HTTP {code} {resp.reason}")
            if code >= 400:
                raise _GiveUp(f"HTTP {code} {resp.reason}")
            if code not in (200, 206):
                raise _GiveUp(f"unexpected HTTP {code} {resp.reason}")
            if "html" in resp.headers.get("Content-Type", "").lower():
                raise _GiveUp("the server answered with an HTML page, not an archive")
            start = 0
            if code == 206:
                m = _CONTENT_RANGE.fullmatch(resp.headers.get("Content-Range", ""))
                if not m or int(m.group(1)) != have:
                    part.unlink()
                    raise _Retry("server resumed at the wrong offset; starting over")
                start = have
            length = resp.headers.get("Content-Length")
            total = start + int(length) if length and length.isdigit() else (size or None)
            bar = progress_bar(progress, label, total, unit=BYTES, transient=True, completed=start)
            written = start
            try:
                head = b"" if start == 0 else None  # the body's first bytes, to tell an HTML page
                with open(part, "ab" if start else "wb") as fh:
                    for chunk in _chunks(resp.raw, policy):
                        if head is not None:
                            head += chunk
                            if len(head) >= _HEAD:
                                _refuse_html(head)
                                head = None
                        fh.write(chunk)
                        written += len(chunk)
                        bar.update(written)
                if head is not None:
                    _refuse_html(head)
            finally:
                bar.close()
            if total is not None and written < total:
                raise _Retry(f"connection closed after {written} of {total} bytes")
    except _GiveUp:
        part.unlink(missing_ok=True)
        raise
    except (requests.ConnectionError, requests.Timeout, requests.exceptions.ChunkedEncodingError, urllib3.exceptions.HTTPError) as exc:
        raise _Retry(f"connection error ({type(exc).__name__})") from None
    except requests.RequestException as exc:
        raise _GiveUp(f"{type(exc).__name__}: {exc}") from None
    except OSError as exc:
        if is_full(exc):
            raise PeacError(f"{reason(exc)} while downloading; free some and rerun to resume", path=part) from None
        raise
