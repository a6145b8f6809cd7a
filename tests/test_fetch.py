"""``peac fetch`` against a local HTTP server on 127.0.0.1 serving archives the tests make."""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import shutil
import stat
import tarfile
import threading
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import platformdirs
import pytest
from typer.testing import CliRunner

from peac.cli.main import app
from peac.errors import PeacError
from peac.fetch import RetryPolicy, data_dir, default_root, fetch_release, load_catalog, single_archive_catalog, unpack
from peac.fetch import download as download_module
from peac.fetch.destination import LOCK_NAME
from peac.fetch.download import download
from peac.fetch.unpack import MAX_RATIO, unpack_into_place
from tests.fakedata import write_fake_dataset

FAST = RetryPolicy(retries=3, backoff_s=0.01, max_backoff_s=0.02, timeout_s=5.0)
HTML = b"<!DOCTYPE html><html><body>Please log in</body></html>"


class Server:
    """Files by URL path, each with a behaviour: range | norange | drop | flaky | html."""

    def __init__(self):
        self.files: dict[str, bytes] = {}
        self.mode: dict[str, str] = {}
        self.log: list[tuple[str, str | None, int]] = []  # (path, Range header, status)
        self.hits: dict[str, int] = {}
        self.lock = threading.Lock()

    def add(self, path: str, data: bytes, mode: str = "range") -> str:
        self.files[path], self.mode[path] = data, mode
        return f"{self.base}{path}"

    def reset(self):
        self.files.clear(), self.mode.clear(), self.log.clear(), self.hits.clear()


def _handler(server: Server):
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args):
            pass

        def _send(self, status, body=b"", headers=()):
            # logged before answering: once the client has its answer, a test may read the log
            server.log.append((self.path, self.headers.get("Range"), status))
            self.send_response(status)
            for k, v in headers:
                self.send_header(k, v)
            if not any(k == "Content-Length" for k, _ in headers):
                self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):
            with server.lock:
                hit = server.hits.get(self.path, 0)
                server.hits[self.path] = hit + 1
            data, mode = server.files.get(self.path), server.mode.get(self.path)
            if data is None:
                return self._send(404, b"not found", [("Content-Type", "text/plain")])
            if mode == "flaky" and hit < 2:
                return self._send(500, b"busy", [("Content-Type", "text/plain")])
            if mode == "html":
                return self._send(200, HTML, [("Content-Type", "text/html; charset=utf-8")])
            rng = self.headers.get("Range")
            if rng and mode != "norange":
                start = int(rng.removeprefix("bytes=").rstrip("-"))
                if start >= len(data):
                    return self._send(416, b"", [("Content-Range", f"bytes */{len(data)}")])
                return self._send(206, data[start:], [
                    ("Content-Type", "application/octet-stream"),
                    ("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}"),
                ])
            if mode == "drop" and hit == 0:
                # promise the whole file, send half, hang up
                server.log.append((self.path, rng, 200))
                self.send_response(200)
                self.send_header("Content-Type", "application/octet-stream")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data[: len(data) // 2])
                self.wfile.flush()
                self.close_connection = True
                return
            return self._send(200, data, [("Content-Type", "application/octet-stream")])

    return Handler


class _QuietServer(ThreadingHTTPServer):
    def handle_error(self, request, client_address):
        """Clients that hang up mid-answer are what these tests provoke: no traceback in the log."""


@pytest.fixture(scope="module")
def http_server():
    state = Server()
    httpd = _QuietServer(("127.0.0.1", 0), _handler(state))
    httpd.daemon_threads = True
    state.base = f"http://127.0.0.1:{httpd.server_address[1]}"
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield state
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture
def server(http_server, monkeypatch):
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    http_server.reset()
    return http_server


@pytest.fixture(scope="module")
def dataset_archives(tmp_path_factory):
    """A fake dataset packed as tar.gz, tar.bz2, tar.xz and zip, wrapped in one top folder."""
    base = tmp_path_factory.mktemp("archives")
    root = write_fake_dataset(base / "peac-fake", instances={1: 1, 2: 1, 3: 1}, n_frames=3, size=(32, 24))
    out = {}
    for kind, mode in (("tar.gz", "w:gz"), ("tar.bz2", "w:bz2"), ("tar.xz", "w:xz")):
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode=mode) as tf:
            tf.add(root, arcname="peac-fake")
        out[kind] = buf.getvalue()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(root.rglob("*")):
            zf.write(path, f"peac-fake/{path.relative_to(root)}")
    out["zip"] = buf.getvalue()
    return out


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def tar_with(members: list[tuple[tarfile.TarInfo, bytes]], good: bytes | None = None) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        if good is not None:
            with tarfile.open(fileobj=io.BytesIO(good), mode="r:gz") as src:
                for m in src.getmembers():
                    tf.addfile(m, src.extractfile(m) if m.isfile() else None)
        for info, data in members:
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data) if data else None)
    return buf.getvalue()


def run_cli(*args):
    return CliRunner().invoke(app, ["fetch", *map(str, args)], env={"COLUMNS": "160"})


def one(server, url_path, data, mode="range", **kw):
    url = server.add(url_path, data, mode)
    return single_archive_catalog(url, kw.pop("sha256", sha(data)), kw.pop("root", None))


# --- download ---------------------------------------------------------------------------
def test_resume_with_range(server, tmp_path):
    data = os.urandom(300_000)
    url = server.add("/a.bin", data)
    target = tmp_path / "a.bin"
    download_module.part_path(target).write_bytes(data[:120_000])
    got = download([url], target, sha256=sha(data), policy=FAST)
    assert target.read_bytes() == data and got.sha256 == sha(data)
    assert server.log == [("/a.bin", "bytes=120000-", 206)]
    assert not download_module.part_path(target).exists()


def test_server_without_range_restarts_from_zero(server, tmp_path):
    data = os.urandom(200_000)
    url = server.add("/b.bin", data, "norange")
    target = tmp_path / "b.bin"
    download_module.part_path(target).write_bytes(data[:50_000])
    download([url], target, sha256=sha(data), policy=FAST)
    assert target.read_bytes() == data
    assert server.log == [("/b.bin", "bytes=50000-", 200)]


def test_complete_part_file_gets_416_and_is_kept(server, tmp_path):
    data = os.urandom(70_000)
    url = server.add("/done.bin", data)
    download_module.part_path(tmp_path / "done.bin").write_bytes(data)
    download([url], tmp_path / "done.bin", sha256=sha(data), policy=FAST)
    assert (tmp_path / "done.bin").read_bytes() == data
    assert server.log == [("/done.bin", "bytes=70000-", 416)]


def test_stale_part_of_another_version_is_discarded_once(server, tmp_path):
    data = os.urandom(90_000)
    url = server.add("/v.bin", data)
    download_module.part_path(tmp_path / "v.bin").write_bytes(os.urandom(30_000))
    download([url], tmp_path / "v.bin", sha256=sha(data), policy=FAST)
    assert (tmp_path / "v.bin").read_bytes() == data
    assert server.log == [("/v.bin", "bytes=30000-", 206), ("/v.bin", None, 200)]


def test_connection_dropped_half_way_is_resumed(server, tmp_path):
    data = os.urandom(400_000)
    url = server.add("/drop.bin", data, "drop")
    download([url], tmp_path / "drop.bin", sha256=sha(data), policy=FAST)
    assert (tmp_path / "drop.bin").read_bytes() == data
    (first, _, s1), (second, resume, s2) = server.log
    assert (first, s1, second, s2) == ("/drop.bin", 200, "/drop.bin", 206)
    # resumed from what had arrived before the connection dropped (half the file, less one read)
    assert 200_000 - download_module.CHUNK < int(resume.removeprefix("bytes=").rstrip("-")) <= 200_000


def test_500_twice_then_success(server, tmp_path):
    data = os.urandom(10_000)
    url = server.add("/flaky.bin", data, "flaky")
    download([url], tmp_path / "f.bin", sha256=sha(data), policy=FAST)
    assert [s for _, _, s in server.log] == [500, 500, 200]


def test_500_beyond_the_retries_fails_with_one_line(server, tmp_path):
    url = server.add("/flaky.bin", b"x" * 100, "flaky")
    with pytest.raises(PeacError) as err:
        download([url], tmp_path / "f.bin", policy=RetryPolicy(retries=1, backoff_s=0.01))
    assert str(err.value) == f"could not download f.bin: {url}: HTTP 500 Internal Server Error (after 2 tries)"
    assert not (tmp_path / "f.bin").exists()


def test_next_mirror_after_404(server, tmp_path):
    data = os.urandom(5_000)
    good = server.add("/mirror2/c.bin", data)
    missing = f"{server.base}/mirror1/c.bin"
    got = download([missing, good], tmp_path / "c.bin", sha256=sha(data), policy=FAST)
    assert got.url == good
    assert [(p, s) for p, _, s in server.log] == [("/mirror1/c.bin", 404), ("/mirror2/c.bin", 200)]


def test_backoff_doubles_and_is_capped():
    p = RetryPolicy(backoff_s=0.5, max_backoff_s=3.0)
    assert [p.wait(k) for k in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_disk_full_while_downloading(server, tmp_path, monkeypatch):
    url = server.add("/d.bin", os.urandom(10_000))
    real_open = open

    class Full:
        def __init__(self, *a, **k):
            self.fh = real_open(*a, **k)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(download_module, "open", Full, raising=False)
    with pytest.raises(PeacError, match="no space left on the device while downloading; free some and rerun to resume"):
        download([url], tmp_path / "d.bin", policy=FAST)
    assert not (tmp_path / "d.bin").exists()


# --- fetch: catalog, lock, verification ------------------------------------------------
@pytest.mark.parametrize("kind", ["tar.gz", "tar.bz2", "tar.xz", "zip"])
def test_fetch_unpacks_each_format_and_checks(server, tmp_path, dataset_archives, kind):
    data = dataset_archives[kind]
    result = fetch_release(one(server, f"/peac-fake.{kind}", data), tmp_path / "d", check=True)
    assert result.root == tmp_path / "d" / "peac-fake"
    assert (result.root / "dataset.toml").is_file()  # the wrapping folder was stepped into
    assert result.report.ok, result.report.problems
    assert result.report.summary["frames"].tolist() == [3, 3, 3]
    assert result.archives[0].verified_by == "given" and result.archives[0].downloaded
    assert not [p for p in (tmp_path / "d").iterdir() if ".unpack-" in p.name or ".old-" in p.name]


def test_already_there_and_verified_downloads_nothing(server, tmp_path, dataset_archives):
    reg = one(server, "/p.tar.gz", dataset_archives["tar.gz"])
    fetch_release(reg, tmp_path, check=False)
    server.log.clear()
    again = fetch_release(reg, tmp_path, check=True)
    assert server.log == []
    assert not again.archives[0].downloaded and not again.unpacked and again.report.ok


def test_empty_hash_is_computed_locked_then_enforced(server, tmp_path, dataset_archives):
    data = dataset_archives["tar.gz"]
    reg = one(server, "/nohash.tar.gz", data, sha256="")
    warnings = []
    first = fetch_release(reg, tmp_path, warn=warnings.append, check=False)
    assert first.archives[0].verified_by == "computed"
    assert len(warnings) == 1 and f"NOT verified, no published sha256; computed {sha(data)}" in warnings[0]
    lock = json.loads((tmp_path / LOCK_NAME).read_text())
    assert lock["archives"]["nohash.tar.gz"] == {"sha256": sha(data), "size": len(data), "urls": [reg.archives[0].urls[0]], "hash_source": "computed"}
    # the server now serves other bytes: the lock catches it
    (tmp_path / "downloads" / "nohash.tar.gz").unlink()
    server.add("/nohash.tar.gz", dataset_archives["tar.bz2"])
    with pytest.raises(PeacError, match=f"sha256 mismatch: expected {sha(data)}, got {sha(dataset_archives['tar.bz2'])}"):
        fetch_release(reg, tmp_path, check=False)


def test_hash_mismatch_kept_aside_never_unpacked_good_root_intact(server, tmp_path, dataset_archives):
    good = dataset_archives["tar.gz"]
    fetch_release(one(server, "/v1/data.tar.gz", good, root="data"), tmp_path, check=False)
    before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "data").rglob("*"))
    bad = dataset_archives["tar.xz"]
    reg = one(server, "/v2/data.tar.gz", bad, sha256=sha(good), root="data")
    (tmp_path / "downloads" / "data.tar.gz").unlink()  # force a new download of the same name
    with pytest.raises(PeacError) as err:
        fetch_release(reg, tmp_path, check=False)
    rejected = tmp_path / "downloads" / "data.tar.gz.rejected"
    assert str(err.value) == f"{rejected}: sha256 mismatch: expected {sha(good)}, got {sha(bad)} (file kept aside, not unpacked)"
    assert rejected.read_bytes() == bad
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "data").rglob("*")) == before


def test_catalog_with_mirrors_writes_dataset_toml(server, tmp_path, dataset_archives):
    # an archive without dataset.toml, like a lab release; the catalog supplies it
    src = tmp_path / "src"
    # frames of the size of the camera dataset.toml gets by default (the real PEAC's)
    write_fake_dataset(src, instances={1: 1, 2: 1, 3: 1}, n_frames=1, size=(640, 480))
    (src / "dataset.toml").unlink()
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        for child in sorted(src.iterdir()):
            tf.add(child, arcname=child.name)
    data = buf.getvalue()
    shutil.rmtree(src)
    server.add("/m2/all.tar.gz", data)
    reg_file = tmp_path / "catalog.toml"
    reg_file.write_text(
        f'[release]\nroot = "PEAC"\n[dataset]\nname = "PEAC"\nversion = "1.0"\nsource = "recorded"\n'
        f'[download]\nretries = 1\nbackoff_s = 0.01\n'
        f'[[archives]]\nname = "all"\nurls = ["{server.base}/m1/all.tar.gz", "{server.base}/m2/all.tar.gz"]\n'
        f'size = {len(data)}\nsha256 = "{sha(data)}"\n'
    )
    result = run_cli("--catalog", reg_file, "--dest", tmp_path / "dest")
    assert result.exit_code == 0, result.stderr
    assert f"all.tar.gz: downloaded, sha256 {sha(data)} (verified against the catalog)" in result.stdout
    assert f"dataset ready: {tmp_path / 'dest' / 'PEAC'}" in result.stdout
    assert 'source = "recorded"' in (tmp_path / "dest" / "PEAC" / "dataset.toml").read_text()


def test_archives_fetched_one_by_one_build_one_root(server, tmp_path):
    src = write_fake_dataset(tmp_path / "src", instances={1: 1, 2: 1, 3: 1}, n_frames=2, size=(32, 24))
    blobs = {}
    for name, parts in (("s1", ["dataset.toml", "scenario1"]), ("s23", ["scenario2", "scenario3"])):
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:xz") as tf:
            for part in parts:
                tf.add(src / part, arcname=f"PEAC/{part}")
        blobs[name] = buf.getvalue()
        server.add(f"/{name}.tar.xz", blobs[name])
    reg_file = tmp_path / "catalog.toml"
    reg_file.write_text("".join(
        f'[[archives]]\nname = "{n}"\nurls = ["{server.base}/{n}.tar.xz"]\nsha256 = "{sha(b)}"\nscenarios = {sc}\n'
        for (n, b), sc in zip(blobs.items(), ([1], [2, 3]))
    ))
    reg = load_catalog(reg_file)
    first = fetch_release(reg, tmp_path / "d", ["s1"], policy=FAST)
    assert first.report.ok and first.report.summary["scenario"].tolist() == [1]
    server.log.clear()
    second = fetch_release(reg, tmp_path / "d", ["s23"], policy=FAST)
    assert [p for p, _, _ in server.log] == ["/s23.tar.xz"]  # s1 is not downloaded again
    assert second.unpacked and second.report.ok
    assert second.report.summary["scenario"].tolist() == [1, 2, 3]
    lock = json.loads((tmp_path / "d" / LOCK_NAME).read_text())
    assert lock["roots"]["PEAC"] == {"s1.tar.xz": sha(blobs["s1"]), "s23.tar.xz": sha(blobs["s23"])}


def test_shipped_catalog_lists_the_release():
    reg = load_catalog()
    assert [a.name for a in reg.archives] == ["scenario1", "scenario2", "scenario3"]
    assert all(a.sha256 == "" and a.size == 0 for a in reg.archives)
    assert all(u.startswith("http://hcr.mines.edu/") for a in reg.archives for u in a.urls)
    assert reg.page == "http://hcr.mines.edu/code/PEAC.html" and reg.root == "PEAC"
    assert [a.scenarios for a in reg.archives] == [(1,), (2,), (3,)]


def test_bad_catalog_is_one_line(tmp_path):
    bad = tmp_path / "r.toml"
    bad.write_text('[[archives]]\nname = "x"\nurls = ["ftp://h/x.zip"]\n')
    with pytest.raises(PeacError, match=r"r.toml: URL 'ftp://h/x.zip' is not http or https"):
        load_catalog(bad)
    bad.write_text('[[archives]]\nname = "x"\nurls = ["http://h/x.zip"]\nsha256 = "abc"\n')
    with pytest.raises(PeacError, match="sha256 'abc' is not 64 hexadecimal digits"):
        load_catalog(bad)
    with pytest.raises(PeacError, match="no archive named nope"):
        load_catalog().select(["nope"])


def test_destination_order(tmp_path, monkeypatch):
    monkeypatch.setenv("PEAC_DATA", str(tmp_path / "env"))
    assert data_dir(tmp_path / "flag") == tmp_path / "flag"
    assert data_dir() == tmp_path / "env"
    monkeypatch.delenv("PEAC_DATA")

    assert data_dir() == Path(platformdirs.user_data_dir("peac", appauthor=False))

    assert default_root(tmp_path) == tmp_path / "PEAC"


# --- bad input through the command line ------------------------------------------------
def test_cli_404_one_line(server, tmp_path):
    result = run_cli("--url", f"{server.base}/nothing.tar.gz", "--dest", tmp_path, "--backoff", "0.01")
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines()[-1] == f"error: could not download nothing.tar.gz: {server.base}/nothing.tar.gz: HTTP 404 Not Found"
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "downloads" / "nothing.tar.gz").exists()


def test_cli_html_instead_of_archive(server, tmp_path):
    url = server.add("/login.tar.gz", b"", "html")
    result = run_cli("--url", url, "--dest", tmp_path, "--backoff", "0.01")
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines()[-1] == f"error: could not download login.tar.gz: {url}: the server answered with an HTML page, not an archive"


def test_html_served_as_octet_stream_is_refused_at_unpack(server, tmp_path):
    url = server.add("/page.zip", HTML)
    with pytest.raises(PeacError) as err:
        fetch_release(single_archive_catalog(url, ""), tmp_path, policy=FAST, check=False)
    assert "the server answered with an HTML page, not an archive" in str(err.value)


def test_cli_truncated_archive(server, tmp_path, dataset_archives):
    data = dataset_archives["tar.gz"][:-2000]
    url = server.add("/cut.tar.gz", data)
    result = run_cli("--url", url, "--sha256", sha(data), "--dest", tmp_path)
    assert result.exit_code == 2
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {tmp_path / 'downloads' / 'cut.tar.gz'}: truncated or damaged archive (")
    assert not (tmp_path / "cut").exists()
    assert not [p for p in tmp_path.iterdir() if ".unpack-" in p.name]


def test_truncated_zip(server, tmp_path, dataset_archives):
    data = dataset_archives["zip"][: len(dataset_archives["zip"]) // 2]
    with pytest.raises(PeacError, match=r"cut.zip: truncated or damaged archive \(BadZipFile"):
        fetch_release(one(server, "/cut.zip", data), tmp_path, check=False)


def _info(name, type_=tarfile.REGTYPE, linkname=""):
    info = tarfile.TarInfo(name)
    info.type, info.linkname, info.mode = type_, linkname, 0o644
    return info


MALICIOUS = [
    ("dotdot", [(_info("peac-fake/../../evil.txt"), b"gotcha")], "member 'peac-fake/../../evil.txt' would land outside the destination"),
    ("absolute", [(_info("/tmp/peac-evil-abs.txt"), b"gotcha")], "member '/tmp/peac-evil-abs.txt' has an absolute path"),
    ("symlink out", [(_info("peac-fake/link", tarfile.SYMTYPE, "../../../etc"), b"")], "link 'peac-fake/link' points outside the tree ('../../../etc')"),
    ("symlink absolute", [(_info("peac-fake/link", tarfile.SYMTYPE, "/etc/passwd"), b"")], "link 'peac-fake/link' points to an absolute path '/etc/passwd'"),
    ("hardlink out", [(_info("peac-fake/hard", tarfile.LNKTYPE, "../outside"), b"")], "link 'peac-fake/hard' points outside the tree ('../outside')"),
    ("device", [(_info("peac-fake/dev0", tarfile.CHRTYPE), b"")], "member 'peac-fake/dev0' is a device file"),
    ("fifo", [(_info("peac-fake/pipe", tarfile.FIFOTYPE), b"")], "member 'peac-fake/pipe' is a special file"),
]


@pytest.mark.parametrize("name,members,message", MALICIOUS, ids=[m[0] for m in MALICIOUS])
def test_malicious_tar_refused_and_good_root_intact(server, tmp_path, dataset_archives, name, members, message):
    good = dataset_archives["tar.gz"]
    fetch_release(one(server, "/good.tar.gz", good, root="data"), tmp_path / "d", check=False)
    before = {p.relative_to(tmp_path): p.stat().st_size for p in (tmp_path / "d" / "data").rglob("*")}
    evil = tar_with(members, good)
    with pytest.raises(PeacError) as err:
        fetch_release(one(server, "/evil.tar.gz", evil, root="data"), tmp_path / "d", check=False)
    assert str(err.value) == f"{tmp_path / 'd' / 'downloads' / 'evil.tar.gz'}: unsafe archive: {message}"
    assert {p.relative_to(tmp_path): p.stat().st_size for p in (tmp_path / "d" / "data").rglob("*")} == before
    assert not (tmp_path / "evil.txt").exists() and not Path("/tmp/peac-evil-abs.txt").exists()
    assert not [p for p in (tmp_path / "d").iterdir() if ".unpack-" in p.name]


def test_symlink_inside_the_tree_is_allowed(server, tmp_path, dataset_archives):
    evil = tar_with([(_info("peac-fake/latest", tarfile.SYMTYPE, "scenario1"), b"")], dataset_archives["tar.gz"])
    result = fetch_release(one(server, "/ok.tar.gz", evil), tmp_path, check=True)
    assert (result.root / "latest").is_symlink() and result.report.ok


def test_malicious_zip_members(server, tmp_path):
    for i, (member, mode, content, message) in enumerate([
        ("../evil.txt", 0o644, b"x", "member '../evil.txt' would land outside the destination"),
        ("/abs.txt", 0o644, b"x", "member '/abs.txt' has an absolute path"),
        ("data/link", stat.S_IFLNK | 0o777, b"../../outside", "link 'data/link' points outside the tree ('../../outside')"),
        ("data/dev", stat.S_IFCHR | 0o644, b"", "member 'data/dev' is a device file"),
    ]):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("data/dataset.toml", 'name = "x"\n')
            info = zipfile.ZipInfo(member)
            info.external_attr = (mode if mode & 0o170000 else stat.S_IFREG | mode) << 16
            zf.writestr(info, content)
        with pytest.raises(PeacError) as err:
            fetch_release(one(server, f"/z{i}.zip", buf.getvalue()), tmp_path, check=False)
        assert str(err.value) == f"{tmp_path / 'downloads' / f'z{i}.zip'}: unsafe archive: {message}"
    assert not (tmp_path.parent / "evil.txt").exists()


def test_full_disk_at_unpack_keeps_good_root(server, tmp_path, dataset_archives, monkeypatch):
    good = dataset_archives["tar.gz"]
    fetch_release(one(server, "/good.tar.gz", good, root="data"), tmp_path, check=False)

    monkeypatch.setattr(unpack.shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10**9, 10**9 - 100, 100))
    other = dataset_archives["tar.xz"]
    with pytest.raises(PeacError, match=r"not enough free space to unpack: needs \d+ bytes, 100 free"):
        fetch_release(one(server, "/new.tar.xz", other, root="data"), tmp_path, check=False)
    assert (tmp_path / "data" / "dataset.toml").is_file()


def test_interrupted_unpack_leaves_no_trace(server, tmp_path, dataset_archives, monkeypatch):
    good = dataset_archives["tar.gz"]
    url = server.add("/good.tar.gz", good)
    assert run_cli("--url", url, "--sha256", sha(good), "--name", "data", "--dest", tmp_path).exit_code == 0
    before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "data").rglob("*"))

    real = unpack.unpack_archive

    def interrupted(archive, into):
        real(archive, into)
        raise KeyboardInterrupt

    monkeypatch.setattr(unpack, "unpack_archive", interrupted)
    other = dataset_archives["zip"]
    url2 = server.add("/other.zip", other)
    result = run_cli("--url", url2, "--sha256", sha(other), "--name", "data", "--dest", tmp_path)
    assert result.exit_code == 130
    assert result.stderr.strip().splitlines()[-1] == "error: interrupted; rerun the same command to resume"
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "data").rglob("*")) == before
    assert not [p for p in tmp_path.iterdir() if ".unpack-" in p.name]
    assert (tmp_path / "downloads" / "other.zip").is_file()  # verified, kept for the rerun


def test_cli_end_to_end_then_check(server, tmp_path, dataset_archives):
    data = dataset_archives["tar.gz"]
    url = server.add("/synthetic/peac-mini.tar.gz", data)
    result = run_cli("--url", url, "--sha256", sha(data), "--dest", tmp_path)
    assert result.exit_code == 0, result.stderr
    root = tmp_path / "peac-mini"
    assert f"peac-mini.tar.gz: downloaded, sha256 {sha(data)} (verified against --sha256)" in result.stdout
    assert "entering-exiting a mine" in result.stdout
    assert f"dataset ready: {root}" in result.stdout
    check = CliRunner().invoke(app, ["check", str(root)])
    assert check.exit_code == 0
    again = run_cli("--url", url, "--sha256", sha(data), "--dest", tmp_path)
    assert again.exit_code == 0 and "already there" in again.stdout and "already unpacked" in again.stdout


def test_cli_unusable_data_exits_2_but_keeps_download(server, tmp_path):
    src = write_fake_dataset(tmp_path / "src" / "broken", instances={1: 1, 2: 1, 3: 1}, n_frames=2, size=(32, 24))
    lux = src / "scenario2" / "instance_01" / "lux.csv"
    lux.write_text(lux.read_text().replace("\n1,", "\n1,x", 1))
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        tf.add(src, arcname="broken")
    data = buf.getvalue()
    url = server.add("/broken.tar.gz", data)
    result = run_cli("--url", url, "--sha256", sha(data), "--dest", tmp_path / "d")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert f"{tmp_path / 'd' / 'broken' / 'scenario2' / 'instance_01' / 'lux.csv'}: line 3: timestamp_s is missing or not a number" in result.stdout.splitlines()
    assert lines[-1] == f"error: {tmp_path / 'd' / 'broken'}: downloaded and verified, but peac check found 1 problem(s) in the data"
    assert (tmp_path / "d" / "downloads" / "broken.tar.gz").is_file()


def test_a_root_not_made_by_fetch_is_left_alone(server, tmp_path, dataset_archives):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "mine.txt").write_text("my own data")
    with pytest.raises(PeacError, match="exists but was not unpacked by peac fetch"):
        fetch_release(one(server, "/g.tar.gz", dataset_archives["tar.gz"], root="data"), tmp_path, check=False)
    assert (tmp_path / "data" / "mine.txt").read_text() == "my own data"


def test_cli_option_misuse(tmp_path):
    result = run_cli("--sha256", "0" * 64, "--dest", tmp_path)
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: peac fetch: --sha256 and --name go with --url"
    bad = run_cli("--url", "http://127.0.0.1:9/x.tar.gz", "--sha256", "zz", "--dest", tmp_path)
    assert bad.stderr.strip() == "error: --sha256: sha256 'zz' is not 64 hexadecimal digits"


# --- links that chain through each other: checked where they land, not by their names ----
def _zip_of(entries) -> bytes:
    """entries: (name, link target or None, data) in archive order."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, target, data in entries:
            info = zipfile.ZipInfo(name)
            info.external_attr = ((stat.S_IFLNK | 0o777) if target is not None else (stat.S_IFREG | 0o644)) << 16
            zf.writestr(info, target.encode() if target is not None else data)
    return buf.getvalue()


def _tar_of(entries) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        for name, target, data in entries:
            info = _info(name, tarfile.SYMTYPE, target) if target is not None else _info(name)
            info.size = 0 if target is not None else len(data)
            tf.addfile(info, None if target is not None else io.BytesIO(data))
    return buf.getvalue()


# Each name is lexically inside the tree; the links only climb out once they exist on disk.
LINK_CHAINS = {
    # l2 -> l1/.. is "." on paper, but l1 -> . makes it the destination's parent
    "one level": [("l1", ".", b""), ("l2", "l1/..", b""), ("l2/X", None, b"escaped")],
    "two levels": [("l1", ".", b""), ("l2", "l1/..", b""), ("l2/up", "..", b""), ("l2/up/X", None, b"escaped")],
    # the link that makes l2 climb comes after l2 itself
    "late link": [("l2", "l1/..", b""), ("l1", ".", b""), ("l2/X", None, b"escaped")],
    "late two levels": [("l2", "l1/..", b""), ("l1", ".", b""), ("l2/up", "..", b""), ("l2/up/X", None, b"escaped")],
    # nothing written through them, but l2 is left pointing out of the tree
    "late link left behind": [("l2", "l1/..", b""), ("l1", ".", b"")],
    # a plain in-tree link, then a file written through it
    "through a link": [("d", None, b"x"), ("sub", ".", b""), ("sub/X", None, b"through")],
}


@pytest.mark.parametrize("kind", ["zip", "tar.gz"])
@pytest.mark.parametrize("chain", list(LINK_CHAINS), ids=list(LINK_CHAINS))
def test_link_chains_never_write_outside(tmp_path, kind, chain):
    dest = tmp_path / "a" / "b" / "dest"
    dest.mkdir(parents=True)
    archive = tmp_path / f"evil.{kind}"
    archive.write_bytes((_zip_of if kind == "zip" else _tar_of)(LINK_CHAINS[chain]))
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(PeacError) as err:
        unpack_into_place([archive], dest / "data")
    assert str(err.value).startswith(f"{archive}: unsafe archive: ")
    assert "\n" not in str(err.value)
    assert sorted(tmp_path.rglob("*")) == before  # nothing written anywhere, no link left behind


def test_second_archive_cannot_write_through_the_first_ones_link(tmp_path):
    first = tmp_path / "first.zip"
    first.write_bytes(_zip_of([("data/dataset.toml", None, b'name = "x"\n'), ("data/l1", ".", b""), ("data/l2", "l1/..", b"")]))
    second = tmp_path / "second.tar.gz"
    second.write_bytes(_tar_of([("data/l2/X", None, b"escaped")]))
    with pytest.raises(PeacError, match="unsafe archive"):
        unpack_into_place([first, second], tmp_path / "dest" / "data")
    assert not list(tmp_path.rglob("X")) and not (tmp_path / "dest" / "data").exists()


def test_link_to_the_wrapping_folder_is_refused(tmp_path):
    """peac-fake/up -> .. is inside the unpacked tree, but points out of the dataset root it becomes."""
    archive = tmp_path / "wrap.zip"
    archive.write_bytes(_zip_of([("peac-fake/dataset.toml", None, b'name = "x"\n'), ("peac-fake/up", "..", b"")]))
    with pytest.raises(PeacError, match=r"unsafe archive: link 'up' points outside the dataset root"):
        unpack_into_place([archive], tmp_path / "dest" / "data")
    assert not (tmp_path / "dest" / "data").exists()


@pytest.mark.parametrize("kind", ["zip", "tar.gz"])
def test_links_inside_the_tree_still_unpack(tmp_path, kind):
    archive = tmp_path / f"ok.{kind}"
    archive.write_bytes((_zip_of if kind == "zip" else _tar_of)([
        ("data/dataset.toml", None, b'name = "x"\n'), ("data/s1/a.txt", None, b"a"),
        ("data/latest", "s1", b""), ("data/s1/self", "a.txt", b""),
    ]))
    root = unpack_into_place([archive], tmp_path / "dest" / "data")
    assert os.readlink(root / "latest") == "s1" and (root / "latest" / "self").read_bytes() == b"a"


# --- archive bombs: unpacked size and member count bounded by the archive's own size -----
def _zip_bomb(n_bytes: int) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("data/dataset.toml", 'name = "x"\n')
        zf.writestr("data/zeros.bin", bytes(n_bytes))
    return buf.getvalue()


def test_zip_bomb_refused_before_anything_is_written(tmp_path):
    archive = tmp_path / "bomb.zip"
    archive.write_bytes(_zip_bomb(200 * 2**20))  # 200 MiB of zeros in about 200 KB
    size = archive.stat().st_size
    with pytest.raises(PeacError) as err:
        unpack_into_place([archive], tmp_path / "dest" / "data")
    assert str(err.value) == (
        f"{archive}: refused: would unpack to {200 * 2**20 + 11} bytes, more than {MAX_RATIO} times the archive's "
        f"{size} bytes (the cap is {max(MAX_RATIO * size, 64 * 2**20)} bytes; an archive bomb?)"
    )
    assert not (tmp_path / "dest" / "data").exists() and list((tmp_path / "dest").iterdir()) == []


def test_tar_bomb_refused(tmp_path):
    archive = tmp_path / "bomb.tar.gz"
    archive.write_bytes(_tar_of([("data/zeros.bin", None, bytes(100 * 2**20))]))
    with pytest.raises(PeacError, match=r"bomb.tar.gz: refused: would unpack to 104857600 bytes, more than 100 times"):
        unpack_into_place([archive], tmp_path / "dest" / "data")


@pytest.mark.slow
def test_too_many_members_refused(tmp_path):
    archive = tmp_path / "many.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for k in range(20_000):
            zf.writestr(f"data/{k}", b"")
    with pytest.raises(PeacError) as err:
        unpack_into_place([archive], tmp_path / "dest" / "data")
    size = archive.stat().st_size
    assert str(err.value) == (f"{archive}: refused: has 20000 members, more than one per KiB of its {size} bytes "
                              "(the cap is 10000 members; an archive bomb?)")


def test_a_dataset_archive_is_well_within_the_caps(tmp_path, dataset_archives):
    for kind in ("zip", "tar.xz"):
        archive = tmp_path / f"good.{kind}"
        archive.write_bytes(dataset_archives[kind])
        assert (unpack_into_place([archive], tmp_path / kind / "data") / "dataset.toml").is_file()
