"""A bad ``--scheduler`` is refused at once, in one line, before any work."""

from __future__ import annotations

import sys
import time

import pytest
from typer.testing import CliRunner

from peac.cli.main import app
from peac.errors import PeacError
from peac.scheduler import check_scheduler_address
from tests.fakedata import write_fake_dataset


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://scheduler.lab:9000",
                                     "tcp://[::1]:8786", "inproc://10.0.0.1/1234/1"])
def test_good_addresses_pass(address):
    assert check_scheduler_address(address) == address


@pytest.mark.parametrize("address,message", [
    ("notascheme", "'notascheme' names no port"),
    ("tcp://127.0.0.1:notaport", "port 'notaport' is not a number from 1 to 65535"),
    ("tcp://127.0.0.1:0", "port '0' is not a number from 1 to 65535"),
    ("tcp://127.0.0.1:99999", "port '99999' is not a number"),
    ("htp://host:8786", "unknown scheme 'htp'"),
    ("tcp://", "'tcp://' is not a Dask scheduler address"),
    ("a b:1", "'a b:1' is not a Dask scheduler address"),
])
def test_bad_addresses_are_one_line(address, message):
    with pytest.raises(PeacError) as err:
        check_scheduler_address(address)
    text = str(err.value)
    assert text.startswith("--scheduler: ") and message in text and "\n" not in text


@pytest.mark.parametrize("address", ["notascheme", "tcp://127.0.0.1:notaport"])
def test_extract_refuses_at_once(tmp_path, address):
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=2, size=(32, 24))
    started = time.monotonic()
    result = CliRunner().invoke(app, ["extract", str(root), "--cache", str(tmp_path / "cache"), "--scheduler", address])
    assert time.monotonic() - started < 5
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --scheduler: ") and "Traceback" not in result.output
    assert not (tmp_path / "cache").exists()


def test_scheduler_without_dask_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if the [dask] extra were not installed
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=2, size=(32, 24))
    result = CliRunner().invoke(app, ["extract", str(root), "--cache", str(tmp_path / "cache"), "--scheduler", "tcp://127.0.0.1:8786"])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines == ["error: --scheduler: needs Dask's distributed, which is not installed: pip install 'peac[dask]'"]
    assert not (tmp_path / "cache").exists()
