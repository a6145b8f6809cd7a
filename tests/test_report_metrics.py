"""Registered metrics reach every table of the report, and eval's three steps can be called alone."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from peac.experiment.evaluation import Scores, score, summarize, write_report
from peac.report import metrics
from tests.test_experiment import FRAMES, HASH, run_and_eval, toys  # noqa: F401  (toys: the fixture)

REPORT_FILES = ["table1.csv", "table1.md", "per_instance.csv", "results.json", "report.md", "accuracy_vs_light.csv",
                "adaptation.csv", "transitions.csv", "fig6_modalities.csv", "weights/Toy/scenario1_instance03.csv"]


def _median_chosen_iou(rows: pd.DataFrame, frames: pd.DataFrame, settings: metrics.Settings) -> float:
    """Median IoU of the chosen proposal over the frames with a labelled person."""
    labelled = frames[frames["has_person"]]
    return float(np.median(labelled["best_iou"])) if len(labelled) else float("nan")


def _snapshot(folder):
    return {name: (folder / name).read_bytes() for name in REPORT_FILES}


def test_a_registered_metric_appears_in_every_table_and_leaves_when_unregistered(tmp_path, toys):  # noqa: F811
    run_and_eval(tmp_path, "before")
    metrics.register_metric("median_chosen_iou", "Median chosen IoU", fmt=".3f", table1=True)(_median_chosen_iou)
    try:
        run_and_eval(tmp_path, "with")
    finally:
        metrics.unregister_metric("median_chosen_iou")
    run_and_eval(tmp_path, "after")
    assert _snapshot(tmp_path / "after") == _snapshot(tmp_path / "before")  # the built-ins are untouched
    rep = tmp_path / "with"

    # expected from the fake cache alone: on a labelled frame proposal 0 has IoU 0.8, the others 0.1
    per = pd.read_csv(rep / "per_instance.csv")
    assert list(per.columns)[-1] == "median_chosen_iou"
    for r in per.itertuples():
        chosen = pd.read_csv(rep / "weights" / "Toy" / f"scenario{r.scenario}_instance{r.instance:02d}.csv")
        labelled = chosen[chosen["frame"] % 6 != 5]
        assert len(chosen) == FRAMES
        assert r.median_chosen_iou == pytest.approx(np.median(np.where(labelled["best_proposal"] == 0, 0.8, 0.1)), abs=1e-6)
    before = pd.read_csv(tmp_path / "before" / "per_instance.csv")
    pd.testing.assert_frame_equal(per.drop(columns="median_chosen_iou"), before)

    res = json.loads((rep / "results.json").read_text())
    s1 = res["methods"]["Toy"]["scenarios"]["1"]["median_chosen_iou"]
    assert s1["mean"] == pytest.approx(per[per["scenario"] == 1]["median_chosen_iou"].mean(), abs=1e-6)
    assert s1["ci_low"] <= s1["mean"] <= s1["ci_high"]
    assert [r["median_chosen_iou"] for r in res["per_instance"]] == pytest.approx(per["median_chosen_iou"].tolist(), abs=1e-6)

    table = pd.read_csv(rep / "table1.csv")
    old = pd.read_csv(tmp_path / "before" / "table1.csv")
    assert list(table.columns)[: len(old.columns)] == list(old.columns)
    assert list(table.columns)[len(old.columns):] == [f"scenario{s}_median_chosen_iou_{k}" for s in (1, 2, 3)
                                                      for k in ("mean", "ci_low", "ci_high")]
    assert table.loc[0, "scenario1_median_chosen_iou_mean"] == pytest.approx(s1["mean"], abs=1e-6)
    assert np.isnan(table.loc[1, "scenario1_median_chosen_iou_mean"])  # the method that did not run
    md = (rep / "table1.md").read_text()
    assert "| I: Median chosen IoU | II: Median chosen IoU | III: Median chosen IoU |" in md.splitlines()[0]
    assert f"{s1['mean']:.3f} [" in md
    report = (rep / "report.md").read_text()
    assert "| Longest gap (s) | Median chosen IoU |" in report


def test_registering_a_taken_name_or_unregistering_an_unknown_one_is_refused():
    before = [m.name for m in metrics.registered_metrics()]
    with pytest.raises(ValueError, match="is taken"):
        metrics.register_metric("frame_accuracy", "again")(_median_chosen_iou)
    with pytest.raises(ValueError, match="is taken"):
        metrics.register_metric("n_frames", "a count")(_median_chosen_iou)
    with pytest.raises(ValueError, match="no metric named"):
        metrics.unregister_metric("not_a_metric")
    assert [m.name for m in metrics.registered_metrics()] == before  # nothing refused was half-registered
    # the built-ins first, in this order (a metric added later comes after them: docs/adding-a-metric.md)
    assert before[:5] == ["frame_accuracy", "proposal_accuracy", "balanced_accuracy", "losses", "longest_gap_s"]


def test_score_summarize_write_are_evaluate(tmp_path, toys):  # noqa: F811
    run_and_eval(tmp_path, "whole")
    scores = score(tmp_path / "run", tmp_path / "cache" / HASH, progress=False)
    assert list(scores.scores.columns) == ["Toy"] and len(scores.scores) == len(scores.rows) == 4 * FRAMES * 3
    write_report(summarize(scores), tmp_path / "steps")
    assert _snapshot(tmp_path / "steps") == _snapshot(tmp_path / "whole")
    # saved, loaded and summarized again, without the models or the cache
    saved = scores.save(tmp_path / "scores")
    (tmp_path / "cache").rename(tmp_path / "cache-gone")
    write_report(summarize(Scores.load(saved)), tmp_path / "again")
    assert _snapshot(tmp_path / "again") == _snapshot(tmp_path / "whole")

    # the same scores summarized again under a stricter IoU: the person's proposal has IoU 0.8 in the
    # fake data, so no labelled frame is a hit any more; the unlabelled ones are decided as before
    strict = summarize(scores, dataclasses.replace(scores.protocol, iou_threshold=0.9)).per_instance
    for r in strict.itertuples():
        chosen = pd.read_csv(tmp_path / "whole" / "weights" / "Toy" / f"scenario{r.scenario}_instance{r.instance:02d}.csv")
        unlabelled = chosen[chosen["frame"] % 6 == 5]
        assert r.frame_accuracy == pytest.approx(unlabelled["correct"].sum() / FRAMES)
    loose = pd.read_csv(tmp_path / "whole" / "per_instance.csv")
    np.testing.assert_allclose(strict["proposal_accuracy"], loose["proposal_accuracy"], atol=1e-6)  # labels: the cache's
