"""One writer per feature cache: a second `peac extract` is refused in one line; a dead owner's lock is taken over."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import peac.extract
from peac.cli.main import app
from peac.errors import PeacError
from peac.lock import exclusive
from tests.fakedata import write_fake_dataset
from tests.test_extract import KILL_SCRIPT, TinyExtractor, file_bytes, run, write_config


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.mark.slow
def test_second_extract_on_the_same_cache_is_refused_and_the_first_finishes(tmp_path, monkeypatch):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2}, n_frames=6, size=(64, 48))
    cfg = write_config(tmp_path / "features.toml", variant=0)
    reference = file_bytes(run(root, tmp_path / "ref", cfg).cache_dir)
    cache = tmp_path / "cache"
    env = dict(os.environ, PEAC_TEST_FRAME_DELAY_S="0.1")
    first = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(root), str(cache), str(cfg)], cwd=Path(__file__).parents[1], env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list(cache.rglob(".*.tmp")):
        time.sleep(0.02)
    assert list(cache.rglob(".*.tmp")), "the first run should be writing"
    monkeypatch.setattr(peac.extract, "_default_factory", TinyExtractor)
    second = CliRunner().invoke(app, ["extract", str(root), "--cache", str(cache), "--features", str(cfg)])
    assert first.wait(timeout=120) == 0
    assert second.exit_code == 2
    lines = [line for line in second.output.splitlines() if line.strip()]
    assert lines == [
        f"error: {cache}: another `peac extract` is writing here (pid {first.pid} on {socket.gethostname()}, since "
        + lines[0].split(", since ")[1]
    ]
    assert lines[0].endswith("); wait for it to finish, or give it another --cache")
    assert file_bytes(next(p for p in cache.iterdir() if p.is_dir())) == reference


def test_lock_of_a_dead_run_is_taken_over(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=2, size=(64, 48))
    cfg = write_config(tmp_path / "features.toml", variant=0)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / ".lock").write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname(), "since": "2026-01-01 00:00:00"}))
    assert [r.status for r in run(root, cache, cfg).instances] == ["written"]
    assert (cache / ".lock").read_text() == ""  # released: no owner named


def test_without_flock_the_recorded_owner_decides(tmp_path, monkeypatch):
    def unsupported(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", unsupported)
    folder = tmp_path / "cache"
    folder.mkdir()
    lock = folder / ".lock"
    lock.write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname(), "since": "2026-01-01 00:00:00"}))
    with exclusive(folder):  # a dead owner on this host: stale
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    lock.write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname(), "since": "2026-01-01 00:00:00"}))
    with pytest.raises(PeacError, match=rf"pid {os.getppid()} on {socket.gethostname()}, since 2026-01-01 00:00:00"):
        with exclusive(folder):
            pass
    lock.write_text(json.dumps({"pid": _dead_pid(), "host": "another-host", "since": "2026-01-01 00:00:00"}))
    with pytest.raises(PeacError, match="another-host"):  # cannot tell whether it runs: respected
        with exclusive(folder):
            pass


def test_one_process_cannot_take_its_own_lock_twice(tmp_path):
    with exclusive(tmp_path):
        with pytest.raises(PeacError, match="another `peac extract` is writing here"):
            with exclusive(tmp_path):
                pass
    with exclusive(tmp_path):  # released
        pass
