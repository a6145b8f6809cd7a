"""A full disk: the error names the file being written, in one line, and nothing old is lost."""

from __future__ import annotations

import errno
import io

import pytest
from typer.testing import CliRunner

from peac.cli.main import app
from peac import atomic
from peac.errors import PeacError
from tests.test_experiment import small_config, toys, write_cache  # noqa: F401  (toys: a fixture)
from peac.experiment.train import train


class _FullDisk(io.BytesIO):
    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")


def _open_on_a_full_disk(real_open):
    def fake(path, mode="r", *a, **k):
        if "w" in mode:
            real_open(path, mode, *a, **k).close()
            return io.TextIOWrapper(_FullDisk()) if "b" not in mode else _FullDisk()
        return real_open(path, mode, *a, **k)
    return fake


def test_write_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    target = tmp_path / "table1.csv"
    target.write_text("old\n")
    monkeypatch.setattr(atomic, "open", _open_on_a_full_disk(open), raising=False)
    with pytest.raises(PeacError) as err:
        atomic.write_text(target, "new\n" * 10_000)
    assert str(err.value) == f"{target}: cannot write it: no space left on the device"
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["table1.csv"]


def test_fsync_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    def full(path):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic, "fsync", full)
    with pytest.raises(PeacError, match=r"x.json: cannot write it: no space left on the device"):
        atomic.write_json(tmp_path / "x.json", {"a": 1})


def test_eval_on_a_full_disk_is_one_line_naming_the_file(tmp_path, toys, monkeypatch):  # noqa: F811

    cache_dir = write_cache(tmp_path / "cache")
    train(cache_dir, tmp_path / "run", small_config(), methods=["Toy"], progress=False)

    def full(path):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic, "fsync", full)
    result = CliRunner().invoke(app, ["eval", "--run", str(tmp_path / "run"), "--cache", str(cache_dir),
                                      "--out", str(tmp_path / "report")])
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error")]
    assert errors == [f"error: {tmp_path / 'report' / 'weights' / 'Toy' / 'scenario1_instance03.csv'}: "
                      "cannot write it: no space left on the device"]
    assert not (tmp_path / "report").exists()
