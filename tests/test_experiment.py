"""Protocol, train, eval and sweep on a small feature cache written in the real format,
with toy methods defined here (registered only for the duration of a test)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from peac.baselines import registry
from peac.baselines.base import Method, SensorWeights
from peac.cache import FeatureFileWriter, instance_path, load_features
from peac.errors import PeacError
from peac.experiment.evaluation import evaluate
from peac.experiment.protocol import Protocol, load_experiment_config, parse_override
from peac.split import evenly_spaced, frame_quotas, make_split, select_training_frames
from peac.experiment.reproduce import find_data
from peac.experiment.stamps import Stage, content_fingerprint, run_stage
from peac.decisions import assign_folds
from peac.experiment.sweep import sweep
from peac.experiment.train import train
from tests.fakedata import write_fake_dataset
from tests.methodfakes import fake_layout

HASH = "0123456789ab"
LAYOUT = [("HOG", "color", 3), ("HOG-D", "depth", 2)]
FRAMES, PROPOSALS = 24, 3


def write_cache(cache_root, instances=None, config_hash=HASH, layout=LAYOUT, source="synthetic", dark=()):
    """A cache folder CACHE/<hash>/ of fake proposal rows: proposal 0 lies on the person, the
    others do not; the first feature column tells them apart, more so in bright frames.
    ``dark``: the (scenario, instance) recorded without lux (NaN lux)."""
    instances = instances or {1: 4, 2: 1, 3: 1}
    cache_dir = cache_root / config_hash
    for s, count in instances.items():
        for i in range(1, count + 1):
            rng = np.random.default_rng(100 * s + i)
            f = np.repeat(np.arange(FRAMES), PROPOSALS)
            p = np.tile(np.arange(PROPOSALS), FRAMES)
            has_person = np.repeat(np.arange(FRAMES) % 6 != 5, PROPOSALS)
            iou = np.where((p == 0) & has_person, 0.8, 0.1).astype(np.float32)
            label = (iou >= 0.5).astype(np.int8)
            lux_norm = np.repeat(np.linspace(0.05, 0.95, FRAMES), PROPOSALS)
            keys = {
                "scenario": np.full(len(f), s, np.int64), "instance": np.full(len(f), i, np.int64),
                "frame": f.astype(np.int64), "proposal": p.astype(np.int64), "timestamp_s": f / 10.0,
                "x": np.full(len(f), 5, np.float32), "y": np.full(len(f), 5, np.float32),
                "w": np.full(len(f), 10, np.float32), "h": np.full(len(f), 20, np.float32),
                "iou": iou, "label": label, "has_person": has_person,
                "lux": 10 ** (lux_norm * 5.6 - 1), "lux_norm": lux_norm,
            }
            if (s, i) in dark:
                keys["lux"] = keys["lux_norm"] = np.full(len(f), np.nan)
            feats = {}
            for name, _, width in layout:
                block = rng.normal(0, 0.3, (len(f), width)).astype(np.float32)
                block[:, 0] += label * (0.5 + lux_norm)
                feats[name] = block
            meta = {"config_hash": config_hash, "modalities": [list(m) for m in layout], "frames": FRAMES,
                    "scenario": s, "instance": i, "sources": {}, "dataset_root": "", "dataset_source": source}
            path = instance_path(cache_dir, s, i)
            path.parent.mkdir(parents=True, exist_ok=True)
            with FeatureFileWriter(path, layout, meta) as w:
                w.write(keys, feats)
    return cache_dir


class ToyModel:
    """What the report reads from a ROPA-like model: sensor and modality weights."""

    def __init__(self, modalities):
        self.modalities_ = modalities

    def sensor_importance(self, E):
        e = np.asarray(E, dtype=np.float64).reshape(-1)
        return np.column_stack([e, 1 - e])

    def modality_importance(self):
        return np.array([0.75, 0.25])

    def modality_calibration(self):
        return np.array([0.4, 0.6])


class Toy(Method):
    """Thresholds the first HOG column at the midpoint of the class means (alpha shifts it)."""

    name = "Toy"
    consumes = "features"
    modalities = ("HOG", "HOG-D")
    defaults = {"alpha": 0.1, "beta": 0.1}

    def _fit(self, data):
        x, y = data.features.X[:, 0], data.features.y
        self.cut_ = float((x[y == 1].mean() + x[y == 0].mean()) / 2) + float(self.params["alpha"]) - 0.1
        self.log_["objective"] = [3.0, 2.0, 1.5]
        self.model_ = ToyModel([tuple(m) for m in data.features.modalities])

    def _score(self, data):
        return data.features.X[:, 0] - self.cut_

    def _state(self):
        return {"cut": np.array([self.cut_])}, {}

    def _set_state(self, arrays, state, folder):
        self.cut_ = float(arrays["cut"][0])
        self.model_ = ToyModel(self.modalities_)

    def modality_weights(self):
        return {"HOG": 0.75, "HOG-D": 0.25}

    def sensor_weights(self, data):
        # the adaptation hook: any method returning one joins the report's adaptation section
        e = data.features.E[:, 0]
        return SensorWeights(["color", "depth"], np.column_stack([e, 1 - e]), calibration=1 + e)


class NeedsFile(Method):
    name = "NeedsFile"
    consumes = "features"
    defaults = {"weights": ""}

    @classmethod
    def availability(cls, params=None):
        return None if (params or {}).get("weights") else "no weights supplied: pass --yolo-weights FILE"


@pytest.fixture
def toys(monkeypatch):
    registry.load_methods()
    monkeypatch.setitem(registry.METHODS, "Toy", Toy)
    monkeypatch.setitem(registry.METHODS, "NeedsFile", NeedsFile)


def small_config(*extra):
    return load_experiment_config(None, ["protocol.train_frames=30", "metrics.bootstrap_samples=200",
                                         "report.weights_method='Toy'", "sweep.method='Toy'",
                                         "sweep.alphas=[0.1, 0.5]", "sweep.betas=[0.1]", "sweep.folds=2", *extra])


# --- the protocol --------------------------------------------------------------------------
def test_override_parsing():
    assert parse_override("protocol.train_frames=200") == {"protocol": {"train_frames": 200}}
    assert parse_override("sweep.alphas=[0.1, 1]") == {"sweep": {"alphas": [0.1, 1]}}
    assert parse_override("report.weights_method=Fusion") == {"report": {"weights_method": "Fusion"}}
    with pytest.raises(PeacError, match="TABLE.KEY=VALUE"):
        parse_override("no_equals_sign")


def test_config_defaults_are_the_papers():
    cfg = load_experiment_config()
    p = Protocol.from_config(cfg)
    assert (p.train_frames, p.held_out, p.iou_threshold, p.max_gap_s) == (4000, 5, 0.5, 1.0)
    assert cfg["methods"]["ROPA"] == {"alpha": 0.1, "beta": 0.1}
    assert cfg["paper"]["table1"]["ROPA"] == [96.91, 89.72, 79.17]
    with pytest.raises(PeacError, match="iou_threshold"):
        load_experiment_config(None, ["metrics.iou_threshold=1.5"])


@pytest.mark.parametrize(
    "n1, train, held, rule",
    [
        (20, list(range(1, 16)), [16, 17, 18, 19, 20], "the last 5 of 20"),
        (10, [1, 2, 3, 4, 5], [6, 7, 8, 9, 10], "the last 5 of 10"),
        (9, [1, 2, 3, 4, 5], [6, 7, 8, 9], "the last half (4)"),
        (4, [1, 2], [3, 4], "the last half (2)"),
        (3, [1, 2], [3], "the last half (1)"),
    ],
)
def test_split(n1, train, held, rule):
    instances = [(1, i) for i in range(1, n1 + 1)] + [(2, 1), (2, 2), (3, 1)]
    split = make_split(instances, Protocol())
    assert split.train == tuple((1, i) for i in train)
    assert split.test == tuple([(1, i) for i in held] + [(2, 1), (2, 2), (3, 1)])
    assert rule in split.rule


def test_split_needs_two_training_scenario_instances():
    with pytest.raises(PeacError, match="at least 2"):
        make_split([(1, 1), (2, 1)], Protocol())


@pytest.mark.parametrize(
    "counts, total, quotas",
    [
        ([100, 100, 100], 90, [30, 30, 30]),
        ([10, 100, 100], 90, [10, 40, 40]),   # a short instance gives its unused share to the others
        ([10, 20], 100, [10, 20]),            # fewer frames than asked: all of them
        ([50, 50, 50], 100, [33, 33, 34]),
    ],
)
def test_frame_quotas(counts, total, quotas):
    assert frame_quotas(counts, total) == quotas


def test_evenly_spaced_frames():
    assert evenly_spaced(10, 5).tolist() == [1, 3, 5, 7, 9]
    assert evenly_spaced(10, 1).tolist() == [5]
    assert evenly_spaced(4, 9).tolist() == [0, 1, 2, 3]
    assert len(set(evenly_spaced(1000, 999).tolist())) == 999


def test_training_frames_keep_every_proposal_of_a_chosen_frame():
    keys = pd.DataFrame({"scenario": 1, "instance": np.repeat([1, 2], 20), "frame": np.tile(np.repeat(np.arange(10), 2), 2)})
    mask = select_training_frames(keys, 6)
    chosen = keys[mask]
    assert len(chosen) == 12  # 3 frames per instance, 2 proposals each
    assert chosen.groupby("instance")["frame"].unique().map(list).to_dict() == {1: [1, 5, 8], 2: [1, 5, 8]}


# --- train and eval --------------------------------------------------------------------------
def test_train_writes_models_log_and_config(tmp_path, toys):
    cache_dir = write_cache(tmp_path / "cache")
    result = train(cache_dir, tmp_path / "run", small_config(), methods=["Toy,NeedsFile"], progress=False)
    assert result.trained == ["Toy"] and "--yolo-weights" in result.not_run["NeedsFile"]
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["feature_config_hash"] == HASH
    assert run["modalities"] == [list(m) for m in LAYOUT]
    assert run["split"]["train"] == [[1, 1], [1, 2]]
    assert run["split"]["test"] == [[1, 3], [1, 4], [2, 1], [3, 1]]
    assert run["train_frames"] == 30 and run["train_rows"] == 30 * PROPOSALS
    assert run["methods"]["NeedsFile"] == {"status": "not run", "reason": result.not_run["NeedsFile"], "display_name": "NeedsFile"}
    log = json.loads((tmp_path / "run" / "training_log.json").read_text())
    assert log["methods"]["Toy"]["objective"] == [3.0, 2.0, 1.5] and log["methods"]["Toy"]["seconds"] >= 0
    assert json.loads((tmp_path / "run" / "config.json").read_text())["protocol"]["train_frames"] == 30
    assert (tmp_path / "run" / "models" / "Toy" / "method.json").is_file()
    assert not (tmp_path / "run" / "models" / "NeedsFile").exists()


def test_train_yolo_weights_make_the_method_available(tmp_path, toys):
    cache_dir = write_cache(tmp_path / "cache")
    weights = tmp_path / "w.onnx"
    weights.write_bytes(b"x")
    with pytest.raises(NotImplementedError):  # available now, so it is fitted (and the toy cannot fit)
        train(cache_dir, tmp_path / "run", small_config(), methods=["NeedsFile"], yolo_weights=weights, progress=False)


def run_and_eval(tmp_path, name="report"):
    cache_dir = tmp_path / "cache" / HASH
    if not cache_dir.exists():
        write_cache(tmp_path / "cache")
    if not (tmp_path / "run" / "run.json").exists():
        train(cache_dir, tmp_path / "run", small_config(), methods=["Toy", "NeedsFile"], progress=False)
    return evaluate(tmp_path / "run", cache_dir, tmp_path / name, progress=False)


@pytest.mark.slow
def test_eval_writes_every_report_file(tmp_path, toys):
    result = run_and_eval(tmp_path)
    rep = tmp_path / "report"
    for name in ("table1.md", "table1.csv", "per_instance.csv", "results.json", "report.md", "fig6_modalities.csv",
                 "accuracy_vs_light.csv", "figures/fig6_modalities.png", "figures/accuracy_vs_light.png"):
        assert (rep / name).is_file(), name
    for s in (1, 2, 3):
        assert (rep / "figures" / f"weights_Toy_scenario{s}.png").is_file()
    assert (rep / "figures" / "adaptation.png").is_file()
    weights = pd.read_csv(rep / "weights" / "Toy" / "scenario1_instance03.csv")
    assert list(weights.columns) == ["frame", "timestamp_s", "lux", "lux_norm", "color_weight", "depth_weight",
                                     "calibration_factor", "color_representativeness", "depth_representativeness",
                                     "best_proposal", "correct"]
    assert len(weights) == FRAMES
    np.testing.assert_allclose(weights["color_weight"], weights["lux_norm"], atol=1e-6)  # the toy's rule
    np.testing.assert_allclose(weights["color_representativeness"] + weights["depth_representativeness"], 1, atol=1e-9)
    adaptation = pd.read_csv(rep / "adaptation.csv")
    assert list(adaptation.columns) == ["method", "scope", "lux_low", "lux_high", "n_frames", "color_share", "depth_share",
                                        "color_representativeness", "depth_representativeness",
                                        "median_calibration_factor", "frame_accuracy", "fusion_frame_accuracy",
                                        "gain_over_fusion"]
    assert set(adaptation["method"]) == {"Toy"} and adaptation["fusion_frame_accuracy"].isna().all()  # no Fusion run
    everything = adaptation[adaptation["scope"] == "all"]
    assert everything["n_frames"].sum() == 4 * FRAMES and len(everything) == 10
    changes = pd.read_csv(rep / "transitions.csv")
    assert len(changes) == 4 and set(changes["direction"]) == {"brighter"}  # one rising ramp per test run

    table = pd.read_csv(rep / "table1.csv")
    assert table["method"].tolist() == ["Toy", "NeedsFile"]
    toy, needs = table.iloc[0], table.iloc[1]
    assert toy["status"] == "ok" and needs["status"] == "not run" and "--yolo-weights" in needs["reason"]
    assert toy["scenario1_instances"] == 2 and toy["scenario2_instances"] == 1
    assert 0 <= toy["scenario1_ci_low_pct"] <= toy["scenario1_mean_pct"] <= toy["scenario1_ci_high_pct"] <= 100
    assert np.isnan(needs["scenario1_mean_pct"])
    assert {"paper_scenario1_pct", "paper_scenario2_pct", "paper_scenario3_pct"} <= set(table.columns)

    per = pd.read_csv(rep / "per_instance.csv")
    assert per[["scenario", "instance"]].values.tolist() == [[1, 3], [1, 4], [2, 1], [3, 1]]
    res = json.loads((rep / "results.json").read_text())
    assert res["source"] == "synthetic"
    mean = res["methods"]["Toy"]["scenarios"]["1"]["frame_accuracy"]["mean"]
    assert mean == pytest.approx(per[per["scenario"] == 1]["frame_accuracy"].mean(), abs=1e-6)  # CSVs keep 6 decimals
    assert table.loc[0, "scenario1_mean_pct"] == pytest.approx(100 * mean, abs=1e-6)
    report = (rep / "report.md").read_text()
    assert "**synthetic** data" in report and "figures/weights_Toy_scenario1.png" in report
    assert "## Adaptation to light" in report and "representativeness" in report
    assert "NeedsFile: no weights supplied" in report
    assert result.table["method"].tolist() == ["Toy", "NeedsFile"]


@pytest.mark.slow
def test_eval_bytes_are_deterministic(tmp_path, toys):
    run_and_eval(tmp_path, "a")
    run_and_eval(tmp_path, "b")
    files = ["table1.csv", "table1.md", "results.json", "per_instance.csv", "fig6_modalities.csv", "accuracy_vs_light.csv",
             "weights/Toy/scenario1_instance03.csv", "weights/Toy/scenario3_instance01.csv", "adaptation.csv",
             "transitions.csv"]
    for name in files:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    text = (tmp_path / "a" / "results.json").read_text()
    assert "seconds" not in text and "time" not in json.loads(text)


@pytest.mark.slow
def test_eval_refuses_a_cache_of_another_feature_config(tmp_path, toys):
    run_and_eval(tmp_path)
    other = write_cache(tmp_path / "other", config_hash="ba9876543210")
    with pytest.raises(PeacError, match="trained on 0123456789ab"):
        evaluate(tmp_path / "run", other, tmp_path / "r2", progress=False)
    with pytest.raises(PeacError, match="no features for feature config 0123456789ab"):
        evaluate(tmp_path / "run", tmp_path / "other", tmp_path / "r2", progress=False)


@pytest.mark.slow
def test_eval_refuses_a_cache_with_other_modalities(tmp_path, toys):
    run_and_eval(tmp_path)
    other = write_cache(tmp_path / "other", layout=[("HOG", "color", 4), ("HOG-D", "depth", 2)])
    with pytest.raises(PeacError, match=r"holds modalities HOG\(4\), HOG-D\(2\), the run was trained on HOG\(3\), HOG-D\(2\)"):
        evaluate(tmp_path / "run", other, tmp_path / "r2", progress=False)


def test_eval_refuses_a_folder_that_is_not_a_run(tmp_path, toys):
    write_cache(tmp_path / "cache")
    with pytest.raises(PeacError, match="not a trained run"):
        evaluate(tmp_path / "nothing", tmp_path / "cache" / HASH, tmp_path / "r", progress=False)


def test_train_refuses_a_cache_root_without_this_feature_config(tmp_path, toys):
    write_cache(tmp_path / "cache")
    with pytest.raises(PeacError, match="it holds 0123456789ab"):
        train(tmp_path / "cache", tmp_path / "run", small_config(), methods=["Toy"], progress=False)
    with pytest.raises(PeacError, match="no such feature cache folder"):
        train(tmp_path / "missing", tmp_path / "run", small_config(), methods=["Toy"], progress=False)


# --- the sweep ---------------------------------------------------------------------------
def test_folds_are_whole_instances():
    folds = assign_folds([(1, 3), (1, 1), (1, 2), (1, 5), (1, 4)], 3)
    assert folds == [[(1, 1), (1, 4)], [(1, 2), (1, 5)], [(1, 3)]]
    assert assign_folds([(1, 1), (1, 2)], 3) == [[(1, 1)], [(1, 2)]]


def test_sweep_writes_the_grid_and_its_folds(tmp_path, toys):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 6, 2: 1, 3: 1})
    result = sweep(cache_dir, tmp_path / "sweep", small_config(), progress=False)
    grid = pd.read_csv(tmp_path / "sweep" / "fig7_sweep.csv")
    assert list(grid.columns) == ["method", "alpha", "beta", "feature_scale", "frame_accuracy", "std", "n_instances", "folds"]
    assert grid[["alpha", "beta"]].values.tolist() == [[0.1, 0.1], [0.5, 0.1]]
    assert grid["feature_scale"].tolist() == [1.0, 1.0]  # the toy has no feature_scale: swept over alpha x beta alone
    assert grid["n_instances"].tolist() == [3, 3] and grid["folds"].tolist() == [2, 2]
    folds = pd.read_csv(tmp_path / "sweep" / "fig7_sweep_folds.csv")
    # every validation instance is a training instance (1-3 of 6), each in exactly one fold
    assert sorted(set(folds["instance"])) == [1, 2, 3]
    assert folds.groupby("instance")["fold"].nunique().max() == 1
    assert (tmp_path / "sweep" / "figures" / "fig7_sweep.png").is_file()
    assert result.best["alpha"] == 0.1  # the toy's cut moves away from the midpoint as alpha grows


#: a block per modality (Table 1's six), as ROPA and Fusion read them
EVERY_MODALITY = fake_layout({"HOG": 3, "LBP": 2, "GIST": 2, "HOG-D": 3, "LBP-D": 2, "GIST-D": 2}, other=2)


def ropa_config(*extra):
    return load_experiment_config(None, ["protocol.train_frames=200", "metrics.bootstrap_samples=50",
                                         "sweep.alphas=[0.1, 1.0]", "sweep.betas=[0.1]",
                                         "sweep.feature_scales=[1.0, 0.01, 0.001]", "sweep.folds=2", *extra])


@pytest.mark.slow
def test_sweep_chooses_feature_scale_and_trains_the_cv_row(tmp_path):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 6, 2: 1, 3: 1}, layout=EVERY_MODALITY)
    cfg = ropa_config()
    result = sweep(cache_dir, tmp_path / "sweep", cfg, progress=False)
    grid = pd.read_csv(tmp_path / "sweep" / "fig7_sweep.csv")
    assert len(grid) == 2 * 1 * 3 and sorted(set(grid["feature_scale"])) == [0.001, 0.01, 1.0]
    chosen = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert chosen["chosen"] == {k: result.best[k] for k in ("alpha", "beta", "feature_scale")}
    # the folds hold Scenario I training instances only (1-3 of 6; 4-6 and Scenarios II, III are test instances)
    assert sorted(i for fold in chosen["fold_instances"] for i in fold) == [[1, 1], [1, 2], [1, 3]]
    again = sweep(cache_dir, tmp_path / "sweep2", cfg, progress=False)
    for name in ("fig7_sweep.csv", "fig7_sweep_folds.csv", "sweep.json"):
        assert (tmp_path / "sweep" / name).read_bytes() == (tmp_path / "sweep2" / name).read_bytes(), name
    assert again.best == result.best

    methods = ["ROPA", "ROPA (CV)", "Fusion"]
    plain = train(cache_dir, tmp_path / "plain", cfg, methods=methods, progress=False)
    assert "sweep" in plain.not_run["ROPA (CV)"]
    train(cache_dir, tmp_path / "run", cfg, methods=methods, sweep=tmp_path / "sweep", progress=False)
    saved = json.loads((tmp_path / "run" / "models" / "ROPA (CV)" / "method.json").read_text())
    assert {k: saved["params"][k] for k in ("alpha", "beta", "feature_scale")} == chosen["chosen"]
    assert json.loads((tmp_path / "run" / "models" / "ROPA" / "method.json").read_text())["params"]["feature_scale"] == 1.0
    for name in ("a", "b"):
        evaluate(tmp_path / "run", cache_dir, tmp_path / name, progress=False)
    rep = tmp_path / "a"
    assert pd.read_csv(rep / "table1.csv")["method"].tolist() == methods
    text = (rep / "report.md").read_text()
    c = chosen["chosen"]
    assert f"ROPA (CV) with alpha = {c['alpha']:g}, beta = {c['beta']:g}, feature_scale = {c['feature_scale']:g}" in text
    assert "![Fig. 7](figures/fig7_sweep.png)" in text and (rep / "figures" / "fig7_sweep.png").is_file()
    adaptation = pd.read_csv(rep / "adaptation.csv")
    assert list(dict.fromkeys(adaptation["method"])) == ["ROPA", "ROPA (CV)"]  # Fusion exposes no adaptation
    full = adaptation[adaptation["n_frames"] > 0]
    np.testing.assert_allclose(full["gain_over_fusion"], full["frame_accuracy"] - full["fusion_frame_accuracy"], atol=1e-6)
    np.testing.assert_allclose(full["color_share"] + full["depth_share"], 1, atol=1e-6)
    for png in ("weights_ROPA_scenario1", "weights_ROPA-CV_scenario3", "adaptation"):
        assert (rep / "figures" / f"{png}.png").is_file(), png
    for name in ("adaptation.csv", "transitions.csv", "weights/ROPA-CV/scenario2_instance01.csv", "results.json",
                 "table1.csv", "fig7_sweep.csv"):
        assert (rep / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


@pytest.mark.slow
def test_train_refuses_a_sweep_of_other_features(tmp_path):
    cache_dir = write_cache(tmp_path / "cache", instances={1: 6, 2: 1, 3: 1}, layout=EVERY_MODALITY)
    cfg = ropa_config()
    sweep(cache_dir, tmp_path / "sweep", cfg, progress=False)
    info = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    (tmp_path / "sweep" / "sweep.json").write_text(json.dumps({**info, "feature_config_hash": "ffffffffffff"}))
    with pytest.raises(PeacError, match="feature config ffffffffffff"):
        train(cache_dir, tmp_path / "run", cfg, methods=["ROPA (CV)"], sweep=tmp_path / "sweep", progress=False)
    with pytest.raises(PeacError, match="no sweep result"):
        train(cache_dir, tmp_path / "run", cfg, methods=["ROPA (CV)"], sweep=tmp_path / "nothing", progress=False)


@pytest.mark.slow
def test_training_and_scoring_in_parallel_give_the_same_files(tmp_path, monkeypatch):
    """--jobs 2 fits each method alone in a worker (the costliest first) and scores the test
    instances two at a time, joined in split order: the same model files and report bytes."""
    cache_dir = write_cache(tmp_path / "cache", instances={1: 6, 2: 2, 3: 2}, layout=EVERY_MODALITY)
    cfg = ropa_config()
    methods = ["HOG", "Fusion", "ROPA"]
    one = train(cache_dir, tmp_path / "one", cfg, methods=methods, progress=False)
    import peac.experiment.evaluation as evaluation
    import peac.experiment.train as training

    def refuse(*args, **kwargs):
        raise AssertionError("the parent of parallel work loads what only its workers need")

    with monkeypatch.context() as patch:  # the workers read the training rows; the parent only their keys
        patch.setattr(training, "load_training_set", refuse)
        two = train(cache_dir, tmp_path / "two", cfg, methods=methods, progress=False, jobs=2)
    assert one.trained == two.trained and sorted(one.trained) == sorted(methods)
    for name in methods:
        files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one" / "models" / name).rglob("*") if p.is_file())
        assert files
        for rel in files:
            a, b = ((tmp_path / r / rel) for r in ("one", "two"))
            assert a.read_bytes() == b.read_bytes(), rel  # method.json too: no wall time inside
    run_one, run_two = (json.loads((tmp_path / r / "run.json").read_text()) for r in ("one", "two"))
    assert run_one == run_two
    assert set(json.loads((tmp_path / "two" / "training_log.json").read_text())["methods"]) == set(methods)

    evaluate(tmp_path / "one", cache_dir, tmp_path / "rep1", progress=False)
    with monkeypatch.context() as patch:  # the workers load the models; the parent none
        patch.setattr(evaluation, "load_method", refuse)
        evaluate(tmp_path / "one", cache_dir, tmp_path / "rep2", progress=False, jobs=2)
    written = sorted(p.relative_to(tmp_path / "rep1") for p in (tmp_path / "rep1").rglob("*")
                     if p.is_file() and p.suffix in (".csv", ".json", ".md"))
    assert any(str(rel).startswith("weights/ROPA/") for rel in written)
    for rel in written:
        assert (tmp_path / "rep1" / rel).read_bytes() == (tmp_path / "rep2" / rel).read_bytes(), rel
    with pytest.raises(PeacError, match="--jobs must be at least 1"):
        evaluate(tmp_path / "one", cache_dir, tmp_path / "rep3", progress=False, jobs=0)


# --- stage stamps (peac reproduce) ----------------------------------------------------------
def test_stage_skips_reruns_on_changed_input_and_resumes_after_interruption(tmp_path):
    out, stamps = tmp_path / "out.txt", tmp_path / "stamps"
    state = {"input": "a", "runs": 0, "fail": False}

    def work():
        state["runs"] += 1
        if state["fail"]:
            raise KeyboardInterrupt
        out.write_text(f"made from {state['input']}")

    stage = Stage("make", lambda: {"input": state["input"]},
                  lambda: content_fingerprint([out], tmp_path) if out.is_file() else None, work)
    assert run_stage(stage, stamps) is True and state["runs"] == 1
    assert run_stage(stage, stamps) is False and state["runs"] == 1      # up to date: skipped
    state["input"] = "b"
    assert run_stage(stage, stamps) is True and out.read_text() == "made from b"  # input changed: reruns
    out.write_text("edited by hand")
    assert run_stage(stage, stamps) is True and out.read_text() == "made from b"  # output changed: reruns
    state.update(input="c", fail=True)
    with pytest.raises(KeyboardInterrupt):
        run_stage(stage, stamps)
    assert not (stamps / "make.json").exists()                           # an interrupted stage leaves no stamp
    state["fail"] = False
    assert run_stage(stage, stamps) is True and out.read_text() == "made from c"
    assert json.loads((stamps / "make.json").read_text())["input_detail"] == {"input": "c"}


def test_reproduce_finds_a_release_where_peac_fetch_puts_it(tmp_path, monkeypatch):
    monkeypatch.setenv("PEAC_DATA", str(tmp_path / "dest"))
    out = tmp_path / "out"
    assert find_data(out, None, "small") == (out / "data" / "synthetic-small", True)
    root = write_fake_dataset(tmp_path / "dest" / "PEAC")
    assert find_data(out, None, "small") == (root, False)


def test_training_set_is_one_route_from_the_cache_to_the_training_rows(tmp_path):
    """``TrainingSet``: the split of what the cache holds, the protocol's training frames as keys
    alone, the same rows with their features, and the same rows again instance by instance."""
    from peac.experiment.data import TrainingSet

    cache_dir = write_cache(tmp_path / "cache")
    protocol = Protocol.from_config(load_experiment_config(overrides=["protocol.train_frames=30"]))
    training = TrainingSet.open(cache_dir, protocol)  # --cache naming the hash folder itself
    assert training.cache_dir == cache_dir
    assert training.split == make_split([(1, i) for i in range(1, 5)] + [(2, 1), (3, 1)], protocol)
    every = load_features(cache_dir, instances=training.split.train)
    expected = every.select_rows(select_training_frames(every.keys, 30))
    rows = training.rows()
    assert training.keys.X.shape == (len(expected.y), 0) and training.frames == 30
    pd.testing.assert_frame_equal(training.keys.keys, expected.keys)
    np.testing.assert_array_equal(rows.X, expected.X)
    pd.testing.assert_frame_equal(rows.keys, expected.keys)
    parts = list(training.by_instance())
    assert [tuple(p.keys[["scenario", "instance"]].iloc[0]) for p in parts] == sorted(training.split.train)
    np.testing.assert_array_equal(np.concatenate([p.X for p in parts]), expected.X)
    pd.testing.assert_frame_equal(pd.concat([p.keys for p in parts], ignore_index=True), expected.keys)


def test_the_rows_sharing_x_t_x_compute_it_once_and_train_the_same_models(tmp_path, monkeypatch):
    """ROPA and Fusion read the same six blocks: train computes their X^T X once
    (ropa.statistics.GramCache), and each saved model is the bytes of its fit alone."""
    from peac.baselines.base import MethodData
    from peac.baselines.registry import get_method
    from peac.experiment.data import load_training_set
    from peac.experiment.train import params_for
    from ropa import solver

    cache_dir = write_cache(tmp_path / "cache", instances={1: 4, 2: 1, 3: 1}, layout=EVERY_MODALITY)
    cfg = ropa_config()
    passes = []
    real_gram = solver.gram
    monkeypatch.setattr(solver, "gram", lambda X, *a, **k: passes.append(X.shape) or real_gram(X, *a, **k))
    run = train(cache_dir, tmp_path / "run", cfg, methods=["HOG", "Fusion", "ROPA"], progress=False)
    assert sorted(run.trained) == ["Fusion", "HOG", "ROPA"] and len(passes) == 1
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    split = make_split([(1, i) for i in range(1, 5)] + [(2, 1), (3, 1)], Protocol.from_config(cfg))
    rows = load_training_set(cache_dir, split.train, Protocol.from_config(cfg).train_frames)
    assert info["train_rows"] == len(rows.y) and info["modalities"] == [list(m) for m in rows.modalities]
    for name in ("Fusion", "ROPA"):
        alone = get_method(name)(**params_for(cfg, name, None)).fit(MethodData(rows))
        alone.save(tmp_path / "alone" / name)
        assert (tmp_path / "alone" / name / "ropa.npz").read_bytes() == \
            (tmp_path / "run" / "models" / name / "ropa.npz").read_bytes()


def test_parallel_scoring_parts_start_with_the_costliest():
    """``peac eval --jobs``: each method that reads frames is a part of its own, the feature
    methods one part; every instance's costliest part (YOLO) is handed out first, the cheap
    feature part last, so the workers finish together."""
    from peac.experiment.evaluation import score_tasks

    names = ["ROPA", "HOG", "mCNN", "YOLO", "SSDLite", "HOG-SVM"]
    instances = [(1, 3), (2, 1)]
    tasks = score_tasks(instances, names)
    assert [(s, i) for s, i, _, _ in tasks[:2]] == instances
    assert [names for _, _, _, names in tasks[::2]] == [["YOLO"], ["SSDLite"], ["mCNN"], ["HOG-SVM"], ["ROPA", "HOG"]]
    # the parts are numbered in Table-1 order, so an instance joins them in that order
    part = {tuple(n): k for _, _, k, n in tasks}
    assert sorted(part, key=part.get) == [("ROPA", "HOG"), ("mCNN",), ("YOLO",), ("SSDLite",), ("HOG-SVM",)]
    assert len(tasks) == 5 * len(instances)
