"""An imported root runs through the benchmark: four recorded instances (ROS 1, ROS 2
sqlite3 and MCAP bags) imported, labelled from MOT files, then `peac extract`, `train`
and `eval` on it. Small frames (160 x 120) and 20 frames per instance keep it short."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

pytest.importorskip("rosbags")

import peac.cli.main  # noqa: E402,F401  (registers every command)
from peac.cli.app import app  # noqa: E402
from tests import rosbagfakes as rf  # noqa: E402


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_extract_train_eval_on_an_imported_root(tmp_path):
    runner = CliRunner()
    root = tmp_path / "root"
    for s, i, kind in [(1, 1, "ros1"), (1, 2, "sqlite3"), (2, 1, "mcap"), (3, 1, "ros1")]:
        bag = tmp_path / (f"s{s}i{i}" + (".bag" if kind == "ros1" else ""))
        rec = rf.write_recording(bag, kind=kind, frames=20, drop_depth=(5,), lux_hz=4)
        out = runner.invoke(app, ["import", "bag", str(bag), "--out", str(root), "--scenario", str(s),
                                  "--instance", str(i), "--no-progress"])
        assert out.exit_code == 0, out.output
        gt = tmp_path / f"gt{s}{i}.txt"  # MOT frames count from 1
        gt.write_text("".join(f"{k + 1},1,{','.join(map(str, rec.boxes[src]))},1,1,1\n" for k, src in enumerate(rec.depth_frames)))
        out = runner.invoke(app, ["import", "labels", str(gt), "--root", str(root), "--scenario", str(s),
                                  "--instance", str(i), "--format", "mot"])
        assert out.exit_code == 0, out.output

    check = runner.invoke(app, ["check", str(root)])
    assert check.exit_code == 0, check.output
    cache, run, rep = tmp_path / "cache", tmp_path / "run", tmp_path / "rep"
    ex = runner.invoke(app, ["extract", str(root), "--cache", str(cache)])
    assert ex.exit_code == 0, ex.output
    assert "4 written, 0 up to date, 0 failed (76 frames" in ex.output
    tr = runner.invoke(app, ["train", "--cache", str(cache), "--out", str(run), "-m", "ROPA", "-m", "HOG"])
    assert tr.exit_code == 0, tr.output
    assert "trained ROPA" in tr.output and "19 training frames" in tr.output
    ev = runner.invoke(app, ["eval", "--run", str(run), "--cache", str(cache), "--out", str(rep)])
    assert ev.exit_code == 0, ev.output
    assert "recorded data" in ev.output
    results = json.loads((rep / "results.json").read_text())
    assert results["source"] == "recorded"
    per = pd.read_csv(rep / "per_instance.csv")
    assert sorted(set(zip(per["scenario"], per["instance"]))) == [(1, 2), (2, 1), (3, 1)]
    assert (per["n_person_frames"] == 19).all()
