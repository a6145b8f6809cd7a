"""Table 1 and report.md writers on hand-made results; figures redrawn from CSVs alone."""

from __future__ import annotations


import numpy as np
import pandas as pd
import pytest

from peac.atomic import write_json, write_text
from peac.baselines.registry import TABLE1_ORDER
from peac.errors import PeacError
from peac.experiment.evaluation import _context_map
from peac.report import adaptation, metrics
from peac.report.adaptation import method_slug
from peac.report.figures import redraw
from peac.report.page import render_report
from peac.report.tables import table1, table1_markdown, write_csv
from ropa import ROPAPlus


BUILT_IN_METRICS = ("frame_accuracy", "proposal_accuracy", "balanced_accuracy", "losses", "longest_gap_s")


@pytest.fixture(autouse=True)
def built_in_metrics_only(monkeypatch):
    """These tests pin the bytes the built-in metrics give on hand-made results; a metric
    registered after them is one more column (tests/test_report_metrics.py follows one through
    every table), so adding a metric changes nothing here (docs/adding-a-metric.md)."""
    monkeypatch.setattr(metrics, "_REGISTRY", {n: m for n, m in metrics._REGISTRY.items() if n in BUILT_IN_METRICS})


def summary(mean, lo, hi, n=5):
    stat = {"mean": mean, "std": 0.01, "ci_low": lo, "ci_high": hi}
    return {"n_instances": n, "frame_accuracy": stat, "proposal_accuracy": stat, "balanced_accuracy": stat,
            "losses": {**stat, "mean": 1.5, "total": 3}, "longest_gap_s": {**stat, "mean": 2.0, "max": 4.25}}


SUMMARIES = {"ROPA": {1: summary(0.9, 0.85, 0.95), 2: summary(0.8, 0.7, 0.9), 3: summary(0.5, 0.25, 0.75, 1)}}
STATUS = {
    "ROPA": {"status": "trained", "reason": "", "display_name": "ROPA"},
    "YOLO": {"status": "not run", "reason": "no weights supplied: pass --yolo-weights FILE", "display_name": "YOLO"},
}
PAPER = {"ROPA": [96.91, 89.72, 79.17], "YOLO": [88.13, 77.65, 47.08]}


def test_table1_columns_and_values():
    t = table1(SUMMARIES, STATUS, PAPER)
    assert list(t.columns) == [
        "method", "display_name", "status", "reason",
        "scenario1_mean_pct", "scenario1_ci_low_pct", "scenario1_ci_high_pct", "scenario1_instances",
        "scenario2_mean_pct", "scenario2_ci_low_pct", "scenario2_ci_high_pct", "scenario2_instances",
        "scenario3_mean_pct", "scenario3_ci_low_pct", "scenario3_ci_high_pct", "scenario3_instances",
        "paper_scenario1_pct", "paper_scenario2_pct", "paper_scenario3_pct",
    ]
    ropa, yolo = t.iloc[0], t.iloc[1]
    assert (ropa["scenario1_mean_pct"], ropa["scenario1_ci_low_pct"], ropa["scenario1_ci_high_pct"]) == pytest.approx((90, 85, 95))
    assert ropa["scenario3_instances"] == 1 and ropa["paper_scenario2_pct"] == 89.72
    assert yolo["status"] == "not run" and yolo["reason"].startswith("no weights")
    assert np.isnan(yolo["scenario1_mean_pct"]) and yolo["paper_scenario3_pct"] == 47.08


def test_table1_csv_bytes(tmp_path):
    write_csv(tmp_path / "t.csv", table1(SUMMARIES, STATUS, PAPER))
    lines = (tmp_path / "t.csv").read_bytes().decode().split("\n")
    assert lines[1] == ("ROPA,ROPA,ok,,90.000000,85.000000,95.000000,5,80.000000,70.000000,90.000000,5,"
                        "50.000000,25.000000,75.000000,1,96.910000,89.720000,79.170000")
    assert lines[2] == ("YOLO,YOLO,not run,no weights supplied: pass --yolo-weights FILE,,,,0,,,,0,,,,0,"
                        "88.130000,77.650000,47.080000")
    assert lines[3] == "" and "\r" not in "".join(lines)


def test_table1_markdown():
    md = table1_markdown(table1(SUMMARIES, STATUS, PAPER)).splitlines()
    assert md[0] == "| Method | I (this run) | II (this run) | III (this run) | I (paper) | II (paper) | III (paper) |"
    assert md[2] == "| ROPA | 90.00 [85.0, 95.0] | 80.00 [70.0, 90.0] | 50.00 [25.0, 75.0] | 96.91 | 89.72 | 79.17 |"
    assert md[3] == "| YOLO | not run: no weights supplied: pass --yolo-weights FILE |  |  | 88.13 | 77.65 | 47.08 |"


def test_a_method_missing_from_the_paper_gets_dashes():
    t = table1({"Fusion": SUMMARIES["ROPA"]}, {"Fusion": STATUS["ROPA"] | {"display_name": "Fusion"}}, PAPER)
    assert table1_markdown(t).splitlines()[2].endswith("| - | - | - |")


def hand_made_report(tmp_path, source="recorded"):
    rep = tmp_path / "report"
    results = {
        "source": source, "dataset_root": "/data/peac", "feature_config_hash": "abcdefabcdef",
        "modalities": [["HOG", "color", 3], ["HOG-D", "depth", 2]],
        "protocol": {"train_scenario": 1, "train_frames": 4000, "metrics": {"iou_threshold": 0.5, "max_gap_s": 1.0}},
        "split": {"train": [[1, 1], [1, 2]], "test": [[1, 3], [2, 1], [3, 1]], "rule": "the last half (1) held out"},
        "train_frames": 40, "train_rows": 120, "weights_method": "ROPA",
        "method_order": ["ROPA", "YOLO"],
        "methods": {
            "ROPA": {"status": "trained", "reason": "", "display_name": "ROPA",
                     "scenarios": {str(k): v for k, v in SUMMARIES["ROPA"].items()}},
            "YOLO": {"status": "not run", "reason": STATUS["YOLO"]["reason"], "display_name": "YOLO", "scenarios": {}},
        },
    }
    write_json(rep / "results.json", results)
    write_text(rep / "table1.md", table1_markdown(table1(SUMMARIES, STATUS, PAPER)))
    t = np.arange(0, 4, 0.25)
    run = pd.DataFrame({
        "scenario": 1, "instance": 3, "frame": np.arange(len(t)), "timestamp_s": t, "lux": 10 ** t, "lux_norm": t / 4,
        "color_weight": t / 4, "depth_weight": 1 - t / 4, "calibration_factor": 1 + t / 4,
        "color_representativeness": 0.5 + t / 8, "depth_representativeness": 0.5 - t / 8,
        "best_proposal": 0, "correct": (np.arange(len(t)) % 3 > 0).astype(int)})
    write_csv(rep / "weights" / "ROPA" / "scenario1_instance03.csv", run.drop(columns=["scenario", "instance"]))
    fusion = run[["scenario", "instance", "frame"]].assign(correct=(np.arange(len(t)) % 2 > 0))
    light = adaptation.by_light({"ROPA": run}, fusion, 4)
    changes = adaptation.transitions({"ROPA": run}, fusion)
    write_csv(rep / "adaptation.csv", light)
    write_csv(rep / "transitions.csv", changes)
    results["adaptation"] = {"reference": "Fusion", "change_rule": {"ratio": 10.0, "within_s": 1.0, "after_s": 2.0},
                             "methods": {"ROPA": {"slug": "ROPA", "swing": adaptation.swing(light, "ROPA")}},
                             "transitions": adaptation.transition_summary(changes)}
    write_json(rep / "results.json", results)
    write_csv(rep / "fig6_modalities.csv", pd.DataFrame({
        "modality": ["HOG", "HOG-D"], "sensor": ["color", "depth"], "importance": [0.7, 0.3], "calibration": [0.2, 0.8]}))
    write_csv(rep / "accuracy_vs_light.csv", pd.DataFrame({
        "method": ["ROPA"] * 2, "lux_low": [0.0, 0.5], "lux_high": [0.5, 1.0], "n_frames": [10, 0],
        "frame_accuracy": [0.7, np.nan]}))
    return rep


@pytest.mark.slow
def test_report_says_what_data_it_was_computed_on(tmp_path):
    rep = hand_made_report(tmp_path, "recorded")
    redraw(rep)
    text = render_report(rep).read_text()
    assert "Computed on **recorded** data" in text
    assert "| ROPA | 90.00 [85.0, 95.0] |" in text
    assert "- YOLO: no weights supplied: pass --yolo-weights FILE" in text
    assert "| ROPA | I | 90.00 | 90.00 | 90.00 | 1.50 | 4.2 |" in text
    for fig in ("figures/weights_ROPA_scenario1.png", "figures/adaptation.png", "figures/fig6_modalities.png",
                "figures/accuracy_vs_light.png"):
        assert f"]({fig})" in text and (rep / fig).is_file()
    # the adaptation section: the swing from the darkest to the brightest bin, per bin, after changes of light
    assert "darkest bin (lux 0-0.25) to brightest (lux 0.75-1): sensor shares color 0.094 -> 0.844" in text
    assert "| ROPA | 0.0-0.2 | 4 | 0.094 | 0.906 |" in text
    assert "### After large changes of light" in text and "| ROPA | brighter |" in text
    assert "Fig. 7" not in text  # no sweep yet
    synthetic = render_report(hand_made_report(tmp_path / "s", "synthetic")).read_text()
    assert "Computed on **synthetic** data" in synthetic and "not measurements of the recorded" in synthetic


@pytest.mark.slow
def test_sweep_results_join_the_report(tmp_path):
    rep = hand_made_report(tmp_path)
    write_csv(rep / "fig7_sweep.csv", pd.DataFrame({
        "method": "ROPA", "alpha": [0.1, 0.1, 1.0, 1.0], "beta": [0.1, 1.0, 0.1, 1.0],
        "frame_accuracy": [0.9, 0.8, 0.7, 0.6], "std": 0.01, "n_instances": 5, "folds": 3}))
    redraw(rep)
    text = render_report(rep).read_text()
    assert "![Fig. 7](figures/fig7_sweep.png)" in text
    assert "Best cross-validated frame accuracy 90.00% at alpha = 0.1, beta = 0.1" in text


@pytest.mark.slow
def test_redraw_needs_only_the_csvs(tmp_path):
    rep = hand_made_report(tmp_path)
    (rep / "results.json").unlink()  # figures do not need the results, only their CSVs
    written = sorted(p.name for p in redraw(rep))
    assert written == ["accuracy_vs_light.png", "adaptation.png", "fig6_modalities.png", "weights_ROPA_scenario1.png"]
    for name in written:
        assert (rep / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_without_results_is_refused(tmp_path):
    with pytest.raises(PeacError, match="no results.json"):
        render_report(tmp_path)


def test_results_json_bytes_are_fixed_by_the_content(tmp_path):
    # results.json's bytes, written out by hand: sorted keys at every depth, two-space indent,
    # ASCII escapes, shortest float repr, one final newline, whatever order the keys came in
    expected = ('{\n  "a": {\n    "y": "\\u00e9",\n    "z": null\n  },\n  "b": [\n    1,\n    0.1,\n    true\n  ]\n}\n')
    write_json(tmp_path / "one.json", {"b": [1, 0.1, True], "a": {"z": None, "y": "\u00e9"}})
    write_json(tmp_path / "two.json", {"a": {"y": "\u00e9", "z": None}, "b": [1, 0.1, True]})
    assert (tmp_path / "one.json").read_text(encoding="ascii") == expected
    assert (tmp_path / "two.json").read_bytes() == expected.encode()
    with pytest.raises(ValueError):  # NaN is not JSON: refused, never written as a bare NaN
        write_json(tmp_path / "nan.json", {"x": float("nan")})
    assert not (tmp_path / "nan.json").exists()


@pytest.mark.slow
def test_context_map_of_fig6_joins_the_report(tmp_path):
    rep = hand_made_report(tmp_path)
    rows = [{"method": "ROPA+", "modality": m, "sensor": s, "context": c, "calibration": v}
            for (m, s), vals in ((("HOG", "color"), (0.3, 0.1)), (("HOG-D", "depth"), (0.05, 0.55)))
            for c, v in zip(("lux_norm", "depth_valid"), vals)]
    write_csv(rep / "fig6_context.csv", pd.DataFrame(rows))
    written = {p.name for p in redraw(rep)}
    assert "fig6_context.png" in written
    first = (rep / "figures" / "fig6_context.png").read_bytes()
    redraw(rep)
    assert (rep / "figures" / "fig6_context.png").read_bytes() == first
    text = render_report(rep).read_text()
    assert "![Fig. 6 context](figures/fig6_context.png)" in text and "`fig6_context.csv`" in text


def test_context_map_table_of_a_trained_model():
    rng = np.random.default_rng(0)
    X, E = rng.normal(size=(400, 5)), rng.random((400, 2))
    y = (X[:, 0] * E[:, 0] + X[:, 3] * E[:, 1] > 0.3).astype(int)
    model = ROPAPlus().fit(X, y, E, [("HOG", "color", 3), ("HOG-D", "depth", 2)], ["lux_norm", "depth_valid"])

    class Fitted:
        model_ = model

    t = _context_map({"ROPA+": Fitted(), "HOG": object()})
    assert list(t.columns) == ["method", "modality", "sensor", "context", "calibration"]
    assert t["method"].unique().tolist() == ["ROPA+"] and len(t) == 4
    assert np.isclose(t["calibration"].sum(), 1.0)
    assert _context_map({"HOG": object()}) is None


def test_every_registered_method_has_its_own_weights_folder():
    slugs = [method_slug(name) for name in TABLE1_ORDER]
    assert len(set(slugs)) == len(slugs), slugs
    assert method_slug("ROPA+") == "ROPA-plus" and method_slug("ROPA (CV)") == "ROPA-CV"


def _png_width(path) -> int:
    return int.from_bytes(path.read_bytes()[16:20], "big")     # the IHDR chunk's width


@pytest.mark.slow
def test_the_transitions_panel_is_drawn_when_no_change_of_light_happened(tmp_path):
    """An empty transitions.csv is a result (no 10x change in any test run): the panel is still
    drawn, as wide as with changes; without the file there is none."""
    from peac.report.adaptation_figures import draw_adaptation

    rep = hand_made_report(tmp_path, "recorded")
    with_changes = draw_adaptation(rep / "adaptation.csv", tmp_path / "with.png", rep / "transitions.csv")
    empty = tmp_path / "empty.csv"
    write_csv(empty, pd.read_csv(rep / "transitions.csv").iloc[0:0])
    none = draw_adaptation(rep / "adaptation.csv", tmp_path / "none.png", empty)
    without = draw_adaptation(rep / "adaptation.csv", tmp_path / "without.png", tmp_path / "missing.csv")
    assert len(pd.read_csv(rep / "transitions.csv")) > 0
    assert abs(_png_width(none) - _png_width(with_changes)) < 20          # tight bounding boxes differ by a pixel
    assert _png_width(none) > _png_width(without) + 200
