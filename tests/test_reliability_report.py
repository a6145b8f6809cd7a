"""``peac eval`` builds its report beside --out and swaps it in whole: an interrupted eval
leaves the previous report as it was, and files the report does not own survive."""

from __future__ import annotations

from pathlib import Path

import pytest

from peac.report import tables
from peac.experiment import evaluation
from peac.experiment.evaluation import evaluate
from tests.test_experiment import HASH, small_config, toys, write_cache  # noqa: F401  (toys: a fixture)
from peac.experiment.train import train

# every test here trains and evaluates a run
pytestmark = pytest.mark.slow


def _snapshot(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def run(tmp_path, toys):  # noqa: F811
    cache_dir = write_cache(tmp_path / "cache")
    train(cache_dir, tmp_path / "run", small_config(), methods=["Toy"], progress=False)
    return tmp_path / "run", cache_dir


@pytest.fixture
def other_run(tmp_path, run):
    """A second run whose report differs from the first one's in every file."""
    train(run[1], tmp_path / "run2", small_config("protocol.train_frames=12", "methods.Toy.alpha=0.3"),
          methods=["Toy"], progress=False)
    return tmp_path / "run2", run[1]


def _mine(out):
    """A user's own files in the report folder, some beside the report's own."""
    (out / "notes.txt").write_text("my notes")
    (out / "weights" / "my_weights.csv").write_text("a,b\n1,2\n")
    (out / "mine" / "deep").mkdir(parents=True)
    (out / "mine" / "deep" / "x.bin").write_bytes(b"\x00\x01")


@pytest.mark.parametrize("when", ["first weights file", "third weights file", "figures", "report.md"])
def test_interrupted_eval_leaves_the_old_report_whole(tmp_path, run, other_run, monkeypatch, when):
    out = tmp_path / "report"
    evaluate(*run, out, progress=False)
    _mine(out)
    before = _snapshot(out)
    assert len([k for k in before if k.startswith("weights/Toy/scenario")]) == 4

    calls = {"n": 0}
    real_csv, real_redraw, real_render = tables.write_csv, evaluation.redraw, evaluation.render_report

    def write_csv(path, *a, **k):
        if "weights" in Path(path).parts:
            calls["n"] += 1
            if when == "third weights file" and calls["n"] == 3 or when == "first weights file":
                raise KeyboardInterrupt
        return real_csv(path, *a, **k)

    def redraw(folder):
        real_redraw(folder)
        if when == "figures":
            raise KeyboardInterrupt

    def render(folder):
        real_render(folder)
        if when == "report.md":
            raise KeyboardInterrupt

    monkeypatch.setattr(tables, "write_csv", write_csv)
    monkeypatch.setattr(evaluation, "redraw", redraw)
    monkeypatch.setattr(evaluation, "render_report", render)
    with pytest.raises(KeyboardInterrupt):
        evaluate(*other_run, out, progress=False)
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "report", "run", "run2"]  # no half-built report left


def test_eval_replaces_only_what_the_report_owns(tmp_path, run, other_run):
    out = tmp_path / "report"
    evaluate(*other_run, out, progress=False)
    assert _snapshot(out)["table1.csv"] != _snapshot(_fresh(tmp_path, run))["table1.csv"]
    evaluate(*run, out, progress=False)
    first = _snapshot(out)
    _mine(out)
    # what an earlier eval of another split would have left: the report's own, and stale
    (out / "weights" / "scenario9_instance01.csv").write_text("frame\n0\n")
    (out / "figures" / "weights_scenario9.png").write_bytes(b"old")
    evaluate(*run, out, progress=False)
    after = _snapshot(out)
    assert "weights/scenario9_instance01.csv" not in after and "figures/weights_scenario9.png" not in after
    assert after["notes.txt"] == b"my notes" and after["weights/my_weights.csv"] == b"a,b\n1,2\n"
    assert after["mine/deep/x.bin"] == b"\x00\x01"
    assert {k: v for k, v in after.items() if k in first} == first  # same run, same bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "fresh", "report", "run", "run2"]


def _fresh(tmp_path, run):
    evaluate(*run, tmp_path / "fresh", progress=False)
    return tmp_path / "fresh"


def test_a_failing_eval_touches_nothing(tmp_path, run):
    out = tmp_path / "report"
    evaluate(*run, out, progress=False)
    _mine(out)
    before = _snapshot(out)
    with pytest.raises(Exception):
        evaluate(tmp_path / "no-run", run[1], out, progress=False)
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "report", "run"]


def test_a_report_folder_reached_through_a_link_keeps_its_link(tmp_path, run):
    real = tmp_path / "elsewhere" / "report"
    real.mkdir(parents=True)
    (real / "notes.txt").write_text("mine")
    (tmp_path / "report").symlink_to(real)
    evaluate(*run, tmp_path / "report", progress=False)
    evaluate(*run, tmp_path / "report", progress=False)
    assert (tmp_path / "report").is_symlink() and (real / "table1.csv").is_file()
    assert (real / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in (tmp_path / "elsewhere").iterdir()) == ["report"]
